"""Beyond the paper: a look-ahead question chooser (no training).

The look-ahead asks F_T itself which question would help: for every answer the simulator
could give, the answer's words are appended to the command, and all augmented commands go
through F_T in one deterministic batch. A question scores the expected uncertainty of the
maps its answers would give; "This one?" scores the uncertainty of acting now.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from .. import data as D
from ..uncertainty import ucb_map
from ..vocabulary import PAPER, Vocabulary
from .maps import (LABELS, as_mass, candidate_axis, command_kinds, near_peak, peak_share,
                   question_labels)
from .simulator import repeats

# Thresholds, all read from ``calibrate()`` on 46 training images (138 unambiguous, 263
# ambiguous, 261 ambiguous + one valid answer), never from the 265 test cases.
#: Asking must lower the expected uncertainty by this much to beat "This one?": the 95th
#: percentile (0.215) of that gain on unambiguous commands ("this" on 95% of them; on 14%
#: of the ambiguous ones).
QUESTION_MARGIN = 0.22
#: Penalty on a question of the kind the command already uses (colour / position): people
#: resolve "the left block" by colour and "the green block" by position. The look-ahead's
#: best question is valid for 76% of ambiguous commands with 0, 90% with 0.4 (no gain above).
SAME_KIND = 0.40
#: A question ranks after "This one?" if its ``plausible`` value is below this.
MIN_PLAUSIBLE = 0.02


@dataclass
class Lookahead:
    """The look-ahead's view of one command.

    - ``expected[q]`` = sum_a p(a) U(F_T(C + a)) over ``answer_options(q)``, with p(a) the
      share of the current M_p's mass within 20 px of the peak of F_T(C + a), normalised
      over the options (answers pointing at a suspected block are likely);
      ``expected["this"]`` = U(now) - QUESTION_MARGIN: acting now.
    - ``plausible[q]``: would a person see q as a question about the candidates?
      p("yes") times the peak share of F_T(C + q) (a colour no candidate has gives a vague
      map); a position question must also lie along the direction between M_p's two
      strongest candidates (``candidate_axis``: "upper or lower?" for blocks one above
      the other), else 0.

    In the simulator all colour questions have the same answers (the intended colour), as
    do all position questions: ``expected`` (plus SAME_KIND for a question of the kind the
    command already uses) picks the kind, ``plausible`` the question in it."""
    command: str
    expected: dict
    plausible: dict
    same_kind: dict
    vocabulary: Vocabulary = PAPER

    def ranked(self, same_kind_penalty: float = SAME_KIND) -> list[str]:
        """Allowed labels (none repeats a command word), best first: "This one?" first when
        no plausible question's ``expected`` beats acting now, else after those that do. A
        question of the kind the command already uses pays ``same_kind_penalty``."""
        vocab = self.vocabulary
        qs = [q for q in question_labels(vocab) if not repeats(q, self.command, vocab)]
        qs.sort(key=lambda q: (self.plausible[q] < MIN_PLAUSIBLE,
                               self.expected[q] + same_kind_penalty * self.same_kind[q],
                               -self.plausible[q], vocab.index(q)))
        now, useful = self.expected["this"], [q for q in qs if self.plausible[q] >= MIN_PLAUSIBLE]
        if not useful or now <= min(self.expected[q] for q in useful):
            return ["this"] + qs
        k = next((j for j, q in enumerate(qs) if q not in useful or self.expected[q] >= now), len(qs))
        return qs[:max(k, 1)] + ["this"] + qs[max(k, 1):]


def answer_options(label: str, vocabulary: Vocabulary = PAPER) -> list[str]:
    """The labels whose words the simulator could append when asked ``label``: any colour
    for a colour question; this or any other position label for a position question."""
    kind = vocabulary.kind(label)
    if kind == "this":
        return []
    return list(vocabulary.colours if kind == "colour" else vocabulary.positions)


def score_maps(command: str, heat: torch.Tensor, m_p, m_u, vocabulary: Vocabulary = PAPER) -> Lookahead:
    """The look-ahead from F_T's maps ``heat`` of ``augmented_commands(command)`` and the
    current MC-dropout M_p, M_u (eqs. 3-5): acting now is judged on the UCB map M_c of
    eq. (6), which spreads where dropout samples disagree."""
    m_p, m_u = torch.as_tensor(m_p).float(), torch.as_tensor(m_u).float()
    u = (1 - peak_share(heat)).tolist()
    u[0] = float(1 - peak_share(ucb_map(m_p, m_u))[0])
    now = as_mass(m_p[None])[0]
    near = near_peak(heat[1:])
    yes = (near * now).sum(1).tolist()                        # p(answer) before normalising
    labels = question_labels(vocabulary)
    k = {q: j for j, q in enumerate(labels)}
    axis = candidate_axis(m_p)
    kinds = command_kinds(command, vocabulary)
    expected, plausible, same = {"this": u[0] - QUESTION_MARGIN}, {}, {}
    for q in labels:
        opts = answer_options(q, vocabulary)
        w = np.array([yes[k[a]] for a in opts])
        w = w / w.sum() if w.sum() > 0 else np.full(len(opts), 1 / len(opts))
        kind = vocabulary.kind(q)
        expected[q] = float(w @ np.array([u[1 + k[a]] for a in opts]))
        same[q] = kinds[kind]
        plausible[q] = yes[k[q]] * (1 - u[1 + k[q]])
        if kind == "position" and q not in axis:
            plausible[q] = 0.0
    return Lookahead(command, expected, plausible, same, vocabulary)


@torch.no_grad()
def lookahead(robot, command: str, m_p=None, m_u=None) -> Lookahead:
    """Look-ahead for ``command`` on the robot's current image: the 15 augmented commands
    in one batch; ``m_p``, ``m_u``: the command's MC-dropout maps (computed if not given)."""
    if m_p is None or m_u is None:
        m_p, m_u = robot.heatmaps(command)
    return score_maps(command, robot.augmented_maps(command), m_p, m_u, robot.vocabulary)


# ---------------------------------------------------------------- thresholds
@torch.no_grad()
def calibrate(ds: D.Dataset, robot, images=None, seed: int = 0) -> dict:
    """The statistics the thresholds above were read from, on training images only
    (default: every 10th from the third, 46 images): per image 3 unambiguous commands, all
    ambiguous ones, and each ambiguous one with one of its valid answers appended.
    Returns, per set, rows of (peak share of M_p, max M_u, the look-ahead's gain
    U(now) - min E[U] over plausible questions, whether its best question other than
    "This one?" is a valid one: 1, 0, or NaN for commands with no valid list)."""
    rng = np.random.default_rng(seed)
    images = ds.train_ids[2::10] if images is None else images
    stats = {"unambiguous": [], "ambiguous": [], "answered": []}
    for i in images:
        robot.look(ds.image(i))
        cmds = ds.commands.get(i, [])
        picked = rng.choice(len(cmds), min(3, len(cmds)), replace=False)
        sets = {"unambiguous": [(cmds[k].text, None) for k in picked], "ambiguous": [], "answered": []}
        for c, valid in ds.questions("ambiguous", i).items():
            sets["ambiguous"].append((c, valid))
            qs = [q for q in valid if q != "this" and not repeats(q, c)]
            if qs:
                sets["answered"].append((" ".join([c, *PAPER.words(qs[rng.integers(len(qs))])]), None))
        for name, items in sets.items():
            for c, valid in items:
                m_p, m_u = robot.heatmaps(c)
                la = lookahead(robot, c, m_p, m_u)
                asks = [q for q in LABELS if not repeats(q, c) and la.plausible[q] >= MIN_PLAUSIBLE]
                gain = la.expected["this"] + QUESTION_MARGIN - min([la.expected[q] for q in asks] or [np.inf])
                best = next(q for q in la.ranked() if q != "this")
                stats[name].append((float(peak_share(m_p)[0]), float(m_u.max()), gain,
                                    np.nan if valid is None else float(best in valid)))
    return {k: np.array(v) for k, v in stats.items()}
