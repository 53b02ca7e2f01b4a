"""Training tasks, one a network: each gives ``steps_per_epoch``, ``start_epoch(rng)``,
``loss(step, rng)`` and ``evaluate()`` to the loop (``loop.train``), and receives the
networks it needs (F_Q and the grounded chooser learn from the shipped F_T's maps).

- ``PickupTask``: Text2Pickup (eq. 2's MSE to a Gaussian heatmap) and the baseline.
- ``QuestionTask``: F_Q, cross-entropy over the questions (Sec. III-B).
- ``GroundedTask``: the grounded chooser (``interaction.grounded``).

Introduced in lessons 03, 05 and 06.
"""
from __future__ import annotations

import math

import numpy as np
import torch
import torch.nn.functional as F

from .. import data as D
from .. import heatmaps
from .. import language as L
from ..baseline import Baseline, summed_word_vectors
from ..table import unambiguous_accuracy
from ..hourglass import Text2Pickup, images_to_tensor
from ..interaction.grounded import GroundedNet, allowed
from ..interaction.simulator import answered_variants
from ..language import CommandBank
from ..questions import QuestionGenerationNet
from ..uncertainty import ucb_map
from ..vocabulary import PAPER, Vocabulary
from .calibration import split_train_images
from .configs import TrainConfig
from .map_cache import feature_cache, heatmap_cache


def load_images(ds: D.Dataset, ids, size: int) -> torch.Tensor:
    return images_to_tensor([ds.image(i) for i in ids], size)


def heatmap_targets(x, y, size=heatmaps.HEATMAP_SIZE) -> torch.Tensor:
    return torch.from_numpy(heatmaps.gaussian_heatmap(np.asarray(x), np.asarray(y), size))


def build_model(cfg: TrainConfig, vocabulary: Vocabulary = PAPER):
    if cfg.model == "t2p":
        return Text2Pickup(cfg.model_config)
    if cfg.model == "baseline":
        return Baseline(cfg.model_config.input_size)
    if cfg.model == "qgn":
        return QuestionGenerationNet(cfg.model_config.heatmap_size)
    if cfg.model == "chooser":
        return GroundedNet(n_questions=len(vocabulary))
    raise ValueError(f"unknown model {cfg.model!r} (choose t2p, baseline, qgn or chooser)")


# ---------------------------------------------------------------- the loop
class PickupTask:
    """Batches and loss for Text2Pickup (eq. 2) and the baseline: a batch holds a few
    images, each with several of its commands, so the image half runs once per image.
    With ``cfg.answered`` > 0 that share of the commands that can be is trained in one of
    their ``answered_variants`` (an answer's words at the end), the same target."""

    def __init__(self, cfg: TrainConfig, ds: D.Dataset, model, device: str = "cpu"):
        self.cfg, self.ds, self.model, self.device = cfg, ds, model, device
        ids = ds.train_ids[: cfg.max_train_images] if cfg.max_train_images else ds.train_ids
        self.ids = [i for i in ids if ds.commands.get(i)]
        self.images = load_images(ds, self.ids, cfg.model_config.input_size).to(device)
        self.bank = CommandBank()
        self.variants: dict[str, list[str]] = {}  # command -> its answered_variants
        self.steps_per_epoch = math.ceil(len(self.ids) / cfg.images_per_batch)

    def start_epoch(self, rng):
        self.order = rng.permutation(len(self.ids))

    def examples(self, step: int, rng):
        """Step ``step``'s examples of the epoch, mirrored at random: (images (B, 3, n_i, n_i),
        texts, xs, ys: each command's target in 250 px, index: each command's image)."""
        cfg = self.cfg
        sel = self.order[step * cfg.images_per_batch:(step + 1) * cfg.images_per_batch]
        ims, texts, xs, ys, index = [], [], [], [], []
        for k, j in enumerate(sel):
            hflip = cfg.flip and rng.random() < 0.5
            vflip = cfg.flip and rng.random() < 0.5
            im = self.images[j]
            if hflip:
                im = im.flip(-1)
            if vflip:
                im = im.flip(-2)
            ims.append(im)
            cmds = self.ds.commands[self.ids[j]]
            pick = rng.choice(len(cmds), cfg.commands_per_image,
                              replace=len(cmds) < cfg.commands_per_image)
            for p in pick:
                c = cmds[p]
                text = L.mirror_command(c.text, hflip, vflip) if (hflip or vflip) else c.text
                if cfg.answered and rng.random() < cfg.answered:
                    variants = self.variants.get(text)
                    if variants is None:  # once a command (setdefault would work it out each time)
                        variants = self.variants[text] = answered_variants(text)
                    if variants:
                        text = variants[rng.integers(len(variants))]
                texts.append(text)
                xs.append(D.IMAGE_SIZE - 1 - c.x if hflip else c.x)
                ys.append(D.IMAGE_SIZE - 1 - c.y if vflip else c.y)
                index.append(k)
        return torch.stack(ims), texts, xs, ys, index

    def batch(self, step: int, rng):
        """Step ``step``'s batch: (images, words, lengths, index (N,), xs, ys) (``examples``)."""
        ims, texts, xs, ys, index = self.examples(step, rng)
        w, n = self.bank.batch(texts)
        return ims, w.to(self.device), n, torch.tensor(index, device=self.device), xs, ys

    def loss(self, step: int, rng) -> torch.Tensor:
        ims, w, n, index, xs, ys = self.batch(step, rng)
        if self.cfg.model == "t2p":
            heat = self.model(ims, w, n, index)
            return F.mse_loss(heat.float(), heatmap_targets(xs, ys).to(self.device))
        pred = self.model(ims, summed_word_vectors(w, n), index)
        target = torch.tensor(np.stack([xs, ys], 1) / D.IMAGE_SIZE, dtype=torch.float32)
        return F.mse_loss(pred.float(), target.to(self.device))

    def evaluate(self) -> float:
        return unambiguous_accuracy(self.model, self.cfg.model, self.ds)


def build_task(cfg: TrainConfig, ds: D.Dataset, model, progress: bool = True,
               device: str = "cpu", t2p=None, vocabulary: Vocabulary = PAPER, questions=None):
    """The task that trains ``model``; F_Q's and the chooser's need F_T (``t2p``); the
    chooser's can learn another ``vocabulary`` from other ``questions`` lists."""
    if (vocabulary is not PAPER or questions is not None) and cfg.model != "chooser":
        raise ValueError("another vocabulary or question lists: only the chooser learns them")
    if cfg.model in ("qgn", "chooser") and t2p is None:
        raise ValueError(f"training {cfg.model} needs F_T's maps: pass t2p")
    if cfg.model == "qgn":
        return QuestionTask(cfg, ds, model, t2p, progress=progress)
    if cfg.model == "chooser":
        return GroundedTask(cfg, ds, model, t2p, progress=progress, vocabulary=vocabulary,
                            questions=questions)
    return PickupTask(cfg, ds, model, device)



def question_examples(ds: D.Dataset, ids) -> list[tuple[int, str, list[str]]]:
    """(image, command, valid question labels) from ``question_ambiguous`` and
    ``question_certain`` (whose only label is ``this``) of the images ``ids``."""
    out = []
    for i in ids:
        for kind in ("ambiguous", "certain"):
            for command, labels in ds.questions(kind, i).items():
                out.append((i, command, labels))
    return out



class QuestionTask:
    """Batches and loss for F_Q: cross-entropy over the 15 questions for every (command,
    valid question) pair, with M_p, M_u from the shipped F_T, mirrored at random (maps,
    image, command words and position labels together). ``progress=False`` hides the bar
    of the M_p / M_u computation (``training.loop.train(..., progress=False)`` passes it on).
    ``cfg.held_out``: the chooser's training images only (``split_train_images``), so
    that F_Q's settings can be compared on the calibration images
    (``calibration.held_out_choices``)."""

    def __init__(self, cfg, ds: D.Dataset, model, t2p, progress: bool = True):
        self.cfg, self.ds, self.model = cfg, ds, model
        ids = split_train_images(ds)[0] if cfg.held_out else ds.train_ids
        ids = ids[: cfg.max_train_images] if cfg.max_train_images else ids
        self.train_examples = question_examples(ds, ids)
        test_ids = ds.test_ids[:4] if cfg.max_train_images else ds.test_ids
        self.test_examples = question_examples(ds, test_ids)
        if cfg.question_loss == "pairs":  # the paper: one cross-entropy term per valid question
            self.items = [(i, c, [q]) for i, c, labels in self.train_examples for q in labels]
        elif cfg.question_loss == "any-valid":  # -log of the total probability of the valid ones
            self.items = self.train_examples
        else:
            raise ValueError(f"unknown question_loss {cfg.question_loss!r} (pairs or any-valid)")
        self.maps = heatmap_cache(t2p, ds, self.train_examples + self.test_examples,
                                  progress=progress)
        size = model.heatmap_size
        all_ids = sorted({i for i, _, _ in self.train_examples + self.test_examples})
        self.images = dict(zip(all_ids, images_to_tensor([ds.image(i) for i in all_ids], size)))
        self.bank = CommandBank()
        self.batch = cfg.images_per_batch * cfg.commands_per_image
        self.steps_per_epoch = max(1, len(self.items) // self.batch)

    def inputs(self, keys, hflips=None, vflips=None):
        """(M_c, image, words, lengths) for a list of (image, command) keys."""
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
            texts.append(L.mirror_command(c, h, v) if (h or v) else c)
        w, n = self.bank.batch(texts)
        return torch.stack(mcs), torch.stack(ims), w, n

    def start_epoch(self, rng):
        self.order = rng.permutation(len(self.items))

    def loss(self, step: int, rng) -> torch.Tensor:
        sel = [self.items[j] for j in self.order[step * self.batch:(step + 1) * self.batch]]
        flip = self.cfg.flip
        hf = rng.random(len(sel)) < 0.5 if flip else np.zeros(len(sel), bool)
        vf = rng.random(len(sel)) < 0.5 if flip else np.zeros(len(sel), bool)
        valid = torch.zeros(len(sel), len(PAPER), dtype=torch.bool)
        for k, ((_, _, labels), h, v) in enumerate(zip(sel, hf, vf)):
            for q in labels:
                valid[k, PAPER.index(PAPER.mirror(q, bool(h), bool(v)))] = True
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
                hits += PAPER.labels[best] in labels
        self.model.train()
        return hits / max(1, len(self.test_examples))


def targets(command: str, labels, ambiguous: bool, vocabulary: Vocabulary = PAPER) -> torch.Tensor:
    """(n_q,) 0/1: the questions that would settle the case: the valid labels, except
    "This one?" on an ambiguous command (pointing may hit the other block)."""
    t = torch.zeros(len(vocabulary))
    for q in labels:
        if not (q == "this" and ambiguous):
            t[vocabulary.index(q)] = 1.0
    return t


def label_swap(horizontal: bool, vertical: bool, vocabulary: Vocabulary = PAPER) -> torch.Tensor:
    """(n_q,) index of each question's label in the mirrored scene (``vocabulary``)."""
    return torch.tensor([vocabulary.index(vocabulary.mirror(q, horizontal, vertical))
                         for q in vocabulary.labels])


def clear_commands(ds: D.Dataset, i: int, every: int = 1) -> list[str]:
    """The texts of every ``every``-th of image ``i``'s ``Dataset.clear_commands``, once
    each: pointing settles them."""
    return list(dict.fromkeys([c.text for c in ds.clear_commands(i)][::every]))


def chooser_rows(ds: D.Dataset, questions, ids, clear_every: int = 0) -> list[tuple]:
    """(image, command, labels, ambiguous) of each image's question lists
    (``questions(kind, image)``), then, with ``clear_every``, of its ``clear_commands``
    that the lists do not hold, labelled "this"."""
    rows = []
    for i in ids:
        listed = {kind: questions(kind, i) for kind in ("ambiguous", "certain")}
        rows += [(i, c, labels, kind == "ambiguous") for kind, lists in listed.items()
                 for c, labels in lists.items()]
        if clear_every:
            rows += [(i, c, ["this"], False) for c in clear_commands(ds, i, clear_every)
                     if c not in listed["ambiguous"] and c not in listed["certain"]]
    return rows


class GroundedTask:
    """Batches and loss for ``GroundedNet`` in ``loop.train``: -log of the probability
    of the questions that settle the case (module docstring), over the ``question_ambiguous``
    and ``question_certain`` commands of the training images outside the calibration split
    (``split_train_images``); mirrored at random (position labels swapped). With
    ``cfg.clear_every`` = N, every Nth clear ``train_script`` command of those images joins
    them as a case "This one?" settles (``clear_commands``): the lists hold few clear ones.

    ``vocabulary`` and ``questions(kind, image) -> {command: labels}`` (default: the dataset's
    lists, ``ds.questions``) let it learn a vocabulary with more questions (lesson 07)."""

    def __init__(self, cfg, ds: D.Dataset, model, t2p, progress: bool = True,
                 vocabulary: Vocabulary = PAPER, questions=None):
        self.cfg, self.ds, self.model, self.vocabulary = cfg, ds, model, vocabulary
        self.questions = questions if questions is not None else ds.questions
        self.swaps = label_swap(True, False, vocabulary), label_swap(False, True, vocabulary)
        ids = split_train_images(ds)[0]
        ids = ids[: cfg.max_train_images] if cfg.max_train_images else ids
        test_ids = ds.test_ids[:4] if cfg.max_train_images else ds.test_ids
        self.train_rows = chooser_rows(ds, self.questions, ids, cfg.clear_every)
        self.test_rows = chooser_rows(ds, self.questions, test_ids)
        keys = [(i, c) for i, c, _, _ in self.train_rows + self.test_rows]
        maps = heatmap_cache(t2p, ds, keys, progress=progress)
        self.feats = feature_cache(t2p, ds, keys, maps, vocabulary, progress=progress)
        self.batch = cfg.images_per_batch * cfg.commands_per_image
        self.steps_per_epoch = max(1, len(self.train_rows) // self.batch)
        self.train_tensors, self.test_tensors = self.tensors(self.train_rows), self.tensors(self.test_rows)

    def tensors(self, rows):
        f = torch.stack([self.feats[(i, c)][0] for i, c, _, _ in rows])
        g = torch.stack([self.feats[(i, c)][1] for i, c, _, _ in rows])
        t = torch.stack([targets(c, labels, amb, self.vocabulary) for _, c, labels, amb in rows])
        mask = torch.stack([allowed(c, self.vocabulary) for _, c, _, _ in rows])
        return f, g, t, mask

    def start_epoch(self, rng):
        self.order = rng.permutation(len(self.train_rows))

    def loss(self, step: int, rng) -> torch.Tensor:
        rows = torch.as_tensor(self.order[step * self.batch:(step + 1) * self.batch])
        f, g, t, mask = (x[rows] for x in self.train_tensors)
        labels = torch.arange(len(self.vocabulary)).repeat(len(rows), 1)
        if self.cfg.flip:
            for k in range(len(rows)):  # the mirrored scene: the same maps, other position names
                for swap, on in zip(self.swaps, (rng.random() < 0.5, rng.random() < 0.5)):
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
        return float(np.mean([self.vocabulary.labels[b] in labels
                              for b, (_, _, labels, _) in zip(best, self.test_rows)]))
