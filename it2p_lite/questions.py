"""The question network F_Q (Sec. III-B, Fig. 4): which of the 15 questions to ask.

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

from . import data as D
from .lstm import LSTMEncoder


class QuestionNet(nn.Module):
    """(M_c (N, n_m, n_m), image (N, 3, n_m, n_m), words, lengths) -> V_Q (N, 15) logits."""

    def __init__(self, heatmap_size: int = D.HEATMAP_SIZE, hidden: int = 256,
                 filters=(16, 32, 64), n_questions: int = len(D.QUESTIONS), dropout: float = 0.2):
        super().__init__()
        layers, cin = [], 4
        for f in filters:
            layers += [nn.Conv2d(cin, f, 3, padding=1), nn.ReLU(), nn.MaxPool2d(2)]
            cin = f
        self.cnn = nn.Sequential(*layers)
        side = heatmap_size >> len(filters)
        self.f2 = nn.Linear(cin * side * side, hidden)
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


def rank_questions(scores: torch.Tensor) -> list[str]:
    """The 15 question labels, best first, for one row of V_Q."""
    order = torch.argsort(scores.flatten(), descending=True).tolist()
    return [D.QUESTIONS[k] for k in order]
