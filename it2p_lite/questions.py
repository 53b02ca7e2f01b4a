"""The question network F_Q (Sec. III-B, Fig. 4): which of the 15 questions to ask.

Its image input is the UCB map M_c = M_p + beta * M_u of eq. (6) stacked with the image
resized to the heatmap size (4 channels) -> three 3x3 conv + 2x2 max-pool layers
(16, 32, 64 filters) -> FC -> f2. An LSTM over the command gives g; f3 = FC([f2, g]) has
g's size, and the question scores are V_Q = FC(f3 * g), one per question.

Introduced in lesson 05 (``notebooks/05_questions.ipynb``).
"""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from . import data as D
from .baseline import conv_pool_stack
from .lstm import LSTMEncoder
from .uncertainty import BETA, ucb_map


class QuestionNet(nn.Module):
    """(M_c (N, n_m, n_m), image (N, 3, n_m, n_m), words, lengths) -> V_Q (N, 15) logits."""

    def __init__(self, heatmap_size: int = D.HEATMAP_SIZE, hidden: int = 256,
                 filters=(16, 32, 64), n_questions: int = len(D.QUESTIONS), dropout: float = 0.2):
        super().__init__()
        self.cnn = conv_pool_stack(4, filters)
        side = heatmap_size >> len(filters)
        self.f2 = nn.Linear(filters[-1] * side * side, hidden)
        self.encoder = LSTMEncoder(50, hidden)
        self.f3 = nn.Linear(2 * hidden, hidden)
        self.out = nn.Linear(hidden, n_questions)
        self.dropout = dropout
        self.heatmap_size = heatmap_size

    def forward(self, m_c, image, words, lengths):
        x = torch.cat([m_c[:, None], image], dim=1)
        f2 = F.relu(self.f2(self.cnn(x).flatten(1)))
        f2 = F.dropout(f2, self.dropout, self.training)
        g = self.encoder(words, lengths)
        f3 = F.relu(self.f3(torch.cat([f2, g], dim=1)))
        return self.out(f3 * g)


def question_values(qgn, image, m_p, m_u, words, lengths, beta: float = BETA) -> torch.Tensor:
    """V_Q (15,) of F_Q for one command: the UCB map of eq. (6) from M_p and M_u, with the
    image (1, 3, n, n) at F_Q's size and the command's word vectors."""
    m_c = ucb_map(torch.as_tensor(m_p), torch.as_tensor(m_u), beta)[None]
    return qgn(m_c, image, words, lengths)[0]


def rank_questions(scores: torch.Tensor) -> list[str]:
    """The 15 question labels, best first, for one row of V_Q."""
    order = torch.argsort(scores.flatten(), descending=True).tolist()
    return [D.QUESTIONS[k] for k in order]


# ---------------------------------------------------------------- training data
#: How a mirror image changes a position question (colours and "this" stay).
HORIZONTAL_LABELS = {"left": "right", "right": "left", "upperleft": "upperright",
                     "upperright": "upperleft", "lowerleft": "lowerright", "lowerright": "lowerleft"}
VERTICAL_LABELS = {"upper": "lower", "lower": "upper", "upperleft": "lowerleft",
                   "lowerleft": "upperleft", "upperright": "lowerright", "lowerright": "upperright"}


def question_examples(ds: D.Dataset, ids) -> list[tuple[int, str, list[str]]]:
    """(image, command, valid question labels) from ``question_ambiguous`` and
    ``question_certain`` (whose only label is ``this``) of the images ``ids``."""
    out = []
    for i in ids:
        for kind in ("ambiguous", "certain"):
            for command, labels in ds.questions(kind, i).items():
                out.append((i, command, labels))
    return out


@torch.no_grad()
def heatmap_cache(t2p, ds: D.Dataset, examples, samples: int = 100, seed: int = 0,
                  path=None, progress: bool = True) -> dict[tuple[int, str], tuple]:
    """M_p and M_u (float16, 64x64) from the shipped F_T for each (image, command, ...) of
    ``examples``, computed once with MC dropout and cached in ``path`` (tensors only)."""
    from tqdm import tqdm

    from .hourglass import images_to_tensor
    from .language import CommandBank
    from .uncertainty import mc_dropout_heatmaps
    keys = sorted({(e[0], e[1]) for e in examples})
    cache = read_cache(path, ("m_p", "m_u"))
    todo = [k for k in keys if k not in cache]
    bank, image, tensor = CommandBank(), None, None
    for i, command in tqdm(todo, desc="M_p, M_u", disable=not progress or not todo):
        if i != image:
            image, tensor = i, images_to_tensor([ds.image(i)], t2p.config.input_size)
        w, n = bank.batch([command])
        m_p, m_u = mc_dropout_heatmaps(t2p, tensor, w, n, samples, seed=seed)
        cache[(i, command)] = (m_p.half(), m_u.half())
    if path is not None and todo:
        write_cache(path, cache, ("m_p", "m_u"))
    return cache


def read_cache(path, names) -> dict:
    """{(image, command): (tensor, tensor)} from a cache file of ``write_cache`` (tensors
    and strings only, read with weights_only); {} when there is none."""
    if path is None or not Path(path).exists():
        return {}
    saved = torch.load(path, weights_only=True)
    if not {"images", "commands", *names} <= set(saved):
        return {}
    return {(int(i), c): (a, b) for i, c, a, b in
            zip(saved["images"].tolist(), saved["commands"], saved[names[0]], saved[names[1]])}


def write_cache(path, cache: dict, names) -> None:
    """Write {(image, command): (tensor, tensor)} atomically, the pairs stacked as ``names``."""
    from .train import atomic_save
    items = sorted(cache.items())
    atomic_save({"images": torch.tensor([k[0] for k, _ in items]),
                 "commands": [k[1] for k, _ in items],
                 names[0]: torch.stack([v[0] for _, v in items]),
                 names[1]: torch.stack([v[1] for _, v in items])}, path)


def heatmap_cache_path() -> Path:
    """Where M_p / M_u of the shipped F_T are cached: keyed by its weights' digest, so a
    retrained F_T never reuses stale maps (``IT2P_CACHE`` overrides the folder)."""
    from .weights import manifest
    root = Path(os.environ.get("IT2P_CACHE") or Path.home() / ".cache" / "it2p-lite")
    return root / f"heatmaps-{manifest()['t2p']['sha256'][:12]}.pt"


class QuestionTask:
    """Batches and loss for F_Q: cross-entropy over the 15 questions for every (command,
    valid question) pair, with M_p, M_u from the shipped F_T, mirrored at random (maps,
    image, command words and position labels together). ``progress=False`` hides the bar
    of the M_p / M_u computation (``train.train(..., progress=False)`` passes it on)."""

    def __init__(self, cfg, ds: D.Dataset, model, progress: bool = True):
        from .hourglass import images_to_tensor
        from .language import CommandBank
        from .weights import load_t2p
        self.cfg, self.ds, self.model = cfg, ds, model
        ids = ds.train_ids[: cfg.max_train_images] if cfg.max_train_images else ds.train_ids
        self.train_examples = question_examples(ds, ids)
        test_ids = ds.test_ids[:4] if cfg.max_train_images else ds.test_ids
        self.test_examples = question_examples(ds, test_ids)
        if cfg.question_loss == "pairs":  # the paper: one cross-entropy term per valid question
            self.items = [(i, c, [q]) for i, c, labels in self.train_examples for q in labels]
        elif cfg.question_loss == "any-valid":  # -log of the total probability of the valid ones
            self.items = self.train_examples
        else:
            raise ValueError(f"unknown question_loss {cfg.question_loss!r} (pairs or any-valid)")
        t2p = load_t2p()
        self.maps = heatmap_cache(t2p, ds, self.train_examples + self.test_examples,
                                  path=heatmap_cache_path(), progress=progress)
        size = model.heatmap_size
        all_ids = sorted({i for i, _, _ in self.train_examples + self.test_examples})
        self.images = dict(zip(all_ids, images_to_tensor([ds.image(i) for i in all_ids], size)))
        self.bank = CommandBank()
        self.batch = cfg.images_per_batch * cfg.commands_per_image
        self.steps_per_epoch = max(1, len(self.items) // self.batch)

    def inputs(self, keys, hflips=None, vflips=None):
        """(M_c, image, words, lengths) for a list of (image, command) keys."""
        from .language import mirror_command
        mcs, ims, texts = [], [], []
        for k, (i, c) in enumerate(keys):
            m_p, m_u = self.maps[(i, c)]
            m_c, im = ucb_map(m_p.float(), m_u.float()), self.images[i]
            h = bool(hflips[k]) if hflips is not None else False
            v = bool(vflips[k]) if vflips is not None else False
            if h:
                m_c, im = m_c.flip(-1), im.flip(-1)
            if v:
                m_c, im = m_c.flip(-2), im.flip(-2)
            mcs.append(m_c)
            ims.append(im)
            texts.append(mirror_command(c, h, v) if (h or v) else c)
        w, n = self.bank.batch(texts)
        return torch.stack(mcs), torch.stack(ims), w, n

    def start_epoch(self, rng):
        self.order = rng.permutation(len(self.items))

    def loss(self, step: int, rng) -> torch.Tensor:
        sel = [self.items[j] for j in self.order[step * self.batch:(step + 1) * self.batch]]
        flip = self.cfg.flip
        hf = rng.random(len(sel)) < 0.5 if flip else np.zeros(len(sel), bool)
        vf = rng.random(len(sel)) < 0.5 if flip else np.zeros(len(sel), bool)
        valid = torch.zeros(len(sel), len(D.QUESTIONS), dtype=torch.bool)
        for k, ((_, _, labels), h, v) in enumerate(zip(sel, hf, vf)):
            for q in labels:
                q = HORIZONTAL_LABELS.get(q, q) if h else q
                q = VERTICAL_LABELS.get(q, q) if v else q
                valid[k, D.QUESTIONS.index(q)] = True
        m_c, im, w, n = self.inputs([(i, c) for i, c, _ in sel], hf, vf)
        logits = self.model(m_c, im, w, n)
        chosen = logits.masked_fill(~valid, float("-inf")).logsumexp(1)
        return (logits.logsumexp(1) - chosen).mean()  # = cross-entropy for one label

    @torch.no_grad()
    def evaluate(self) -> float:
        """Share of test commands whose best-scored question is one of their valid ones."""
        self.model.eval()
        hits = 0
        for k in range(0, len(self.test_examples), 256):
            chunk = self.test_examples[k:k + 256]
            scores = self.model(*self.inputs([(i, c) for i, c, _ in chunk]))
            for (_, _, labels), best in zip(chunk, scores.argmax(1).tolist()):
                hits += D.QUESTIONS[best] in labels
        self.model.train()
        return hits / max(1, len(self.test_examples))
