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
was not fitted on (``grounded.split_train_images``): their unambiguous commands of
``question_certain`` (wrong = M_p's argmax misses the target) and ambiguous ones of
``question_ambiguous`` in the test set's proportion (265 : 994), which count as wrong
whenever the robot acts: it cannot know which of the fitting blocks was meant.

Introduced in lesson 06 (``notebooks/06_interactive.ipynb``).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from . import data as D

LEVEL = 0.98  #: default success level of the acts taken without a question
#: The test set's mixture: 265 ambiguous simulator cases per 994 unambiguous commands.
AMBIGUOUS_SHARE = 265 / (265 + 994)


def act_score(grounded_logits: torch.Tensor, command: str) -> float:
    """1 - P("This one?") under the grounded chooser's softmax over the questions that do
    not repeat ``command``: near 0 when the command names one block, near 1 when not."""
    from .grounded import allowed
    logits = torch.as_tensor(grounded_logits).float().masked_fill(~allowed(command), float("-inf"))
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


def calibrated_stop(tau: float):
    """A stopping rule for ``dialogue.play_dialogue``: stop asking once ``act_score`` of the
    current command is at most ``tau`` (the ask-or-act threshold)."""
    def stop(robot, command, m_p, m_u) -> bool:
        return act_score(robot.grounded_scores(command, m_p, m_u), command) <= tau
    return stop


@dataclass
class Calibration:
    """Calibration commands from training images: score, wrong-if-acted, ambiguous."""
    scores: np.ndarray
    wrong: np.ndarray
    ambiguous: np.ndarray

    def threshold(self, level: float = LEVEL) -> float:
        return conformal_threshold(self.scores, self.wrong, level)


@torch.no_grad()
def calibration_set(ds: D.Dataset, t2p=None, chooser=None, images=None, seed: int = 0,
                    progress: bool = True) -> Calibration:
    """Scores of the calibration images' ``question_certain`` commands and of ambiguous
    commands drawn in the test mixture's proportion (default images: the chooser's
    held-out training images), with M_p, M_u (T = 100) and the chooser's features from the
    caches F_Q's and the chooser's training fill (computed when missing)."""
    from .grounded import feature_cache, feature_cache_path, split_train_images
    from .questions import heatmap_cache, heatmap_cache_path
    from .weights import load_chooser, load_t2p
    ids = split_train_images(ds)[1] if images is None else list(images)
    if set(ids) & set(ds.test_ids):
        raise ValueError("calibration must use training images only")
    rng = np.random.default_rng(seed)
    certain = [(i, c) for i in ids for c in ds.questions("certain", i)]
    ambiguous = [(i, c) for i in ids for c in ds.questions("ambiguous", i)]
    n_amb = min(len(ambiguous), round(len(certain) * AMBIGUOUS_SHARE / (1 - AMBIGUOUS_SHARE)))
    ambiguous = [ambiguous[k] for k in sorted(rng.choice(len(ambiguous), n_amb, replace=False))]
    t2p = t2p or load_t2p()
    chooser = (chooser or load_chooser()).eval()
    keys = certain + ambiguous
    maps = heatmap_cache(t2p, ds, keys, path=heatmap_cache_path(), progress=progress)
    feats = feature_cache(t2p, ds, keys, maps, path=feature_cache_path(), progress=progress)
    targets = {(c.image, c.text): (c.x, c.y) for i in ids for c in ds.commands.get(i, [])}
    scores, wrong = [], []
    amb = np.r_[np.zeros(len(certain), bool), np.ones(len(ambiguous), bool)]
    for (i, c), is_amb in zip(keys, amb):
        f, g = feats[(i, c)]
        scores.append(act_score(chooser(f[None], g[None])[0], c))
        m_p = maps[(i, c)][0].float()
        hit = not is_amb and D.is_success(*D.heatmap_argmax(m_p.numpy()), *targets[(i, c)])
        wrong.append(not hit)
    return Calibration(np.array(scores), np.array(wrong), amb)


def test_cases(ds: D.Dataset) -> list[tuple[D.SimulatorCase, list[str], bool]]:
    """All 1,259 test cases as (case, questions the simulator accepts, ambiguous): the 994
    unambiguous commands accept only "This one?" (``question_certain``'s rule), the 265
    ambiguous cases their ``question_ambiguous`` list."""
    out = [(D.SimulatorCase(c.image, c.text, c.x, c.y, "", ""), ["this"], False)
           for c in ds.test_commands()]
    questions = {i: ds.questions("ambiguous", i) for i in ds.simulator}  # one file an image
    for case in ds.simulator_cases():
        out.append((case, questions[case.image].get(case.text, []), True))
    return out


def play_ask_or_act(robot, ds: D.Dataset, case: D.SimulatorCase, valid: list[str], tau: float,
                    chooser: str = "combined"):
    """Act at once if ``act_score`` <= ``tau``, else ask ``chooser``'s best question once:
    ``dialogue.play_dialogue`` with one question and ``calibrated_stop(tau)``."""
    from .dialogue import play_dialogue
    return play_dialogue(robot, ds, case, chooser, max_questions=1, stop=calibrated_stop(tau),
                         confirm=True, skip_known=False, valid=valid)


@dataclass
class AskOrActResult:
    level: float
    tau: float
    success: int          #: of all cases
    n: int
    asked_unambiguous: int  #: needless questions
    n_unambiguous: int
    asked_ambiguous: int
    n_ambiguous: int
    refused: int
    n_calibration: int = 0
    acted_wrong: int = 0    #: picks made without asking that missed

    @property
    def needless_rate(self) -> float:
        return self.asked_unambiguous / max(1, self.n_unambiguous)


def evaluate_ask_or_act(robot, ds: D.Dataset, calibration: Calibration, level: float = LEVEL,
                        chooser: str = "combined", cases=None) -> AskOrActResult:
    """Play ask-or-act on the test cases (default all 1,259) with tau from ``calibration``."""
    tau = calibration.threshold(level)
    cases = test_cases(ds) if cases is None else cases
    eps = [(play_ask_or_act(robot, ds, c, v, tau, chooser), amb) for c, v, amb in cases]
    return AskOrActResult(
        level=level, tau=tau, success=sum(e.success for e, _ in eps), n=len(eps),
        asked_unambiguous=sum(bool(e.questions) for e, a in eps if not a),
        n_unambiguous=sum(not a for _, a in eps),
        asked_ambiguous=sum(bool(e.questions) for e, a in eps if a),
        n_ambiguous=sum(a for _, a in eps), refused=sum(e.refused for e, _ in eps),
        n_calibration=len(calibration.scores),
        acted_wrong=sum(not e.questions and not e.success for e, _ in eps))
