"""The interactive loop of IT2P (Sec. III, Fig. 1): predict M_p and M_u, score the 15
questions with F_Q, ask the best one, append the (simulated) answer to the command, and
run F_T again.

Introduced in lesson 06 (``notebooks/06_interactive.ipynb``).
"""
from __future__ import annotations

import hashlib
from collections import OrderedDict
from dataclasses import dataclass, field

import numpy as np
import torch

from . import data as D
from .hourglass import images_to_tensor
from .language import CommandBank
from .simulator import Answer
from .questions import question_values
from .uncertainty import BETA, T_SAMPLES, mc_dropout_heatmaps


class Robot:
    """F_T with MC dropout and F_Q, on one image at a time."""

    MAPS_KEPT = 1024  #: (M_p, M_u) pairs kept (32 KB each): the table's games share them

    def __init__(self, t2p=None, qgn=None, samples: int = T_SAMPLES, seed: int = 0,
                 beta: float = BETA, chooser=None):
        from .weights import load_t2p
        self.t2p = t2p if t2p is not None else load_t2p()
        self._qgn = qgn
        self._chooser = chooser
        self.samples, self.seed, self.beta = samples, seed, beta
        self.bank = CommandBank()
        self._image_id, self._tensors, self._feats, self._canonical = None, None, None, None
        self._maps: OrderedDict = OrderedDict()  # (image digest, command) -> (M_p, M_u)
        self._grounded_last = None

    @property
    def chooser(self):
        """The grounded question chooser (``grounded``), loaded on first use."""
        if self._chooser is None:
            from .weights import load_chooser
            self._chooser = load_chooser()
        return self._chooser

    @torch.no_grad()
    def grounded_scores(self, command: str, m_p, m_u) -> torch.Tensor:
        """The grounded chooser's logits (15,) for the command: F_T's maps of the command
        with each question's words (one batch) and of the 14 canonical commands (once per
        image). The last result is kept: ask-or-act's stopping rule and the question it
        then asks score the same command on the same maps."""
        from .dialogue import augmented_commands, augmented_heatmaps
        from .grounded import canonical_maps, question_features
        last = self._grounded_last
        if last and last[0] == (self._image_id, command) and last[1] is m_p and last[2] is m_u:
            return last[3]
        if self._canonical is None:  # "pick up the red block", ...: once per image
            self._canonical = canonical_maps(self.t2p, self.features(), self.bank)
        heat = augmented_heatmaps(self.t2p, self.features(), self.bank, augmented_commands(command))
        f, g = question_features(command, m_p, m_u, heat, self._canonical)
        self.chooser.eval()
        scores = self.chooser(f[None], g[None])[0]
        self._grounded_last = ((self._image_id, command), m_p, m_u, scores)
        return scores

    @torch.no_grad()
    def combined_scores(self, command: str, m_p, m_u) -> torch.Tensor:
        """F_Q's V_Q and the grounded chooser's logits as a product of experts (15,)."""
        from .grounded import combined_scores
        return combined_scores(self.question_scores(command, m_p, m_u),
                               self.grounded_scores(command, m_p, m_u), command)

    @property
    def qgn(self):
        """F_Q, loaded on first use (the look-ahead chooser does not need it)."""
        if self._qgn is None:
            from .weights import load_qgn
            self._qgn = load_qgn()
        return self._qgn

    def look(self, image) -> None:
        """Set the scene: an RGB uint8 image (H, W, 3). Looking again at the same image
        keeps its encoding."""
        im = D.to_rgb_uint8(image)
        digest = hashlib.sha1(im.tobytes()).hexdigest()
        if digest == self._image_id:
            return
        self.size = (im.shape[1], im.shape[0])
        self._image, self._feats, self._image_id, self._canonical = im, None, digest, None
        self._tensors = [images_to_tensor([im], self.t2p.config.input_size), None]

    @torch.no_grad()
    def features(self):
        """F_T's bottom-up features of the current image (computed once per image)."""
        if self._feats is None:
            self.t2p.eval()
            self._feats = self.t2p.encode_image(self._tensors[0])
        return self._feats

    @torch.no_grad()
    def heatmaps(self, command: str):
        """(M_p, M_u) for the current image and ``command`` (eqs. 3-5). The seeded MC
        samples make them a function of the two, so the last MAPS_KEPT are kept."""
        key = (self._image_id, command, self.samples, self.seed)
        if key in self._maps:
            self._maps.move_to_end(key)
            return self._maps[key]
        w, n = self.bank.batch([command])
        maps = mc_dropout_heatmaps(self.t2p, self._tensors[0], w, n, self.samples, seed=self.seed)
        self._maps[key] = maps
        if len(self._maps) > self.MAPS_KEPT:
            self._maps.popitem(last=False)
        return maps

    @torch.no_grad()
    def question_scores(self, command: str, m_p, m_u) -> torch.Tensor:
        """V_Q (15,) for the command, from the UCB map of eq. (6)."""
        self.qgn.eval()
        if self._tensors[1] is None:
            self._tensors[1] = images_to_tensor([self._image], self.qgn.heatmap_size)
        w, n = self.bank.batch([command])
        return question_values(self.qgn, self._tensors[1], m_p, m_u, w, n, self.beta)

    def point(self, m_p) -> tuple[float, float]:
        """The pixel of the current image that M_p's argmax maps back to."""
        return D.heatmap_argmax(m_p.numpy() if hasattr(m_p, "numpy") else m_p, self.size)


@dataclass
class Episode:
    """One simulator case played out: the questions asked, the answers, the result."""
    case: D.SimulatorCase
    questions: list[str] = field(default_factory=list)
    answers: list[Answer] = field(default_factory=list)
    command: str = ""
    point: tuple[float, float] = (np.nan, np.nan)
    success: bool = False
    refused: bool = False  #: the simulator refused a question (``Answer.refused``)


def play_one_question(robot: Robot, ds: D.Dataset, case: D.SimulatorCase,
                      chooser: str = "learned") -> Episode:
    """The paper's IT2P on one case: ask the best question once ("This one?" included; F_Q's
    by default), append the answer, run F_T again and pick M_p's argmax."""
    from .dialogue import play_dialogue
    return play_dialogue(robot, ds, case, chooser, max_questions=1, stop=False, confirm=True,
                         skip_known=False)
