"""Assignments with nbgrader: the source lessons are marked, the release is the student
version, and grading gives the points expected (``it2p_lite.app.assignments``)."""
import csv
import json
import os
import re

import nbformat
import pytest

from it2p_lite.app import assignments as A
from it2p_lite.app import sandbox

LESSONS = A.lessons("notebooks")
#: CI installs bubblewrap (.ci/run) and grades in it; elsewhere without it, unsandboxed
SANDBOXED = bool(os.environ.get("CI")) or sandbox.bwrap() is not None


def exercises(nb) -> list[tuple[int, int, dict]]:
    """(solution cell, grader cell, grader's nbgrader metadata) of each exercise."""
    cells, out = nb["cells"], []
    for k, c in enumerate(cells):
        if c["cell_type"] == "code" and "checks.check_" in "".join(c["source"]):
            prev = max(j for j in range(k) if cells[j]["cell_type"] == "code")
            out.append((prev, k, c["metadata"].get("nbgrader", {})))
    return out


def investigations(nb) -> list[tuple[int, dict]]:
    """(answer cell, its nbgrader metadata) of each investigation: a written answer, graded by hand."""
    return [(k, c["metadata"]["nbgrader"]) for k, c in enumerate(nb["cells"])
            if c["cell_type"] == "markdown" and c["metadata"].get("nbgrader", {}).get("grade")]


@pytest.mark.parametrize("path", LESSONS, ids=lambda p: p.stem[:2])
def test_every_exercise_of_the_source_is_marked_and_carries_points(path):
    nb = json.loads(path.read_text())
    found = exercises(nb)
    assert found, f"{path.name} has no graded exercise"
    for sol, grader, meta in found:
        src = "".join(nb["cells"][sol]["source"])
        assert "### BEGIN SOLUTION" in src and "### END SOLUTION" in src, (path.name, sol)
        assert nb["cells"][sol]["metadata"]["nbgrader"]["solution"] is True
        assert meta.get("grade") is True and meta.get("locked") is True and meta.get("points", 0) > 0
    total = sum(meta["points"] for _, _, meta in found)
    first = "".join(nb["cells"][0]["source"])
    assert f"{len(found)} graded exercises, {total} points in all" in first, path.name
    ids = [m["grade_id"] for _, _, m in found]
    for k, meta in investigations(nb):  # the teacher's reference answer, worth points
        assert meta.get("solution") is True and meta.get("points", 0) > 0, (path.name, k)
        assert "Reference answer" in "".join(nb["cells"][k]["source"]), (path.name, k)
        assert f"investigation graded by hand ({meta['points']} points" in first, path.name
        ids.append(meta["grade_id"])
    assert len(set(ids)) == len(ids)


@pytest.fixture(scope="module")
def released(tmp_path_factory) -> list:
    """Every lesson's student version, released once for the tests below."""
    return A.release("notebooks", tmp_path_factory.mktemp("release"))


def test_the_release_has_stubs_locked_graders_and_no_outputs(released):
    written = released
    assert [p.name for p in written] == [p.name for p in LESSONS]
    for src_path, rel_path in zip(LESSONS, written):
        src, rel = json.loads(src_path.read_text()), json.loads(rel_path.read_text())
        text = json.dumps(rel)
        assert "BEGIN SOLUTION" not in text and "END SOLUTION" not in text
        regions = sum("".join(c["source"]).count("### BEGIN SOLUTION") for c in src["cells"])
        stubs = sum("".join(c["source"]).count("raise NotImplementedError()") for c in rel["cells"])
        assert stubs == regions > 0, rel_path.name
        assert not any(c.get("outputs") for c in rel["cells"] if c["cell_type"] == "code")
        assert "Reference answer" not in text, rel_path.name
        for (_, meta), (k, rel_meta) in zip(investigations(src), investigations(rel)):
            assert rel_meta["points"] == meta["points"]
            assert "".join(rel["cells"][k]["source"]).strip() == "YOUR ANSWER HERE"
        for (_, _, meta), (_, grader, rel_meta) in zip(exercises(src), exercises(rel)):
            assert rel_meta["grade_id"] == meta["grade_id"] and rel_meta["points"] == meta["points"]
            assert rel["cells"][grader]["metadata"]["editable"] is False  # locked


#: One planted error a lesson: (function, its wrong body, the exercise that loses its points).
PLANTED = {
    "00": ("my_is_success", "return abs(px - x) < 20 and abs(py - y) < 20", "ex3-is_success"),
    "01": ("my_tokenize", "return command.split()", "ex1-tokenize"),
    "02": ("my_lstm_param_count", "return 4 * hidden * (embed_dim + hidden)", "ex3-lstm_param_count"),
    "03": ("my_upsample2x", "return x.repeat(1, 1, 2, 2)", "ex2-upsample2x"),
    "04": ("my_ucb_map", "return beta * m_p + m_u", "ex3-ucb_map"),
    "05": ("best_valid_question", "return valid[0]", "ex3-best_valid_question"),
    "06": ("my_play_one_question", "return play(robot, ds, case, policy.one_question(chooser))",
           "ex2-play_one_question"),
    "07": ("conformal_threshold", "return float(np.max(scores))", "ex2-conformal_threshold"),
    "08": ("dls_step", "return J.T @ e", "ex2-dls_step"),
}


def submit(path, tmp_path, student, function=None, body=None) -> None:
    """A submission: the source lesson, with ``function``'s solution replaced by ``body``."""
    nb = json.loads(path.read_text())
    for cell in nb["cells"]:
        src = "".join(cell["source"])
        if function and f"def {function}(" in src:
            pattern = rf"(def {function}\(.*?\n)(\s*)### BEGIN SOLUTION\n.*?### END SOLUTION"
            src, n = re.subn(pattern, lambda m: f"{m.group(1)}{m.group(2)}{body}", src, count=1,
                             flags=re.S)
            assert n == 1, function
        cell["source"] = src.splitlines(keepends=True)
    (tmp_path / "submitted" / student).mkdir(parents=True, exist_ok=True)
    (tmp_path / "submitted" / student / path.name).write_text(json.dumps(nb))


@pytest.fixture(scope="module")
def graded(released, tmp_path_factory):
    """The lessons handed in by three students and graded in one go, two course folders at
    once (``grade --jobs 2``, one torch thread a kernel): bob hands in every lesson's source
    with one planted error (``PLANTED``), carol every lesson's release as handed out (every
    stub still raising), alice lesson 00's source (the reference answers, end to end; that
    every other lesson's reference answers pass their graders is what nbval's run of the
    source shows, and bob's full marks on all but the planted exercise that nbgrader gives a
    passing grader its points). -> (folder, grades); the executed submissions are in
    folder/autograded/STUDENT/."""
    tmp = tmp_path_factory.mktemp("graded")
    submit(LESSONS[0], tmp, "alice")
    for path, rel in zip(LESSONS, released):
        function, body, _ = PLANTED[path.stem[:2]]
        submit(path, tmp, "bob", function, body)
        (tmp / "submitted" / "carol").mkdir(parents=True, exist_ok=True)
        (tmp / "submitted" / "carol" / path.name).write_text(rel.read_text())
    grades = A.grade(tmp / "submitted", "notebooks", tmp / "grades.csv", tmp / "feedback", jobs=2,
                     autograded=tmp / "autograded", sandboxed=SANDBOXED)
    return tmp, grades


@pytest.mark.parametrize("path", LESSONS, ids=lambda p: p.stem[:2])
def test_a_release_runs_top_to_bottom_with_only_its_graders_failing(graded, path):
    """carol's submission is the release untouched: run top to bottom by nbgrader, the cells
    that fail are exactly the graders, and she gets none of their points."""
    folder, grades = graded
    nb = nbformat.read(folder / "autograded" / "carol" / path.name, as_version=4)
    failed = {k for k, c in enumerate(nb.cells) if c.cell_type == "code"
              and any(o.get("output_type") == "error" for o in c.outputs)}
    graders = {k for k, c in enumerate(nb.cells) if c.cell_type == "code"
               and c.metadata.get("nbgrader", {}).get("grade")}
    assert graders and failed == graders, f"cells failing that are no grader: {sorted(failed - graders)}"
    mine = [g for g in grades if g.student == "carol" and g.lesson == path.stem and not g.by_hand]
    assert mine and all(g.points == 0 and g.max_points > 0 for g in mine), mine


@pytest.mark.parametrize("path", LESSONS, ids=lambda p: p.stem[:2])
def test_grading_gives_full_marks_to_the_source_and_the_points_expected_to_a_planted_error(
        graded, path):
    folder, grades = graded
    lesson = path.stem[:2]
    _, _, loses = PLANTED[lesson]
    students = ("alice", "bob", "carol") if path == LESSONS[0] else ("bob", "carol")
    grades = [g for g in grades if g.lesson == path.stem and g.student in ("alice", "bob")]
    by_hand = {g.exercise for g in grades if g.by_hand}
    nb = json.loads(path.read_text())
    assert by_hand == {meta["grade_id"] for _, meta in investigations(nb)}  # left to the teacher
    points = {(g.student, g.exercise): (g.points, g.max_points) for g in grades if not g.by_hand}
    most = {meta["grade_id"]: meta["points"] for _, _, meta in exercises(nb)}
    assert loses in most and {e for (_, e) in points} == set(most), points
    for e, m in most.items():
        assert points[("bob", e)] == ((0, m) if e == loses else (m, m)), (e, points[("bob", e)])
        if "alice" in students:
            assert points[("alice", e)] == (m, m), (e, points[("alice", e)])
    for _, grader, _ in exercises(nb):  # the source's run that nbval repeats: every grader passed
        outputs = nb["cells"][grader]["outputs"]
        assert outputs and all(o["output_type"] == "stream" for o in outputs), (path.name, grader)
        assert "".join(outputs[0]["text"]).startswith("passed: "), (path.name, grader)
    rows = [r for r in csv.DictReader(open(folder / "grades.csv")) if r["lesson"] == path.stem]
    assert len(rows) == len(students) * (len(most) + len(by_hand))
    assert {r["student"] for r in rows} == set(students)
    for r in rows:  # a written answer is the teacher's, unless left blank (nbgrader: 0 points)
        hand = r["exercise"] in by_hand and r["student"] != "carol"
        assert (r["graded"], r["points"] == "") == (("by hand", True) if hand
                                                    else ("autograded", False)), r
        assert r["student"] != "carol" or float(r["points"]) == 0, r
    for student in students:
        assert (folder / "feedback" / student / f"{path.stem}.html").stat().st_size > 1000


def test_a_release_of_one_lesson_writes_that_lesson_only(released, tmp_path):
    one, = A.release("notebooks", tmp_path, only=["00"])
    assert one.name == LESSONS[0].name and one.read_text() == released[0].read_text()
    readme = (tmp_path / "README.md").read_text()
    assert f"- `{LESSONS[0].name}`" in readme and "python -m it2p_lite site" in readme


def test_the_release_tells_students_where_the_site_is(tmp_path):
    A.release("notebooks", tmp_path, only=["00"], site="https://example.org/it2p-lite/")
    assert "at <https://example.org/it2p-lite/>" in (tmp_path / "README.md").read_text()
    for bad in ("javascript:alert(1)", "https://a b", "ftp://x", "https://x/\x1b[2J", "file:///etc"):
        with pytest.raises(A.AssignmentError, match="not a web address"):
            A.release("notebooks", tmp_path / "bad", only=["00"], site=bad)
    assert not (tmp_path / "bad").exists()


def test_bad_assignment_input_gets_one_line(tmp_path):
    with pytest.raises(A.AssignmentError, match="no lesson 42"):
        A.release("notebooks", tmp_path, only=["42"])
    with pytest.raises(A.AssignmentError, match="no such folder"):
        A.grade(tmp_path / "nope", "notebooks", tmp_path / "g.csv", tmp_path / "fb", only=["00"])
    with pytest.raises(A.AssignmentError, match="jobs must be a whole number of at least 1, got 0"):
        A.grade(tmp_path / "nope", "notebooks", tmp_path / "g.csv", tmp_path / "fb", jobs=0)


def test_grade_command_totals_leave_written_answers_to_the_teacher(monkeypatch, tmp_path, capsys):
    from it2p_lite.app import cli
    rows = [A.Grade("alice", "06_interactive_loop", "ex1-simulator_answer", 3.0, 3.0),
            A.Grade("alice", "06_interactive_loop", "ex2-play_one_question", 0.0, 4.0),
            A.Grade("alice", "06_interactive_loop", "inv-beta", None, 3.0)]
    monkeypatch.setattr(A, "grade", lambda *a, **k: rows)
    assert cli.main(["grade", str(tmp_path), "--csv", str(tmp_path / "g.csv")]) == 0
    out = capsys.readouterr().out
    assert "alice 06_interactive_loop: 3 of 7 points, 3 more to grade by hand" in out


@pytest.mark.parametrize("jobs, it2p_threads, expected", [(2, None, "half"), (2, "1", None)])
def test_students_graded_at_once_share_the_cores_torch_threads(monkeypatch, tmp_path, jobs,
                                                               it2p_threads, expected):
    """With --jobs 2 each notebook's kernel gets half the cores (two kernels of 2 threads on
    2 cores wait on each other); IT2P_THREADS, when set, is what every kernel is given."""
    if it2p_threads is None:
        monkeypatch.delenv("IT2P_THREADS", raising=False)
    else:
        monkeypatch.setenv("IT2P_THREADS", it2p_threads)
    seen = []

    def spy(argv, exchange, env, *args):  # what a submission's run is given; nothing started
        seen.append(env.get("IT2P_THREADS"))
        return sandbox.Outcome(1, 0.0, "not started by the test")

    monkeypatch.setattr(A.sandbox, "run", spy)
    monkeypatch.setattr(A, "_preflight", lambda *a: None)  # its own run is not a student's
    for student in ("alice", "bob"):
        submit(LESSONS[0], tmp_path, student)
    grades = A.grade(tmp_path / "submitted", "notebooks", tmp_path / "g.csv", tmp_path / "fb",
                     only=["00"], jobs=jobs, sandboxed=SANDBOXED)
    assert {g.student for g in grades} == {"alice", "bob"} and len(seen) == 2
    half = max(1, len(os.sched_getaffinity(0)) // 2)
    assert seen and set(seen) == {str(half) if expected == "half" else it2p_threads}


def test_release_works_with_the_interpreters_programs_off_path(monkeypatch, tmp_path):
    """nbgrader starts ``alembic`` by name: ``release`` puts this interpreter's programs first
    on PATH, so a venv that is not activated still releases."""
    monkeypatch.setenv("PATH", "/usr/bin:/bin")
    one, = A.release("notebooks", tmp_path, only=["00"])
    assert "raise NotImplementedError()" in one.read_text()
