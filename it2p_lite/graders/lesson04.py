"""Graders for lesson 04 (MC-dropout uncertainty): used by the notebook as
``from it2p_lite.graders import lesson04 as checks``.
"""
from __future__ import annotations

import numpy as np
import torch

from .. import data as D
from ..uncertainty import BETA, mean_and_std, ucb_map
from .common import passed, refuse_shortcuts


def check_mean_and_std(fn) -> None:
    """``fn(samples)`` -> (M_p, M_u) over the first axis of a (T, H, W) tensor of T sampled
    heatmaps: the mean (eq. 3) and the square root of the predictive variance
    E[M^2] - M_p^2 (eqs. 4-5), i.e. the standard deviation that divides by T, not T - 1."""
    fn = refuse_shortcuts(fn, mean_and_std)
    g = torch.Generator().manual_seed(5)
    cases = [torch.randn(100, 8, 8, generator=g),
             torch.rand(5, 64, 64, generator=g) * 0.5 - 0.1,
             torch.randn(2, 3, 4, generator=g),
             torch.randn(1, 4, 4, generator=g),                 # T = 1: no spread at all
             torch.full((7, 5, 5), 0.37),  # identical samples (E[M^2] - M_p^2 < 0 in float32)
             torch.randn(50, 6, 7, generator=g) * 0.01 + 0.8]    # a small spread on a large mean
    for k, s in enumerate(cases):
        d = s.double()
        ref_p = d.mean(0)
        ref_u = ((d - ref_p) ** 2).mean(0).sqrt()
        out = fn(s.clone())
        assert isinstance(out, (tuple, list)) and len(out) == 2, "fn should return a pair (M_p, M_u)"
        gp, gu = (torch.as_tensor(v).double() for v in out)
        T = s.shape[0]
        assert gp.shape == ref_p.shape and gu.shape == ref_u.shape, (
            f"case {k} (T = {T}): shapes {tuple(gp.shape)} and {tuple(gu.shape)}, expected "
            f"{tuple(ref_p.shape)} for both (average over the T samples, axis 0)")
        if not torch.allclose(gp, ref_p, atol=1e-5):
            raise AssertionError(f"case {k} (T = {T}): M_p is off by up to "
                                 f"{float((gp - ref_p).abs().max()):.2e}: it is the mean over axis 0")
        if torch.isnan(gu).any():
            raise AssertionError(
                f"case {k} (T = {T}): M_u holds NaN"
                + (" (torch.std divides by T - 1, which is 0 for one sample)" if T == 1 else
                   " (rounding can make E[M^2] - M_p^2 slightly negative: clamp it at 0 before the sqrt)"))
        if not torch.allclose(gu, ref_u, atol=2e-4):
            hint = ""
            if T > 1 and torch.allclose(gu, ref_u * (T / (T - 1)) ** 0.5, atol=2e-4):
                hint = " (that is the unbiased std, divided by T - 1: eq. 4 averages over T)"
            elif torch.allclose(gu, ref_u ** 2, atol=2e-4):
                hint = " (that is the variance: M_u is its square root, eq. 5)"
            raise AssertionError(f"case {k} (T = {T}): M_u is off by up to "
                                 f"{float((gu - ref_u).abs().max()):.2e}{hint}")
    passed("mean_and_std gives M_p and M_u on 6 sample sets, incl. T = 1 and identical samples")


def check_ucb_map(fn) -> None:
    """``fn(m_p, m_u, beta=2.0)`` -> M_c = M_p + beta * M_u (eq. 6), like
    ``uncertainty.ucb_map``; called once without beta to test the paper's default."""
    fn = refuse_shortcuts(fn, ucb_map)
    g = torch.Generator().manual_seed(6)
    m_p, m_u = torch.rand(64, 64, generator=g), torch.rand(64, 64, generator=g) * 0.2
    cases = [(m_p, m_u, 2.0), (m_p, m_u, 0.0), (m_p, m_u, 0.5), (m_p, torch.zeros(64, 64), 3.0),
             (torch.rand(8, 8, generator=g) - 0.5, torch.rand(8, 8, generator=g), 10.0), (m_p, m_u, None)]
    for k, (p, u, beta) in enumerate(cases):
        ref = ucb_map(p, u, BETA if beta is None else beta)
        got = fn(p.clone(), u.clone()) if beta is None else fn(p.clone(), u.clone(), beta)
        got = torch.as_tensor(got, dtype=ref.dtype)
        call = "fn(m_p, m_u)" if beta is None else f"fn(m_p, m_u, beta={beta})"
        assert got.shape == ref.shape, f"{call}: shape {tuple(got.shape)}, expected {tuple(ref.shape)}"
        if not torch.allclose(got, ref, atol=1e-5):
            b = BETA if beta is None else beta
            hint = ""
            if torch.allclose(got, b * p + u, atol=1e-5):
                hint = " (beta scales M_p here: it multiplies the uncertainty M_u)"
            elif beta is None:
                hint = f" (the default beta should be the paper's {BETA})"
            elif torch.allclose(got, p - b * u, atol=1e-5):
                hint = " (an upper bound adds the uncertainty)"
            raise AssertionError(f"{call} differs from M_p + beta * M_u by up to "
                                 f"{float((got - ref).abs().max()):.3f}{hint}")
    passed("ucb_map gives M_p + beta * M_u for 6 calls, incl. beta = 0 and the default beta = 2")


def check_success_rate(fn) -> None:
    """``fn(predictions, targets)`` -> the percentage (0-100) of predicted pixels (px, py)
    that lie within 20 px of their target (x, y) at 256 px image size; all coordinates are
    at 250 px, so the radius there is 20 * 250 / 256 = 19.53 px (``data.is_success``)."""
    fn = refuse_shortcuts(fn, D.is_success)
    rng = np.random.default_rng(7)
    t = rng.uniform(0, 250, size=(200, 2))
    ang = rng.uniform(0, 2 * np.pi, 200)
    r = rng.uniform(0, 40, 200)
    p = t + np.stack([r * np.cos(ang), r * np.sin(ang)], 1)
    cases = [([(10.0, 10.0)], [(10.0, 10.0)]),
             ([(0.0, 0.0), (0.0, 0.0)], [(19.0, 0.0), (0.0, 19.8)]),   # 19.8 px: inside at 250, outside at 256
             ([(50.0, 50.0), (200.0, 30.0), (120.0, 80.0)], [(240.0, 240.0), (10.0, 200.0), (120.0, 99.0)]),
             ([tuple(a) for a in p], [tuple(b) for b in t]),
             ([(5.0, 5.0)] * 4, [(5.0, 5.0), (5.0, 24.0), (5.0, 25.0), (24.0, 24.0)])]
    for k, (preds, targets) in enumerate(cases):
        hits = [D.is_success(px, py, x, y) for (px, py), (x, y) in zip(preds, targets)]
        ref = 100.0 * sum(hits) / len(hits)
        got = fn(list(preds), list(targets))
        try:
            got = float(got)
        except (TypeError, ValueError):
            raise AssertionError(f"case {k}: fn should return one number, got {got!r}") from None
        if abs(got - ref) > 1e-6:
            d = np.hypot(*(np.array(preds) - np.array(targets)).T)
            loose = 100.0 * float(np.mean(d < 20.0))
            hint = ""
            if abs(got * 100 - ref) < 1e-6 and ref != 0:
                hint = " (that is a fraction: give a percentage, 0 to 100)"
            elif abs(got - loose) < 1e-6:
                hint = (f" (20 px is the radius at 256 px; the coordinates are at 250 px, "
                        f"where it is {D.SUCCESS_PX:.2f} px)")
            raise AssertionError(f"case {k} ({len(preds)} predictions): {got:.2f}%, expected {ref:.2f}%{hint}")
    passed("success_rate agrees with the 20 px rule on 5 lists, incl. the 19.53 px edge")
