"""Batch prediction, the stable interface other tools call:
``python -m it2p_lite predict --cases IN.jsonl --out OUT.jsonl [--samples T]``.

Each input line ``{"image": PATH, "command": TEXT}`` gives one output line, in order,
``{"x": column, "y": row, "questions": [labels, best first]}`` in the input image's own
pixels (argmax of M_p mapped back); the questions are ranked by the robot's policy
(``interaction.policy.shipped_policy``), so the first is the one the demo asks. Lines are read and written one at a time, so memory
stays flat on any file size, and the lines before a bad one are kept.
"""
from __future__ import annotations

import json
import os

import torch

from .. import data as D
from ..interaction.policy import Policy, shipped_policy
from ..interaction.robot import Robot
from ..uncertainty import T_SAMPLES
from ..vocabulary import PAPER, Vocabulary


class CasesError(ValueError):
    """A line of a cases file that cannot be predicted; the message names the line."""


class Predictor:
    """The robot on single images: ``Predictor().predict(image, command)``; ``policy``
    ranks the questions (default: the shipped policy; None: no questions)."""

    def __init__(self, model=None, samples: int = T_SAMPLES, seed: int = 0,
                 policy: Policy | None | str = "shipped", vocabulary: Vocabulary = PAPER):
        if not isinstance(samples, int) or isinstance(samples, bool) or samples < 1:
            raise ValueError(f"samples must be a positive integer, got {samples!r}")
        self.robot = Robot(model, samples=samples, seed=seed, vocabulary=vocabulary, maps_kept=8)
        self.model = self.robot.t2p
        self.policy = shipped_policy() if policy == "shipped" else policy
        self.samples, self.seed = samples, seed
        self._last = None  # the command of the last ``heatmaps`` call

    def heatmaps(self, image, command: str):
        """(M_p, M_u) as (64, 64) float32 arrays, and the image's (width, height).

        ``image`` is a path or an array (gray, RGB or RGBA; uint8, uint16 or float)."""
        im = D.read_image(image) if isinstance(image, (str, os.PathLike)) else D.to_rgb_uint8(image)
        self._last = None
        self.robot.look(im)
        m_p, m_u = self.robot.heatmaps(command)
        self._last = command
        return m_p.numpy(), m_u.numpy(), (im.shape[1], im.shape[0])

    @torch.no_grad()
    def rank_questions(self, m_p, m_u) -> list[str]:
        """The question labels ranked by the policy for the last ``heatmaps`` call."""
        if self.policy is None:
            return []
        if self._last is None:
            raise ValueError("rank_questions ranks the maps of the last heatmaps() call: call it first")
        return self.policy.ranking(self.robot, self._last, torch.as_tensor(m_p), torch.as_tensor(m_u))

    def predict(self, image, command: str) -> dict:
        """``{"x", "y", "questions"}`` for one image and command (x, y in its own pixels)."""
        m_p, m_u, size = self.heatmaps(image, command)
        x, y = D.heatmap_argmax(m_p, size)
        return {"x": round(float(x), 2), "y": round(float(y), 2),
                "questions": self.rank_questions(m_p, m_u)}


def _parse_case(line: str, where: str, base: str) -> tuple[str, str]:
    try:
        case = json.loads(line)
    except json.JSONDecodeError as e:
        raise CasesError(f"{where}: not valid JSON ({e.msg} at column {e.colno})") from None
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
    return os.path.join(base, case["image"]), case["command"]


def _opened(path, mode: str, what: str):
    """``open(path, mode)``, or a :class:`CasesError` saying it cannot ``what``."""
    try:
        return open(path, mode, encoding=None if "b" in mode else "utf-8")
    except OSError as e:
        raise CasesError(f"{path}: cannot {what} ({e.strerror})") from None


def predict_cases(cases: str | os.PathLike, out: str | os.PathLike, samples: int = T_SAMPLES,
                  predictor: Predictor | None = None) -> int:
    """Predict every line of ``cases`` into ``out`` (streamed); returns the number written.

    Relative image paths are taken from the working directory. A bad line raises
    :class:`CasesError` naming it; the lines before it are already written."""
    predictor = predictor or Predictor(samples=samples)
    n, base = 0, os.getcwd()
    with _opened(cases, "rb", "read the cases file") as fin, \
            _opened(out, "w", "write the predictions") as fout:
        for lineno, raw in enumerate(fin, 1):
            where = f"{cases}:{lineno}"
            try:
                line = raw.decode("utf-8")
            except UnicodeDecodeError as e:
                raise CasesError(f"{where}: not UTF-8 text (byte {e.start})") from None
            if not line.strip():
                continue
            image, command = _parse_case(line, where, base)
            try:
                result = predictor.predict(image, command)
            except (D.DataError, ValueError) as e:
                raise CasesError(f"{where}: {e}") from None
            fout.write(json.dumps(result) + "\n")
            fout.flush()
            n += 1
    return n
