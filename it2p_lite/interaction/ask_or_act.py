"""Calibrated ask-or-act (past the paper; after KnowNo, Ren et al. 2023): on every command,
ambiguous or not, the robot either picks at once or asks one question first.

It acts when its score ``act_score`` is at most a threshold tau. The score is one minus
the probability that the grounded chooser (``grounded``) gives "This one?": the chooser
was trained to put it first exactly when the command already names one block. tau comes
from split conformal risk control (Angelopoulos et al., 2022): the loss of a calibration
command is 1 when the robot would act on it and be wrong. That loss can only grow with
tau, so the largest tau with (n * risk(tau) + 1) / (n + 1) <= 1 - level keeps the expected
rate of wrong picks made without asking at most 1 - level, on new commands drawn like the
calibration ones. Calibration commands come from training images only, those the chooser
was not fitted on (``training.calibration.split_train_images``): all their ambiguous
commands (``script_ambiguous``), which count as wrong whenever the robot acts (it cannot
know which of the fitting blocks was meant), and unambiguous ones (``train_script``; wrong =
M_p's argmax misses the target) drawn to the test set's proportion (994 : 265).

Introduced in lesson 07 (``notebooks/07_beyond_the_paper.ipynb``).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from ..vocabulary import PAPER, Vocabulary
from .grounded import allowed

#: Default success level of the acts taken without a question. Read on training images only:
#: the 91 calibration images' 3,835 unambiguous commands and 696 ambiguous cases with a known
#: target, played with the truthful person, the robot asking again after each answer
#: (success weighted to the test mixture), with the chooser fitted also on the clear
#: commands (``train chooser --clear-every 1``): 0.98 (tau 0.51) 99.14% with 0.8% needless
#: questions; 0.985 (tau 0.31) 99.31% with 1.25%; 0.99 (tau 0.08) 99.43% with 3.1%.
LEVEL = 0.985
#: The test set's mixture: 265 ambiguous simulator cases per 994 unambiguous commands.
AMBIGUOUS_SHARE = 265 / (265 + 994)


def act_score(grounded_logits: torch.Tensor, command: str, vocabulary: Vocabulary = PAPER) -> float:
    """1 - P("This one?") under the grounded chooser's softmax over the questions that do
    not repeat ``command``: near 0 when the command names one block, near 1 when not."""
    logits = torch.as_tensor(grounded_logits).float()
    logits = logits.masked_fill(~allowed(command, vocabulary), float("-inf"))
    return float(1 - torch.softmax(logits, -1)[0])


def conformal_threshold(scores, wrong, level: float = LEVEL) -> float:
    """The largest tau with (n * risk(tau) + 1) / (n + 1) <= 1 - level, where risk(tau) is
    the share of calibration commands with score <= tau (acted on) that are ``wrong``;
    -inf (always ask) when even the most confident one cannot be trusted."""
    scores, wrong = np.asarray(scores, float), np.asarray(wrong, bool)
    if scores.shape != wrong.shape or scores.ndim != 1 or not len(scores):
        raise ValueError("scores and wrong must be 1-d arrays of the same, non-zero length")
    if not 0 < level < 1:
        raise ValueError(f"level must lie strictly between 0 and 1, got {level}")
    n, alpha = len(scores), 1 - level
    order = np.argsort(scores, kind="stable")
    s, risk = scores[order], np.cumsum(wrong[order]) / n  # risk when acting on the k+1 lowest
    ok = (n * risk + 1) / (n + 1) <= alpha + 1e-12
    last = np.flatnonzero(~np.concatenate([ok, [False]]))[0]  # risk grows: keep the prefix
    if last == 0:
        return -np.inf
    tau = s[last - 1]
    # ties: acting on a score acts on every equal one, so stay below a tie that breaks it
    if last < n and s[last] == tau:
        below = s[s < tau]
        return below[-1] if len(below) else -np.inf
    return float(tau)


class CalibratedStop:
    """The stopping rule of ask-or-act: act (stop asking) once ``act_score`` of the grounded
    chooser (``choosers.GroundedChooser``) on the current command is at most ``tau``."""

    def __init__(self, grounded, tau: float):
        self.grounded, self.tau = grounded, float(tau)

    def __call__(self, robot, command, m_p, m_u) -> bool:
        return act_score(self.grounded.scores(robot, command, m_p, m_u), command,
                         robot.vocabulary) <= self.tau

    def __repr__(self) -> str:
        return f"CalibratedStop(tau={self.tau:.3f})"


@dataclass
class Calibration:
    """Calibration commands from training images: score, wrong-if-acted, ambiguous."""
    scores: np.ndarray
    wrong: np.ndarray
    ambiguous: np.ndarray

    def threshold(self, level: float = LEVEL) -> float:
        return conformal_threshold(self.scores, self.wrong, level)
