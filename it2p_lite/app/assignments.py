"""Assignments a teacher can hand out, with nbgrader (Project Jupyter's tool for assigning and
grading notebooks). The lessons in ``notebooks/`` are the source: each exercise's reference
answer sits inside ``### BEGIN SOLUTION`` / ``### END SOLUTION``, and the cell that calls its
grader is locked and worth points (cell metadata).

- ``release``: the student version of every lesson, ``release/NN_name.ipynb``: the solutions
  replaced by stubs that raise ``NotImplementedError``, the grader cells locked, no outputs.
- ``grade``: autograde a folder of submissions (``SUBMITTED/STUDENT/NN_name.ipynb``): one CSV row
  per student and exercise (points, of how many, why) and each student's feedback as HTML.
  Each notebook runs in a sandbox of its own (``sandbox``), after its locked cells are put
  back as released and its own code read for tampering (``submissions``, ``tampering``); its
  points are decided here, outside, from the notebook it ran. An investigation's written
  answer (a markdown cell worth points) is left to the teacher: its row has no points and says
  "by hand" (one left as the release's "YOUR ANSWER HERE" gets 0); points the teacher writes
  there are kept when the class is graded again.

``python -m it2p_lite release`` and ``python -m it2p_lite grade`` run them; nbgrader's
``generate_assignment`` makes the release in a temporary course folder, so nothing is left
behind but the output.
"""
from __future__ import annotations

import csv
import html
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

from .. import settings
from ..infra import cache
from ..data import DataError, find_data_root
from ..infra.printable import printable
from . import sandbox, submissions
from .sandbox import Limits


class AssignmentError(RuntimeError):
    """nbgrader could not release or grade a notebook (the message says which and why)."""


@dataclass
class Grade:
    student: str
    lesson: str
    exercise: str
    points: float | None  #: None: an investigation that the teacher grades by hand
    max_points: float
    note: str = ""        #: why it scored 0, or why it is held for the teacher
    graded: str = "autograded"  #: or "by hand" (the teacher's), or "held" (0 until cleared)

    @property
    def by_hand(self) -> bool:
        return self.points is None


def lessons(source: str | os.PathLike = "notebooks") -> list[Path]:
    """The lesson notebooks of ``source``: ``NN_name.ipynb``, in lesson order."""
    found = sorted(Path(source).glob("[0-9][0-9]_*.ipynb"))
    if not found:
        raise AssignmentError(f"{source}: no lesson notebooks (NN_name.ipynb) here")
    return found


def _nbgrader(root: Path, *args: str) -> None:
    """Run nbgrader on the course folder ``root``, with this interpreter's programs first on
    PATH (nbgrader starts ``alembic`` by name: a venv that is not activated still works)."""
    db = f"sqlite:///{root / 'gradebook.db'}"
    cmd = [sys.executable, "-m", "nbgrader", *args, "--force", f"--CourseDirectory.root={root}",
           f"--CourseDirectory.db_url={db}"]
    env = {**os.environ, "PATH": os.pathsep.join([os.path.dirname(sys.executable),
                                                  os.environ.get("PATH", "")])}
    r = subprocess.run(cmd, capture_output=True, text=True, cwd=root, env=env)
    if r.returncode != 0:
        lines = [line.strip() for line in r.stderr.strip().splitlines() if line.strip()]
        errors = [line for line in lines if "Error" in line or "error" in line.split(":")[0]]
        said = " | ".join(dict.fromkeys(errors[-3:] or lines[-4:]))
        raise AssignmentError(f"nbgrader {' '.join(args)} failed: {printable(said)[:600]}")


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


#: A web address a release may point students to: http(s), printable, no spaces or quotes.
SITE_URL = re.compile(r"https?://[A-Za-z0-9.-]+(:\d+)?(/[A-Za-z0-9._~!$&'()*+,;=:@%/-]*)?")


def release(source: str | os.PathLike = "notebooks", out: str | os.PathLike = "release",
            only=None, site: str | None = None) -> list[Path]:
    """Write the student version of the lessons (all, or those ``only`` names: "00", ...;
    their paths are returned) and a README.md that tells students what they are and where the course's website is
    (``site``: its address; ``python -m it2p_lite site`` builds it)."""
    if site is not None and not SITE_URL.fullmatch(site):
        raise AssignmentError(f"--site {printable(site)}: not a web address (http:// or https://)")
    out = Path(out)
    written = []
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        for lesson in _course(root, _chosen(source, only)):
            out.mkdir(parents=True, exist_ok=True)
            target = out / f"{lesson}.ipynb"
            shutil.copy(root / "release" / lesson / f"{lesson}.ipynb", target)
            written.append(target)
    (out / "README.md").write_text(_release_readme([p.stem for p in written], site), encoding="utf-8")
    return written


def _release_readme(lessons: list[str], site: str | None) -> str:
    where = (f"Read the lessons with their figures, equations and the 3-D pick at <{site}>\n"
             "(the exercises' answers are not there). " if site else
             "Your teacher may publish the lessons as a website (`python -m it2p_lite site`). ")
    return ("# it2p-lite: your lessons\n\n"
            "Each notebook is one lesson. Write your answers where it says YOUR CODE HERE or\n"
            "YOUR ANSWER HERE, run the grader cell after each exercise, and hand the notebooks in\n"
            "under their own names. Set up once with `pip install -r environment.txt && pip\n"
            "install -e .` in the course's folder, then `jupyter lab`.\n\n"
            f"{where}\n\n" + "".join(f"- `{name}.ipynb`\n" for name in lessons))


def _releases(root: Path, chosen: list[Path]) -> dict[str, dict]:
    """{lesson: its released notebook} for the ``chosen`` lessons, made in ``root``."""
    return {lesson: json.loads((root / "release" / lesson / f"{lesson}.ipynb").read_text())
            for lesson in _course(root, chosen)}


def _sandbox_env(threads: int | None, sandboxed: bool, home: str) -> tuple[dict, list, list]:
    """(the environment of a submission's run, the folders it reads, the folders it sees as
    throw-away overlays): the dataset read-only, the disk cache as an overlay (it reads what
    the teacher's runs kept; what it writes is gone with it)."""
    env = {"IT2P_FAST": "", **settings.passed_on("IT2P_FAST"), "IT2P_OFFLINE": "1",
           "MPLCONFIGDIR": f"{home}/.matplotlib", "IPYTHONDIR": f"{home}/.ipython",
           "JUPYTER_RUNTIME_DIR": f"{home}/.jupyter/runtime", "JUPYTER_PLATFORM_DIRS": "1",
           "TMPDIR": "/tmp" if sandboxed else home}
    # the package this process grades with, ahead of any other install: a checkout that is not
    # the one installed in editable mode is still the one the sandbox shows and imports
    env["PYTHONPATH"] = os.path.dirname(os.path.abspath(sandbox.package_dir()))
    threads = threads or settings.threads_set()  # the user's, when grade chose none
    if threads:
        env.update(IT2P_THREADS=str(threads), OMP_NUM_THREADS=str(threads))
    readable, overlays = [], []
    try:
        data = os.path.realpath(find_data_root())
        env["IT2P_DATA"] = data
        readable.append(data)
    except DataError:
        pass  # the lessons say so themselves
    shared = os.path.realpath(cache.cache_dir())
    if sandboxed and os.path.isdir(shared):
        env["IT2P_CACHE"] = shared
        overlays.append(shared)
    elif not sandboxed:
        env["IT2P_CACHE"] = shared
    else:
        env["IT2P_CACHE"] = f"{home}/.cache/it2p-lite"
    return env, readable, overlays


#: What the sandbox must run, as a lesson would, before any student's notebook is graded.
_PREFLIGHT = "import it2p_lite.graders.common\nprint('passed: it2p_lite imports in the sandbox')"
PREFLIGHT_LIMITS = Limits(cell_s=120, notebook_s=300)


def _runner(inside: str, cell_s: float) -> list[str]:
    """The command that runs ``inside/in.ipynb`` into ``inside/out.ipynb`` (``notebook_runner``)."""
    return [sys.executable, "-m", "it2p_lite.app.notebook_runner", f"{inside}/in.ipynb",
            f"{inside}/out.ipynb", f"{cell_s:g}"]


def _runner_failed(run) -> str:
    """Why the notebook runner itself failed, from its exit code and its last line of stderr
    ("" when it ended well or at its time limit)."""
    if run.returncode in (0, None):
        return ""
    last = (run.stderr_tail.strip().splitlines() or [""])[-1]
    return f"the runner failed (exit {run.returncode}): {printable(last)[:200]}"


def _preflight(tmp: Path, run_env, sandboxed: bool, limits: Limits) -> None:
    """Refuse before anyone is graded when the sandbox cannot run a notebook that imports the
    package (a class of zeros for a fault of ours): one line, naming the cause."""
    import nbformat
    exchange = tmp / "preflight"
    exchange.mkdir(parents=True)
    nb = nbformat.v4.new_notebook(cells=[nbformat.v4.new_code_cell(_PREFLIGHT)])
    nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
    (exchange / "in.ipynb").write_text(nbformat.writes(nb))
    env, readable, overlays = run_env
    if not sandboxed:
        env = {**env, "HOME": str(exchange)}
    check = Limits(PREFLIGHT_LIMITS.cell_s, PREFLIGHT_LIMITS.notebook_s, limits.memory_bytes,
                   limits.file_bytes, limits.disk_bytes, limits.processes)
    run = sandbox.run(_runner(sandbox.EXCHANGE if sandboxed else str(exchange), check.cell_s),
                      exchange, env, check, readable, overlays, sandboxed)
    cause = _runner_failed(run) or ("it ran past its time" if run.timed_out else "")
    try:
        out = submissions.read_notebook(exchange / "out.ipynb", limits.file_bytes)
        outputs = out["cells"][0].get("outputs", [])
    except (ValueError, KeyError, IndexError) as e:
        out, outputs = {}, []
        cause = cause or f"it left no notebook ({e})"
    if any("passed: " in "".join(o.get("text", "")) for o in outputs):
        return
    error = next((o for o in outputs if o.get("output_type") == "error"), None)
    stopped = out.get("metadata", {}).get("it2p_grading", {}).get("stopped", "") if out else ""
    cause = (f"{error.get('ename')}: {error.get('evalue')}" if error else "") or stopped or cause \
        or "it printed no pass line"
    raise AssignmentError(f"the sandbox cannot run the package, so no one was graded: "
                          f"{printable(cause)[:300]}")


def _feedback(path: Path, hand_in, rows: list[Grade], nb) -> None:
    """The student's feedback page: their points and each hint first, then the notebook as
    it ran (its HTML sanitised: a submission cannot put scripts in the teacher's browser)."""
    lines = [f"<h1>{html.escape(hand_in.lesson)}: {html.escape(hand_in.student)}</h1>",
             "<table><tr><th>exercise</th><th>points</th><th>of</th><th>why</th></tr>"]
    for g in rows:
        got = "to be graded by hand" if g.by_hand else f"{g.points:g}"
        lines.append(f"<tr><td>{html.escape(g.exercise)}</td><td>{got}</td><td>{g.max_points:g}</td>"
                     f"<td>{html.escape(g.note)}</td></tr>")
    lines.append("</table>")
    body = ""
    if nb is not None:
        from nbconvert import HTMLExporter
        try:
            body, _ = HTMLExporter(sanitize_html=True).from_notebook_node(nb)
        except Exception as e:  # a notebook nbconvert cannot draw: the table still goes out
            body = f"<p>(the notebook could not be shown: {html.escape(type(e).__name__)})</p>"
    head = "\n".join(lines)
    if "<body" in body:
        i = body.index(">", body.index("<body")) + 1
        page = body[:i] + head + body[i:]
    else:
        page = f"<!DOCTYPE html><html><meta charset='utf-8'><body>{head}</body></html>"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(page, encoding="utf-8")


def _kept_by_hand(csv_path: Path) -> dict[tuple[str, str, str], float]:
    """Points the teacher wrote into an earlier ``grades.csv``'s "by hand" rows."""
    kept = {}
    try:
        with open(csv_path, newline="", encoding="utf-8") as f:
            for r in csv.DictReader(f):
                if r.get("graded") == "by hand" and (r.get("points") or "").strip():
                    try:
                        got, most = float(r["points"]), float(r["max_points"])
                    except (TypeError, ValueError):
                        continue
                    if 0 <= got <= most:
                        kept[(r["student"], r["lesson"], r["exercise"])] = got
    except (OSError, UnicodeDecodeError, csv.Error):
        pass
    return kept


def grade(submitted: str | os.PathLike, source: str | os.PathLike = "notebooks",
          csv_path: str | os.PathLike = "grades.csv", feedback: str | os.PathLike = "feedback",
          only=None, jobs: int = 1, autograded: str | os.PathLike | None = None,
          sandboxed: bool = True, limits: Limits = Limits()) -> list[Grade]:
    """Autograde every submission against the source lessons; write the points to
    ``csv_path`` (student, lesson, exercise, points, max_points, graded, note) and each
    student's feedback to ``feedback/STUDENT/LESSON.html`` (and, with ``autograded``, each
    submission as it ran to ``autograded/STUDENT/LESSON.ipynb``). Each notebook runs in a
    sandbox of its own under ``limits`` (``sandboxed=False``: in a plain process, where it can
    reach the teacher's files). A hand-in that cannot be read or run gets 0 and the reason;
    one whose code may forge its grade is held for the teacher (0, and the flags in the
    note). ``jobs``: how many notebooks run at once (their kernels get cores / jobs torch
    threads each, unless ``IT2P_THREADS`` says otherwise)."""
    if not isinstance(jobs, int) or isinstance(jobs, bool) or jobs < 1:
        raise AssignmentError(f"jobs must be a whole number of at least 1, got {jobs!r}")
    chosen = _chosen(source, only)
    submitted = Path(submitted)
    if not submitted.is_dir():
        raise AssignmentError(f"{printable(submitted)}: no such folder of submissions")
    hand_ins = submissions.find(submitted, [nb.stem for nb in chosen])
    if not hand_ins:
        raise AssignmentError(f"{printable(submitted)}: no submissions (expected STUDENT/NN_name.ipynb)")
    if sandboxed and sandbox.bwrap() is None:
        raise AssignmentError("no sandbox here (grade runs each submission in bubblewrap: "
                              "apt-get install bubblewrap); --unsandboxed grades without one, "
                              "where a submission can read and change the teacher's files")
    threads = None
    if jobs > 1 and not settings.threads_set():
        threads = max(1, len(os.sched_getaffinity(0)) // jobs)
    kept = _kept_by_hand(Path(csv_path))
    run_env = _sandbox_env(threads, sandboxed, sandbox.HOME)  # the same for every sandbox
    with tempfile.TemporaryDirectory() as tmp:
        _preflight(Path(tmp), run_env, sandboxed, limits)
        releases = _releases(Path(tmp) / "course", chosen)

        def grade_one(k_and_hand_in) -> list[Grade]:
            k, hand_in = k_and_hand_in
            try:
                return grade_hand_in(k, hand_in)
            except Exception as e:  # a fault of ours on one hand-in: its rows say so, the class goes on
                why = f"grading failed here: {type(e).__name__}: {printable(str(e))[:200]}"
                return [Grade(hand_in.student, hand_in.lesson, ex.grade_id, 0.0, ex.points, why)
                        for ex in submissions.exercises(releases[hand_in.lesson])]

        def grade_hand_in(k, hand_in) -> list[Grade]:
            release = releases[hand_in.lesson]
            submissions.prepare(hand_in, release)
            executed, why = None, ""
            if hand_in.notebook is not None:
                exchange = Path(tmp) / "runs" / str(k)
                exchange.mkdir(parents=True)
                (exchange / "in.ipynb").write_text(json.dumps(hand_in.notebook))
                inside = sandbox.EXCHANGE if sandboxed else str(exchange)
                env, readable, overlays = run_env
                if not sandboxed:  # each run's own folder
                    env = _sandbox_env(threads, sandboxed, str(exchange / "home"))[0]
                run = sandbox.run(_runner(inside, limits.cell_s), exchange, env, limits, readable,
                                  overlays, sandboxed)
                if run.timed_out:
                    why = f"the notebook ran past its {limits.notebook_s:g} s"
                why = why or _runner_failed(run)
                try:
                    executed = submissions.read_notebook(exchange / "out.ipynb", limits.file_bytes)
                except ValueError as e:
                    why = why or f"the run left no notebook ({e}; {printable(run.stderr_tail)[-200:]})"
                shutil.rmtree(exchange, ignore_errors=True)
            rows = []
            for ex, points, note in submissions.verdicts(hand_in, release, executed, why):
                key = (hand_in.student, hand_in.lesson, ex.grade_id)
                if points is None and key in kept:
                    points, note = kept[key], "kept from the earlier grades.csv"
                rows.append(Grade(hand_in.student, hand_in.lesson, ex.grade_id, points, ex.points,
                                  note, "by hand" if ex.by_hand and (points is None or key in kept)
                                  else "autograded"))
            if hand_in.flags:
                held = "held for the teacher: " + "; ".join(hand_in.flags[:5]) + (
                    f" (and {len(hand_in.flags) - 5} more)" if len(hand_in.flags) > 5 else "")
                for g in rows:
                    if g.graded == "autograded":
                        g.note = f"{held}; {g.points:g} if cleared" + (f"; {g.note}" if g.note else "")
                        g.points, g.graded = 0.0, "held"
            if hand_in.notes:
                rows[0].note = "; ".join(filter(None, [rows[0].note, *hand_in.notes]))
            shown = executed if executed is not None else hand_in.notebook
            _feedback(Path(feedback) / hand_in.student / f"{hand_in.lesson}.html", hand_in, rows,
                      shown)
            if autograded is not None and executed is not None:
                (Path(autograded) / hand_in.student).mkdir(parents=True, exist_ok=True)
                with open(Path(autograded) / hand_in.student / f"{hand_in.lesson}.ipynb", "w") as f:
                    json.dump(executed, f)
            return rows

        with ThreadPoolExecutor(jobs) as pool:
            graded = list(pool.map(grade_one, enumerate(hand_ins)))
    grades = [g for rows in graded for g in rows]
    with open(csv_path, "w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(["student", "lesson", "exercise", "points", "max_points", "graded", "note"])
        for g in grades:
            w.writerow([g.student, g.lesson, g.exercise, "" if g.by_hand else f"{g.points:g}",
                        f"{g.max_points:g}", g.graded, g.note])
    return grades
