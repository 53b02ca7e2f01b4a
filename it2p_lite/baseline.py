"""The paper's baseline (Sec. IV-D, Fig. 7a): three conv + max-pool layers over the image,
the *sum* of the command's word vectors as its language feature, and a regression of the
target's position p = (x / n_i, y / n_i).

Introduced in lesson 04 (``notebooks/04_uncertainty.ipynb``).
"""
from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn


def conv_pool_stack(cin: int, filters=(16, 32, 64)) -> nn.Sequential:
    """The paper's small CNN (Fig. 3 and Fig. 7a): a 3x3 conv, ReLU and 2x2 max-pool per
    entry of ``filters``."""
    layers = []
    for f in filters:
        layers += [nn.Conv2d(cin, f, 3, padding=1), nn.ReLU(), nn.MaxPool2d(2)]
        cin = f
    return nn.Sequential(*layers)


class Baseline(nn.Module):
    """Image (B, 3, 64, 64) and summed word vectors (B, 50) -> (x, y) in [0, 1]."""

    def __init__(self, input_size: int = 64, filters=(16, 32, 64), hidden: int = 256):
        super().__init__()
        self.cnn = conv_pool_stack(3, filters)
        side = input_size >> len(filters)
        self.fc = nn.Sequential(nn.Linear(filters[-1] * side * side + 50, hidden), nn.ReLU(),
                                nn.Linear(hidden, hidden), nn.ReLU(), nn.Linear(hidden, 2))
        self.input_size = input_size

    def forward(self, images, summed_words, index=None):
        f = self.cnn(images).flatten(1)
        if index is not None:
            f = f[index]
        return torch.sigmoid(self.fc(torch.cat([f, summed_words], dim=1)))


def summed_word_vectors(words: torch.Tensor, lengths: torch.Tensor) -> torch.Tensor:
    """e_s = sum_k e_k over each command's words (padding is zero): (B, L, 50) -> (B, 50)."""
    del lengths  # padded positions are zero vectors
    return words.sum(dim=1)


def baseline_loss(pred, target):
    return F.mse_loss(pred, target)
