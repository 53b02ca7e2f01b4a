"""Nothing lost, nothing hangs (issue 30): an earlier OUT survives a run that stops early,
pipes are refused without waiting, a full or unwritable cache is a warning, thresholds and
cache entries are checked against their digests, and a run folder is locked."""
import errno
import json
import os
import shutil
import signal
import subprocess
import sys
import time

import pytest
import torch

from it2p_lite.infra import cache, files
from it2p_lite import data as D
from it2p_lite import weights as W
from it2p_lite.app import cli
from it2p_lite.app.predict import CasesError, Predictor, predict_cases
from it2p_lite.training import loop
from it2p_lite.training.configs import TrainingError

from helpers import assert_cli_error

COMMAND = "pick up the yellow block"


def _cases(dataset, path, n, first=None):
    """``n`` lines on the 23 test images, distinct commands (no two lines share their maps)."""
    ids = dataset.test_ids
    lines = [json.dumps({"image": str(dataset.image_path(ids[k % len(ids)])),
                         "command": f"{COMMAND} {'please ' * (k // len(ids) % 5)}".strip()})
             for k in range(n)]
    path.write_text("\n".join(([first] if first else []) + lines) + "\n")
    return path


def _start_predict(cases, out, samples=100):
    return subprocess.Popen([sys.executable, "-m", "it2p_lite", "predict", "--cases", str(cases),
                             "--out", str(out), "--samples", str(samples)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))


def _wait_for_lines(path, n, proc, seconds=240):
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        if path.exists() and path.read_bytes().count(b"\n") >= n:
            return
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.2)
    raise AssertionError(f"{path} did not reach {n} lines")


def _whole_json_lines(path):
    text = path.read_text()
    assert text.endswith("\n")
    return [json.loads(x) for x in text.splitlines()]


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "Ctrl-C"])
def test_a_signal_leaves_out_as_it_was_and_the_lines_done_in_out_partial(dataset, tmp_path, sig):
    cases, out = _cases(dataset, tmp_path / "IN.jsonl", 400), tmp_path / "OUT.jsonl"
    partial = tmp_path / "OUT.jsonl.partial"
    out.write_text("the previous run's predictions\n")
    p = _start_predict(cases, out)
    _wait_for_lines(partial, 2, p)
    p.send_signal(sig)
    _, err = p.communicate(timeout=120)
    assert p.returncode == 128 + sig
    done = _whole_json_lines(partial)
    word = "terminated" if sig == signal.SIGTERM else "interrupted"
    assert err == (f"{word}; {out} is unchanged; the {len(done)} predictions before it are in "
                   f"{partial}\n")
    assert out.read_text() == "the previous run's predictions\n"
    assert 2 <= len(done) < 400 and all(d["action"] in ("pick", "ask", "refuse") for d in done)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["IN.jsonl", "OUT.jsonl", "OUT.jsonl.partial"]


@pytest.mark.slow
def test_after_sigkill_the_next_run_leaves_only_out(dataset, tmp_path):
    """A killed run leaves OUT.partial (named, not hidden); a second run into the same OUT
    meanwhile is refused in one line; the next run replaces OUT.partial and renames it."""
    cases, out = _cases(dataset, tmp_path / "IN.jsonl", 400), tmp_path / "OUT.jsonl"
    partial = tmp_path / "OUT.jsonl.partial"
    out.write_text("the previous run's predictions\n")
    p = _start_predict(cases, out)
    try:
        _wait_for_lines(partial, 1, p)
        second = _cases(dataset, tmp_path / "two.jsonl", 2)
        r = subprocess.run([sys.executable, "-m", "it2p_lite", "predict", "--cases", str(second),
                            "--out", str(out), "--samples", "2"], capture_output=True, text=True)
        assert r.returncode == 2
        assert_cli_error(r.stderr, f"{out}: another predict is writing it")
    finally:
        p.kill()
        p.communicate()
    assert out.read_text() == "the previous run's predictions\n" and partial.exists()
    r = subprocess.run([sys.executable, "-m", "it2p_lite", "predict", "--cases", str(second),
                        "--out", str(out), "--samples", "2"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert len(_whole_json_lines(out)) == 2
    assert sorted(p.name for p in tmp_path.iterdir()) == ["IN.jsonl", "OUT.jsonl", "two.jsonl"]


def test_out_partial_given_as_the_cases_file_is_refused_and_kept(dataset, tmp_path, capsys):
    out = tmp_path / "OUT.jsonl"
    partial = _cases(dataset, tmp_path / "OUT.jsonl.partial", 2)
    before = partial.read_bytes()
    assert cli.main(["predict", "--cases", str(partial), "--out", str(out), "--samples", "2"]) == 2
    assert_cli_error(capsys.readouterr().err, f"{partial}: is the cases file {partial} itself")
    assert partial.read_bytes() == before and not out.exists()


def test_a_bad_first_line_leaves_out_as_it_was(dataset, tmp_path, capsys):
    cases = _cases(dataset, tmp_path / "IN.jsonl", 2, first="{not json")
    out = tmp_path / "OUT.jsonl"
    out.write_text("the previous run's predictions\n")
    assert cli.main(["predict", "--cases", str(cases), "--out", str(out), "--samples", "2"]) == 2
    assert_cli_error(capsys.readouterr().err, "IN.jsonl:1: not valid JSON", f"{out} is unchanged")
    assert out.read_text() == "the previous run's predictions\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["IN.jsonl", "OUT.jsonl"]


class _BrokenBatch(Predictor):
    """Its batched step fails (as a 64-word command counted as 65 did), or its predict has
    a bug on one command."""

    def prepare(self, image, commands):
        raise ValueError("the command has 65 words; at most 64 are allowed")

    def predict(self, image, command, asked=(), answers=None):
        if command.endswith("bug"):
            raise RuntimeError("a bug")
        return super().predict(image, command, asked, answers)


def test_errors_of_the_batched_step_name_their_line_and_keep_the_lines_before(dataset, tmp_path):
    path = str(dataset.image_path(dataset.test_ids[0]))
    lines = [{"image": path, "command": COMMAND}, {"image": path, "command": "block " * 65},
             {"image": path, "command": COMMAND}]
    cases, out = tmp_path / "IN.jsonl", tmp_path / "OUT.jsonl"
    cases.write_text("".join(json.dumps(x) + "\n" for x in lines))
    predictor = _BrokenBatch(samples=2)
    with pytest.raises(CasesError, match=r"IN.jsonl:2: the command has 65 words") as e:
        predict_cases(cases, out, predictor=predictor)
    assert "the 1 prediction before it is in" in str(e.value)
    assert len(_whole_json_lines(tmp_path / "OUT.jsonl.partial")) == 1
    lines[1]["command"] = f"{COMMAND} bug"
    cases.write_text("".join(json.dumps(x) + "\n" for x in lines))
    with pytest.raises(RuntimeError, match="a bug") as e:
        predict_cases(cases, out, predictor=predictor)
    assert e.value.__notes__ == ["while predicting " + f"{cases}:2",
                                 f"{out} is unchanged; the 1 prediction before it is in {out}.partial"]
    assert not out.exists()


@pytest.mark.slow
def test_pipes_are_refused_without_waiting_and_a_shell_pipe_is_read(dataset, tmp_path, capsys):
    fifo = tmp_path / "cases.jsonl"
    os.mkfifo(fifo)
    out = tmp_path / "OUT.jsonl"
    t0 = time.monotonic()
    assert cli.main(["predict", "--cases", str(fifo), "--out", str(out), "--samples", "2"]) == 2
    assert_cli_error(capsys.readouterr().err, f"{fifo}: cannot read the cases file: it is a named "
                     "pipe (FIFO), not a file", "--cases /dev/stdin")
    out_fifo = tmp_path / "out-pipe.jsonl"
    os.mkfifo(out_fifo)
    good = _cases(dataset, tmp_path / "good.jsonl", 1)
    assert cli.main(["predict", "--cases", str(good), "--out", str(out_fifo), "--samples", "2"]) == 2
    assert_cli_error(capsys.readouterr().err, "a pipe that no process reads")
    elsewhere = tmp_path / "elsewhere.txt"
    elsewhere.write_text("someone's file\n")
    for planted in ("fifo", "link"):  # OUT.partial planted as a pipe, or a link to elsewhere
        partial = tmp_path / "OUT.jsonl.partial"
        os.mkfifo(partial) if planted == "fifo" else partial.symlink_to(elsewhere)
        assert cli.main(["predict", "--cases", str(good), "--out", str(out), "--samples", "2"]) == 2
        assert_cli_error(capsys.readouterr().err, f"{partial}: is not a regular file; remove it")
        partial.unlink()
    assert time.monotonic() - t0 < 60
    r = subprocess.run([sys.executable, "-m", "it2p_lite", "predict", "--cases", "/dev/stdin",
                        "--out", str(out), "--samples", "2"], input=good.read_text(),
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert len(_whole_json_lines(out)) == 1
    assert elsewhere.read_text() == "someone's file\n"  # the link was not written through


@pytest.mark.slow
def test_a_pipe_in_the_dataset_folder_is_named_not_waited_on(dataset, tmp_path):
    root = tmp_path / "it2p-baxter"
    shutil.copytree(dataset.root, root)
    planted = [root / "train_img" / "0001.jpg", root / "train_script" / "0001.txt",
               root / "question_certain" / "0001.npz", root / "test_simulator" / "0013.txt"]
    planted = [p for p in planted if p.exists()][:3] + [root / "train_img" / "9999.jpg"]
    for p in planted:
        p.unlink(missing_ok=True)
        os.mkfifo(p)
    for extra in ([], ["--no-digests"]):
        r = subprocess.run([sys.executable, "-m", "it2p_lite", "check-data", str(root), *extra],
                           capture_output=True, text=True, timeout=120)
        assert r.returncode != 0
        for p in planted:
            assert f"{p}: is a named pipe (FIFO), not a file" in r.stdout + r.stderr, (extra, p)
    for read in (D.read_image, D.load_question_file, D.read_lines, files.file_sha256):
        with pytest.raises((D.DataError, files.NotAFileError), match="named pipe"):
            read(planted[-1])


def test_files_open_regular_refuses_what_is_not_a_file(tmp_path):
    import socket
    fifo, loop_, sock = tmp_path / "p", tmp_path / "loop", tmp_path / "s"
    os.mkfifo(fifo)
    os.symlink(loop_, loop_)
    listener = socket.socket(socket.AF_UNIX)
    listener.bind(str(sock))
    for path, words in ((fifo, "named pipe"), (loop_, "loop"), (tmp_path, "folder"), ("/dev/zero", "device"),
                        (sock, "socket")):
        with pytest.raises(files.NotAFileError, match=words):
            files.open_regular(path)
    with pytest.raises(FileNotFoundError):
        files.open_regular(tmp_path / "none")
    (tmp_path / "f").write_bytes(b"abc")
    assert files.read_regular(tmp_path / "f") == b"abc"
    listener.close()


# ------------------------------------------------------------------ the disk cache
NAMES = ("m_p", "m_u")


def test_a_cache_entry_whose_value_was_replaced_is_recomputed(tmp_path):
    path = tmp_path / "maps.pt"
    a, b = torch.ones(4, 4).half(), torch.zeros(4, 4).half()
    assert cache.write(path, {("img", "cmd"): (a, b), ("img", "other"): (b, a)}, NAMES)
    saved = torch.load(path, weights_only=True)
    saved["m_p"][0] = torch.full((4, 4), 9.0).half()  # a value replaced, its digest kept
    torch.save(saved, path)
    with pytest.warns(cache.CacheWarning, match="1 cache entry did not match their digest"):
        got = cache.read(path, NAMES)
    assert set(got) == {("img", "other")}


def test_a_cache_that_cannot_be_written_is_a_warning_and_leaves_nothing(tmp_path, monkeypatch):
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    entries = {("img", "cmd"): (torch.ones(2), torch.zeros(2))}
    with pytest.warns(cache.CacheWarning, match="cannot write the cache .*going on without it"):
        assert not cache.write(blocker / "cache" / "maps.pt", entries, NAMES)

    def full(path, mode, dump):
        raise OSError(errno.ENOSPC, "No space left on device")
    monkeypatch.setattr(cache, "_replace", full)
    with pytest.warns(cache.CacheWarning, match="No space left on device"):
        assert not cache.write(tmp_path / "maps.pt", entries, NAMES)
    monkeypatch.setenv("IT2P_CACHE", str(tmp_path))
    with pytest.warns(cache.CacheWarning, match="the result is not kept"):
        assert cache.remember("history", {}, lambda: [1.5]) == [1.5]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a-file"]  # no lock, no temporary file


FULL_DISK_CALIBRATE = """
import resource, signal, sys
signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
resource.setrlimit(resource.RLIMIT_FSIZE, (4096, 4096))  # a disk that holds no map cache
from it2p_lite.training import map_cache
from it2p_lite import data as D
from it2p_lite.weights import load_t2p
maps = map_cache.heatmap_cache(load_t2p(), D.load_dataset(), [(15, "pick up the left block")],
                               samples=2, progress=False)
print(sorted(maps))
"""


def test_maps_computed_on_a_full_disk_are_returned_with_a_warning(tmp_path):
    r = subprocess.run([sys.executable, "-c", FULL_DISK_CALIBRATE], capture_output=True, text=True,
                       env={**os.environ, "IT2P_CACHE": str(tmp_path)}, timeout=300)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "[(15, 'pick up the left block')]"
    assert "CacheWarning" in r.stderr and "File too large" in r.stderr and "Traceback" not in r.stderr
    assert list(tmp_path.iterdir()) == []


def test_a_lock_file_is_removed_when_let_go_and_waiters_take_a_new_one(tmp_path):
    lock = tmp_path / "x.lock"
    with files.held_lock(lock):
        assert lock.exists()
        with pytest.raises(BlockingIOError):
            with files.held_lock(lock, wait=False):
                pass
    assert not lock.exists()
    with files.held_lock(lock, wait=False):
        pass
    assert not lock.exists()


# ------------------------------------------------------------------ thresholds and run folders
def _weights_copy(tmp_path):
    folder = tmp_path / "weights"
    shutil.copytree(W.WEIGHTS_DIR, folder, ignore=shutil.ignore_patterns("*.pt"))
    return folder


def test_an_edited_threshold_is_refused(tmp_path):
    folder = _weights_copy(tmp_path)
    m = json.loads((folder / "manifest.json").read_text())
    assert W.act_threshold(directory=folder)["tau"] == m["chooser"]["act_threshold"]["tau"]
    for key, value, words in (("tau", 1e9, "is not the one calibrate wrote"),  # never asks
                              ("sha256", None, "has no sha256")):
        edited = json.loads(json.dumps(m))
        edited["chooser"]["act_threshold"][key] = value
        if value is None:
            del edited["chooser"]["act_threshold"][key]
        (folder / "manifest.json").write_text(json.dumps(edited))
        with pytest.raises(W.WeightsError, match=words):
            W.act_threshold(directory=folder)
    edited = json.loads(json.dumps(m))
    edited["chooser"]["sha256"] = "0" * 64  # another chooser: its threshold no longer holds
    (folder / "manifest.json").write_text(json.dumps(edited))
    with pytest.raises(W.WeightsError, match="calibrated with another chooser"):
        W.act_threshold(directory=folder)
    r = json.loads((W.WEIGHTS_DIR / W.REFUSAL).read_text())
    assert W.refusal_threshold()["tau"] == r["tau"] and r["sha256"] == W.record_digest(r)


def test_a_second_train_run_into_one_folder_is_refused(dataset, tmp_path):
    cfg = loop.TrainConfig(epochs=1, max_train_images=2, commands_per_image=2, eval_every=99)
    run = tmp_path / "run"
    run.mkdir()
    with files.held_lock(run / "train.lock"):  # another run holds the folder
        with pytest.raises(TrainingError, match="another train run is using this folder"):
            loop.train(cfg, run, dataset, progress=False, log=lambda s: None)
    loop.train(cfg, run, dataset, progress=False, log=lambda s: None)
    assert sorted(p.name for p in run.iterdir()) == ["checkpoint.pt"]


def test_a_checkpoint_that_cannot_be_written_leaves_no_temporary_file(tmp_path, monkeypatch):
    def full(fd):  # the bytes went to the temporary file; the disk cannot keep them
        raise OSError(errno.ENOSPC, "No space left on device")
    monkeypatch.setattr(os, "fsync", full)
    with pytest.raises(OSError, match="No space left"):
        loop.atomic_save({"x": 1}, tmp_path / "checkpoint.pt")
    assert list(tmp_path.iterdir()) == []


def test_a_full_disk_is_one_line_from_the_command_line(tmp_path, capsys, monkeypatch):
    def full(args):
        raise OSError(errno.ENOSPC, "No space left on device", str(tmp_path / "x.pt"))
    monkeypatch.setattr(cli.program("check-data"), "main", full)  # any command whose disk fills up
    assert cli.main(["check-data"]) == 2
    assert_cli_error(capsys.readouterr().err, f"{tmp_path / 'x.pt'}: No space left on device")


@pytest.mark.slow
def test_bounded_caches_past_their_bound_give_the_same_predictions(dataset, tmp_path, monkeypatch):
    """A run with many more distinct commands than each bounded cache keeps (LSTM states,
    maps, augmented maps, the choosers' scores, the micro-batch) predicts what the default
    bounds predict."""
    from it2p_lite.app import predict as predict_module
    from it2p_lite.fast import robot as fast_robot
    from it2p_lite.interaction import choosers, robot
    words = ["", "please", "now", "the", "block", "that", "one", "there", "here", "again"]
    ids = dataset.test_ids[:3]
    lines = [{"image": str(dataset.image_path(ids[k % 3])),
              "command": f"pick up the {colour} block {words[k % 10]}".strip()}
             for k, colour in enumerate(["red", "yellow", "green", "blue", "purple", "left",
                                         "upper", "lower right", "middle", "right"] * 4)]
    cases = tmp_path / "IN.jsonl"
    cases.write_text("".join(json.dumps(x) + "\n" for x in lines))
    predict_cases(cases, tmp_path / "default.jsonl", predictor=Predictor(samples=4))
    for module, name, bound in ((robot, "STATES_KEPT", 3), (fast_robot, "AUGMENTED_KEPT", 2),
                                (choosers, "SCORES_KEPT", 2), (predict_module, "BATCH_LINES", 4)):
        monkeypatch.setattr(module, name, bound)
    predict_cases(cases, tmp_path / "small.jsonl", predictor=predict_module.Predictor(samples=4))
    default, small = _whole_json_lines(tmp_path / "default.jsonl"), _whole_json_lines(tmp_path / "small.jsonl")
    assert len(default) == len(small) == 40
    for a, b in zip(default, small):
        assert (a["action"], a["question"], a["read"]) == (b["action"], b["question"], b["read"])
        assert abs(a["x"] - b["x"]) < 1e-3 and abs(a["y"] - b["y"]) < 1e-3
