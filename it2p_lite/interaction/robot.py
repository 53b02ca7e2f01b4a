"""The robot's view of one scene: F_T with MC dropout on one image at a time (eqs. 3-5),
its bottom-up features computed once per image, and the maps of the last commands kept.
The choosers (``choosers``) and the policy (``policy``) read the scene through it.

Introduced in lesson 06 (``notebooks/06_interactive_loop.ipynb``).
"""
from __future__ import annotations

from collections import OrderedDict

import torch

from .. import data as D
from ..infra.cache import image_digest
from ..hourglass import images_to_tensor
from ..language import CommandBank
from ..uncertainty import T_SAMPLES, dropout_masks, mc_dropout_heatmaps, mean_and_std
from ..vocabulary import PAPER, Vocabulary
from ..weights import load_t2p
from .maps import augmented_commands, augmented_heatmaps, canonical_commands


MAPS_KEPT = 1024  #: (M_p, M_u) pairs kept (32 KB each): the table's games share them
CHUNK = 32  #: rows of F_T's top-down path per pass in ``sample_heat`` (their features stay in cache)
FUSED_CHUNK = 64  #: the same with a ``decoder`` (its rows take less memory on the way)
STATES_KEPT = 4096  #: LSTM states h of commands kept (1 KB each)
AUGMENTED_KEPT = 64  #: commands whose augmented maps are kept for the image (240 KB each)


class Robot:
    """F_T with MC dropout on one image at a time (``look``, then ``heatmaps``).

    ``early_stop``: None (the lessons' path: all T samples, ``mc_dropout_heatmaps``), or a
    rule ``early_stop(robot, command, M_p, M_u, samples)`` -> bool (``samples``: the first
    samples' heatmaps) with an int ``first``: M_p and
    M_u come from the first ``first`` samples when it says the policy's decisions would not
    change with all T (``quick.QuickStop``), else from all T, in ``sample_heat``'s batches.

    ``decoder``: None (``t2p.decode``, the lessons' path), or a function
    ``decoder(feats, h, masks)`` -> heatmaps with a ``dtype`` and a ``float32()`` copy that
    ``sample_heat`` runs the top-down rows through (``fast.fused.fused_decoder``: F_T's path
    folded, in ``predict`` and ``bench``).

    ``augmented_rows``: None (all), or a function ``(command, vocabulary)`` -> bool
    (1 + questions,) of the ``augmented_maps`` rows that ``sample_heat`` computes with the MC
    samples (e.g. ``grounded.rows_read``); the rows left out are NaN until a caller asks
    ``augmented_maps`` for them."""

    def __init__(self, t2p=None, samples: int = T_SAMPLES, seed: int = 0,
                 vocabulary: Vocabulary = PAPER, maps_kept: int = MAPS_KEPT, early_stop=None,
                 decoder=None, augmented_rows=None):
        if augmented_rows is not None and not callable(augmented_rows):
            raise TypeError(f"augmented_rows must be None or a function (command, vocabulary) -> "
                            f"bool rows, got {type(augmented_rows).__name__}")
        self.augmented_rows = augmented_rows
        self.t2p = t2p if t2p is not None else load_t2p()
        self.decoder = decoder
        #: the float32 decoder of the maps an early-stop rule sent back for all T samples
        self.exact_decoder = None if self.decoder is None or self.decoder.dtype == torch.float32 \
            else self.decoder.float32()
        self.maps_kept = maps_kept
        self.early_stop = early_stop
        self.samples_used = None  #: how many MC samples the last computed maps took
        self.samples, self.seed, self.vocabulary = samples, seed, vocabulary
        self.bank = CommandBank()
        self.image_id = None  #: digest of the image the robot looks at
        self._image, self._inputs, self._feats, self._canonical = None, {}, None, None
        self._maps: OrderedDict = OrderedDict()  # (image digest, command, T, seed) -> (M_p, M_u)
        self._states: OrderedDict = OrderedDict()  # command -> F_T's LSTM state h (hidden,)
        self._augmented: OrderedDict = OrderedDict()  # (image digest, command) -> maps
        self._masks = None  # (T, seed, the masks of uncertainty.dropout_masks)

    def look(self, image) -> None:
        """Set the scene: an RGB uint8 image (H, W, 3). Looking again at the same image
        keeps its encoding."""
        im = D.to_rgb_uint8(image)
        digest = image_digest(im)  # bytes and shape: the same bytes as 500 x 125 are another image
        if digest == self.image_id:
            return
        self.size = (im.shape[1], im.shape[0])
        self._image, self._feats, self.image_id, self._canonical = im, None, digest, None
        self._augmented.clear()
        self._inputs = {self.t2p.config.input_size: images_to_tensor([im], self.t2p.config.input_size)}

    def image_tensor(self, size: int) -> torch.Tensor:
        """The current image as a (1, 3, size, size) network input (kept per size)."""
        if size not in self._inputs:
            self._inputs[size] = images_to_tensor([self._image], size)
        return self._inputs[size]

    @torch.no_grad()
    def features(self):
        """F_T's bottom-up features of the current image (computed once per image)."""
        if self._feats is None:
            self.t2p.eval()
            self._feats = self.t2p.encode_image(self.image_tensor(self.t2p.config.input_size))
        return self._feats

    def words(self, command: str):
        """(word vectors (1, L, 50), lengths (1,)) of a command."""
        return self.bank.batch([command])

    @torch.no_grad()
    def heatmaps(self, command: str, exact: bool = False):
        """(M_p, M_u) for the current image and ``command`` (eqs. 3-5). The seeded MC
        samples make them a function of the two, so the last ``maps_kept`` are kept.
        ``exact``: all T samples even with an ``early_stop`` rule (its rule reads the
        maps as they are, not with blocks ruled out: ``exclusion``)."""
        exact = exact and self.early_stop is not None
        key = (self.image_id, command, self.samples, self.seed) + (("exact",) if exact else ())
        if key in self._maps:
            self._maps.move_to_end(key)
            return self._maps[key]
        if self.early_stop is None or exact:
            w, n = self.words(command)
            maps = mc_dropout_heatmaps(self.t2p, self.image_tensor(self.t2p.config.input_size), w, n,
                                       self.samples, seed=self.seed)
            self.samples_used = self.samples
        else:
            maps = self._early_stopped(command)
        self._maps[key] = maps
        if len(self._maps) > self.maps_kept:
            self._maps.popitem(last=False)
        return maps

    def _early_stopped(self, command: str):
        """(M_p, M_u) of the first ``early_stop.first`` samples if the rule accepts them,
        else of all T (the same samples as ``heatmaps`` without a rule)."""
        k = min(int(self.early_stop.first), self.samples)
        heat = self.sample_heat(command, 0, k)
        maps = mean_and_std(heat)
        if k < self.samples and not self.early_stop(self, command, *maps, heat):
            if self.exact_decoder is not None:  # a close call: all T samples in float32
                heat = self.sample_heats([command], 0, exact=True)[0]
            else:
                heat = torch.cat([heat, self.sample_heat(command, k)])
            maps, k = mean_and_std(heat), self.samples
        self.samples_used = k
        return maps

    @torch.no_grad()
    def augmented_maps(self, command: str, rows=None) -> torch.Tensor:
        """F_T's maps (1 + questions, 64, 64) of the command and of the command with each
        question's words appended (``maps.augmented_commands``), dropout off, one batch.
        Kept for the image when ``sample_heat`` computed them with the MC samples; those
        are returned if they have every row of ``rows`` (bool (1 + questions,), default
        all; the rows ``augmented_rows`` left out are NaN), else all are computed."""
        kept = self._augmented.get((self.image_id, command))
        if kept is not None:
            self._augmented.move_to_end((self.image_id, command))
            missing = torch.isnan(kept[:, 0, 0])
            if not (missing if rows is None else missing & torch.as_tensor(rows, dtype=torch.bool)).any():
                return kept
        maps = augmented_heatmaps(self.t2p, self.features(), self.bank,
                                  augmented_commands(command, self.vocabulary))
        if kept is not None:
            self._augmented[(self.image_id, command)] = maps
        return maps

    @torch.no_grad()
    def states(self, commands: list[str]) -> torch.Tensor:
        """F_T's LSTM states h (N, hidden) of ``commands`` (eq. 1; each kept once computed)."""
        new = list(dict.fromkeys(c for c in commands if c not in self._states))
        if new:
            self.t2p.eval()
            w, n = self.bank.batch(new)
            for c, h in zip(new, self.t2p.encoder(w, n)):
                self._states[c] = h
        out = torch.stack([self._states[c] for c in commands])  # before anything is evicted
        for c in dict.fromkeys(commands):  # least recently used goes first
            self._states.move_to_end(c)
        while len(self._states) > STATES_KEPT:
            self._states.popitem(last=False)
        return out

    def masks(self) -> list[torch.Tensor]:
        """The dropout masks of the robot's T samples and seed (``uncertainty.dropout_masks``)."""
        if self._masks is None or self._masks[:2] != (self.samples, self.seed):
            self._masks = (self.samples, self.seed, dropout_masks(self.t2p, self.samples, self.seed))
        return self._masks[2]

    @torch.no_grad()
    def sample_heat(self, command: str, start: int = 0, stop: int | None = None) -> torch.Tensor:
        """MC samples ``start:stop`` (of T) of F_T's heatmaps for ``command`` (eq. 3), as
        (stop - start, 64, 64) logits: those of ``heatmaps`` (the same masks), from the
        image's features computed once, in chunks of ``CHUNK`` rows. The first call for a
        command also runs its ``augmented_maps`` in the same batch (kept for the image), and
        the image's first its ``canonical_maps``."""
        return self.sample_heats([command], start, stop)[0]

    @torch.no_grad()
    def sample_heats(self, commands: list[str], start: int = 0, stop: int | None = None,
                     exact: bool = False):
        """``sample_heat`` of several commands on the current image, in one batched pass
        (``exact``: through the float32 decoder, where ``fused`` is bfloat16)."""
        masks = self.masks()
        stop = self.samples if stop is None else stop
        if not 0 <= start < stop <= self.samples:
            raise ValueError(f"samples {start}:{stop} are not within the robot's T = {self.samples}")
        k = stop - start
        h_commands = self.states(list(commands))  # a command that cannot be read raises here
        extra = []  # (command, its augmented rows computed here) not yet kept
        for c in dict.fromkeys(commands):
            if (self.image_id, c) not in self._augmented:
                extra.append((c, self._rows_computed(c)))
        texts = [t for c, rows in extra
                 for t, r in zip(augmented_commands(c, self.vocabulary), rows.tolist()) if r]
        n_aug = len(texts)
        if self._canonical is None:  # the image's first command: its canonical maps too
            texts += canonical_commands(self.vocabulary)
        rows = torch.cat([h_commands.repeat_interleave(k, 0), self.states(texts)]) if texts else \
            h_commands.repeat_interleave(k, 0)
        ones = torch.ones(len(texts), masks[0].shape[1], 1, 1)
        masks = [torch.cat([m[start:stop].repeat(len(commands), 1, 1, 1), ones]) for m in masks]
        feats = self.features()
        decode = self.exact_decoder if exact and self.exact_decoder is not None else self.decoder
        if decode is None:
            decode = lambda f, h, masks: self.t2p.decode(f, h, masks=masks)  # noqa: E731
        chunk = CHUNK if self.decoder is None else FUSED_CHUNK
        at = k * len(commands)  # the MC rows, then the rows without dropout: never one chunk
        heat = torch.cat([decode(feats, rows[i:min(i + chunk, end)], [m[i:min(i + chunk, end)] for m in masks])
                          for begin, end in ((0, at), (at, len(rows))) for i in range(begin, end, chunk)])
        for c, rows in extra:
            maps = heat.new_full((len(rows), *heat.shape[1:]), float("nan"))
            maps[rows] = heat[at:at + int(rows.sum())]
            self._augmented[(self.image_id, c)] = maps
            at += int(rows.sum())
        while len(self._augmented) > AUGMENTED_KEPT:
            self._augmented.popitem(last=False)
        if len(texts) > n_aug:
            self._canonical = heat[at:].clone()
        return [heat[j * k:(j + 1) * k].clone() for j in range(len(commands))]

    def _rows_computed(self, command: str) -> torch.Tensor:
        """(1 + questions,) bool: the augmented rows ``sample_heats`` computes for ``command``."""
        n = len(self.vocabulary.labels)
        if self.augmented_rows is None:
            return torch.ones(n, dtype=torch.bool)
        rows = torch.as_tensor(self.augmented_rows(command, self.vocabulary), dtype=torch.bool)
        if rows.shape != (n,):
            raise ValueError(f"augmented_rows gave {tuple(rows.shape)} rows for {command!r}, "
                             f"expected ({n},)")
        return rows

    @torch.no_grad()
    def prepare(self, commands: list[str]) -> None:
        """Compute and keep (M_p, M_u) of several commands on the current image at once, with
        ``early_stop`` (``heatmaps`` then returns them); a command that cannot be read is left
        for ``heatmaps`` to refuse. Without a rule this does nothing."""
        if self.early_stop is None:
            return
        todo = []
        for c in dict.fromkeys(commands):
            if (self.image_id, c, self.samples, self.seed) in self._maps:
                continue
            try:
                self.bank.batch([c])
            except (TypeError, ValueError):
                continue
            todo.append(c)
        todo = todo[:max(self.maps_kept, 0)]
        if not todo:
            return
        k = min(int(self.early_stop.first), self.samples)
        done, rest = {}, []
        for c, heat in zip(todo, self.sample_heats(todo, 0, k)):
            maps = mean_and_std(heat)
            if k == self.samples or self.early_stop(self, c, *maps, heat):
                done[c] = maps
            else:
                rest.append((c, heat))
        if rest and self.exact_decoder is not None:  # close calls: all T samples in float32
            for (c, _), heat in zip(rest, self.sample_heats([c for c, _ in rest], 0, exact=True)):
                done[c] = mean_and_std(heat)
        elif rest:
            more = self.sample_heats([c for c, _ in rest], k)
            for (c, heat), tail in zip(rest, more):
                done[c] = mean_and_std(torch.cat([heat, tail]))
        for c in todo:
            self._maps[(self.image_id, c, self.samples, self.seed)] = done[c]
        while len(self._maps) > self.maps_kept:
            self._maps.popitem(last=False)

    @torch.no_grad()
    def canonical_maps(self) -> torch.Tensor:
        """F_T's maps of "pick up the q block" for each question (once per image)."""
        if self._canonical is None:
            self._canonical = augmented_heatmaps(self.t2p, self.features(), self.bank,
                                                 canonical_commands(self.vocabulary))
        return self._canonical

    def point(self, m_p) -> tuple[float, float]:
        """The pixel of the current image that M_p's argmax maps back to."""
        return D.heatmap_argmax(m_p.numpy() if hasattr(m_p, "numpy") else m_p, self.size)
