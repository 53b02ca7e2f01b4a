"""The robot's view of one scene: F_T with MC dropout on one image at a time (eqs. 3-5),
its bottom-up features computed once per image, and the maps of the last commands kept.
The choosers (``choosers``) and the policy (``policy``) read the scene through it.

Introduced in lesson 06 (``notebooks/06_interactive_loop.ipynb``).
"""
from __future__ import annotations

from collections import OrderedDict

import torch

from .. import data as D
from .. import heatmaps
from ..infra.cache import image_digest
from ..hourglass import images_to_tensor
from ..language import CommandBank
from ..uncertainty import T_SAMPLES, mc_dropout_heatmaps
from ..vocabulary import PAPER, Vocabulary
from ..weights import load_t2p
from .maps import augmented_commands, augmented_heatmaps, canonical_commands


MAPS_KEPT = 1024  #: (M_p, M_u) pairs kept (32 KB each): the table's games share them
STATES_KEPT = 4096  #: LSTM states h of commands kept (1 KB each)


class Robot:
    """F_T with MC dropout on one image at a time (``look``, then ``heatmaps``): the lessons'
    path, all T samples through ``uncertainty.mc_dropout_heatmaps``, the last ``maps_kept``
    maps kept (the seeded samples make them a function of the image and the command).
    ``fast.robot.FastRobot`` is the same robot with ``predict``'s fast path."""

    def __init__(self, t2p=None, samples: int = T_SAMPLES, seed: int = 0,
                 vocabulary: Vocabulary = PAPER, maps_kept: int = MAPS_KEPT):
        self.t2p = t2p if t2p is not None else load_t2p()
        self.maps_kept = maps_kept
        self.samples_used = None  #: how many MC samples the last computed maps took
        self.samples, self.seed, self.vocabulary = samples, seed, vocabulary
        self.bank = CommandBank()
        self.image_id = None  #: digest of the image the robot looks at
        self._image, self._inputs, self._feats, self._canonical = None, {}, None, None
        self._maps: OrderedDict = OrderedDict()  # (image digest, command, T, seed) -> (M_p, M_u)
        self._states: OrderedDict = OrderedDict()  # command -> F_T's LSTM state h (hidden,)

    def look(self, image) -> None:
        """Set the scene: an RGB uint8 image (H, W, 3). Looking again at the same image
        keeps its encoding."""
        im = D.to_rgb_uint8(image)
        digest = image_digest(im)  # bytes and shape: the same bytes as 500 x 125 are another image
        if digest == self.image_id:
            return
        self.size = (im.shape[1], im.shape[0])
        self._image, self._feats, self.image_id, self._canonical = im, None, digest, None
        self._new_image()
        self._inputs = {self.t2p.config.input_size: images_to_tensor([im], self.t2p.config.input_size)}


    def _new_image(self) -> None:
        """What a subclass keeps per image is dropped here (the plain robot keeps none)."""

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
        """(M_p, M_u) for the current image and ``command`` (eqs. 3-5), from all T samples
        (``exact`` is for ``FastRobot``, whose early stop may take fewer)."""
        key = self._key(command, exact)
        if key in self._maps:
            self._maps.move_to_end(key)
            return self._maps[key]
        maps = self._computed(command, exact)
        self._maps[key] = maps
        if len(self._maps) > self.maps_kept:
            self._maps.popitem(last=False)
        return maps

    def _key(self, command: str, exact: bool) -> tuple:
        return (self.image_id, command, self.samples, self.seed)

    def _computed(self, command: str, exact: bool):
        w, n = self.words(command)
        self.samples_used = self.samples
        return mc_dropout_heatmaps(self.t2p, self.image_tensor(self.t2p.config.input_size), w, n,
                                   self.samples, seed=self.seed)

    @torch.no_grad()
    def augmented_maps(self, command: str, rows=None) -> torch.Tensor:
        """F_T's maps (1 + questions, 64, 64) of the command and of the command with each
        question's words appended (``maps.augmented_commands``), dropout off, one batch
        (``rows``: the rows a caller needs; the plain robot computes them all)."""
        return augmented_heatmaps(self.t2p, self.features(), self.bank,
                                  augmented_commands(command, self.vocabulary))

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

    def prepare(self, commands: list[str]) -> None:
        """Nothing to do ahead of ``heatmaps`` for the plain robot (``FastRobot`` computes
        several commands' maps in one batch here)."""

    @torch.no_grad()
    def canonical_maps(self) -> torch.Tensor:
        """F_T's maps of "pick up the q block" for each question (once per image)."""
        if self._canonical is None:
            self._canonical = augmented_heatmaps(self.t2p, self.features(), self.bank,
                                                 canonical_commands(self.vocabulary))
        return self._canonical

    def point(self, m_p) -> tuple[float, float]:
        """The pixel of the current image that M_p's argmax maps back to."""
        return heatmaps.heatmap_argmax(m_p.numpy() if hasattr(m_p, "numpy") else m_p, self.size)
