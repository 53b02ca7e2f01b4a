"""The interactive loop of IT2P (Sec. III, Fig. 1): predict M_p and M_u, score the 15
questions with F_Q, ask the best one, append the (simulated) answer to the command, and
run F_T again.

Introduced in lesson 06 (``notebooks/06_interactive.ipynb``).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch

from . import data as D
from .hourglass import images_to_tensor
from .language import CommandBank
from .questions import rank_questions
from .simulator import Answer, answer, extend_command
from .uncertainty import BETA, T_SAMPLES, mc_dropout_heatmaps, ucb_map


class Robot:
    """F_T with MC dropout and F_Q, on one image at a time."""

    def __init__(self, t2p=None, qgn=None, samples: int = T_SAMPLES, seed: int = 0,
                 beta: float = BETA):
        from .weights import load_qgn, load_t2p
        self.t2p = t2p if t2p is not None else load_t2p()
        self._qgn, self._load_qgn = qgn, load_qgn
        self.samples, self.seed, self.beta = samples, seed, beta
        self.bank = CommandBank()
        self._image_id, self._tensors, self._feats = None, None, None

    @property
    def qgn(self):
        """F_Q, loaded on first use (the look-ahead chooser does not need it)."""
        if self._qgn is None:
            self._qgn = self._load_qgn()
        return self._qgn

    def look(self, image) -> None:
        """Set the scene: an RGB uint8 image (H, W, 3)."""
        im = D.to_rgb_uint8(image)
        self.size = (im.shape[1], im.shape[0])
        self._image, self._feats = im, None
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
        """(M_p, M_u) for the current image and ``command`` (eqs. 3-5)."""
        w, n = self.bank.batch([command])
        return mc_dropout_heatmaps(self.t2p, self._tensors[0], w, n, self.samples, seed=self.seed)

    @torch.no_grad()
    def question_scores(self, command: str, m_p, m_u) -> torch.Tensor:
        """V_Q (15,) for the command, from the UCB map of eq. (6)."""
        self.qgn.eval()
        if self._tensors[1] is None:
            self._tensors[1] = images_to_tensor([self._image], self.qgn.heatmap_size)
        w, n = self.bank.batch([command])
        m_c = ucb_map(m_p, m_u, self.beta)[None]
        return self.qgn(m_c, self._tensors[1], w, n)[0]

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
    refused: bool = False  #: the simulator refused a question (invalid or repeating)


def play_one_question(robot: Robot, ds: D.Dataset, case: D.SimulatorCase) -> Episode:
    """The paper's IT2P on one case: ask F_Q's best question once, then pick."""
    valid = ds.questions("ambiguous", case.image).get(case.text, [])
    robot.look(ds.image(case.image))
    m_p, m_u = robot.heatmaps(case.text)
    question = rank_questions(robot.question_scores(case.text, m_p, m_u))[0]
    ep = Episode(case, [question], command=case.text)
    ans = answer(case, question, case.text, valid, pointed=robot.point(m_p))
    ep.answers.append(ans)
    if not ans.ok:
        ep.refused = ans.question != "this"
        ep.point = robot.point(m_p)
        return ep
    if ans.done:  # "This one?" - yes
        ep.point, ep.success = robot.point(m_p), True
        return ep
    ep.command = extend_command(case.text, ans)
    m_p, _ = robot.heatmaps(ep.command)
    ep.point = robot.point(m_p)
    ep.success = D.is_success(*ep.point, case.x, case.y)
    return ep
