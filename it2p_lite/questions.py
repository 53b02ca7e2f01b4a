"""The question generation network F_Q (Sec. III-B, Fig. 3): which of the 15 questions to
ask. Its class is ``QuestionGenerationNet``; ``qgn`` is its short name (its weights
``qgn.pt``, ``weights.load_qgn``, ``train qgn``), as ``t2p`` is Text2Pickup's.

Its image input is the UCB map M_c = M_p + beta * M_u of eq. (6) stacked with the image
resized to the heatmap size (4 channels) -> three 3x3 conv + 2x2 max-pool layers
(16, 32, 64 filters) -> FC -> f2. An LSTM over the command gives g; f3 = FC([f2, g]) has
g's size, and the question scores are V_Q = FC(f3 * g), one per question.

Introduced in lesson 05 (``notebooks/05_questions.ipynb``).
"""
from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from . import heatmaps
from .baseline import conv_pool_stack
from .lstm import LSTMEncoder
from .uncertainty import BETA, ucb_map
from .vocabulary import PAPER, Vocabulary


class QuestionGenerationNet(nn.Module):
    """(M_c (N, n_m, n_m), image (N, 3, n_m, n_m), words, lengths) -> V_Q (N, n_q) logits
    (n_q = 15 questions in the paper's ``vocabulary``)."""

    def __init__(self, heatmap_size: int = heatmaps.HEATMAP_SIZE, hidden: int = 256,
                 filters=(16, 32, 64), n_questions: int = len(PAPER), dropout: float = 0.2):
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


def rank_questions(scores: torch.Tensor, vocabulary: Vocabulary = PAPER) -> list[str]:
    """The question labels, best first, for one row of V_Q."""
    order = torch.argsort(scores.flatten(), descending=True).tolist()
    return [vocabulary.labels[k] for k in order]
