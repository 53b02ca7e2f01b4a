"""``python -m it2p_lite grade SUBMITTED``: autograde a class (``assignments.grade``: each
notebook in a sandbox of its own), then print each student's points per lesson and how many
passed each exercise."""
from __future__ import annotations

from ..infra.printable import printable
from .arguments import positive_int


def add_arguments(p) -> None:
    p.add_argument("submitted", help="a folder holding STUDENT/NN_name.ipynb")
    p.add_argument("--source", default="notebooks", help="the lessons (default notebooks/)")
    p.add_argument("--csv", default="grades.csv")
    p.add_argument("--feedback", default="feedback")
    p.add_argument("--autograded", default=None, metavar="DIR",
                   help="also keep each submission as executed (DIR/STUDENT/NN_name.ipynb)")
    p.add_argument("--lessons", nargs="*", default=None, metavar="NN", help="only these lessons")
    p.add_argument("--jobs", type=positive_int, default=1,
                   help="notebooks graded at once (default 1; each in a sandbox of its own, its "
                        "kernel on the cores / N torch threads)")
    p.add_argument("--cell-timeout", type=positive_int, default=600, metavar="S",
                   help="seconds a cell may run before its notebook is stopped (default 600)")
    p.add_argument("--notebook-timeout", type=positive_int, default=1800, metavar="S",
                   help="seconds a notebook may run in all (default 1800)")
    p.add_argument("--memory-gib", type=positive_int, default=12, metavar="G",
                   help="memory (data) a submission's process may allocate, GiB (default 12)")
    p.add_argument("--unsandboxed", action="store_true",
                   help="run the submissions without a sandbox (where bubblewrap cannot run): "
                        "each can then read and change the teacher's files")


def main(args) -> int:
    from .assignments import Limits, grade
    limits = Limits(cell_s=args.cell_timeout, notebook_s=args.notebook_timeout,
                    memory_bytes=args.memory_gib << 30)
    grades = grade(args.submitted, args.source, args.csv, args.feedback, args.lessons, jobs=args.jobs,
                   autograded=args.autograded, sandboxed=not args.unsandboxed, limits=limits)
    totals: dict = {}
    for g in grades:
        got, most, by_hand, held = totals.get((g.student, g.lesson), (0.0, 0.0, 0.0, 0))
        if g.by_hand:  # a written answer: the teacher's to grade
            by_hand += g.max_points
        else:
            got, most, held = got + g.points, most + g.max_points, held + (g.graded == "held")
        totals[(g.student, g.lesson)] = (got, most, by_hand, held)
    for (student, lesson), (got, most, by_hand, held) in sorted(totals.items()):
        left = f", {by_hand:g} more to grade by hand" if by_hand else ""
        flag = ", held for the teacher (see the note in the CSV)" if held else ""
        print(f"{printable(student)} {lesson}: {got:g} of {most:g} points{left}{flag}")
    exercises: dict = {}
    for g in grades:
        if not g.by_hand and g.graded != "by hand":
            n, ok = exercises.get((g.lesson, g.exercise), (0, 0))
            exercises[(g.lesson, g.exercise)] = (n + 1, ok + (g.points == g.max_points))
    for (lesson, exercise), (n, ok) in sorted(exercises.items()):
        print(f"  {lesson} {exercise}: {ok} of {n} passed")
    print(f"wrote {args.csv} and the feedback in {args.feedback}/")
    return 0
