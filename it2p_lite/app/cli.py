"""``python -m it2p_lite COMMAND``: the dispatcher. Each program is a module of ``app``
that owns its arguments (``add_arguments(parser)``) and its run (``main(args)``); only the
command's own module is imported, so ``check-data``, ``fetch-data`` and ``bench --ik`` load
no torch. Here: bad input told in one line, Ctrl-C and SIGTERM (a program sets its torch
threads for its run only, through ``settings.torch_threads``). Paths default to the working
directory (``figures/``, ``runs/``, ``data/``, ``build/``), never to where the package is
installed."""
from __future__ import annotations

import errno
import importlib
import signal
import sys
import threading
import warnings

from ..infra.printable import printable
from .arguments import Parser

#: Every program: its command, its module in ``app`` and its one line in ``--help``.
PROGRAMS = {
    "demo": ("demo", "the whole loop on a test image: heatmaps, question, answer, new "
                     "heatmaps, Baxter's pick in Meshcat"),
    "reproduce": ("reproduce", "print the paper's table and write Fig. 7b"),
    "train": ("train", "train a network and ship its weights"),
    "calibrate": ("calibrate", "ask-or-act's threshold for the shipped chooser, written to "
                               "the weights' manifest"),
    "predict": ("predict", "predict a JSONL file of {image, command} cases"),
    "bench": ("bench", "time one interaction turn"),
    "phrasing": ("phrasing", "the robot on people's phrasing, one row a family of commands "
                             "and answers"),
    "release": ("release", "the student version of the lessons (nbgrader): solutions "
                           "replaced by stubs, graders locked, no outputs"),
    "grade": ("grade", "autograde a folder of submissions (nbgrader): points per student and "
                       "exercise in a CSV, feedback per student"),
    "time-lessons": ("lesson_times", "run every lesson as CI does and print how long each takes"),
    "site": ("site", "the course as a static website: the README and the lessons with their "
                     "committed outputs (Sphinx; nothing is run)"),
    "check-data": ("check_data", "validate a dataset folder"),
    "fetch-data": ("fetch", "download the dataset from the authors' repository"),
}


def program(command: str):
    """The module of ``command`` (a key of ``PROGRAMS``), imported."""
    return importlib.import_module(f".{PROGRAMS[command][0]}", __package__)


def parser(commands=None) -> Parser:
    """The command line: every command is listed, and the arguments of ``commands`` (a list
    of commands; default None, all of them, which imports every program) are added."""
    p = Parser(prog="python -m it2p_lite", description="The programs of it2p-lite (see README).")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for command, (_module, help_line) in PROGRAMS.items():
        sp = sub.add_parser(command, help=help_line, description=help_line)
        if commands is None or command in commands:
            module = program(command)
            module.add_arguments(sp)
            sp.set_defaults(fn=module.main)
    return p


def parse_args(argv=None):
    """``argv`` parsed with only its command's program imported."""
    argv = sys.argv[1:] if argv is None else list(argv)
    return parser([a for a in argv[:1] if a in PROGRAMS]).parse_args(argv)


#: The errors that mean bad input or a bad file, printed as one line: (module, class). They
#: are looked up in the modules already loaded, so a command that needs no torch loads none.
USER_ERRORS = (("data", "DataError"), ("app.assignments", "AssignmentError"), ("app.fetch", "FetchError"), ("app.predict", "CasesError"),
               ("pick.kinematics", "UnreachableError"), ("training.configs", "TrainingError"),
               ("weights", "WeightsError"))


#: What the machine refuses: a full disk or quota, a read-only or unwritable folder, a file
#: too large. Told in one line (the file and why), as bad input is.
MACHINE_ERRNOS = (errno.ENOSPC, errno.EDQUOT, errno.EROFS, errno.EACCES, errno.EPERM, errno.EFBIG)


def is_user_error(e: Exception) -> bool:
    if isinstance(e, (ValueError, FileNotFoundError)):
        return True
    if isinstance(e, OSError) and e.errno in MACHINE_ERRNOS:
        return True
    root = __package__.rsplit(".", 1)[0]
    loaded = (sys.modules.get(f"{root}.{module}") for module, _ in USER_ERRORS)
    return any(m is not None and isinstance(e, getattr(m, name))
               for m, (_, name) in zip(loaded, USER_ERRORS))


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised where the command is (as Ctrl-C is) so that its clean-up runs."""


def _terminated(signum, frame):
    signal.signal(signal.SIGTERM, signal.SIG_DFL)  # a second SIGTERM ends it at once
    raise Terminated()


def _one_line_warning(message, category, filename, lineno, file=None, line=None):
    print(f"warning: {printable(message)}", file=file or sys.stderr)


def main(argv=None) -> int:
    args = parse_args(argv)
    in_main_thread = threading.current_thread() is threading.main_thread()
    before = signal.signal(signal.SIGTERM, _terminated) if in_main_thread else None
    try:
        with warnings.catch_warnings():  # the package's warnings as one line each, as errors are
            warnings.showwarning = _one_line_warning
            return args.fn(args)
    except KeyboardInterrupt as e:
        terminated = isinstance(e, Terminated)
        notes = getattr(e, "__notes__", ())  # predict's: where the lines done are
        print("; ".join(["terminated" if terminated else "interrupted", *notes]), file=sys.stderr)
        return 128 + (signal.SIGTERM if terminated else signal.SIGINT)
    except Exception as e:  # noqa: BLE001 - re-raised unless it is bad input
        if not is_user_error(e):
            raise
        if isinstance(e, OSError) and e.filename is not None and e.strerror:
            what = f"{e.filename}: {e.strerror}"  # "[Errno 28] ..." said plainly
        else:
            what = str(e)
        print(f"error: {printable(what)}", file=sys.stderr)
        return 2
    finally:
        if in_main_thread:
            signal.signal(signal.SIGTERM, signal.SIG_DFL if before is None else before)
