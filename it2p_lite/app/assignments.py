"""Assignments a teacher can hand out, with nbgrader (Project Jupyter's tool for assigning and
grading notebooks). The lessons in ``notebooks/`` are the source: each exercise's reference
answer sits inside ``### BEGIN SOLUTION`` / ``### END SOLUTION``, and the cell that calls its
grader is locked and worth points (cell metadata).

- ``release``: the student version of every lesson, ``release/NN_name.ipynb``: the solutions
  replaced by stubs that raise ``NotImplementedError``, the grader cells locked, no outputs.
- ``grade``: autograde a folder of submissions (``SUBMITTED/STUDENT/NN_name.ipynb``): one CSV row
  per student and exercise (points, of how many) and each student's feedback as HTML. An
  investigation's written answer (a markdown cell worth points) is left to the teacher: its
  row has no points and says "by hand" (one left as the release's "YOUR ANSWER HERE" gets 0
  from nbgrader itself).

``python -m it2p_lite release`` and ``python -m it2p_lite grade`` run them; nbgrader's own
commands do the work in a temporary course folder, so nothing is left behind but the output.
"""
from __future__ import annotations

import csv
import os
import shutil
import subprocess
import sys
import tempfile
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

from nbgrader.api import Gradebook

CELL_TIMEOUT_S = 900  #: per notebook cell, when nbgrader executes a submission


class AssignmentError(RuntimeError):
    """nbgrader could not release or grade a notebook (the message says which and why)."""


@dataclass
class Grade:
    student: str
    lesson: str
    exercise: str
    points: float | None  #: None: an investigation that the teacher grades by hand
    max_points: float

    @property
    def by_hand(self) -> bool:
        return self.points is None


def lessons(source: str | os.PathLike = "notebooks") -> list[Path]:
    """The lesson notebooks of ``source``: ``NN_name.ipynb``, in lesson order."""
    found = sorted(Path(source).glob("[0-9][0-9]_*.ipynb"))
    if not found:
        raise AssignmentError(f"{source}: no lesson notebooks (NN_name.ipynb) here")
    return found


def _nbgrader(root: Path, *args: str, threads: int | None = None) -> None:
    """Run nbgrader on the course folder ``root``; ``threads``: the torch threads of the
    lesson kernels it starts (``IT2P_THREADS``; None: the lessons' own)."""
    db = f"sqlite:///{root / 'gradebook.db'}"
    cmd = [sys.executable, "-m", "nbgrader", *args, "--force", f"--CourseDirectory.root={root}",
           f"--CourseDirectory.db_url={db}", f"--ExecutePreprocessor.timeout={CELL_TIMEOUT_S}"]
    env = None
    if threads is not None:
        env = {**os.environ, "IT2P_THREADS": str(threads), "OMP_NUM_THREADS": str(threads)}
    r = subprocess.run(cmd, capture_output=True, text=True, cwd=root, env=env)
    if r.returncode != 0:
        tail = " | ".join(line for line in r.stderr.strip().splitlines()[-4:] if line.strip())
        raise AssignmentError(f"nbgrader {' '.join(args)} failed: {tail}")


def _course(root: Path, notebooks: list[Path]) -> list[str]:
    """A course folder with each notebook as an assignment of its own name; their ids.
    One ``generate_assignment`` call releases them all (each call starts nbgrader anew,
    about 3 s)."""
    ids = []
    for nb in notebooks:
        (root / "source" / nb.stem).mkdir(parents=True)
        shutil.copy(nb, root / "source" / nb.stem / nb.name)
        ids.append(nb.stem)
    _nbgrader(root, "generate_assignment", ids[0] if len(ids) == 1 else "*")
    return ids


def _chosen(source, only) -> list[Path]:
    found = lessons(source)
    if not only:
        return found
    chosen = [nb for nb in found if any(nb.stem == o or nb.stem.startswith(f"{o}_") for o in only)]
    missing = [o for o in only if not any(nb.stem == o or nb.stem.startswith(f"{o}_") for nb in found)]
    if missing:
        raise AssignmentError(f"no lesson {', '.join(missing)} in {source}")
    return chosen


def release(source: str | os.PathLike = "notebooks", out: str | os.PathLike = "release",
            only=None) -> list[Path]:
    """Write the student version of the lessons (all, or those ``only`` names: "00", ...)."""
    out = Path(out)
    written = []
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        for lesson in _course(root, _chosen(source, only)):
            out.mkdir(parents=True, exist_ok=True)
            target = out / f"{lesson}.ipynb"
            shutil.copy(root / "release" / lesson / f"{lesson}.ipynb", target)
            written.append(target)
    return written


def _submissions(submitted: Path, ids: list[str]) -> list[tuple[str, str, Path]]:
    """(student, lesson, notebook) for ``SUBMITTED/STUDENT/LESSON.ipynb`` (or nbgrader's
    ``SUBMITTED/STUDENT/LESSON/LESSON.ipynb``)."""
    if not submitted.is_dir():
        raise AssignmentError(f"{submitted}: no such folder of submissions")
    found = []
    for student in sorted(p for p in submitted.iterdir() if p.is_dir()):
        for lesson in ids:
            for nb in (student / f"{lesson}.ipynb", student / lesson / f"{lesson}.ipynb"):
                if nb.is_file():
                    found.append((student.name, lesson, nb))
                    break
    if not found:
        raise AssignmentError(f"{submitted}: no submissions (expected STUDENT/NN_name.ipynb)")
    return found


def grade(submitted: str | os.PathLike, source: str | os.PathLike = "notebooks",
          csv_path: str | os.PathLike = "grades.csv", feedback: str | os.PathLike = "feedback",
          only=None, jobs: int = 1, autograded: str | os.PathLike | None = None) -> list[Grade]:
    """Autograde every submission against the source lessons; write the points to
    ``csv_path`` (student, lesson, exercise, points, max_points) and each student's
    feedback to ``feedback/STUDENT/LESSON.html`` (and, with ``autograded``, each submission
    as nbgrader executed it to ``autograded/STUDENT/LESSON.ipynb``: its outputs and errors,
    beside the written answers to grade by hand). ``jobs``: how many students are graded
    at once (each group of students in a course folder of its own, copied from one; with
    more than one, their kernels share the cores: cores / jobs torch threads each, unless
    ``IT2P_THREADS`` says otherwise)."""
    if not isinstance(jobs, int) or isinstance(jobs, bool) or jobs < 1:
        raise AssignmentError(f"jobs must be a whole number of at least 1, got {jobs!r}")
    found: dict[tuple[str, str], list[Grade]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        course = Path(tmp) / "course"
        chosen = _chosen(source, only)
        subs = _submissions(Path(submitted), [nb.stem for nb in chosen])  # before nbgrader starts
        ids = _course(course, chosen)
        students = sorted({student for student, _, _ in subs})
        groups = [students[k::jobs] for k in range(min(jobs, len(students)))]
        roots = []
        for k, group in enumerate(groups):
            root = Path(tmp) / f"grading{k}"
            shutil.copytree(course, root)
            for student, lesson, nb in subs:
                if student in group:
                    dest = root / "submitted" / student / lesson
                    dest.mkdir(parents=True, exist_ok=True)
                    shutil.copy(nb, dest / f"{lesson}.ipynb")
            roots.append((root, sorted({lesson for st, lesson, _ in subs if st in group})))

        threads = None
        if len(roots) > 1 and not os.environ.get("IT2P_THREADS"):
            threads = max(1, len(os.sched_getaffinity(0)) // len(roots))

        def autograde(root_and_lessons) -> None:  # every lesson of the folder in one call
            root, their_lessons = root_and_lessons
            which = their_lessons[0] if len(their_lessons) == 1 else "*"
            _nbgrader(root, "autograde", which, threads=threads)
            _nbgrader(root, "generate_feedback", which)

        with ThreadPoolExecutor(len(roots)) as pool:  # each runs nbgrader in processes of its own
            list(pool.map(autograde, roots))
        for (root, _), group in zip(roots, groups):
            with Gradebook(f"sqlite:///{root / 'gradebook.db'}") as gb:
                for student, lesson, _ in subs:
                    if student not in group:
                        continue
                    rows = found.setdefault((student, lesson), [])
                    for nb in gb.find_submission(lesson, student).notebooks:
                        for g in sorted(nb.grades, key=lambda g: g.name):
                            hand = g.auto_score is None and g.manual_score is None  # a written answer
                            rows.append(Grade(student, lesson, g.name,
                                              None if hand else float(g.score), float(g.max_score)))
            for student in group:
                for lesson in ids:
                    html = root / "feedback" / student / lesson / f"{lesson}.html"
                    if html.exists():
                        (Path(feedback) / student).mkdir(parents=True, exist_ok=True)
                        shutil.copy(html, Path(feedback) / student / f"{lesson}.html")
                    ran = root / "autograded" / student / lesson / f"{lesson}.ipynb"
                    if autograded is not None and ran.exists():
                        (Path(autograded) / student).mkdir(parents=True, exist_ok=True)
                        shutil.copyfile(ran, Path(autograded) / student / f"{lesson}.ipynb")
    grades = [g for student, lesson, _ in subs for g in found[(student, lesson)]]
    with open(csv_path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["student", "lesson", "exercise", "points", "max_points", "graded"])
        for g in grades:
            w.writerow([g.student, g.lesson, g.exercise, "" if g.by_hand else f"{g.points:g}",
                        f"{g.max_points:g}", "by hand" if g.by_hand else "autograded"])
    return grades
