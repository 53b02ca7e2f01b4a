"""What every program's command line shares: argparse types (whole numbers, MC-dropout
samples, levels, shares, writable folders), the one-line ``Parser`` and ``--threads``.
Torch-free, as ``cli`` is: a program's arguments are read before torch loads."""
from __future__ import annotations

import argparse
import math
import os
from pathlib import Path

from ..infra.printable import printable
from ..settings import lesson_threads

MAX_SAMPLES = 1000  #: uncertainty.MAX_SAMPLES (not imported here: parsing loads no torch)
THREADS_HELP = "torch threads (default: IT2P_THREADS, else 2)"
DATA_HELP = "dataset folder (default: IT2P_DATA, data/, ../shared)"


class Parser(argparse.ArgumentParser):
    """argparse, with its errors as the one line "error: ..." (exit 2) of every command."""

    def error(self, message):
        self.exit(2, f"error: {printable(message)} (see {self.prog} --help)\n")


def whole_number(text: str, low: int = 1, high: int | None = None) -> int:
    """argparse type: a whole number in [low, high]."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if value < low:
        raise argparse.ArgumentTypeError(f"expected at least {low}, got {value}")
    if high is not None and value > high:
        raise argparse.ArgumentTypeError(f"expected at most {high}, got {value}")
    return value


def positive_int(text: str) -> int:
    """argparse type: a whole number of at least 1."""
    return whole_number(text)


def whole_number_or_zero(text: str) -> int:
    """argparse type: a whole number of at least 0."""
    return whole_number(text, 0)


def mc_samples(text: str) -> int:
    """argparse type: a number of MC-dropout samples T, 1 to MAX_SAMPLES."""
    return whole_number(text, 1, MAX_SAMPLES)


def mc_samples_or_zero(text: str) -> int:
    """argparse type: MC-dropout samples T, 0 (one pass, dropout off) to MAX_SAMPLES."""
    return whole_number(text, 0, MAX_SAMPLES)


def _number(text: str) -> float:
    """A command-line number, or argparse's one-line error."""
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None


def level(text: str) -> float:
    """argparse type: a success level strictly between 0 and 1."""
    value = _number(text)
    if not (math.isfinite(value) and 0 < value < 1):
        raise argparse.ArgumentTypeError(f"expected a level strictly between 0 and 1 "
                                         f"(0.98: 98%), got {text}")
    return value


def share(text: str) -> float:
    """argparse type: a share from 0 to 1."""
    value = _number(text)
    if not (math.isfinite(value) and 0 <= value <= 1):
        raise argparse.ArgumentTypeError(f"expected a share from 0 to 1 (0.3: 30%), got {text}")
    return value


def writable_folder(text: str) -> str:
    """argparse type: a folder that is or can be made and written (checked, not made)."""
    path = Path(text)
    probe = path
    while not probe.exists() and probe != probe.parent:
        probe = probe.parent
    if not probe.is_dir():
        raise argparse.ArgumentTypeError(f"cannot write in {text!r}: {str(probe)!r} is not a folder")
    if not os.access(probe, os.W_OK | os.X_OK):
        raise argparse.ArgumentTypeError(f"cannot write in {text!r}: {str(probe)!r} is not writable")
    return text


def add_threads(p: argparse.ArgumentParser) -> None:
    """``--threads N``: the program's torch threads (``command_threads``)."""
    p.add_argument("--threads", type=positive_int, default=None, help=THREADS_HELP)


def command_threads(args) -> int:
    """The torch threads of a command: ``--threads`` as given, else ``IT2P_THREADS`` (the
    lessons' and the test suite's setting), else 2; kept in ``args.threads``. A command sets
    them (torch's threads are the process's); ``cli.main`` gives the caller's back."""
    if args.threads is None:
        args.threads = lesson_threads()
    return args.threads
