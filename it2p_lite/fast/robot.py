"""The robot of ``predict`` and ``bench``: lesson 06's ``Robot`` with the fast path (an early
stop of MC dropout, F_T's folded decoder, several commands in one batch, the augmented maps
computed with the MC samples). No lesson needs it; ``bench --agreement`` measures how often it
decides as the plain robot does."""
from __future__ import annotations

from collections import OrderedDict

import torch

from ..interaction.maps import augmented_commands, augmented_heatmaps, canonical_commands
from ..interaction.robot import MAPS_KEPT, Robot
from ..uncertainty import T_SAMPLES, dropout_masks, mean_and_std
from ..vocabulary import PAPER, Vocabulary

CHUNK = 32  #: rows of F_T's top-down path per pass in ``sample_heat`` (their features stay in cache)
FOLDED_CHUNK = 64  #: the same with a ``decoder`` (its rows take less memory on the way)
AUGMENTED_KEPT = 64  #: commands whose augmented maps are kept for the image (240 KB each)


class FastRobot(Robot):
    """``Robot`` with ``predict``'s and ``bench``'s fast path; the same MC samples (the same
    seeded masks), so the same maps where it takes all T.

    ``early_stop``: None (all T samples), or a rule ``early_stop(robot, command, M_p, M_u,
    samples)`` -> bool (``samples``: the first samples' heatmaps) with an int ``first``: M_p
    and M_u come from the first ``first`` samples when it says the policy's decisions would
    not change with all T (``early_stop.EarlyStop``), else from all T, in ``sample_heat``'s batches.

    ``decoder``: None (``t2p.decode``), or a function ``decoder(feats, h, masks)`` ->
    heatmaps with a ``dtype`` and a ``float32()`` copy that ``sample_heat`` runs the top-down
    rows through (``folded.folded_decoder``: F_T's path folded).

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
        super().__init__(t2p, samples, seed, vocabulary, maps_kept)
        self.augmented_rows = augmented_rows
        self.decoder = decoder
        #: the float32 decoder of the maps an early-stop rule sent back for all T samples
        self.exact_decoder = None if self.decoder is None or self.decoder.dtype == torch.float32 \
            else self.decoder.float32()
        self.early_stop = early_stop
        self._augmented: OrderedDict = OrderedDict()  # (image digest, command) -> maps
        self._masks = None  # (T, seed, the masks of uncertainty.dropout_masks)

    def _new_image(self) -> None:
        self._augmented.clear()

    def _key(self, command: str, exact: bool) -> tuple:
        exact = exact and self.early_stop is not None
        return (self.image_id, command, self.samples, self.seed) + (("exact",) if exact else ())

    def _computed(self, command: str, exact: bool):
        """All T samples (no rule, or ``exact``: its rule reads the maps as they are, not with
        blocks ruled out: ``exclusion``), else the rule's early stop."""
        if self.early_stop is None or exact:
            return super()._computed(command, exact)
        return self._early_stopped(command)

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
        """``Robot.augmented_maps``, kept for the image when ``sample_heat`` computed them with the MC samples; those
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
        (``exact``: through the float32 decoder, where the decoder's precision is bfloat16)."""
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
        chunk = CHUNK if self.decoder is None else FOLDED_CHUNK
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
