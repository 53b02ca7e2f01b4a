"""The command encoder of eq. (1): an LSTM over the word vectors, last hidden state h.

Introduced in lesson 02 (``notebooks/02_lstm.ipynb``), where the cell is written by hand
and checked against ``torch.nn.LSTM``.
"""
from __future__ import annotations

import torch
from torch import nn


def lstm_cell(x, h, c, w_ih, w_hh, b_ih, b_hh):
    """One LSTM step, h_t = gamma([h_{t-1}, e_t]) of eq. (1), with torch's gate order
    (input, forget, cell, output). Returns (h_t, c_t)."""
    gates = x @ w_ih.T + b_ih + h @ w_hh.T + b_hh
    i, f, g, o = gates.chunk(4, dim=-1)
    c = torch.sigmoid(f) * c + torch.sigmoid(i) * torch.tanh(g)
    h = torch.sigmoid(o) * torch.tanh(c)
    return h, c


def gate_activations(lstm: nn.LSTM, words: torch.Tensor) -> dict[str, torch.Tensor]:
    """The gates of a one-layer ``lstm`` at each word of one command (``words``: (n, E)), from
    h = c = 0, with :func:`lstm_cell`'s equations (eq. 1): {"input", "forget", "output": the
    sigmoid gates, "candidate": tanh(g), "cell": c_t, "hidden": h_t}, each (n, H)."""
    w_ih, w_hh, b_ih, b_hh = lstm.weight_ih_l0, lstm.weight_hh_l0, lstm.bias_ih_l0, lstm.bias_hh_l0
    h = c = torch.zeros(lstm.hidden_size)
    out = {k: [] for k in ("input", "forget", "output", "candidate", "cell", "hidden")}
    with torch.no_grad():
        for x in words:
            i, f, g, o = (x @ w_ih.T + b_ih + h @ w_hh.T + b_hh).chunk(4, dim=-1)
            i, f, g, o = torch.sigmoid(i), torch.sigmoid(f), torch.tanh(g), torch.sigmoid(o)
            c = f * c + i * g
            h = o * torch.tanh(c)
            for k, v in zip(out, (i, f, o, g, c, h)):
                out[k].append(v)
    return {k: torch.stack(v) for k, v in out.items()}


class LSTMEncoder(nn.Module):
    """Word vectors (B, L, 50) with lengths (B,) -> last hidden state h_{n_c} (B, hidden)."""

    def __init__(self, embed_dim: int = 50, hidden: int = 256):
        super().__init__()
        self.hidden = hidden
        self.lstm = nn.LSTM(embed_dim, hidden, batch_first=True)

    def forward(self, words: torch.Tensor, lengths: torch.Tensor) -> torch.Tensor:
        lengths = torch.as_tensor(lengths, dtype=torch.int64).cpu()
        packed = nn.utils.rnn.pack_padded_sequence(words, lengths, batch_first=True,
                                                   enforce_sorted=False)
        _, (h, _) = self.lstm(packed)
        return h[-1]
