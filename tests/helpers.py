"""Helpers shared by several test files (imported as ``from helpers import ...``)."""
import os
import subprocess
import sys

import numpy as np


def run_cli(*args, timeout=None, **kw):
    """``python -m it2p_lite ARGS`` in a subprocess, its output captured as text."""
    return subprocess.run([sys.executable, "-m", "it2p_lite", *args], capture_output=True,
                          text=True, timeout=timeout, **kw)


def assert_one_line_error(message: str, *must_contain: str):
    """``message`` is one line, holds no traceback, and names each of ``must_contain``."""
    text = message.strip()
    assert text and "\n" not in text, f"not one line: {message!r}"
    assert "Traceback" not in text
    for part in must_contain:
        assert part in text, f"{part!r} not in {text!r}"


def assert_cli_error(err: str, *must_contain: str):
    """``err``, a command's whole stderr, is the one line "error: ...\\n", holds no
    traceback, and names each of ``must_contain``."""
    assert err.startswith("error: ") and err.count("\n") == 1, err
    assert_one_line_error(err, *must_contain)


class RunsCommand:
    """Unpickling this runs ``touch MARKER``: the payload a safe loader must refuse."""

    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


def brute_force_threshold(scores, wrong, level):
    """Reference: try every candidate tau, keep the largest whose corrected risk fits."""
    scores, wrong = np.asarray(scores, float), np.asarray(wrong, bool)
    n, best = len(scores), -np.inf
    for tau in np.unique(scores):
        risk = np.mean((scores <= tau) & wrong)
        if (n * risk + 1) / (n + 1) > 1 - level + 1e-12:
            break  # the risk only grows with tau
        best = float(tau)
    return best
