"""Fewer MC samples when they settle the turn (past the paper): the robot draws the first
``first`` of its T dropout samples (eqs. 3-5), and keeps their M_p and M_u when the
policy's three decisions stand clear of what the rest could change:

- the pick: M_p's argmax beats every other cell by ``PIXEL_Z`` standard errors of the
  difference between the K-sample and the T-sample means of (sample at the argmax - sample
  at the cell): std over the K samples x sqrt(1/K - 1/T);
- act or ask: ask-or-act's ``act_score`` lies ``ACT_MARGIN`` or more from its threshold tau
  on the logit scale (a score is a probability: near a tau of 0.8 or 0.1 the room on one
  side is small);
- the question: the chooser's best question of those the policy may ask (``askable_masks``)
  leads the next by ``QUESTION_LEAD``.

Otherwise it draws the other T - K samples (the same masks: the maps are then exactly the
T-sample ones). ``python -m it2p_lite bench --agreement`` checks the decisions against T = 100
on all 1,259 test cases; the margins were read from training images only.
"""
from __future__ import annotations

import math

import torch

from ..interaction.ask_or_act import CalibratedStop, act_score
from ..interaction.grounded import allowed
from ..interaction.maps import command_kinds
from ..interaction.policy import NeverStop, Policy

FIRST_SAMPLES = 25    #: K, the samples drawn first
# Read from 371 training cases (3 unambiguous and 3 ambiguous commands on every 7th
# training image from the second): with K = 20 / 30 these margins kept 57% / 62% of them
# early with 1 / 0 decisions unlike T = 100's (K = 25 here). Read again for the F_T trained
# with answered variants (K = 25): act margin 0.1 / 0.2 / 0.3 kept 60.6% / 59.3% / 56.3%
# early with 4 / 2 / 1 decisions unlike T = 100's.
PIXEL_Z = 3.0         #: standard errors by which M_p's argmax must lead every other cell
# The act margin was read as 0.3 in act_score at tau 0.416; on the logit scale that is 1.26
# above tau and 1.69 below. At a tau of 0.830 a margin of 0.3 above tau would settle no
# "ask" (it needs a score of 1.13), so every asked turn drew all T samples.
ACT_MARGIN = 1.25     #: |logit(act_score) - logit(tau)| needed to trust act-or-ask
QUESTION_LEAD = 1.0  #: lead (log-probability) of the best allowed question over the next


def _logit(p: float) -> float:
    """log(p / (1 - p)), kept finite (scores of exactly 0 or 1, a tau of -inf or inf)."""
    p = min(max(float(p), 1e-6), 1 - 1e-6)
    return math.log(p / (1 - p))


def pixel_z(heat: torch.Tensor, samples: int) -> float:
    """The smallest lead of the k-sample M_p's argmax over another cell, in standard errors
    of its k-sample mean against the T-sample one (``heat``: the k samples (k, n, n) of eq.
    3; inf when k = T, 0 for k = 1)."""
    k = heat.shape[0]
    if k >= samples:
        return math.inf
    if k < 2:
        return 0.0
    flat = heat.flatten(1).double()
    top = int(flat.mean(0).argmax())
    diff = flat[:, top:top + 1] - flat                       # (k, cells)
    mean = diff.mean(0)
    std = ((diff - mean) ** 2).sum(0).div_(k - 1).sqrt_()   # = diff.std(0), several times faster
    se = std * math.sqrt(1 / k - 1 / samples)
    z = mean / se.clamp_min(1e-12)
    z[top] = math.inf
    return float(z.min())


def question_lead(scores: torch.Tensor, command: str, vocabulary, askable=None) -> float:
    """The best allowed question's score minus the next one's (inf if one is allowed);
    ``askable``: a mask of the questions the policy may ask (default: those ``allowed``)."""
    mask = allowed(command, vocabulary) if askable is None else askable
    s = torch.as_tensor(scores).double().masked_fill(~mask, -math.inf)
    top2 = torch.topk(s, 2).values
    if not math.isfinite(float(top2[1])):
        return math.inf
    return float(top2[0] - top2[1])


def askable_masks(policy: Policy, command: str, vocabulary) -> list[torch.Tensor]:
    """Masks of the questions ``policy`` may ask next on ``command`` (``Policy.may_ask``).
    With ``skip_known`` a position question is skipped once one was answered, which a
    command naming a place does not tell (an answer is appended to it), so then a second
    mask, as if a position was answered: the question is settled when it leads in both."""
    def mask(answered):
        return torch.tensor([policy.may_ask(q, command, vocabulary, answered)
                             for q in vocabulary.labels])
    if policy.skip_known and command_kinds(command, vocabulary)["position"]:
        return [mask(()), mask(vocabulary.positions[:1])]
    return [mask(())]


class EarlyStop:
    """The early-stop rule of ``robot.FastRobot(early_stop=...)`` for ``policy`` (module docstring);
    a policy whose stop or chooser it cannot read (no ``scores``) always gets all T."""

    def __init__(self, policy: Policy, first: int = FIRST_SAMPLES, pixel: float = PIXEL_Z,
                 act: float = ACT_MARGIN, question: float = QUESTION_LEAD):
        if not isinstance(first, int) or first < 1:
            raise ValueError(f"first must be a positive whole number, got {first!r}")
        self.policy, self.first = policy, first
        self.pixel, self.act, self.question = pixel, act, question

    def margins(self, robot, command: str, m_p, m_u, heat) -> dict:
        """{"pixel": z, "act": |logit act_score - logit tau|, "question": lead} of the maps of the k
        samples ``heat`` (None where the policy's part is not one this rule reads)."""
        policy, stop = self.policy, self.policy.stop
        out = {"pixel": pixel_z(heat, robot.samples), "act": None, "question": None}
        if isinstance(stop, NeverStop):
            out["act"] = math.inf
        elif isinstance(stop, CalibratedStop):
            a = act_score(stop.grounded.scores(robot, command, m_p, m_u), command, robot.vocabulary)
            out["act"] = abs(_logit(a) - _logit(stop.tau))
        if hasattr(policy.chooser, "scores"):
            scores = policy.chooser.scores(robot, command, m_p, m_u)
            out["question"] = min(question_lead(scores, command, robot.vocabulary, mask)
                                  for mask in askable_masks(policy, command, robot.vocabulary))
        return out

    def __call__(self, robot, command: str, m_p, m_u, heat) -> bool:
        m = self.margins(robot, command, m_p, m_u, heat)
        if m["act"] is None or m["question"] is None:
            return False
        return m["pixel"] >= self.pixel and m["act"] >= self.act and m["question"] >= self.question

    def __repr__(self) -> str:
        return (f"EarlyStop(first={self.first}, pixel={self.pixel}, act={self.act}, "
                f"question={self.question})")
