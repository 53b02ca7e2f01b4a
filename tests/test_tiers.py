"""The suite's tiers (issue 31): ``-m "not slow"`` is a developer's quick run with no
notebook, no class graded and no browser; ``-m lessonNN`` is one lesson's notebook and tests."""
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent


def _collected(*args) -> list[str]:
    r = subprocess.run([sys.executable, "-m", "pytest", "--collect-only", "-q", "-n", "0", *args],
                       capture_output=True, text=True, cwd=REPO, timeout=300)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    return [line for line in r.stdout.splitlines() if "::" in line]


@pytest.mark.slow
def test_the_quick_tier_leaves_out_notebooks_grading_and_browsers():
    quick = _collected("-m", "not slow")
    files = {n.split("::")[0] for n in quick}
    assert len(quick) > 400 and not any(f.endswith(".ipynb") for f in files)
    for slow in ("tests/test_assignments.py", "tests/test_hostile_class.py", "tests/test_panel_browser.py",
                 "tests/test_train_scale.py"):
        assert slow not in files, slow
    assert "tests/test_references.py" in files and "tests/test_layers.py" in files


@pytest.mark.slow
def test_a_lesson_marker_selects_that_lessons_notebook_and_tests():
    files = {n.split("::")[0] for n in _collected("-m", "lesson03")}
    assert {"notebooks/03_text2pickup.ipynb", "tests/test_checks_03_core.py"} <= files
    assert not any(f.startswith("notebooks/") and not f.startswith("notebooks/03_") for f in files)
