import os

import pytest
import torch

from it2p_lite import data as D
from it2p_lite.settings import lesson_threads
from helpers import meshcat_servers

# The tests never download: fetch-data refuses every non-local address (an explicit setting
# of it2p_lite.app.fetch, not a guess from pytest's variables).
os.environ["IT2P_OFFLINE"] = "1"

# pytest-xdist's workers (pyproject's addopts: up to two) share the cores: unless
# IT2P_THREADS says otherwise, each worker and the notebook kernels it starts use
# cores / workers torch threads, 1 or 2 (the counts the notebooks' outputs are checked at;
# more threads a worker on 2 cores left the suite twice as slow).
_WORKERS = int(os.environ.get("PYTEST_XDIST_WORKER_COUNT") or 0)
_USERS_THREADS = os.environ.get("IT2P_THREADS") or None
if _WORKERS > 1 and _USERS_THREADS is None:
    os.environ["IT2P_THREADS"] = str(max(1, min(2, len(os.sched_getaffinity(0)) // _WORKERS)))


@pytest.fixture
def suite_workers():
    """(pytest-xdist's workers, 0 without it; IT2P_THREADS as the user set it, or None)."""
    return _WORKERS, _USERS_THREADS


@pytest.fixture(autouse=True)
def _threads():
    """Each test starts with the suite's torch threads, whatever the test before it set."""
    torch.set_num_threads(lesson_threads())


@pytest.fixture(scope="session")
def dataset():
    """The real dataset; missing data fails in CI (CI=true) and skips elsewhere."""
    try:
        return D.load_dataset()
    except D.DataError as e:
        if os.environ.get("CI"):
            pytest.fail(f"the dataset is required in CI: {e}")
        pytest.skip(str(e))


@pytest.fixture
def passes(capsys):
    """passes(grader, *answers): the grader accepts the answers (prints 'passed: ...')."""
    def check(grader, *answers):
        grader(*answers)
        assert capsys.readouterr().out.startswith("passed: ")
    return check


def _alive(pid):
    try:
        os.kill(pid, 0)
        return True
    except OSError:
        return False


@pytest.fixture(scope="session", autouse=True)
def _no_meshcat_server_survives():
    """Stop this session's meshcat servers and fail if one (ours, or a notebook kernel's
    whose kernel is gone) is still running a few seconds later."""
    yield
    import time
    import sys
    if "it2p_lite.pick.server" in sys.modules:
        sys.modules["it2p_lite.pick.server"].stop_all()
    deadline = time.monotonic() + 5
    while True:
        left = [(pid, parent) for pid, parent in meshcat_servers()
                if parent == os.getpid() or not _alive(parent)]
        if not left or time.monotonic() > deadline:
            break
        time.sleep(0.2)
    for pid, _ in left:
        os.kill(pid, 9)
    assert not left, f"meshcat servers left running after the tests: {left}"


# ---------------------------------------------------------------- tiers: markers by file
#: Test files (and notebooks) of each lesson: ``pytest -m lesson03`` runs lesson 03's notebook,
#: its graders' tests and the tests of the modules it builds.
LESSON_FILES = {
    "lesson00": ("00_", "test_checks_00_02.py", "test_data.py", "test_safe_pickle.py", "test_image_files.py"),
    "lesson01": ("01_", "test_checks_00_02.py", "test_language_and_nets.py", "test_reading.py"),
    "lesson02": ("02_", "test_checks_00_02.py", "test_language_and_nets.py"),
    "lesson03": ("03_", "test_checks_03_04.py", "test_checks_03_core.py", "test_language_and_nets.py",
                 "test_train_resume.py"),
    "lesson04": ("04_", "test_checks_03_04.py", "test_checks_04_core.py"),
    "lesson05": ("05_", "test_checks_05.py", "test_questions.py", "test_vocabulary.py", "test_cache.py"),
    "lesson06": ("06_", "test_checks_06.py", "test_simulator.py", "test_dialogue.py", "test_robot.py",
                 "test_policy.py"),
    "lesson07": ("07_", "test_checks_07.py", "test_ask_or_act.py", "test_grounded.py", "test_impossible.py",
                 "test_truthful.py", "test_panel.py", "test_panel_browser.py", "test_negation.py",
                 "test_saying_no.py", "test_reading.py", "test_relations.py", "test_phrasing.py"),
    "lesson08": ("08_", "test_checks_08.py", "test_scene.py", "test_page.py", "test_demo.py",
                 "test_panel_browser.py"),
}
#: Files whose tests drive a real browser (headless Chromium).
BROWSER_FILES = ("test_panel_browser.py", "test_scene.py", "test_site.py")
#: Files whose tests take long (tens of seconds each or more, measured with --durations):
#: grading whole classes, training, subprocesses of the command line, every notebook.
SLOW_FILES = ("test_assignments.py", "test_hostile_class.py", "test_train_scale.py", "test_distributed.py",
              "test_kill_resume.py", "test_demo.py", "test_streaming.py", "test_wheel.py", "test_cli.py",
              "test_panel_browser.py", "test_early_stop.py", "test_site.py", "test_phrasing.py")


def pytest_collection_modifyitems(config, items):
    for item in items:
        name = item.path.name
        for lesson, files in LESSON_FILES.items():
            if name in files or (name.endswith(".ipynb") and name.startswith(files[0])):
                item.add_marker(lesson)
        if name in BROWSER_FILES:
            item.add_marker("browser")
        if name in SLOW_FILES or name.endswith(".ipynb"):
            item.add_marker("slow")
