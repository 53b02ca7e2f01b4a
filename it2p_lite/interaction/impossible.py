"""Impossible commands (past the paper): "pick up the purple block" when no block of the
image is purple. The robot should say "I see no purple block." instead of picking
something, asking, or pointing at a blue block.

What the robot sees: F_T's map for the canonical command "pick up the c block" of each
colour c (dropout off, once per image, ``Robot.canonical_maps``). F_T was trained to draw
a Gaussian of peak 1 on the named block (eq. 2), so the map's highest value, its *colour
score*, is near 1 when a c block is there and low when none is. A command is refused when
a colour it names (the target's, or a block it is described by) scores below a threshold
tau. No label of the dataset is read at decision time; the labels (``Dataset.blocks``)
only pick tau on training images (``refusal_threshold``, ``training.calibration``).

Introduced past the paper, in lesson 07 ("Commands that cannot be obeyed").
"""
from __future__ import annotations

import numpy as np
import torch

from .. import data as D
from ..language import tokenize
from ..vocabulary import PAPER, Vocabulary
from .maps import question_labels


def named_colours(command: str, vocabulary: Vocabulary = PAPER) -> list[str]:
    """The colour words of ``command``, each once, in the order said."""
    out = []
    for w in tokenize(command):
        if w in vocabulary.colours and w not in out:
            out.append(w)
    return out


def colour_scores_from_maps(canonical: torch.Tensor, vocabulary: Vocabulary = PAPER) -> dict[str, float]:
    """{colour: highest value of F_T's map of "pick up the <colour> block"} from the
    canonical maps (one per question but "This one?", ``maps.canonical_commands``)."""
    labels = question_labels(vocabulary)
    if canonical.shape[0] != len(labels):
        raise ValueError(f"expected {len(labels)} canonical maps, got {canonical.shape[0]}")
    return {c: float(canonical[labels.index(c)].max()) for c in vocabulary.colours}


def colour_scores(robot) -> dict[str, float]:
    """The colour score of each colour on the robot's current image."""
    return colour_scores_from_maps(robot.canonical_maps(), robot.vocabulary)


def refusal_text(colour: str) -> str:
    """What the robot says when it refuses: ``"I see no purple block."``."""
    return f"I see no {colour} block."


class RefuseAbsentColour:
    """The refusal rule: a command is impossible when a colour it names scores below
    ``tau`` on the current image (``absent`` gives that colour, or None)."""

    def __init__(self, tau: float):
        tau = float(tau)
        if not np.isfinite(tau):
            raise ValueError(f"the refusal threshold must be a finite number, got {tau}")
        self.tau = tau

    def absent(self, robot, command: str) -> str | None:
        named = named_colours(command, robot.vocabulary)
        if not named:
            return None
        scores = colour_scores(robot)
        return next((c for c in named if scores[c] < self.tau), None)

    def __repr__(self) -> str:
        return f"RefuseAbsentColour(tau={self.tau:.3f})"


def swap_colour(command: str, colour_word_index: int, colour: str,
                vocabulary: Vocabulary = PAPER) -> str:
    """``command`` with its ``colour_word_index``-th colour word replaced by ``colour``."""
    words, k = command.split(), -1
    for j, w in enumerate(words):
        if w in vocabulary.colours:
            k += 1
            if k == colour_word_index:
                words[j] = colour
                return " ".join(words)
    raise ValueError(f"{command!r} has no colour word number {colour_word_index}")


def impossible_commands(commands, present, vocabulary: Vocabulary = PAPER) -> list[tuple[str, str]]:
    """(command, absent colour) made from the dataset's ``commands`` of one image: every
    command that names a colour, with one of its colour words swapped for each colour not
    in ``present`` (the image's block colours); each text once."""
    absent = [c for c in vocabulary.colours if c not in set(present)]
    out, seen = [], set()
    for text in commands:
        n = sum(w in vocabulary.colours for w in text.split())
        for k in range(n):
            for c in absent:
                new = swap_colour(text, k, c, vocabulary)
                if new not in seen:
                    seen.add(new)
                    out.append((new, c))
    return out


def image_impossible_commands(ds: D.Dataset, image: int, vocabulary: Vocabulary = PAPER):
    """``impossible_commands`` of image ``image`` from its ``train_script`` commands and the
    colours of its blocks (``Dataset.blocks``)."""
    present = {b.colour for b in ds.blocks(image)}
    return impossible_commands(dict.fromkeys(c.text for c in ds.commands.get(image, [])),
                               present, vocabulary)


def command_score(command: str, scores: dict[str, float], vocabulary: Vocabulary = PAPER) -> float:
    """The lowest colour score among the colours ``command`` names (inf if it names none):
    the command is refused when this is below tau."""
    return min((scores[c] for c in named_colours(command, vocabulary)), default=np.inf)


def refusal_threshold(possible, impossible) -> float:
    """tau from calibration commands: ``possible`` and ``impossible`` are their
    ``command_score``s. Refusing below tau costs the share of possible commands refused
    plus the share of impossible ones not refused; tau is the middle of the widest gap
    between neighbouring scores where that sum is smallest (ties: the widest gap, so both
    kinds of command keep the most margin)."""
    p = np.asarray(possible, float)
    q = np.asarray(impossible, float)
    p, q = p[np.isfinite(p)], q[np.isfinite(q)]
    if not len(p) or not len(q):
        raise ValueError("calibration needs possible and impossible commands that name a colour")
    values = np.unique(np.r_[p, q])
    if len(values) < 2:
        return float(values[0])
    cuts = (values[:-1] + values[1:]) / 2
    cost = ((p[None] < cuts[:, None]).mean(1) + (q[None] >= cuts[:, None]).mean(1))
    best = np.flatnonzero(cost <= cost.min() + 1e-12)
    gaps = values[1:] - values[:-1]
    return float(cuts[best[np.argmax(gaps[best])]])
