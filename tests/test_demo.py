"""``python -m it2p_lite demo``: the whole loop, end to end, in a subprocess."""
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from helpers import assert_cli_error, run_cli

TIMEOUT = 300  # s, for one demo process


def test_demo_plays_the_dialogue_and_writes_the_figures(dataset, tmp_path):
    r = run_cli("demo", "--samples", "10", "--figures", str(tmp_path), timeout=TIMEOUT)
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    assert "User: pick up the left block" in lines
    asked = next(k for k, l in enumerate(lines) if l.startswith("Robot: ") and l.endswith("one?"))
    assert lines[asked + 1].startswith("User: ")
    assert any(l.startswith("Robot: picking up the") and "arm" in l for l in lines[asked + 2:])
    assert (tmp_path / "demo_heatmaps.png").stat().st_size > 10_000
    from it2p_lite.pick import scene as S
    if S.chromium() is not None or os.environ.get("CI"):
        assert (tmp_path / "demo_scene.png").stat().st_size > 5_000, r.stdout
        assert (tmp_path / "demo_scene.html").stat().st_size < 2_000_000
    else:
        assert "no scene snapshot" in r.stdout and "Chromium" in r.stdout


def test_demo_ask_reads_the_answer_from_stdin(dataset, tmp_path):
    r = run_cli("demo", "--ask", "--samples", "10", "--no-scene", "--figures", str(tmp_path),
                "--command", "pick up the left block", input="purple\n", timeout=TIMEOUT)
    assert r.returncode == 0, r.stderr
    assert "Robot: picking up the purple block" in r.stdout, r.stdout
    assert (tmp_path / "demo_heatmaps.png").exists() and not (tmp_path / "demo_scene.png").exists()


@pytest.mark.parametrize("args, message", [
    (("--image", "76", "--command", "pick up the block please"), "--ask"),
    (("--image", "9999",), "no image 9999"),
])
def test_demo_errors_are_clear(dataset, tmp_path, args, message):
    r = run_cli("demo", *args, "--figures", str(tmp_path), timeout=TIMEOUT)
    assert r.returncode == 2 and message in r.stderr and "Traceback" not in r.stderr


def test_demo_ask_with_no_input_gives_one_line(dataset, tmp_path):
    r = run_cli("demo", "--ask", "--samples", "10", "--no-scene", "--figures", str(tmp_path),
                input="", timeout=TIMEOUT)
    assert r.returncode == 2
    assert_cli_error(r.stderr, "demo --ask: the input ended before an answer the robot understands "
                               "(yes, no, a colour (red, yellow, green, blue, purple) or a place")
    assert not (tmp_path / "demo_heatmaps.png").exists()


def test_demo_ask_asks_again_until_an_answer_names_a_known_word(dataset, tmp_path):
    """300 random bytes (3 lines, none starting with yes or no, none naming a colour or a
    place) are asked again, then "purple" is taken; what was typed is echoed escaped."""
    import random

    from it2p_lite.language import tokenize
    noise = random.Random(3).randbytes(300)
    lines = noise.decode("utf-8", "surrogateescape").split("\n")
    known = {"red", "yellow", "green", "blue", "purple", "upper", "lower", "left", "right", "middle"}
    yes_no = ("yes", "y", "yeah", "yep", "no", "n", "nope")
    assert len(lines) == 3
    assert not any(tokenize(l)[:1] in [[w] for w in yes_no] or known & set(tokenize(l)) for l in lines)
    r = subprocess.run([sys.executable, "-m", "it2p_lite", "demo", "--ask", "--samples", "10",
                        "--no-scene", "--figures", str(tmp_path)], input=noise + b"\npurple\n",
                       capture_output=True, timeout=TIMEOUT)
    out = r.stdout.decode("utf-8", "surrogateescape")
    assert r.returncode == 0, r.stderr
    asked = next(l for l in out.splitlines() if l.startswith("Robot: ") and l.endswith(" one?"))
    sorry = ("Robot: Sorry, I understand yes, no, a colour (red, yellow, green, blue, purple) or a "
             "place (upper, right, lower, left, middle). " + asked[len("Robot: "):])
    assert out.splitlines().count(sorry) == 3, out  # the same question, asked again each time
    assert "Robot: picking up the purple block" in out
    assert not set(out) & {"\x1b", "\x00", "\x07"}


def test_demo_without_chromium_replaces_every_output_of_the_last_run(dataset, tmp_path):
    figures = tmp_path / "figures"
    figures.mkdir()
    for name in ("demo_heatmaps.png", "demo_scene.png", "demo_scene.html"):
        (figures / name).write_bytes(b"the last run's")
    no_chromium = tmp_path / "bin"
    no_chromium.mkdir()
    env = {**os.environ, "PATH": f"{no_chromium}:{Path(sys.executable).parent}"}
    r = run_cli("demo", "--samples", "10", "--figures", str(figures), env=env, timeout=TIMEOUT)
    assert r.returncode == 0, r.stderr
    assert "(no scene snapshot: Chromium is not installed" in r.stdout
    assert sorted(p.name for p in figures.iterdir()) == ["demo_heatmaps.png", "demo_scene.html"]
    assert (figures / "demo_heatmaps.png").stat().st_size > 10_000
    assert "<html" in (figures / "demo_scene.html").read_text()[:2000].lower()


FAKE_CHROMIUM = """#!{python}
import os, subprocess, sys, time
profile = next(a.split("=", 1)[1] for a in sys.argv if a.startswith("--user-data-dir="))
os.makedirs(profile, exist_ok=True)
with open(os.path.join(profile, "Local State"), "wb") as f:
    f.write(b"x" * 100_000)
helper = subprocess.Popen([sys.executable, "-c", "import os, sys, time\\n"
                           "while True:\\n"
                           "    open(os.path.join(sys.argv[1], str(time.time_ns())), 'w').close()\\n"
                           "    time.sleep(0.02)", profile])  # a renderer, writing into the profile
with open(os.environ["FAKE_CHROMIUM_PIDS"], "w") as f:
    f.write(f"{{os.getpid()}} {{helper.pid}}")
time.sleep(600)
"""


def _gone(pid):
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] == "Z"
    except OSError:
        return True


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
def test_a_signal_while_chromium_runs_leaves_nothing_behind(dataset, tmp_path, sig):
    """Chromium (a stand-in that never finishes and whose helper writes into its profile)
    is running when the demo gets ``sig``: it exits 128 + sig, says so in one line, and
    leaves no temporary folder, no stray snapshot, no new output and no Chromium process."""
    bin_, tmp, figures, pids = tmp_path / "bin", tmp_path / "tmp", tmp_path / "figures", tmp_path / "pids"
    for d in (bin_, tmp, figures):
        d.mkdir()
    (bin_ / "chromium").write_text(FAKE_CHROMIUM.format(python=sys.executable))
    (bin_ / "chromium").chmod(0o755)
    (figures / "demo_scene.png").write_bytes(b"the last run's")
    env = {**os.environ, "PATH": f"{bin_}:{os.environ['PATH']}", "TMPDIR": str(tmp),
           "FAKE_CHROMIUM_PIDS": str(pids)}
    # Ctrl-C's default action even where the tests run in a background job, whose commands
    # start with SIGINT ignored (Python then keeps ignoring it, and the demo would not stop)
    p = subprocess.Popen([sys.executable, "-m", "it2p_lite", "demo", "--samples", "10", "--figures",
                          str(figures)], env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    started = []
    try:
        deadline = time.monotonic() + TIMEOUT
        while not (pids.exists() and pids.read_text().count(" ") == 1):
            assert p.poll() is None and time.monotonic() < deadline, p.communicate()
            time.sleep(0.1)
        started = [int(x) for x in pids.read_text().split()]
        time.sleep(0.5)  # the helper is writing
        p.send_signal(sig)
        _out, err = p.communicate(timeout=60)
        assert p.returncode == 128 + sig
        assert err == ("terminated\n" if sig == signal.SIGTERM else "interrupted\n")
        assert not list(tmp.glob("it2p-*")), list(tmp.iterdir())
        assert [x.name for x in figures.iterdir()] == ["demo_scene.png"]
        assert (figures / "demo_scene.png").read_bytes() == b"the last run's"
        time.sleep(0.5)
        assert all(_gone(pid) for pid in started)
    finally:
        if p.poll() is None:
            p.kill()
        for pid in started:  # what the stand-in started, if the demo left it running
            if not _gone(pid):
                os.kill(pid, signal.SIGKILL)
