"""``python -m it2p_lite demo``: the whole loop, end to end, in a subprocess."""
import os

import pytest

from helpers import run_cli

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
