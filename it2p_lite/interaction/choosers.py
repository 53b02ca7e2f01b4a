"""The robot's question choosers, as objects with one interface:
``chooser.rank(robot, command, m_p, m_u)`` -> every question label, best first.

- ``FQChooser``: the paper's question network F_Q (Sec. III-B), V_Q from the UCB map of eq. (6).
- ``GroundedChooser``: our network over F_T's view of each question (``grounded``).
- ``CombinedChooser``: F_Q and the grounded chooser as a product of experts.
- ``LookaheadChooser``: no training, F_T's expected uncertainty after each answer (``lookahead``).

The learned ones also give ``scores`` (one logit a question). Each loads its shipped
network when none is given.

Introduced in lessons 06 (``FQChooser``) and 07 (the others; ``notebooks/07_beyond_the_paper.ipynb``).
"""
from __future__ import annotations

from collections import OrderedDict

import torch

from ..questions import question_values, rank_questions
from ..uncertainty import BETA
from ..weights import load_network, load_qgn
from .grounded import GroundedNet, combined_scores, question_features, rows_read
from .lookahead import SAME_KIND, lookahead


SCORES_KEPT = 64  #: the scores of the last maps a chooser scored, kept (predict's batch)


class _Kept:
    """The scores of the last ``SCORES_KEPT`` (key, M_p, M_u), the maps checked by identity:
    ask-or-act's stopping rule, the quick stop and the question then asked score the same
    maps, sometimes with other commands' maps scored in between."""

    def __init__(self):
        self._items: OrderedDict = OrderedDict()

    def get(self, key, m_p, m_u):
        hit = self._items.get((key, id(m_p), id(m_u)))
        if hit is not None and hit[0] is m_p and hit[1] is m_u:
            return hit[2]
        return None

    def put(self, key, m_p, m_u, scores) -> None:
        self._items[(key, id(m_p), id(m_u))] = (m_p, m_u, scores)  # the maps held: ids stay theirs
        while len(self._items) > SCORES_KEPT:
            self._items.popitem(last=False)

    def clear(self) -> None:
        self._items.clear()


def load_grounded(name: str = "chooser", directory=None) -> GroundedNet:
    """The shipped grounded chooser network, in eval mode (a fresh copy each call)."""
    return load_network(name, lambda _entry: GroundedNet(), directory)


class FQChooser:
    """The paper's F_Q: V_Q (n_q,) for the command, from the UCB map of eq. (6)."""
    name = "learned"

    def __init__(self, qgn=None, beta: float = BETA):
        self.qgn = qgn if qgn is not None else load_qgn()
        self.beta = beta
        self.kept = _Kept()  # the last results, as GroundedChooser keeps them

    @torch.no_grad()
    def scores(self, robot, command: str, m_p, m_u) -> torch.Tensor:
        key = (id(robot), robot.image_id, command, self.beta, id(self.qgn), self.qgn.training,
               sum(p._version for p in self.qgn.parameters()))  # the same F_Q, unchanged
        kept = self.kept.get(key, m_p, m_u)
        if kept is not None:
            return kept
        self.qgn.eval()
        w, n = robot.words(command)
        v = question_values(self.qgn, robot.image_tensor(self.qgn.heatmap_size), m_p, m_u,
                            w, n, self.beta)
        self.kept.put(key, m_p, m_u, v)
        return v

    def rank(self, robot, command: str, m_p, m_u) -> list[str]:
        return rank_questions(self.scores(robot, command, m_p, m_u), robot.vocabulary)


class GroundedChooser:
    """The grounded chooser's logits (n_q,): F_T's maps of the command with each question's
    words (one batch) and of the canonical commands (once per image) turned into features
    (``grounded.question_features``) and scored by ``GroundedNet``; -inf for a question
    whose map the robot left out (``FastRobot(augmented_rows=grounded.rows_read)``: only
    questions that repeat the command, which no decision reads). The last results are kept
    (``_Kept``)."""
    name = "grounded"

    def __init__(self, net=None):
        self.net = net if net is not None else load_grounded()
        self.kept = _Kept()

    @torch.no_grad()
    def scores(self, robot, command: str, m_p, m_u) -> torch.Tensor:
        key = (id(robot), robot.image_id, command)
        kept = self.kept.get(key, m_p, m_u)
        if kept is not None:
            return kept
        aug = robot.augmented_maps(command, rows=rows_read(command, robot.vocabulary))
        f, g = question_features(command, m_p, m_u, aug, robot.canonical_maps(), robot.vocabulary)
        self.net.eval()
        scores = self.net(f[None], g[None])[0]
        left_out = torch.isnan(aug[:, 0, 0])  # rows the robot did not compute (augmented_rows)
        left_out[0] = False
        if left_out.any():  # questions that repeat the command: no decision reads them
            scores = scores.masked_fill(left_out, float("-inf"))
        self.kept.put(key, m_p, m_u, scores)
        return scores

    def rank(self, robot, command: str, m_p, m_u) -> list[str]:
        return rank_questions(self.scores(robot, command, m_p, m_u), robot.vocabulary)


class CombinedChooser:
    """F_Q's V_Q and the grounded chooser's logits as a product of experts (n_q,)."""
    name = "combined"

    def __init__(self, fq: FQChooser | None = None, grounded: GroundedChooser | None = None):
        self.fq = fq if fq is not None else FQChooser()
        self.grounded = grounded if grounded is not None else GroundedChooser()

    @torch.no_grad()
    def scores(self, robot, command: str, m_p, m_u) -> torch.Tensor:
        return combined_scores(self.fq.scores(robot, command, m_p, m_u),
                               self.grounded.scores(robot, command, m_p, m_u), command,
                               robot.vocabulary)

    def rank(self, robot, command: str, m_p, m_u) -> list[str]:
        return rank_questions(self.scores(robot, command, m_p, m_u), robot.vocabulary)


class LookaheadChooser:
    """The look-ahead's order (``lookahead.Lookahead.ranked``); it needs no network of its own.
    ``same_kind``: the penalty on a question of the kind the command already uses."""
    name = "lookahead"

    def __init__(self, same_kind: float = SAME_KIND):
        self.same_kind = same_kind

    def rank(self, robot, command: str, m_p, m_u) -> list[str]:
        return lookahead(robot, command, m_p, m_u).ranked(self.same_kind)
