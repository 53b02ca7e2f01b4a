"""Past the paper: a question chooser grounded in F_T. For each of the 15 questions it asks
F_T what the question would do, and a small network fitted on the training images'
lists of valid questions turns those answers into a score.

What F_T says about a colour or position question q, on the current image and command C
(all maps deterministic, in one batch with the look-ahead's; ``dialogue``):

- ``resolves``: peak share of F_T(C + q's words): would "yes" leave one block?
- ``agrees``: share of the current M_p within 20 px of that map's peak: is it a candidate?
- ``exists``: peak share of F_T("pick up the q block"): is there one q block at all?
- ``overlaps``: share of M_p within 20 px of that map's peak: is the q block a candidate?
- ``on_axis``: for a position, does it lie along the line between M_p's two strongest
  candidates (``dialogue.candidate_axis``)?
- ``same_kind``: does the command already use q's kind (colour / position)?

For "This one?" ``resolves`` is the peak share of the UCB map M_c (eq. 6), the rest 0.
The network sees these, four numbers about the command as a whole (peak share of M_c, max
M_u, names a colour, names a position) and which question it is, and gives one logit per
question. It is trained so that its best question is one that settles the case: the loss
of a command is -log of the total softmax probability of its questions that would (its
valid labels; "This one?" only for unambiguous commands), over the questions that do not
repeat the command. On held-out training images (every 5th) this gave 89.1% valid best
questions against 88.9% for a per-question binary cross-entropy (3 seeds each).

Introduced in lesson 06 (``notebooks/06_interactive.ipynb``).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from torch import nn

from . import data as D
from .dialogue import (LABELS, as_mass, augmented_heatmaps, candidate_axis, command_kinds,
                       near_peak, peak_share)
from .questions import HORIZONTAL_LABELS, VERTICAL_LABELS
from .simulator import QUESTION_WORDS, repeats
from .uncertainty import ucb_map

PER_QUESTION = ("resolves", "agrees", "exists", "overlaps", "on_axis", "same_kind")
PER_COMMAND = ("peak_share_now", "max_uncertainty", "names_colour", "names_position")
#: The command F_T reads to find "the q block": "pick up the upper right block".
CANONICAL = [f"pick up the {' '.join(QUESTION_WORDS[q])} block" for q in LABELS]


def question_features(command: str, m_p, m_u, augmented, canonical):
    """(15, 6) per-question and (4,) per-command features (module docstring) from the
    current M_p, M_u, F_T's maps of ``dialogue.augmented_commands(command)`` (15) and of
    ``CANONICAL`` (14) on the same image."""
    m_p, m_u = torch.as_tensor(m_p).float(), torch.as_tensor(m_u).float()
    now = as_mass(m_p[None])[0]
    aug = augmented[1:]
    kinds = command_kinds(command)
    names_colour, names_position = kinds["colour"], kinds["position"]
    axis = candidate_axis(m_p)
    share_now = float(peak_share(ucb_map(m_p, m_u))[0])
    f = torch.zeros(len(D.QUESTIONS), len(PER_QUESTION))
    f[0, 0] = share_now
    f[1:, 0] = peak_share(aug)
    f[1:, 1] = (near_peak(aug) * now).sum(1).float()
    f[1:, 2] = peak_share(canonical)
    f[1:, 3] = (near_peak(canonical) * now).sum(1).float()
    for k, q in enumerate(LABELS, start=1):
        colour = q in D.COLOURS
        f[k, 4] = float(not colour and q in axis)
        f[k, 5] = float(names_colour if colour else names_position)
    g = torch.tensor([share_now, float(m_u.max()), float(names_colour), float(names_position)])
    return f, g


def combined_scores(v_q: torch.Tensor, grounded: torch.Tensor, command: str) -> torch.Tensor:
    """F_Q and the grounded chooser as a product of experts: the sum of their log-softmax
    scores over the questions ``allowed`` for ``command`` (-inf for the others)."""
    ok = allowed(command)
    lp = lambda s: torch.log_softmax(s.masked_fill(~ok, float("-inf")), -1)
    return lp(v_q) + lp(grounded)


def allowed(command: str) -> torch.Tensor:
    """(15,) bool: the questions that do not repeat a word of ``command``."""
    return torch.tensor([not repeats(q, command) for q in D.QUESTIONS])


class GroundedChooser(nn.Module):
    """(features (N, 15, 6), command features (N, 4)) -> logits (N, 15): an MLP shared by
    all questions, over the question's features, the command's, and the question's identity
    (alone and crossed with the command's kind flags)."""

    def __init__(self, hidden: int = 64):
        super().__init__()
        n_q = len(D.QUESTIONS)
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


# ---------------------------------------------------------------- training data
@torch.no_grad()
def canonical_maps(t2p, feats, bank) -> torch.Tensor:
    """F_T's maps of the 14 ``CANONICAL`` commands on one encoded image."""
    return augmented_heatmaps(t2p, feats, bank, CANONICAL)


@torch.no_grad()
def feature_cache(t2p, ds: D.Dataset, keys, maps, path=None, progress: bool = True) -> dict:
    """(f, g) for each (image, command) of ``keys``, with M_p, M_u from ``maps``
    (``questions.heatmap_cache``), cached in ``path`` (tensors only)."""
    from tqdm import tqdm

    from .dialogue import augmented_commands
    from .hourglass import images_to_tensor
    from .language import CommandBank
    from .questions import read_cache, write_cache
    cache = read_cache(path, ("f", "g"))
    todo = sorted({k for k in keys if k not in cache})
    bank, image = CommandBank(), None
    t2p.eval()
    for i, command in tqdm(todo, desc="F_T's view of the questions", disable=not progress or not todo):
        if i != image:
            image = i
            feats = t2p.encode_image(images_to_tensor([ds.image(i)], t2p.config.input_size))
            canon = canonical_maps(t2p, feats, bank)
        aug = augmented_heatmaps(t2p, feats, bank, augmented_commands(command))
        m_p, m_u = (m.float() for m in maps[(i, command)])
        cache[(i, command)] = question_features(command, m_p, m_u, aug, canon)
    if path is not None and todo:
        write_cache(path, cache, ("f", "g"))
    return cache


def feature_cache_path() -> Path:
    """Next to the M_p / M_u cache, keyed by the shipped F_T's digest."""
    from .questions import heatmap_cache_path
    p = heatmap_cache_path()
    return p.with_name(p.name.replace("heatmaps-", "grounded-"))


def targets(command: str, labels, ambiguous: bool) -> torch.Tensor:
    """(15,) 0/1: the questions that would settle the case: the valid labels, except
    "This one?" on an ambiguous command (pointing may hit the other block)."""
    t = torch.zeros(len(D.QUESTIONS))
    for q in labels:
        if not (q == "this" and ambiguous):
            t[D.QUESTIONS.index(q)] = 1.0
    return t


#: Every CALIBRATION_EVERY-th training image is kept out of the chooser's training: ask-or-act
#: calibrates its threshold on those (``ask_or_act``), on scores of a model that never saw them.
CALIBRATION_EVERY = 5


def split_train_images(ds: D.Dataset) -> tuple[list[int], list[int]]:
    """(images the chooser is fitted on, images ask-or-act is calibrated on): all training
    images, split one in CALIBRATION_EVERY."""
    ids = list(ds.train_ids)
    return ([i for k, i in enumerate(ids) if k % CALIBRATION_EVERY],
            ids[::CALIBRATION_EVERY])


def _label_swap(table: dict) -> torch.Tensor:
    """(15,) index of each question's label in the mirrored scene (``questions.*_LABELS``)."""
    return torch.tensor([D.QUESTIONS.index(table.get(q, q)) for q in D.QUESTIONS])


HORIZONTAL_SWAP, VERTICAL_SWAP = _label_swap(HORIZONTAL_LABELS), _label_swap(VERTICAL_LABELS)


class GroundedTask:
    """Batches and loss for ``GroundedChooser`` in ``train.train``: -log of the probability
    of the questions that settle the case (module docstring), over the ``question_ambiguous``
    and ``question_certain`` commands of the training images outside the calibration split
    (``split_train_images``); mirrored at random (position labels swapped)."""

    def __init__(self, cfg, ds: D.Dataset, model, progress: bool = True):
        from .questions import heatmap_cache, heatmap_cache_path
        from .weights import load_t2p
        self.cfg, self.ds, self.model = cfg, ds, model
        ids = split_train_images(ds)[0]
        ids = ids[: cfg.max_train_images] if cfg.max_train_images else ids
        test_ids = ds.test_ids[:4] if cfg.max_train_images else ds.test_ids
        self.train_rows, self.test_rows = self._rows(ids), self._rows(test_ids)
        t2p = load_t2p()
        keys = [(i, c) for i, c, _, _ in self.train_rows + self.test_rows]
        maps = heatmap_cache(t2p, ds, keys, path=heatmap_cache_path(), progress=progress)
        self.feats = feature_cache(t2p, ds, keys, maps, path=feature_cache_path(), progress=progress)
        self.batch = cfg.images_per_batch * cfg.commands_per_image
        self.steps_per_epoch = max(1, len(self.train_rows) // self.batch)
        self.train_tensors, self.test_tensors = self.tensors(self.train_rows), self.tensors(self.test_rows)

    def _rows(self, ids):
        return [(i, c, labels, kind == "ambiguous") for i in ids for kind in ("ambiguous", "certain")
                for c, labels in self.ds.questions(kind, i).items()]

    def tensors(self, rows):
        f = torch.stack([self.feats[(i, c)][0] for i, c, _, _ in rows])
        g = torch.stack([self.feats[(i, c)][1] for i, c, _, _ in rows])
        t = torch.stack([targets(c, labels, amb) for _, c, labels, amb in rows])
        mask = torch.stack([allowed(c) for _, c, _, _ in rows])
        return f, g, t, mask

    def start_epoch(self, rng):
        self.order = rng.permutation(len(self.train_rows))

    def loss(self, step: int, rng) -> torch.Tensor:
        rows = torch.as_tensor(self.order[step * self.batch:(step + 1) * self.batch])
        f, g, t, mask = (x[rows] for x in self.train_tensors)
        labels = torch.arange(len(D.QUESTIONS)).repeat(len(rows), 1)
        if self.cfg.flip:
            for k in range(len(rows)):  # the mirrored scene: the same maps, other position names
                for swap, on in ((HORIZONTAL_SWAP, rng.random() < 0.5), (VERTICAL_SWAP, rng.random() < 0.5)):
                    if on:
                        labels[k] = swap[labels[k]]
        logits = self.model(f, g, labels).masked_fill(~mask, float("-inf"))
        good = (t > 0) & mask
        keep = good.any(1)  # a command whose every valid question repeats it teaches nothing
        chosen = logits.masked_fill(~good, float("-inf")).logsumexp(1)
        return (logits.logsumexp(1) - chosen)[keep].mean()

    @torch.no_grad()
    def evaluate(self) -> float:
        """Share of test commands whose best allowed question is one of their valid ones."""
        self.model.eval()
        f, g, _, mask = self.test_tensors
        best = self.model(f, g).masked_fill(~mask, float("-inf")).argmax(1).tolist()
        self.model.train()
        return float(np.mean([D.QUESTIONS[b] in labels for b, (_, _, labels, _) in zip(best, self.test_rows)]))
