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


def notebook_answer(lesson: str, name: str):
    """The reference answer ``name`` as the lesson's notebook defines it (its solution cell,
    run on its own with the modules the lessons import): what a student would write."""
    import json
    import math
    import re
    from pathlib import Path

    import numpy as np
    import torch
    import torch.nn.functional as F
    from torch import nn

    from it2p_lite import data as D
    from it2p_lite import heatmaps
    from it2p_lite import language as L
    from it2p_lite.interaction import maps, simulator
    from it2p_lite.pick import kinematics as R
    nb = next(Path(__file__).resolve().parents[1].glob(f"notebooks/{lesson}_*.ipynb"))
    for cell in json.loads(nb.read_text())["cells"]:
        src = "".join(cell["source"])
        if cell["cell_type"] == "code" and f"def {name}(" in src and "### BEGIN SOLUTION" in src:
            space = {"np": np, "torch": torch, "F": F, "nn": nn, "D": D, "L": L, "R": R,
                     "heatmaps": heatmaps, "maps": maps, "simulator": simulator, "math": math, "re": re}
            exec(compile(src, f"{nb.name}:{name}", "exec"), space)  # noqa: S102 - our notebook
            return space[name]
    raise LookupError(f"no solution cell defines {name} in {nb.name}")


HUES = {"red": 0, "yellow": 27, "green": 65, "blue": 110, "purple": 140}  # OpenCV hue, 0-180


def colour_pixels(png):
    """How many pixels of each block colour, and dark (robot) pixels, a screenshot holds."""
    import cv2
    im = cv2.imread(str(png))
    hsv = cv2.cvtColor(im, cv2.COLOR_BGR2HSV).astype(int)
    counts = {}
    for name, h in HUES.items():
        d = np.minimum(abs(hsv[..., 0] - h), 180 - abs(hsv[..., 0] - h))
        counts[name] = int(((d < 8) & (hsv[..., 1] > 120) & (hsv[..., 2] > 60)).sum())
    counts["dark"] = int((im.max(axis=2) < 70).sum())
    return counts


def meshcat_servers():
    """(pid, parent pid it watches) of every it2p meshcat server process on this machine."""
    found = []
    for d in os.listdir("/proc"):
        if not d.isdigit():
            continue
        try:
            with open(f"/proc/{d}/cmdline", "rb") as f:
                argv = f.read().split(b"\0")
        except OSError:
            continue
        if b"it2p_lite.pick.server" in argv and b"--serve" in argv:
            found.append((int(d), int(argv[argv.index(b"--serve") + 3])))
    return found
