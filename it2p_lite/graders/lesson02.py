"""Graders for lesson 02 (the LSTM): used by the notebook as
``from it2p_lite.graders import lesson02 as checks``.
"""
from __future__ import annotations

import torch
from torch import nn

from ..lstm import lstm_cell
from .common import passed, refuse_shortcuts


def check_lstm_cell(fn) -> None:
    """``fn(x, h, c, w_ih, w_hh, b_ih, b_hh)`` -> (h_t, c_t): one LSTM step with torch's
    gate order (input, forget, cell, output), compared with ``lstm.lstm_cell``."""
    fn = refuse_shortcuts(fn, lstm_cell)
    g = torch.Generator().manual_seed(0)
    for n_in, hid, batch in [(5, 3, 4), (50, 8, 2), (7, 4, None)]:
        shape = (batch,) if batch else ()
        w_ih = torch.randn(4 * hid, n_in, generator=g)
        w_hh = torch.randn(4 * hid, hid, generator=g)
        b_ih, b_hh = torch.randn(4 * hid, generator=g), torch.randn(4 * hid, generator=g)
        x = torch.randn(*shape, n_in, generator=g)
        for h, c in [(torch.zeros(*shape, hid), torch.zeros(*shape, hid)),
                     (torch.randn(*shape, hid, generator=g), torch.randn(*shape, hid, generator=g))]:
            rh, rc = lstm_cell(x, h, c, w_ih, w_hh, b_ih, b_hh)
            out = fn(x.clone(), h.clone(), c.clone(), w_ih, w_hh, b_ih, b_hh)
            assert isinstance(out, tuple) and len(out) == 2, "fn should return a pair (h_t, c_t)"
            gh, gc = (torch.as_tensor(v) for v in out)
            assert gh.shape == rh.shape and gc.shape == rc.shape, \
                f"shapes {tuple(gh.shape)}, {tuple(gc.shape)}, expected {tuple(rh.shape)} twice"
            if not torch.allclose(gc, rc, atol=1e-5):
                raise AssertionError(
                    f"c_t is wrong (input {n_in}, hidden {hid}): c_t = sigmoid(f) * c_(t-1) + "
                    "sigmoid(i) * tanh(g), with the 4 * hidden gate rows in the order i, f, g, o")
            if not torch.allclose(gh, rh, atol=1e-5):
                raise AssertionError(f"c_t is right but h_t is wrong (input {n_in}, hidden {hid}): "
                                     "h_t = sigmoid(o) * tanh(c_t)")
    passed("lstm_cell matches lstm.lstm_cell for 3 sizes, batched and not, from zero and random states")


def check_last_valid_state(fn) -> None:
    """``fn(outputs, lengths)`` -> (B, H): for each command b the output at its last real
    word, ``outputs[b, lengths[b] - 1]`` (outputs is (B, L, H), padded at the end)."""
    g = torch.Generator().manual_seed(1)
    for lengths in [[5, 3, 1], [4, 4], [1], [2, 7, 7, 3]]:
        lengths = torch.tensor(lengths)
        out = torch.randn(len(lengths), int(lengths.max()), 6, generator=g)
        ref = torch.stack([out[b, int(n) - 1] for b, n in enumerate(lengths)])
        got = torch.as_tensor(fn(out.clone(), lengths.clone()))
        assert got.shape == ref.shape, f"lengths {lengths.tolist()}: shape {tuple(got.shape)}, " \
                                       f"expected {tuple(ref.shape)}"
        if not torch.allclose(got, ref):
            hint = ""
            if torch.allclose(got, out[:, -1]):
                hint = " (that is the last padded step: shorter commands end earlier)"
            raise AssertionError(f"lengths {lengths.tolist()}: wrong rows picked{hint}")
    passed("last_valid_state picks the last real step for 4 batches, incl. length 1 and no padding")


def check_lstm_param_count(fn) -> None:
    """``fn(embed_dim, hidden)`` -> the number of learnable numbers in a one-layer
    ``torch.nn.LSTM(embed_dim, hidden)`` (weights and both biases)."""
    for e, h in [(50, 256), (50, 32), (1, 1), (300, 128)]:
        ref = sum(p.numel() for p in nn.LSTM(e, h).parameters())
        got = fn(e, h)
        if got != ref:
            hint = ""
            if got == 4 * h * (e + h) + 4 * h:
                hint = " (torch keeps two bias vectors, b_ih and b_hh)"
            elif got in (h * (e + h) + 2 * h, h * (e + h) + h):
                hint = " (there are four gates, each with its own weights)"
            raise AssertionError(f"fn({e}, {h}) = {got}, expected {ref}{hint}")
    passed("lstm_param_count is right for 4 sizes, incl. the encoder's 50 -> 256")
