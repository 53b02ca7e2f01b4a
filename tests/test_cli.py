import json
import os
import subprocess
import sys

import pytest

from it2p_lite import heatmaps
from it2p_lite.app import fetch
from it2p_lite.app.predict import CasesError, Predictor, predict_cases

from helpers import assert_one_line_error, run_cli


def test_predict_cli_matches_api_in_each_image_own_pixels(dataset, tmp_path):
    import cv2
    cmd = dataset.commands[15][0]
    big = tmp_path / "big.png"
    cv2.imwrite(str(big), cv2.resize(cv2.imread(str(dataset.image_path(15))), (500, 400)))
    cases = tmp_path / "cases.jsonl"
    cases.write_text(json.dumps({"image": str(dataset.image_path(15)), "command": cmd.text}) + "\n"
                     + json.dumps({"image": str(big), "command": cmd.text}) + "\n")
    out = tmp_path / "out.jsonl"
    r = run_cli("predict", "--cases", str(cases), "--out", str(out), "--samples", "10")
    assert r.returncode == 0, r.stderr
    rows = [json.loads(l) for l in out.read_text().splitlines()]
    from it2p_lite.data import QUESTIONS
    assert len(rows) == 2 and sorted(rows[0]["questions"]) == sorted(QUESTIONS)
    api = Predictor(samples=10).predict(str(dataset.image_path(15)), cmd.text)
    assert rows[0] == api
    assert abs(rows[0]["x"] - cmd.x) < 20 and abs(rows[0]["y"] - cmd.y) < 20
    assert abs(rows[1]["x"] - 2 * rows[0]["x"]) < 8 and abs(rows[1]["y"] - 1.6 * rows[0]["y"]) < 8


def test_predict_names_the_bad_line_and_keeps_earlier_ones(dataset, tmp_path):
    cases = tmp_path / "cases.jsonl"
    good = json.dumps({"image": str(dataset.image_path(19)), "command": "pick up the red block"})
    cases.write_text(good + "\n" + json.dumps({"image": "nope.jpg", "command": "pick up it"}) + "\n")
    out = tmp_path / "out.jsonl"
    r = run_cli("predict", "--cases", str(cases), "--out", str(out), "--samples", "5")
    assert r.returncode == 2 and "cases.jsonl:2" in r.stderr and "nope.jpg" in r.stderr
    assert "Traceback" not in r.stderr and f"{out} is unchanged" in r.stderr
    assert not out.exists() and len((tmp_path / "out.jsonl.partial").read_text().splitlines()) == 1
    cases.write_text(good + "\n{not json\n")
    with pytest.raises(CasesError, match=":2: not valid JSON"):
        predict_cases(cases, out, samples=5)


def test_bench_json_last_line(dataset):
    # the threads named in the JSON are the ones IT2P_THREADS gave the command (no --threads)
    r = run_cli("bench", "--json", "--samples", "10", "--repeats", "2",
                env={**os.environ, "IT2P_THREADS": "1"})
    assert r.returncode == 0, r.stderr
    result = json.loads(r.stdout.strip().splitlines()[-1])
    assert result["turn_ms"] > 0 and result["samples"] == 10
    for key in ("paper_way_ms", "turn_with_question_ms", "paper_way_p90_ms", "turn_p90_ms",
                "t100_turn_with_question_ms", "threads", "cpu", "torch"):
        assert key in result, key
    assert result["ratio_vs_paper"] == round(result["paper_way_ms"] / result["turn_with_question_ms"], 1)
    assert result["threads"] == 1 and "torch " in result["torch"]


@pytest.mark.parametrize("argv", [["demo"], ["reproduce"], ["train", "t2p"], ["bench"],
                                  ["predict", "--cases", "in.jsonl", "--out", "out.jsonl"]],
                         ids=lambda argv: argv[0])
def test_a_commands_threads_are_its_flag_else_it2p_threads_else_two(argv, monkeypatch):
    from it2p_lite.app.arguments import command_threads
    from it2p_lite.app.cli import parse_args as parser
    monkeypatch.delenv("IT2P_THREADS", raising=False)
    assert command_threads(parser(argv)) == 2
    monkeypatch.setenv("IT2P_THREADS", "1")
    assert command_threads(parser(argv)) == 1
    assert command_threads(parser(argv + ["--threads", "3"])) == 3
    monkeypatch.setenv("IT2P_THREADS", "many")
    with pytest.raises(ValueError, match="IT2P_THREADS"):
        command_threads(parser(argv))


def test_predict_runs_on_its_threads_and_gives_the_callers_back(dataset, tmp_path, monkeypatch,
                                                               capsys):
    import torch

    from it2p_lite.app.cli import main
    cases, out = tmp_path / "cases.jsonl", tmp_path / "out.jsonl"
    cases.write_text(json.dumps({"image": str(dataset.image_path(15)),
                                 "command": "pick up the red block"}) + "\n")
    seen, real = [], torch.set_num_threads
    monkeypatch.setattr(torch, "set_num_threads", lambda n: (seen.append(n), real(n))[1])
    torch.set_num_threads(2)
    monkeypatch.setenv("IT2P_THREADS", "1")
    assert main(["predict", "--cases", str(cases), "--out", str(out), "--samples", "2"]) == 0
    assert seen[1:] == [1, 2] and torch.get_num_threads() == 2  # its own, then the caller's
    assert len(out.read_text().splitlines()) == 1
    monkeypatch.setenv("IT2P_THREADS", "0")
    assert main(["predict", "--cases", str(cases), "--out", str(out), "--samples", "2"]) == 2
    assert_one_line_error(capsys.readouterr().err, "IT2P_THREADS")


def test_fetch_verifies_resumes_and_never_leaves_bad_files(dataset, tmp_path):
    base = dataset.root.as_uri() + "/"
    files = ["train_script/0000.txt", "train_img/0000.jpg"]
    dest = tmp_path / "data"
    assert fetch.fetch_data(dest, base=base, progress=False, only=files) == 2
    assert fetch.fetch_data(dest, base=base, progress=False, only=files) == 0  # already there
    assert (dest / files[1]).read_bytes() == (dataset.root / files[1]).read_bytes()
    # a source whose bytes differ is refused and leaves no file under the final name
    evil = tmp_path / "evil" / "train_script"
    evil.mkdir(parents=True)
    (evil / "0001.txt").write_text("0 0 pick up the block\n")
    with pytest.raises(fetch.FetchError, match="differs"):
        fetch.fetch_data(dest, base=(tmp_path / "evil").as_uri() + "/", progress=False,
                         only=["train_script/0001.txt"])
    assert not (dest / "train_script" / "0001.txt").exists()
    assert not list(dest.rglob("*.part"))


class RangeServer:
    """A local HTTP server of ``folder`` that honours ``Range: bytes=N-`` (206, or 416 when N
    is past the end); ``ranges`` lists the Range header of each request (None: none)."""

    def __init__(self, folder):
        import functools
        import http.server
        import threading
        self.ranges = ranges = []

        class Handler(http.server.SimpleHTTPRequestHandler):
            def do_GET(self):
                data = open(self.translate_path(self.path), "rb").read()
                rng = self.headers.get("Range")
                ranges.append(rng)
                start = int(rng.split("=")[1].split("-")[0]) if rng else 0
                if start >= len(data) and rng:
                    self.send_response(416)
                    self.send_header("Content-Range", f"bytes */{len(data)}")
                    self.send_header("Content-Length", "0")
                    self.end_headers()
                    return
                self.send_response(206 if rng else 200)
                if rng:
                    self.send_header("Content-Range", f"bytes {start}-{len(data) - 1}/{len(data)}")
                self.send_header("Content-Length", str(len(data) - start))
                self.end_headers()
                self.wfile.write(data[start:])

            def log_message(self, *args):
                pass

        self.httpd = http.server.ThreadingHTTPServer(
            ("127.0.0.1", 0), functools.partial(Handler, directory=str(folder)))
        self.url = f"http://127.0.0.1:{self.httpd.server_address[1]}/"
        self.thread = threading.Thread(target=self.httpd.serve_forever, daemon=True)
        self.thread.start()

    def close(self):
        self.httpd.shutdown()
        self.httpd.server_close()


def test_fetch_drops_a_part_the_server_cannot_resume_and_resumes_a_prefix(tmp_path):
    import hashlib
    src = tmp_path / "upstream"
    src.mkdir()
    data = bytes(range(256)) * 40
    (src / "f.bin").write_bytes(data)
    digest = hashlib.sha256(data).hexdigest()
    dest = tmp_path / "data" / "f.bin"
    part = dest.with_name("f.bin.part")
    server = RangeServer(src)
    try:
        dest.parent.mkdir()
        part.write_bytes(data + b"left over from another version")  # longer: HTTP 416
        assert fetch.fetch_file(server.url + "f.bin", dest, digest)
        assert dest.read_bytes() == data and not part.exists()
        assert server.ranges == [f"bytes={len(data) + 30}-", None]  # refused, then all of it
        dest.unlink()
        part.write_bytes(data[:1000])  # a prefix: resumed
        assert fetch.fetch_file(server.url + "f.bin", dest, digest)
        assert dest.read_bytes() == data and server.ranges[2:] == ["bytes=1000-"]
        dest.unlink()
        part.write_bytes(data)  # whole, not yet renamed: nothing to download
        assert fetch.fetch_file(server.url + "f.bin", dest, digest)
        assert dest.read_bytes() == data and len(server.ranges) == 3
    finally:
        server.close()


def test_fetch_refuses_network_when_offline(tmp_path, monkeypatch):
    with pytest.raises(fetch.FetchError, match="network"):
        fetch.fetch_data(tmp_path, progress=False, only=["train_script/0000.txt"], offline=True)
    monkeypatch.setenv("IT2P_OFFLINE", "1")  # the tests' setting (conftest)
    with pytest.raises(fetch.FetchError, match="network"):
        fetch.fetch_data(tmp_path, progress=False, only=["train_script/0000.txt"])
    monkeypatch.setenv("IT2P_OFFLINE", "0")
    assert not fetch.offline_by_default()


def test_check_data_missing_folder_is_clear(tmp_path):
    r = run_cli("check-data", str(tmp_path))
    assert r.returncode == 1 and "no dataset found" in r.stderr and "Traceback" not in r.stderr


def test_bench_ik_reports_the_whole_grid():
    r = run_cli("bench", "--ik")
    assert r.returncode == 0, r.stderr
    result = json.loads(r.stdout.strip().splitlines()[-1])
    assert result["points"] == 200 and result["percent"] == 100.0 and not result["unreachable"]
    assert result["max_error_mm"] < 1.0
    assert "200/200 converged" in r.stdout and "ms per solve" in r.stdout


def test_bench_default_samples_is_the_papers_t():
    from it2p_lite import uncertainty
    from it2p_lite.app import bench
    assert bench.T_SAMPLES == uncertainty.T_SAMPLES


def test_the_parser_bounds_samples_as_the_networks_do():
    from it2p_lite import uncertainty
    from it2p_lite.app import arguments
    assert arguments.MAX_SAMPLES == uncertainty.MAX_SAMPLES


def _predict_lines(tmp_path, lines, *options):
    cases, out = tmp_path / "cases.jsonl", tmp_path / "out.jsonl"
    cases.write_text("".join(json.dumps(line) + "\n" for line in lines))
    r = run_cli("predict", "--cases", str(cases), "--out", str(out), *options)
    assert r.returncode == 0, r.stderr
    return [json.loads(l) for l in out.read_text().splitlines()]


def test_predict_says_what_the_robot_does_and_plays_a_dialogue(dataset, tmp_path):
    """A dialogue through the command line: the robot asks, the person's answer is appended
    to the command (with the question in "asked"), and the robot picks the meant block; an
    impossible command is refused; a typed one is read and the robot says how."""
    image = str(dataset.image_path(15))
    meant = next(c for c in dataset.simulator[15] if c.text == "pick up the upper block"
                 and c.colour == "purple")
    assert "red" not in {b.colour for b in dataset.blocks(15)}
    first, refused, typed = _predict_lines(tmp_path, [
        {"image": image, "command": meant.text},
        {"image": image, "command": "pick up the red block"},
        {"image": image, "command": "Could you pick up the bule block, please?"}])
    assert first["action"] == "ask" and first["question"] in first["questions"]
    assert first["say"].endswith("one?") and first["read"] == meant.text
    assert first["question"] != "this", "the upper block is ambiguous: a colour or a place"
    # the person answers truthfully about the purple block
    from it2p_lite.interaction import simulator
    ans = simulator.answer(meant, first["question"], meant.text, [first["question"]],
                           pointed=(first["x"], first["y"]), mode="truthful")
    second, = _predict_lines(tmp_path, [{"image": image, "asked": [first["question"]],
                                         "command": simulator.extend_command(meant.text, ans)}])
    assert second["action"] == "pick" and second["question"] is None
    assert heatmaps.is_success(second["x"], second["y"], meant.x, meant.y)
    assert second["say"] == f"Picking the block at ({second['x']:.0f}, {second['y']:.0f})."
    assert refused["action"] == "refuse" and refused["say"] == "I see no red block."
    assert refused["question"] is None
    assert typed["read"] == "pick up the blue block" and typed["action"] == "pick"
    assert typed["say"].startswith("I read 'bule' as blue. I left out 'Could you' and 'please'. "
                                   "Picking the block at (")
    blue = next(b for b in dataset.blocks(15) if b.colour == "blue")
    assert heatmaps.is_success(typed["x"], typed["y"], blue.x, blue.y)


def test_predict_policy_option(dataset, tmp_path):
    image = str(dataset.image_path(15))
    line = [{"image": image, "command": "pick up the upper block"},
            {"image": image, "command": "pick up the red block"}]
    act = _predict_lines(tmp_path, line, "--policy", "act")
    assert [r["action"] for r in act] == ["pick", "pick"]      # never asks, never refuses
    fq = _predict_lines(tmp_path, line, "--policy", "fq")
    assert [r["action"] for r in fq] == ["ask", "ask"]         # the paper's protocol asks always
    r = run_cli("predict", "--cases", "x", "--out", "y", "--policy", "polite")
    assert r.returncode == 2 and "invalid choice: 'polite'" in r.stderr


def test_predict_refuses_a_bad_asked_list(dataset, tmp_path):
    cases, out = tmp_path / "cases.jsonl", tmp_path / "out.jsonl"
    cases.write_text(json.dumps({"image": str(dataset.image_path(15)), "command": "pick up the red block",
                                 "asked": ["sideways"]}) + "\n")
    r = run_cli("predict", "--cases", str(cases), "--out", str(out))
    assert r.returncode == 2 and "cases.jsonl:1" in r.stderr and "'sideways'" in r.stderr
    assert "Traceback" not in r.stderr


def test_the_precisions_are_the_decoders():
    from it2p_lite.app.bench import PRECISIONS
    from it2p_lite.fast import folded
    assert PRECISIONS == folded.PRECISIONS


def test_each_program_owns_its_arguments_and_the_dispatcher_imports_only_the_command():
    from it2p_lite.app import cli
    from it2p_lite.interaction.policy import POLICY_NAMES
    for command in cli.PROGRAMS:
        module = cli.program(command)
        assert callable(module.add_arguments) and callable(module.main), command
    args = cli.parse_args(["predict", "--cases", "in.jsonl", "--out", "out.jsonl", "--policy", "act"])
    assert args.fn is cli.program("predict").main and args.policy == "act"
    for name in POLICY_NAMES:
        assert cli.parse_args(["predict", "--cases", "c", "--out", "o", "--policy", name]).policy == name
    with pytest.raises(SystemExit):
        cli.parse_args(["predict", "--cases", "c", "--out", "o", "--policy", "clever"])
    code = ("import sys; from it2p_lite.app.cli import parse_args; parse_args(sys.argv[1:]); "
            "print(sorted(m for m in sys.modules if m == 'torch' or m.startswith('it2p_lite.app.')))")
    for argv in (["check-data", "x"], ["fetch-data"], ["bench", "--ik"]):
        out = subprocess.run([sys.executable, "-c", code, *argv], capture_output=True, text=True,
                             check=True).stdout
        modules = eval(out)
        assert "torch" not in modules, argv
        own = f"it2p_lite.app.{cli.PROGRAMS[argv[0]][0]}"
        assert own in modules and "it2p_lite.app.predict" not in modules, (argv, modules)


def test_predict_plays_a_yes_no_dialogue_and_a_negated_command(dataset, tmp_path):
    """Through the command line: a person who answers only "yes" or "no" (the yes/no
    person of the simulator) gets the meant block, and no pick is of a colour they denied
    or a command excluded; the answers go in "answers" or appended to the command."""
    from it2p_lite.interaction import simulator
    from it2p_lite.interaction.negation_cases import picked_block
    image = str(dataset.image_path(15))
    meant = next(c for c in dataset.simulator[15] if c.text == "pick up the upper block"
                 and c.colour == "purple")
    asked, answers = [], []
    for _ in range(5):
        r, = _predict_lines(tmp_path, [{"image": image, "command": meant.text, "asked": asked,
                                        "answers": answers}])
        if r["action"] != "ask":
            break
        ans = simulator.answer(meant, r["question"], meant.text, None,
                               pointed=(r["x"], r["y"]), mode="yesno")
        assert ans.text in ("yes", "no")
        asked, answers = asked + [r["question"]], answers + [ans.text]
    assert r["action"] == "pick" and heatmaps.is_success(r["x"], r["y"], meant.x, meant.y), (asked, answers)
    denied = {q for q, a in zip(asked, answers) if a == "no"}
    assert picked_block(dataset, 15, (r["x"], r["y"])).colour not in denied
    negated, appended = _predict_lines(tmp_path, [
        {"image": image, "command": "Pick up the upper block that is not yellow."},
        {"image": image, "command": "pick up the upper block no", "asked": ["yellow"]}])
    for r in (negated, appended):
        b = picked_block(dataset, 15, (r["x"], r["y"]))
        assert r["action"] in ("pick", "ask") and (b is None or b.colour != "yellow"), r
    assert negated["say"].startswith("I will not pick the yellow block.")
    assert negated["read"] == "pick up the upper block"


@pytest.mark.parametrize("asked", [{}, "", None, 0, "yellow", {"yellow": 1}, ["yellow"] * 1000])
def test_predict_checks_asked_and_answers_whatever_they_hold(dataset, tmp_path, asked):
    """Issue 30: {}, "", null and 0 were taken for "nothing asked" while "yellow" was refused."""
    cases, out = tmp_path / "cases.jsonl", tmp_path / "out.jsonl"
    for key in ("asked", "answers"):
        cases.write_text(json.dumps({"image": str(dataset.image_path(15)),
                                     "command": "pick up the upper block", key: asked}) + "\n")
        r = run_cli("predict", "--cases", str(cases), "--out", str(out))
        assert r.returncode == 2 and "cases.jsonl:1" in r.stderr and "Traceback" not in r.stderr
        assert (f"'{key}' must be a list" in r.stderr if not isinstance(asked, list) else
                "at most 16" in r.stderr if key == "asked" else "one answer a question" in r.stderr)
