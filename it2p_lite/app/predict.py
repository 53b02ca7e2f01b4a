"""Batch prediction, the stable interface other tools call:
``python -m it2p_lite predict --cases IN.jsonl --out OUT.jsonl [--samples T] [--policy NAME]``.

Each input line ``{"image": PATH, "command": TEXT}`` (in a dialogue also ``"asked": [labels]``
and ``"answers": [the person's answers]``, or the answers appended to the command)
gives one output line, in order: ``{"x": column, "y": row, "questions": [labels, best first],
"action": "pick" | "ask" | "refuse", "question": label or null, "say": the robot's sentence,
"read": the command as read}``, x and y in the input image's own pixels (argmax of M_p mapped
back); the robot's policy (``interaction.policy.shipped_policy`` by default) ranks the
questions and decides (``Policy.decide``). M_p and M_u
come from the first of the T samples when they settle the pick, act-or-ask and the question
(``fast.early_stop``; ``fast=False``: always all T). Lines are read (at most
``MAX_LINE_BYTES`` each) in micro-batches of ``BATCH_LINES`` and written in order; lines of
the same image share its decode and F_T's bottom-up pass, and memory stays flat on any
file size. The lines go to ``OUT.partial`` beside OUT, renamed over OUT when every line is
done: a run stopped by a bad line, Ctrl-C or SIGTERM leaves OUT as it was, and the lines before
in ``OUT.partial`` (its error line says so). OUT is never the cases file itself.
"""
from __future__ import annotations

import errno
import json
import os
import re
import stat

import numpy as np
import torch

from .. import data as D
from .. import heatmaps
from ..infra.files import NotAFileError, open_locked, open_regular
from ..infra.printable import printable
from ..reading import read_command
from ..settings import torch_threads
from ..interaction.exclusion import hear
from ..interaction.grounded import rows_read
from ..interaction.policy import POLICY_NAMES, Policy, named_policy, pick_text, shipped_policy
from ..fast.folded import folded_decoder
from ..fast.early_stop import EarlyStop
from ..fast.robot import FastRobot
from ..uncertainty import MAX_SAMPLES, T_SAMPLES
from ..vocabulary import PAPER, Vocabulary
from ..weights import load_t2p
from .arguments import add_threads, command_threads


MAX_LINE_BYTES = 1 << 20  #: 1 MiB: a longer line is refused (a case is a path and a command)
BATCH_LINES = 32  #: lines read before they are predicted (then written, in order)
MAX_ASKED = 16  #: questions a line's "asked" may list (a policy asks at most 4)


class CasesError(ValueError):
    """A line of a cases file that cannot be predicted; the message names the line."""


class Predictor:
    """The robot on single images: ``Predictor().predict(image, command)``; ``policy``
    ranks the questions (default: the shipped policy; None: no questions). ``fast``: stop
    MC sampling early when the policy's decisions are settled (``fast.early_stop``), and
    run the top-down rows folded (``fast.folded``; ``precision``: ``"float32"``, the
    same maps, or ``"bfloat16"``, faster where the CPU has it, ``bench --agreement`` says
    how close)."""

    def __init__(self, model=None, samples: int = T_SAMPLES, seed: int = 0,
                 policy: Policy | None | str = "shipped", vocabulary: Vocabulary = PAPER,
                 fast: bool = True, precision: str = "float32"):
        if not isinstance(samples, int) or isinstance(samples, bool) or samples < 1:
            raise ValueError(f"samples must be a positive integer, got {samples!r}")
        if samples > MAX_SAMPLES:
            raise ValueError(f"samples must be at most {MAX_SAMPLES}, got {samples}")
        self.policy = shipped_policy() if policy == "shipped" else policy
        early = EarlyStop(self.policy) if fast and self.policy is not None else None
        model = model if model is not None else load_t2p()
        self.robot = FastRobot(model, samples=samples, seed=seed, vocabulary=vocabulary,
                               maps_kept=BATCH_LINES, early_stop=early,
                               decoder=folded_decoder(model, precision) if fast and precision else None,
                               augmented_rows=rows_read if fast else None)
        self.model = self.robot.t2p
        self.samples, self.seed = samples, seed
        self._last = None  # the command of the last ``heatmaps`` call
        self._decoded = None  # (path, size, mtime) and the image last read from it

    def heatmaps(self, image, command: str):
        """(M_p, M_u) as (64, 64) float32 arrays, and the image's (width, height).

        ``image`` is a path or an array (gray, RGB or RGBA; uint8, uint16 or float)."""
        im = self._read(image) if isinstance(image, (str, os.PathLike)) else D.to_rgb_uint8(image)
        self._last = None
        self.robot.look(im)
        m_p, m_u = self.robot.heatmaps(command)
        self._last = command
        arrays = (m_p.numpy(), m_u.numpy())
        self._maps = (*arrays, m_p, m_u)
        return *arrays, (im.shape[1], im.shape[0])

    def _tensors(self, m_p, m_u):
        """The robot's own tensors when given the arrays ``heatmaps`` returned (the
        choosers keep their scores of those), else new ones."""
        kept = getattr(self, "_maps", None)
        if kept is not None and m_p is kept[0] and m_u is kept[1]:
            return kept[2], kept[3]
        return torch.as_tensor(m_p), torch.as_tensor(m_u)

    @torch.no_grad()
    def acts(self, m_p, m_u) -> bool:
        """Would the policy act now (True) or ask, on the maps of the last ``heatmaps`` call?"""
        if self.policy is None:
            return True
        if self._last is None:
            raise ValueError("acts reads the maps of the last heatmaps() call: call it first")
        return self.policy.wants_to_stop(self.robot, self._last, *self._tensors(m_p, m_u))

    def prepare(self, image, commands: list[str]) -> None:
        """Compute the maps of several commands on one image in one batched pass, for the
        ``predict`` calls that follow (``FastRobot.prepare``); errors are left to those calls."""
        try:
            im = self._read(image) if isinstance(image, (str, os.PathLike)) else D.to_rgb_uint8(image)
        except (D.DataError, TypeError, ValueError):
            return
        read = []
        for c in commands:
            try:
                read.append(read_command(c).text)
            except (TypeError, ValueError):
                pass  # its own predict call says what is wrong with it
        self.robot.look(im)
        self.robot.prepare(read)

    def _read(self, path) -> np.ndarray:
        """The image file decoded, the last one kept (keyed by its path, size and time)."""
        try:
            st = os.stat(path)
            key = (os.fspath(path), st.st_size, st.st_mtime_ns)
        except OSError:
            key = None  # read_image names the file in its error
        if key is None or self._decoded is None or self._decoded[0] != key:
            self._decoded = None
            im = D.read_image(path)
            if key is None:
                return im
            self._decoded = (key, im)
        return self._decoded[1]

    @torch.no_grad()
    def rank_questions(self, m_p, m_u) -> list[str]:
        """The question labels ranked by the policy for the last ``heatmaps`` call."""
        if self.policy is None:
            return []
        if self._last is None:
            raise ValueError("rank_questions ranks the maps of the last heatmaps() call: call it first")
        return self.policy.ranking(self.robot, self._last, *self._tensors(m_p, m_u))

    @torch.no_grad()
    def predict(self, image, command: str, asked=(), answers=None) -> dict:
        """What the robot does on one image and command (``reading.read_command`` reads it
        first), after the questions ``asked`` in this dialogue and the person's ``answers``
        (one a question; None: appended to the command, ``exclusion.hear``): ``{"x", "y",
        "questions", "action", "question", "say", "read"}`` — its best guess (x, y in the
        image's own pixels), the questions ranked, ``"pick"``, ``"ask"`` or ``"refuse"``
        (``Policy.respond``), the label asked (else None), its sentence, the command as read."""
        asked = _check_asked(asked, self.robot.vocabulary)
        answers = _check_answers(answers, asked)
        heard = hear(command, asked, answers, self.robot.vocabulary)
        m_p, m_u, size = self.heatmaps(image, heard.command)
        maps = self._tensors(m_p, m_u)
        d = None
        if self.policy is not None:
            d, ruled_p, ruled_u = self.policy.respond(self.robot, heard, asked=asked)
            if heard.excluded or heard.alternatives or heard.denied or d.point is not None:
                maps = (ruled_p, ruled_u)  # what was ruled out, or the block it picks
        x, y = (round(float(v), 2) for v in heatmaps.heatmap_argmax(maps[0].numpy(), size))
        pick = {"action": "pick", "question": None, "say": pick_text(x, y)}
        if d is not None and d.action != "pick":
            pick = {"action": d.action, "question": d.question, "say": d.say}
        questions = self.policy.ranking(self.robot, heard.command, *maps) if self.policy else []
        return {"x": x, "y": y, "questions": questions, **pick,
                "say": " ".join([*heard.notes, pick["say"]]), "read": heard.command}


def _check_answers(answers, asked) -> list[str] | None:
    """The person's answers, one a question ``asked`` (None: none given apart)."""
    if answers is None:
        return None
    if isinstance(answers, str) or not isinstance(answers, (list, tuple)):
        raise ValueError(f"'answers' must be a list of the person's answers, got "
                         f"{type(answers).__name__}")
    if len(answers) != len(asked):
        raise ValueError(f"'answers' must hold one answer a question in 'asked' ({len(asked)}), "
                         f"got {len(answers)}")
    for a in answers:
        if not isinstance(a, str) or not a.strip() or len(a) > 1000:
            raise ValueError(f"'answers' holds {printable(repr(a))[:60]}, not an answer (a "
                             "non-empty string of at most 1,000 characters)")
    return list(answers)


def _check_asked(asked, vocabulary: Vocabulary) -> tuple[str, ...]:
    """The question labels asked so far in a dialogue, checked."""
    if isinstance(asked, str) or not isinstance(asked, (list, tuple)):
        raise ValueError(f"'asked' must be a list of question labels, got {type(asked).__name__}")
    if len(asked) > MAX_ASKED:
        raise ValueError(f"'asked' holds {len(asked)} questions; a dialogue asks at most {MAX_ASKED}")
    for q in asked:
        if not isinstance(q, str) or q not in vocabulary:
            raise ValueError(f"'asked' holds {printable(repr(q))}, not a question label (one of "
                             f"{', '.join(q.label for q in vocabulary)})")
    return tuple(asked)


def _parse_case(line: str, where: str, base: str) -> tuple[str, str, list]:
    try:
        case = json.loads(line)
    except json.JSONDecodeError as e:
        raise CasesError(f"{where}: not valid JSON ({e.msg} at column {e.colno})") from None
    except RecursionError:
        raise CasesError(f"{where}: not valid JSON (nested too deeply)") from None
    except ValueError as e:  # a number of more digits than Python converts
        raise CasesError(f"{where}: not valid JSON ({str(e).split(';')[0]})") from None
    if not isinstance(case, dict):
        raise CasesError(f"{where}: expected an object with 'image' and 'command'")
    for key in ("image", "command"):
        if key not in case:
            raise CasesError(f"{where}: missing '{key}' (each line is an object with 'image' "
                             "and 'command')")
        if not isinstance(case[key], str):
            raise CasesError(f"{where}: '{key}' must be a string, got "
                             f"{type(case[key]).__name__}")
    # os.path, not pathlib: pathlib interns every part of every path it parses
    for key in ("asked", "answers"):  # present, they are checked whatever they hold
        if key in case and not isinstance(case[key], list):
            raise CasesError(f"{where}: '{key}' must be a list, got {type(case[key]).__name__}")
    return os.path.join(base, case["image"]), case["command"], case.get("asked", []), \
        case.get("answers")


def _lines(fin, name: str):
    """(line number, bytes) of each line of the open cases file, at most MAX_LINE_BYTES
    each (a longer one, a file with no newline say, is refused after reading that much)."""
    lineno = 0
    while True:
        raw = fin.readline(MAX_LINE_BYTES + 1)
        if not raw:
            return
        lineno += 1
        if len(raw) > MAX_LINE_BYTES and not raw.endswith(b"\n"):
            raise CasesError(f"{name}:{lineno}: the line is longer than {MAX_LINE_BYTES} bytes "
                             "(each line is one JSON case)")
        yield lineno, raw


def _open_file_named(path) -> int | None:
    """N when ``path`` names this process's open file N (``/dev/stdout``, ``/dev/fd/N``,
    ``/proc/self/fd/N``, or a link to one), else None."""
    own = re.compile(rf"/(?:dev/fd|proc/(?:self|{os.getpid()})/fd)/(\d+)")
    p = os.path.abspath(path)
    for _ in range(40):  # as many links as the kernel follows
        m = own.fullmatch(p)
        if m:
            return int(m.group(1))
        if not os.path.islink(p):
            return None
        p = os.path.normpath(os.path.join(os.path.dirname(p), os.readlink(p)))
    return None


PARTIAL_SUFFIX = ".partial"  #: the lines of a run that stopped early: OUT.jsonl.partial


def _partial_of(out) -> str:
    """``OUT.partial``: beside OUT as the user named it, or beside the file OUT links to."""
    return (os.path.realpath(out) if os.path.islink(out) else os.fspath(out)) + PARTIAL_SUFFIX


class _Output:
    """The predictions file. Lines are written to ``OUT.partial`` beside OUT (beside the file a
    link points to), locked against a second run into the same OUT; ``close(complete=True)``
    renames it over OUT. A run that stops early (an error, Ctrl-C, SIGTERM) leaves OUT as it
    was and its whole lines in ``OUT.partial`` (none written: no partial file); one killed
    outright leaves ``OUT.partial``, which the next run into OUT replaces. A special file (a
    pipe, a device) and ``/dev/stdout`` are written as they are."""

    def __init__(self, path: str | os.PathLike):
        self.path, self.written, self.lines, self.partial = path, 0, 0, None
        try:
            inherited = _open_file_named(path)
            if inherited is not None:  # /dev/stdout: where the shell points it, at its offset
                self.fd = os.dup(inherited)
                return
            try:
                st = os.stat(path)
            except FileNotFoundError:
                st = None
            if st is not None and not stat.S_ISREG(st.st_mode):
                try:  # opened without waiting for a reader, then written
                    self.fd = os.open(path, os.O_WRONLY | os.O_NONBLOCK)
                except OSError as e:
                    if e.errno != errno.ENXIO:
                        raise
                    raise CasesError(f"{printable(path)}: cannot write the predictions (a pipe "
                                     "that no process reads)") from None
                os.set_blocking(self.fd, True)
                return
            self.target, self.partial = os.path.realpath(path), _partial_of(path)
            self.fd = self._open_locked(path)
        except OSError as e:
            if self.partial is not None and e.errno in (errno.ELOOP, errno.ENXIO):  # a link, a pipe
                raise CasesError(f"{printable(self.partial)}: is not a regular file; remove it "
                                 "(predict writes its lines there before they become OUT)") from None
            raise CasesError(f"{printable(path)}: cannot write the predictions ({e.strerror})") from None
        try:
            os.set_blocking(self.fd, True)
            os.ftruncate(self.fd, 0)  # what a killed run left
            if st is not None:
                os.fchmod(self.fd, stat.S_IMODE(st.st_mode))
        except OSError as e:
            os.close(self.fd)
            raise CasesError(f"{printable(self.partial)}: cannot write the predictions "
                             f"({e.strerror})") from None
        except BaseException:
            os.close(self.fd)
            raise

    def _open_locked(self, path) -> int:
        """``OUT.partial`` opened (never through a link, never waiting on a pipe) and locked
        (``files.open_locked``): a second run into the same OUT is refused."""
        flags = os.O_WRONLY | os.O_CREAT | os.O_NOFOLLOW | os.O_NONBLOCK
        try:
            fd = open_locked(self.partial, flags, wait=False)
        except BlockingIOError:
            raise CasesError(f"{printable(path)}: another predict is writing it (its lines are "
                             f"in {printable(self.partial)}); wait for it or choose another "
                             "OUT") from None
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            os.close(fd)
            raise CasesError(f"{printable(self.partial)}: is not a regular file; remove it "
                             "(predict writes its lines there before they become OUT)")
        return fd

    def write_line(self, text: str, where: str) -> None:
        """Write one line (unbuffered); on a write error (disk full) raise :class:`CasesError`."""
        line = text.encode("utf-8") + b"\n"
        data = memoryview(line)
        try:
            while data:
                data = data[os.write(self.fd, data):]
        except OSError as e:
            raise CasesError(f"{printable(self.path)}: cannot write the prediction of {where} "
                             f"({e.strerror})") from None
        self.written += len(line)
        self.lines += 1

    def close(self, complete: bool) -> str:
        """Keep the whole lines written (drop a half one); a complete run puts them under OUT's
        name. Returns what became of them, for the error line of a run that stopped early."""
        if self.partial is None:
            os.close(self.fd)
            return ""
        try:
            try:
                os.ftruncate(self.fd, self.written)
                if complete:
                    os.replace(self.partial, self.target)
                elif not self.lines:
                    os.unlink(self.partial)
            finally:
                os.close(self.fd)  # the lock goes with it, after the rename
        except OSError as e:
            if complete:
                raise CasesError(f"{printable(self.path)}: cannot write the predictions "
                                 f"({e.strerror}); they are in {printable(self.partial)}") from None
        if complete:
            return ""
        if not self.lines:
            return f"{printable(self.path)} is unchanged"
        return (f"{printable(self.path)} is unchanged; the {self.lines} "
                f"prediction{'s' if self.lines != 1 else ''} before it "
                f"{'are' if self.lines != 1 else 'is'} in {printable(self.partial)}")


def _opened(path, mode: str, what: str):
    """``open(path, mode)``, or a :class:`CasesError` saying it cannot ``what``."""
    try:
        return open(path, mode, encoding=None if "b" in mode else "utf-8")
    except OSError as e:
        raise CasesError(f"{printable(path)}: cannot {what} ({e.strerror})") from None


def _open_cases(cases):
    """The cases file, open: a regular file, or a pipe the shell hands over (``/dev/stdin``,
    ``<(...)``); a named pipe, a device or a folder is refused, without waiting on it."""
    if _open_file_named(cases) is not None:
        return _opened(cases, "rb", "read the cases file")
    try:
        return open_regular(cases)
    except NotAFileError as e:
        hint = " (to read a pipe, give it as --cases /dev/stdin)" if "pipe" in e.strerror else ""
        raise CasesError(f"{printable(cases)}: cannot read the cases file: it "
                         f"{e.strerror}{hint}") from None
    except OSError as e:
        raise CasesError(f"{printable(cases)}: cannot read the cases file ({e.strerror})") from None


def _refuse_same_file(fin, cases, out) -> None:
    """A :class:`CasesError` if OUT is the (regular) cases file itself, by any name."""
    try:
        st_out = os.stat(out)
    except OSError:
        return
    st_in = os.fstat(fin.fileno())
    if stat.S_ISREG(st_in.st_mode) and (st_in.st_dev, st_in.st_ino) == (st_out.st_dev, st_out.st_ino):
        raise CasesError(f"{printable(out)}: is the cases file {printable(cases)} itself; write "
                         "the predictions to another file")


def predict_cases(cases: str | os.PathLike, out: str | os.PathLike, samples: int = T_SAMPLES,
                  predictor: Predictor | None = None) -> int:
    """Predict every line of ``cases`` into ``out`` (streamed); returns the number written.

    Relative image paths are taken from the working directory. A bad line raises
    :class:`CasesError` naming it; OUT is then as it was, and the lines before the bad one are
    in ``OUT.partial`` (the error says so; also on Ctrl-C and SIGTERM, in a note)."""
    predictor = predictor or Predictor(samples=samples)
    n, base, name = 0, os.getcwd(), printable(cases)
    with _open_cases(cases) as fin:
        _refuse_same_file(fin, cases, out)
        _refuse_same_file(fin, cases, _partial_of(out))  # the lines of a run cut short, as cases
        fout = _Output(out)
        complete = False
        try:
            try:
                n = _predict_lines(fin, name, base, predictor, fout)
                complete = True
            finally:
                kept = fout.close(complete)
        except CasesError as e:
            raise CasesError(f"{e}; {kept}" if kept else str(e)) from None
        except BaseException as e:  # Ctrl-C, SIGTERM, a bug: the note says where the lines are
            if kept:
                e.add_note(kept)
            raise
    return n


def _predict_lines(fin, name: str, base: str, predictor, fout: _Output) -> int:
    """Read, predict and write the lines in micro-batches; the number written."""
    batch, prepare = [], getattr(predictor, "prepare", None)

    def flush():
        start = 0
        while start < len(batch):  # the lines of one image: one batched pass first
            stop = start + 1
            while stop < len(batch) and batch[stop][1] == batch[start][1]:
                stop += 1
            if prepare is not None:  # a predictor of one line at a time has none
                try:
                    prepare(batch[start][1], [c for _, _, c, _, _ in batch[start:stop]])
                except (D.DataError, TypeError, ValueError):
                    pass  # only a speed-up: each line's own call says what is wrong with it
            for where, image, command, asked, answers in batch[start:stop]:
                try:
                    result = (predictor.predict(image, command, asked, answers)
                              if asked or answers is not None
                              else predictor.predict(image, command))  # a plain predictor too
                except (D.DataError, ValueError) as e:
                    raise CasesError(f"{where}: {printable(e)}") from None
                except Exception as e:  # a bug: its traceback, and the line it met it on
                    e.add_note(f"while predicting {where}")
                    raise
                fout.write_line(json.dumps(result), where)
            start = stop
        batch.clear()

    try:
        for lineno, raw in _lines(fin, name):
            where = f"{name}:{lineno}"
            try:
                line = raw.decode("utf-8")
            except UnicodeDecodeError as e:
                raise CasesError(f"{where}: not UTF-8 text (byte {e.start})") from None
            if not line.strip():
                continue
            batch.append((where, *_parse_case(line, where, base)))
            if len(batch) >= BATCH_LINES:
                flush()
    except CasesError:
        flush()  # the lines before the bad one are predicted and written first
        raise
    flush()
    return fout.lines


def add_arguments(p) -> None:
    p.add_argument("--cases", required=True)
    p.add_argument("--out", required=True)
    p.add_argument("--samples", type=int, default=T_SAMPLES)
    add_threads(p)
    p.add_argument("--policy", choices=POLICY_NAMES, default="shipped",
                   help="the robot's policy (default: shipped, calibrated ask-or-act that "
                        "refuses impossible commands; see README)")


def main(args) -> int:
    with torch_threads(command_threads(args)):
        n = predict_cases(args.cases, args.out,
                          predictor=Predictor(samples=args.samples, policy=named_policy(args.policy)))
    print(f"wrote {n} predictions to {printable(args.out)}")
    return 0
