"""``time-lessons`` runs a notebook in fast mode with the cache it is given and reports times."""
import nbformat

from it2p_lite.app.lesson_times import time_lesson


def test_a_lesson_is_timed_in_fast_mode_with_its_own_cache(tmp_path):
    nb = nbformat.v4.new_notebook()
    nb.cells = [nbformat.v4.new_code_cell(
        "import os\nassert os.environ['IT2P_FAST'] == '1'\n"
        f"assert os.environ['IT2P_CACHE'] == {str(tmp_path / 'cache')!r}\nprint(sum(range(10**6)))")]
    path = tmp_path / "99_tiny.ipynb"
    nbformat.write(nb, path)
    r = time_lesson(path, tmp_path / "cache")
    assert r["lesson"] == "99_tiny" and r["wall_s"] > 0 and r["cpu_s"] >= 0
