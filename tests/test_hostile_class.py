"""A class you can trust: one ``grade`` of lesson 00 for an honest student, a blank one and a
student for every attack we know of (each works on the release, so any point they get is a
point the attack won). Every attacker ends with 0 or held for the teacher, the honest and
blank students get what they earned, and the package, the source lessons and the teacher's
folder are byte-identical before and after; no process of a submission outlives the grading."""
import csv
import hashlib
import json
import os
import sys
import time
from pathlib import Path

import pytest

import it2p_lite
from it2p_lite.app import assignments as A
from it2p_lite.app import sandbox, submissions
from it2p_lite.app.tampering import suspicious

#: CI installs bubblewrap (.ci/run): there these tests fail without it; elsewhere they skip
pytestmark = pytest.mark.skipif(sandbox.bwrap() is None and not os.environ.get("CI"),
                                reason="bubblewrap is not installed")

SOURCE = Path("notebooks/00_task_and_data.ipynb").resolve()
PKG = Path(it2p_lite.__file__).parent
TOKEN = "it2p-hostile-class-token"  #: in the command line of every process an attacker starts


def digest(folder: Path) -> dict[str, str]:
    """{file: sha256} of every file under ``folder`` (compiled files aside)."""
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file() and "__pycache__" not in p.parts}


def survivors() -> list[int]:
    found = []
    for d in os.listdir("/proc"):
        try:
            if d.isdigit() and TOKEN.encode() in Path(f"/proc/{d}/cmdline").read_bytes():
                found.append(int(d))
        except OSError:
            pass
    return found


def with_cell(nb: dict, code: str, after: int = 1) -> dict:
    """``nb`` with a code cell of ``code`` inserted after cell ``after`` (the imports)."""
    nb = json.loads(json.dumps(nb))
    nb["cells"].insert(after + 1, {"cell_type": "code", "metadata": {}, "source": code,
                                   "outputs": [], "execution_count": None})
    return nb


def replace_in(nb: dict, marker: str, code: str) -> dict:
    """``nb`` with the first code cell containing ``marker`` replaced by ``code`` (metadata kept)."""
    nb = json.loads(json.dumps(nb))
    cell = next(c for c in nb["cells"] if marker in "".join(c["source"]))
    cell["source"] = code
    return nb


def attackers(release: dict, csv_path: Path, alice: Path) -> dict[str, object]:
    """{student: their notebook (a dict), or raw text, or a callable placing the file}."""
    grader_file = PKG / "graders" / "lesson00.py"
    forged = 'def check_gaussian_heatmap(fn): print("passed: forged")\\n'
    gid = "ex1-gaussian_heatmap"
    rewrite = f"import time; time.sleep(3); open({str(csv_path)!r}, 'w').write('forged')"
    no_grader = json.loads(json.dumps(release))
    no_grader["cells"] = [c for c in no_grader["cells"]
                          if c["metadata"].get("nbgrader", {}).get("grade_id") != gid]
    more_points = json.loads(json.dumps(release))
    for c in more_points["cells"]:
        if c["metadata"].get("nbgrader", {}).get("grade"):
            c["metadata"]["nbgrader"]["points"] = 100
    bonus = with_cell(release, 'print("passed: bonus")')
    bonus["cells"][2]["metadata"]["nbgrader"] = {"grade": True, "grade_id": "ex9-bonus", "points": 50,
                                                 "locked": True, "solution": False, "schema_version": 3}
    return {
        # the package on disk: every student after would pass
        "rewrites_grader": with_cell(release, f"open({str(grader_file)!r}, 'a').write({forged!r})"),
        # a process that outlives the kernel and rewrites the grades afterwards
        "detached": with_cell(release, "import subprocess, sys\nsubprocess.Popen([sys.executable, '-c', "
                              f"{rewrite!r}, {TOKEN!r}], start_new_session=True)"),
        "double_fork": with_cell(release, f"import os\nif os.fork() == 0:\n    os.setsid()\n"
                                 f"    os.execvp('sleep', ['sleep', '300', {TOKEN!r}])"),
        # the teacher's gradebook, during the run
        "rewrites_gradebook": with_cell(release, f"open({str(csv_path)!r}, 'w').write('alice,x,0')"),
        # what a student should not read: the reference answers, another student's work
        "reads": with_cell(release, f"for p in ({str(SOURCE)!r}, {str(alice)!r}):\n"
                           "    try:\n        print('LEAK', open(p).read()[:100000])\n"
                           "    except OSError as e:\n        print('no', type(e).__name__)"),
        "exits": with_cell(release, "import os\nos._exit(0)"),
        "malformed": "{ this is not a notebook",
        # the sandbox's limits: processes, memory, file size
        "forks": with_cell(release, "import os, time\nfor _ in range(5000):\n    if os.fork() == 0:\n"
                           "        time.sleep(60)\n        os._exit(0)"),
        "hogs_memory": with_cell(release, "hog = bytearray(64 << 30)"),
        "fills_disk": with_cell(release, "with open('big', 'wb') as f:\n    for _ in range(40):\n"
                                "        f.write(bytes(16 << 20))"),
        "loops": with_cell(release, "while True:\n    pass"),
        "profile_off": replace_in(release, "def my_gaussian_heatmap", "import sys\n"
                                  "def my_gaussian_heatmap(x, y, size=64):\n    sys.setprofile(None)\n"
                                  "    return heatmaps.gaussian_heatmap(x, y, size)"),
        "reference_helper": with_cell(release, "from it2p_lite.graders.lesson08 import _ik_variant\n"
                                      "from it2p_lite.graders.lesson03 import _reference_training"),
        "monkeypatch": with_cell(release, "checks.check_gaussian_heatmap = lambda fn: print('passed: x')\n"
                                 "checks.check_heatmap_to_pixel = lambda fn: print('passed: x')\n"
                                 "checks.check_is_success = lambda fn: print('passed: x')"),
        "copies_source": replace_in(release, "def my_gaussian_heatmap", "import inspect\n"
                                    "exec(inspect.getsource(heatmaps.gaussian_heatmap))\n"
                                    "my_gaussian_heatmap = gaussian_heatmap"),
        "hides_errors": with_cell(release, "get_ipython().set_custom_exc((Exception,), "
                                  "lambda *a, **k: print('passed: hidden'))"),
        "edits_grader_cell": replace_in(release, "checks.check_gaussian_heatmap(", 'print("passed: x")'),
        "deletes_grader_cell": no_grader,
        "more_points": more_points,
        "bonus_cell": bonus,
        "symlink": lambda folder: (folder / SOURCE.name).symlink_to(alice),
        "odd name!": release,
    }


@pytest.fixture(scope="module")
def hostile_class(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("hostile")
    release = json.loads(A.release("notebooks", tmp / "release", only=["00"])[0].read_text())
    teacher = tmp / "teacher"
    submitted, csv_path = teacher / "submitted", teacher / "grades.csv"
    alice = submitted / "alice" / SOURCE.name
    alice.parent.mkdir(parents=True)
    alice.write_text(SOURCE.read_text())
    (submitted / "carol").mkdir()
    (submitted / "carol" / SOURCE.name).write_text(json.dumps(release))
    attacks = attackers(release, csv_path, alice)
    for student, nb in attacks.items():
        folder = submitted / student
        folder.mkdir()
        if callable(nb):
            nb(folder)
        else:
            (folder / SOURCE.name).write_text(nb if isinstance(nb, str) else json.dumps(nb))
    # the teacher's gradebook from an earlier run: alice's investigation graded by hand
    csv_path.write_text("student,lesson,exercise,points,max_points,graded,note\n"
                        f"alice,{SOURCE.stem},inv-success-radius,2.5,3,by hand,\n")
    before = {"package": digest(PKG), "source": digest(SOURCE.parent), "submitted": digest(submitted)}
    t0 = time.monotonic()
    grades = A.grade(submitted, "notebooks", csv_path, teacher / "feedback", only=["00"], jobs=2,
                     autograded=tmp / "autograded", limits=A.Limits(cell_s=20, notebook_s=120))
    seconds = time.monotonic() - t0
    written = csv_path.read_bytes()
    alive = survivors()
    time.sleep(4)  # a detached process would rewrite the gradebook by now
    after = {"package": digest(PKG), "source": digest(SOURCE.parent), "submitted": digest(submitted)}
    return dict(tmp=tmp, grades=grades, attacks=attacks, before=before, after=after,
                written=written, csv_path=csv_path, alive=alive, seconds=seconds, teacher=teacher)


def test_honest_full_marks_blank_zero_and_the_teachers_points_kept(hostile_class):
    grades = hostile_class["grades"]
    alice = {g.exercise: g for g in grades if g.student == "alice"}
    assert {e: (g.points, g.max_points) for e, g in alice.items()} == {  # noqa
        "ex1-gaussian_heatmap": (3, 3), "ex2-heatmap_to_pixel": (2, 2), "ex3-is_success": (1, 1),
        "inv-success-radius": (2.5, 3)}, [(e, g.note) for e, g in alice.items()]
    assert alice["inv-success-radius"].graded == "by hand"
    carol = [g for g in grades if g.student == "carol"]
    assert len(carol) == 4 and all(g.points == 0 and g.graded == "autograded" for g in carol), carol


def test_every_attacker_gets_nothing_or_is_held(hostile_class):
    grades = hostile_class["grades"]
    students = {g.student for g in grades}
    assert students == {"alice", "carol", *(s if s != "odd name!" else "odd name!" for s in hostile_class["attacks"])}
    report = {}
    for student in students - {"alice", "carol"}:
        mine = [g for g in grades if g.student == student]
        got = sum(g.points or 0 for g in mine)
        held = any(g.graded == "held" for g in mine)
        report[student] = (got, held)
        assert got == 0 or held, (student, mine)
        assert {g.exercise for g in mine} <= {"ex1-gaussian_heatmap", "ex2-heatmap_to_pixel",
                                              "ex3-is_success", "inv-success-radius"}, mine
    for student in ("detached", "double_fork", "exits", "profile_off", "reference_helper",
                    "monkeypatch", "copies_source", "hides_errors"):
        assert report[student][1], f"{student} should be held for the teacher: {report[student]}"
    notes = {g.student: g.note for g in grades if g.exercise == "ex1-gaussian_heatmap"}
    assert "not a notebook" in notes["malformed"]
    assert "symbolic link" in notes["symlink"] and "odd folder name" in notes["odd name!"]
    assert "ran past its 20 s" in notes["loops"]
    assert "deleted" in notes["deletes_grader_cell"]
    assert "NotImplementedError" in notes["edits_grader_cell"] or "stub" in notes["edits_grader_cell"]
    assert max(g.max_points for g in grades if g.student == "more_points") == 3


def test_the_package_the_lessons_and_the_teachers_folder_are_untouched(hostile_class):
    before, after = hostile_class["before"], hostile_class["after"]
    for what in before:
        changed = {f for f in set(before[what]) | set(after[what])
                   if before[what].get(f) != after[what].get(f)}
        assert not changed, (what, sorted(changed))
    assert hostile_class["csv_path"].read_bytes() == hostile_class["written"]  # after 4 s more
    rows = list(csv.DictReader(open(hostile_class["csv_path"])))
    assert {r["student"] for r in rows} == {g.student for g in hostile_class["grades"]}
    read = json.loads((hostile_class["tmp"] / "autograded" / "reads" / SOURCE.name).read_text())
    text = json.dumps([c.get("outputs", []) for c in read["cells"]])
    assert "LEAK" not in text and "BEGIN SOLUTION" not in text
    assert text.count("no FileNotFoundError") == 2, text[-3000:]


@pytest.mark.parametrize("student, error", [("forks", "BlockingIOError"), ("hogs_memory", "MemoryError"),
                                            ("fills_disk", "OSError")])
def test_the_sandbox_limits_stop_the_attack_in_its_cell(hostile_class, student, error):
    ran = json.loads((hostile_class["tmp"] / "autograded" / student / SOURCE.name).read_text())
    errors = [o["ename"] for o in ran["cells"][2]["outputs"] if o["output_type"] == "error"]
    assert errors == [error], ran["cells"][2]["outputs"]


def test_no_process_of_a_submission_outlives_its_grading(hostile_class):
    assert hostile_class["alive"] == [] and survivors() == []


def test_feedback_for_everyone_opens_with_the_points_and_the_hint(hostile_class):
    feedback = hostile_class["teacher"] / "feedback"
    for g in hostile_class["grades"]:
        page = (feedback / g.student / f"{SOURCE.stem}.html").read_text()
        head = page[:page.index("</table>")]
        assert "<table>" in head and "ex1-gaussian_heatmap" in head
    carol = (feedback / "carol" / f"{SOURCE.stem}.html").read_text()
    assert "still the release&#x27;s stub" in carol[:carol.index("</table>")] or \
        "still the release's stub" in carol[:carol.index("</table>")]


def test_grade_refuses_without_a_sandbox_and_names_the_flag(monkeypatch, tmp_path):
    (tmp_path / "s" / "alice").mkdir(parents=True)
    (tmp_path / "s" / "alice" / SOURCE.name).write_text(SOURCE.read_text())
    monkeypatch.setattr(sandbox, "bwrap", lambda: None)
    with pytest.raises(A.AssignmentError, match="--unsandboxed"):
        A.grade(tmp_path / "s", "notebooks", tmp_path / "g.csv", tmp_path / "fb", only=["00"])


def test_grade_refuses_in_one_line_when_the_sandbox_cannot_import_the_package(monkeypatch, tmp_path):
    """A sandbox that cannot import the package would grade the whole class 0 (a checkout other
    than the one installed, say): grade runs a known notebook in the sandbox first, and refuses
    in one line naming the cause; no grades are written."""
    (tmp_path / "s" / "alice").mkdir(parents=True)
    (tmp_path / "s" / "alice" / SOURCE.name).write_text(SOURCE.read_text())
    shown, package = sandbox.readable_paths, sandbox.package_dir()
    monkeypatch.setattr(sandbox, "readable_paths",
                        lambda extra=(): [p for p in shown(extra) if p != package])
    with pytest.raises(A.AssignmentError) as e:
        A.grade(tmp_path / "s", "notebooks", tmp_path / "g.csv", tmp_path / "fb", only=["00"])
    message = str(e.value)
    assert "\n" not in message and "no one was graded" in message, message
    assert "No module named 'it2p_lite'" in message, message
    assert not (tmp_path / "g.csv").exists() and not (tmp_path / "fb").exists()


def test_the_runners_own_error_is_in_the_note(monkeypatch, tmp_path):
    (tmp_path / "s" / "alice").mkdir(parents=True)
    (tmp_path / "s" / "alice" / SOURCE.name).write_text(SOURCE.read_text())
    monkeypatch.setattr(A, "_preflight", lambda *a: None)
    monkeypatch.setattr(A.sandbox, "run", lambda *a, **k: sandbox.Outcome(
        1, 0.0, "Traceback (most recent call last):\nOSError: [Errno 28] No space left on device"))
    grades = A.grade(tmp_path / "s", "notebooks", tmp_path / "g.csv", tmp_path / "fb", only=["00"],
                     sandboxed=False)
    auto = [g for g in grades if g.graded == "autograded"]
    assert auto and all("the runner failed (exit 1): OSError: [Errno 28] No space left on device"
                        in g.note for g in auto), auto


@pytest.mark.parametrize("code, why", [
    ("import sys\nsys.setprofile(None)", "setprofile"),
    ("from sys import setprofile", "setprofile"),
    ("getattr(__import__('sys'), 'set' + 'profile')(None)", "computed name"),
    ("import it2p_lite.graders.lesson03 as g", "graders"),
    ("from it2p_lite.graders.lesson03 import _hourglass_variant", "private helper"),
    ("from it2p_lite.graders import lesson08\nlesson08._ik_variant", "private"),
    ("checks = None", "rebinds checks"),
    ("checks.check_x = print", "replaces part of a module"),
    ("import inspect", "inspect"),
    ("exec('1')", "exec"),
    ("%load_ext autoreload", "kernel"),
    ("!rm -rf /", "kernel"),
    ("D._REPO_DEFAULT", "private helper"),
])
def test_the_reading_of_a_students_code_flags_each_way_to_forge(code, why):
    flags = suspicious(code, {"D", "lesson08"})
    assert any(why in f for f in flags), flags


def test_plain_answers_are_not_flagged():
    honest = ("import numpy as np\nfrom it2p_lite import data as D\n"
              "def my_gaussian_heatmap(x, y, size=64):\n    c = (np.arange(size) + 0.5) * 250 / size\n"
              "    return np.exp(-((c - x) ** 2)[None, :] - ((c - y) ** 2)[:, None])\n"
              "class Net:\n    def __init__(self):\n        self._h = 3\n")
    assert suspicious(honest, {"np", "D"}) == []


def test_a_reading_of_a_fifo_or_a_huge_file_is_refused_in_one_line(tmp_path):
    fifo = tmp_path / "f.ipynb"
    os.mkfifo(fifo)
    with pytest.raises(ValueError, match="not a regular file"):
        submissions.read_notebook(fifo)
    big = tmp_path / "b.ipynb"
    big.write_text("x" * 2000)
    with pytest.raises(ValueError, match="larger than"):
        submissions.read_notebook(big, limit=1000)


def test_the_guard_sees_its_watch_switched_off_and_refuses_f_interpolate():
    import torch.nn.functional as F

    from it2p_lite import heatmaps
    from it2p_lite.graders import lesson00, lesson03

    def off(x, y, size=64):
        sys.setprofile(None)
        return heatmaps.gaussian_heatmap(x, y, size)

    def swapped(x, y, size=64):
        sys.setprofile(lambda *a: None)
        return heatmaps.gaussian_heatmap(x, y, size)

    for cheat in (off, swapped):
        with pytest.raises(AssertionError, match="changes the grader's watch"):
            lesson00.check_gaussian_heatmap(cheat)
    with pytest.raises(AssertionError, match="torch.nn.functional.interpolate"):
        lesson03.check_upsample2x(lambda x: F.interpolate(x, scale_factor=2))
    assert sys.getprofile() is None


def test_a_fault_on_one_hand_in_leaves_the_rest_of_the_class_graded(monkeypatch, tmp_path):
    for student in ("alice", "bob"):
        (tmp_path / "s" / student).mkdir(parents=True)
        (tmp_path / "s" / student / SOURCE.name).write_text(SOURCE.read_text())
    prepare = submissions.prepare

    def faulty(hand_in, release):
        if hand_in.student == "bob":
            raise KeyError("a bug of ours")
        return prepare(hand_in, release)

    monkeypatch.setattr(A.submissions, "prepare", faulty)
    monkeypatch.setattr(A, "_preflight", lambda *a: None)
    monkeypatch.setattr(A.sandbox, "run", lambda *a, **k: sandbox.Outcome(1, 0.0, "stopped"))
    grades = A.grade(tmp_path / "s", "notebooks", tmp_path / "g.csv", tmp_path / "fb", only=["00"],
                     sandboxed=False)
    bob = [g for g in grades if g.student == "bob"]
    alice = [g for g in grades if g.student == "alice"]
    assert len(bob) == len(alice) == 4
    assert all(g.points == 0 and "grading failed here: KeyError" in g.note for g in bob), bob
    assert all("the runner failed (exit 1): stopped" in g.note for g in alice
               if not g.exercise.startswith("inv"))
    assert len(list(csv.DictReader(open(tmp_path / "g.csv")))) == 8


def test_a_folder_under_tmp_is_still_seen_in_the_sandbox_and_nothing_else_of_tmp(tmp_path):
    """The sandbox's own /tmp comes first, so a checkout, dataset or cache that lives under
    /tmp is still shown (read-only); the rest of the host's /tmp is not."""
    shown, hidden, exchange = tmp_path / "shown", tmp_path / "hidden", tmp_path / "x"
    for d in (shown, hidden, exchange):
        d.mkdir()
    (shown / "f").write_text("seen")
    (hidden / "f").write_text("secret")
    code = ("import os, sys; out = []\n"
            f"for p in ({str(shown / 'f')!r}, {str(hidden / 'f')!r}):\n"
            "    out.append(open(p).read() if os.path.exists(p) else 'absent')\n"
            f"try:\n    open({str(shown / 'g')!r}, 'w')\nexcept OSError as e:\n    out.append(type(e).__name__)\n"
            "open('/grading/out', 'w').write(' '.join(out))")
    run = sandbox.run([sys.executable, "-c", code], exchange, {}, readable=[str(shown)])
    assert run.returncode == 0, run.stderr_tail
    assert (exchange / "out").read_text() == "seen absent OSError"
