"""Past the paper: a question chooser grounded in F_T. For each of the 15 questions it asks
F_T what the question would do, and a small network fitted on the training images'
lists of valid questions (and their clear commands, for which "This one?" is the valid
question: ``train chooser --clear-every``) turns those answers into a score.

What F_T says about a colour or position question q, on the current image and command C
(all maps deterministic, in one batch with the look-ahead's; ``maps``):

- ``resolves``: peak share of F_T(C + q's words): would "yes" leave one block?
- ``agrees``: share of the current M_p within 20 px of that map's peak: is it a candidate?
- ``exists``: peak share of F_T("pick up the q block"): is there one q block at all?
- ``overlaps``: share of M_p within 20 px of that map's peak: is the q block a candidate?
- ``on_axis``: for a position, does it lie along the line between M_p's two strongest
  candidates (``maps.candidate_axis``)?
- ``same_kind``: does the command already use q's kind (colour / position)?

For "This one?" ``resolves`` is the peak share of the UCB map M_c (eq. 6), the rest 0.
The network sees these, four numbers about the command as a whole (peak share of M_c, max
M_u, names a colour, names a position) and which question it is, and gives one logit per
question. It is trained so that its best question is one that settles the case: the loss
of a command is -log of the total softmax probability of its questions that would (its
valid labels; "This one?" only for unambiguous commands), over the questions that do not
repeat the command. On held-out training images (every 5th) this gave 89.1% valid best
questions against 88.9% for a per-question binary cross-entropy (3 seeds each).

Introduced in lesson 07 (``notebooks/07_beyond_the_paper.ipynb``).
"""
from __future__ import annotations

import functools

import torch
from torch import nn

from ..uncertainty import ucb_map
from ..vocabulary import PAPER, Vocabulary
from .maps import as_mass, candidate_axis, command_kinds, near_peak, peak_share, question_labels
from .simulator import repeats

PER_QUESTION = ("resolves", "agrees", "exists", "overlaps", "on_axis", "same_kind")
PER_COMMAND = ("peak_share_now", "max_uncertainty", "names_colour", "names_position")


def question_features(command: str, m_p, m_u, augmented, canonical, vocabulary: Vocabulary = PAPER):
    """(n_q, 6) per-question and (4,) per-command features (module docstring) from the
    current M_p, M_u, F_T's maps of ``maps.augmented_commands(command)`` (n_q) and of
    ``maps.canonical_commands()`` (n_q - 1) on the same image."""
    m_p, m_u = torch.as_tensor(m_p).float(), torch.as_tensor(m_u).float()
    now = as_mass(m_p[None])[0]
    aug = augmented[1:]
    kinds = command_kinds(command, vocabulary)
    names_colour, names_position = kinds["colour"], kinds["position"]
    axis = candidate_axis(m_p)
    share_now = float(peak_share(ucb_map(m_p, m_u))[0])
    f = torch.zeros(len(vocabulary), len(PER_QUESTION))
    f[0, 0] = share_now
    f[1:, 0] = peak_share(aug)
    f[1:, 1] = (near_peak(aug) * now).sum(1).float()
    share, near = _canonical_features(canonical)
    f[1:, 2] = share
    f[1:, 3] = (near * now).sum(1).float()
    on_axis, same_kind = [], []
    for q in question_labels(vocabulary):
        colour = vocabulary.kind(q) == "colour"
        on_axis.append(float(not colour and q in axis))
        same_kind.append(float(names_colour if colour else names_position))
    f[1:, 4], f[1:, 5] = torch.tensor(on_axis), torch.tensor(same_kind)
    g = torch.tensor([share_now, float(m_u.max()), float(names_colour), float(names_position)])
    return f, g


_CANONICAL: list = [None, -1, None]  # the canonical maps last seen, their version, features


def _canonical_features(canonical: torch.Tensor):
    """peak_share and near_peak of an image's canonical maps (kept for the same tensor,
    unchanged: its in-place version counter is checked too)."""
    if _CANONICAL[0] is not canonical or _CANONICAL[1] != canonical._version:
        _CANONICAL[:] = [canonical, canonical._version, (peak_share(canonical), near_peak(canonical))]
    return _CANONICAL[2]


def combined_scores(v_q: torch.Tensor, grounded: torch.Tensor, command: str,
                    vocabulary: Vocabulary = PAPER) -> torch.Tensor:
    """F_Q and the grounded chooser as a product of experts: the sum of their log-softmax
    scores over the questions ``allowed`` for ``command`` (-inf for the others)."""
    ok = allowed(command, vocabulary)
    lp = lambda s: torch.log_softmax(s.masked_fill(~ok, float("-inf")), -1)
    return lp(v_q) + lp(grounded)


def allowed(command: str, vocabulary: Vocabulary = PAPER) -> torch.Tensor:
    """(n_q,) bool: the questions that do not repeat a word of ``command``."""
    return _allowed(command, vocabulary).clone()


def rows_read(command: str, vocabulary: Vocabulary = PAPER) -> torch.Tensor:
    """(1 + questions,) bool: the rows of ``augmented_maps(command)`` whose features feed a
    logit that a decision reads: those of the ``allowed`` questions (not the command's own
    row, nor a repeating question's: every user of the logits masks those). ``Robot`` on
    the fast turn (``augmented_rows``) computes only these."""
    rows = allowed(command, vocabulary)
    rows[0] = False
    return rows


@functools.lru_cache(maxsize=4096)
def _allowed(command: str, vocabulary: Vocabulary) -> torch.Tensor:
    return torch.tensor([not repeats(q, command, vocabulary) for q in vocabulary.labels])


class GroundedNet(nn.Module):
    """(features (N, 15, 6), command features (N, 4)) -> logits (N, 15): an MLP shared by
    all questions, over the question's features, the command's, and the question's identity
    (alone and crossed with the command's kind flags)."""

    def __init__(self, hidden: int = 64, n_questions: int = len(PAPER)):
        super().__init__()
        n_q = n_questions
        self.mlp = nn.Sequential(nn.Linear(len(PER_QUESTION) + len(PER_COMMAND) + 4 * n_q, hidden),
                                 nn.ReLU(), nn.Linear(hidden, 1))
        self.register_buffer("eye", torch.eye(n_q), persistent=False)

    def forward(self, f, g, labels=None):
        """``labels`` (N, 15) long: which question each row is (default 0..14; a mirrored
        example relabels its position questions)."""
        n, n_q = f.shape[0], f.shape[1]
        ident = self.eye[labels] if labels is not None else self.eye.expand(n, n_q, n_q)
        gq = g[:, None, :].expand(n, n_q, g.shape[1])
        x = torch.cat([f, gq, ident, ident * f[..., 5:6], ident * gq[..., 2:3], ident * gq[..., 3:4]], -1)
        return self.mlp(x)[..., 0]
