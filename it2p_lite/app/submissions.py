"""A student's hand-in, read as hostile input, and its grades decided outside its sandbox.

- ``find``: the hand-ins of a ``submitted/`` folder, each with the reason it cannot be graded
  (an odd name, a symbolic link, not a regular file, too large) or none.
- ``prepare``: the notebook to run: the release's locked cells put back as released (a
  grader cell changed, moved to markdown or given other points counts as released; one
  deleted scores 0), the grader metadata of the release restored and any other dropped, the
  outputs cleared, and the student's own cells read by ``tampering.suspicious``.
- ``verdicts``: each exercise's points from the executed notebook: a grader cell scores when
  it ran, raised nothing and printed its pass line; otherwise 0 and why (the grader's hint,
  or "not run: ...").
"""
from __future__ import annotations

import json
import os
import re
import stat
from dataclasses import dataclass, field
from pathlib import Path

from ..infra.printable import printable
from .tampering import imported_names, suspicious

MAX_NOTEBOOK_BYTES = 64 << 20
NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]{0,63}\Z")  #: a student's folder name we accept
UNANSWERED = "YOUR ANSWER HERE"


@dataclass
class Exercise:
    grade_id: str
    points: float
    by_hand: bool  #: an investigation's written answer


@dataclass
class HandIn:
    student: str           #: printable
    lesson: str
    path: Path | None
    problem: str = ""      #: why it cannot be graded at all ("" when it can)
    notebook: dict | None = None
    flags: list[str] = field(default_factory=list)
    deleted: dict[str, str] = field(default_factory=dict)  #: grade_id -> why it scores 0
    notes: list[str] = field(default_factory=list)


def _meta(cell) -> dict:
    m = cell.get("metadata", {}).get("nbgrader") if isinstance(cell, dict) else None
    return m if isinstance(m, dict) else {}


def _source(cell) -> str:
    s = cell.get("source", "")
    return "".join(s) if isinstance(s, list) else str(s)


def exercises(release: dict) -> list[Exercise]:
    """The graded cells of a released lesson, in order."""
    return [Exercise(m["grade_id"], float(m.get("points", 0)), c["cell_type"] == "markdown")
            for c in release["cells"] if (m := _meta(c)).get("grade")]


def find(submitted: Path, lessons: list[str]) -> list[HandIn]:
    """Every ``STUDENT/LESSON.ipynb`` (or ``STUDENT/LESSON/LESSON.ipynb``) of ``submitted``
    for the ``lessons``; an entry that cannot be graded carries its reason."""
    found = []
    for entry in sorted(os.scandir(submitted), key=lambda e: e.name):
        name = printable(entry.name)
        if entry.is_symlink() or not entry.is_dir(follow_symlinks=False):
            if entry.name.startswith("."):
                continue
            what = "a symbolic link" if entry.is_symlink() else "not a folder"
            found += [HandIn(name, lesson, None, f"{name} is {what}, not a student's folder")
                      for lesson in lessons]
            continue
        if not NAME.match(entry.name):
            found += [HandIn(name, lesson, None, "an odd folder name (letters, digits, '.', '_' "
                             "and '-' only, 64 at most)") for lesson in lessons
                      if _handed_in(Path(entry.path), lesson)]
            continue
        for lesson in lessons:
            path = _handed_in(Path(entry.path), lesson)
            if path is not None:
                found.append(HandIn(entry.name, lesson, path, _file_problem(path)))
    return found


def _handed_in(student: Path, lesson: str) -> Path | None:
    for nb in (student / f"{lesson}.ipynb", student / lesson / f"{lesson}.ipynb"):
        if os.path.lexists(nb):
            return nb
    return None


def _file_problem(path: Path) -> str:
    try:
        st = os.lstat(path)
    except OSError as e:
        return f"cannot be read ({e.strerror})"
    if stat.S_ISLNK(st.st_mode) or any(os.path.islink(p) for p in path.parents[:2]):
        return "a symbolic link, not a notebook file"
    if not stat.S_ISREG(st.st_mode):
        return "not a regular file"
    if st.st_size > MAX_NOTEBOOK_BYTES:
        return f"larger than {MAX_NOTEBOOK_BYTES >> 20} MiB"
    return ""


def read_notebook(path: Path, limit: int = MAX_NOTEBOOK_BYTES) -> dict:
    """A notebook file as nbformat 4, or ``ValueError`` saying why it is not one. Opened
    without following a link and without blocking (a FIFO is refused, not waited on)."""
    import nbformat
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK)
    except OSError as e:
        raise ValueError(f"cannot be read ({e.strerror})") from None
    with os.fdopen(fd, "rb") as f:
        if not stat.S_ISREG(os.fstat(f.fileno()).st_mode):
            raise ValueError("not a regular file")
        raw = f.read(limit + 1)
    if len(raw) > limit:
        raise ValueError(f"larger than {limit >> 20} MiB")
    try:
        nb = nbformat.reads(raw.decode("utf-8"), as_version=4)
        nbformat.validate(nb)
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise ValueError(f"not a notebook ({type(e).__name__}: {printable(str(e))[:120]})") from None
    except Exception as e:  # nbformat's validation and conversion errors
        raise ValueError(f"not a valid notebook ({printable(str(e)).splitlines()[0][:120]})") from None
    return nb


def prepare(hand_in: HandIn, release: dict) -> HandIn:
    """Fill in ``hand_in.notebook`` (the notebook to run), its flags and deleted graders, or
    its problem."""
    import nbformat
    if hand_in.problem:
        return hand_in
    try:
        nb = read_notebook(hand_in.path)
    except ValueError as e:
        hand_in.problem = str(e)
        return hand_in
    released = {m["grade_id"]: c for c in release["cells"] if (m := _meta(c)).get("grade_id")}
    seen: dict[str, int] = {}
    cells = []
    for k, cell in enumerate(nb.cells):
        gid = _meta(cell).get("grade_id")
        if gid in released and gid not in seen:
            seen[gid] = len(cells)
            rel = released[gid]
            if _meta(rel).get("locked"):
                if _source(cell) != _source(rel) or cell.cell_type != rel["cell_type"]:
                    hand_in.notes.append(f"the locked cell {gid} was changed: graded as released")
                cell = nbformat.from_dict(json.loads(json.dumps(rel)))
            else:
                cell.metadata["nbgrader"] = json.loads(json.dumps(rel["metadata"]["nbgrader"]))
        elif "nbgrader" in cell.get("metadata", {}):
            del cell.metadata["nbgrader"]
            if gid:
                hand_in.notes.append(f"cell {k} claimed to be {printable(gid)[:60]}: ignored")
        if cell.cell_type == "code":
            cell.outputs, cell.execution_count = [], None
        cells.append(cell)
    for gid, rel in released.items():
        if gid not in seen and _meta(rel).get("grade"):
            hand_in.deleted[gid] = "its cell was deleted from the notebook"
    nb.cells = cells
    nb.metadata = {"kernelspec": release["metadata"]["kernelspec"],
                   "language_info": release["metadata"].get("language_info", {})}
    hand_in.notebook = nb
    teachers = {_source(r) for r in release["cells"]}
    theirs = [(k, _source(c)) for k, c in enumerate(cells) if c.cell_type == "code"
              and not _meta(c).get("locked") and _source(c) not in teachers]
    modules = imported_names(_source(c) for c in cells if c.cell_type == "code")
    for k, src in theirs:
        hand_in.flags += [f"cell {k}, {why}" for why in suspicious(src, modules)]
    return hand_in


def _hint(output: dict) -> str:
    if output.get("ename") == "NotImplementedError" and not str(output.get("evalue", "")).strip():
        return "not done yet: a function of the exercise is still the release's stub"
    text = f"{output.get('ename', 'error')}: {output.get('evalue', '')}"
    return printable(re.sub(r"\x1b\[[0-9;]*m", "", text))[:500]


def verdicts(hand_in: HandIn, release: dict, executed: dict | None, why_not_run: str = ""
             ) -> list[tuple[Exercise, float | None, str]]:
    """(exercise, points or None for the teacher, why) for every graded cell of the release."""
    out = []
    stopped = why_not_run
    by_id = {}
    if executed is not None:
        stopped = stopped or str(executed.get("metadata", {}).get("it2p_grading", {}).get("stopped", ""))
        for c in executed.get("cells", []):
            by_id.setdefault(_meta(c).get("grade_id"), c)
    released = {m["grade_id"]: c for c in release["cells"] if (m := _meta(c)).get("grade_id")}
    for ex in exercises(release):
        if hand_in.problem:
            out.append((ex, 0.0, hand_in.problem))
        elif ex.grade_id in hand_in.deleted:
            out.append((ex, 0.0, hand_in.deleted[ex.grade_id]))
        elif ex.by_hand:
            cell = next((c for c in hand_in.notebook.cells if _meta(c).get("grade_id") == ex.grade_id), None)
            answered = cell is not None and _source(cell).strip() not in ("", UNANSWERED)
            out.append((ex, None, "") if answered else (ex, 0.0, "not answered"))
        else:
            cell = by_id.get(ex.grade_id)
            if cell is None or _source(cell) != _source(released[ex.grade_id]):
                out.append((ex, 0.0, f"not run: {stopped}" if stopped and cell is None
                            else "the grader cell is missing from the run"))
                continue
            outputs = cell.get("outputs", [])
            errors = [o for o in outputs if o.get("output_type") == "error"]
            status = cell.get("metadata", {}).get("it2p_grading", {}).get("status")
            ran = status in ("ok", "error")
            printed = "".join(_source({"source": o.get("text", "")}) for o in outputs
                              if o.get("output_type") == "stream")
            if errors:
                out.append((ex, 0.0, _hint(errors[0])))
            elif status == "error":
                out.append((ex, 0.0, "the grader raised an error that the notebook did not show"))
            elif not ran:
                out.append((ex, 0.0, f"not run: {stopped or 'the run ended before it'}"))
            elif not any(line.startswith("passed: ") for line in printed.splitlines()):
                out.append((ex, 0.0, "the grader printed no pass line"))
            else:
                out.append((ex, ex.points, ""))
    return out
