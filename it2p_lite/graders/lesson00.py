"""Graders for lesson 00 (the task and the data): used by the notebook as
``from it2p_lite.graders import lesson00 as checks``.
"""
from __future__ import annotations

import numpy as np

from .. import heatmaps
from .common import _as_float_array, passed, refuse_shortcuts


def check_gaussian_heatmap(fn) -> None:
    """``fn(x, y, size)`` -> the (size, size) ground-truth heatmap M_p^gt of eq. (2): a Gaussian
    of variance 500 px^2 around (x, y) in the 250 px image, peak 1, sampled at the centres
    of a size x size grid (compared with ``heatmaps.gaussian_heatmap``)."""
    fn = refuse_shortcuts(fn, heatmaps.gaussian_heatmap)
    cases = [(125.0, 125.0, 64), (0.0, 0.0, 64), (249.0, 10.0, 64), (100.3, 57.0, 64),
             (60.0, 200.0, 32), (-30.0, 300.0, 16)]
    for x, y, size in cases:
        ref = heatmaps.gaussian_heatmap(x, y, size=size).astype(np.float64)
        got = _as_float_array(fn(x, y, size), f"fn({x}, {y}, {size})")
        assert got.shape == ref.shape, \
            f"fn({x}, {y}, {size}) has shape {got.shape}, expected {ref.shape}"
        err = float(np.abs(got - ref).max())
        if err > 2e-3:
            if np.argmax(got) != np.argmax(ref) and np.argmax(got.T) == np.argmax(ref):
                hint = " (the peak is mirrored: x is the column, y the row)"
            elif got.sum() < 0.8 * ref.sum() or got.sum() > 1.25 * ref.sum():
                hint = (f" (your map sums to {got.sum():.1f}, the reference's to {ref.sum():.1f}: "
                        "is the variance 500 px^2, i.e. std about 22.4 px?)")
            elif abs(got.max() - ref.max()) > 0.05:
                hint = (f" (your peak is {got.max():.3f}, the reference's {ref.max():.3f}: "
                        "exp(-d^2 / (2 variance)) with no normalising factor)")
            else:
                hint = " (check the cell centres: cell k sits at pixel (k + 0.5) * 250 / size - 0.5)"
            raise AssertionError(f"fn({x}, {y}, {size}) differs from the reference by up to "
                                 f"{err:.4f}{hint}")
    passed("gaussian_heatmap matches heatmaps.gaussian_heatmap on 6 targets, incl. corners and off-image")


def check_heatmap_to_pixel(fn) -> None:
    """``fn(heatmap)`` -> (x column, y row) in the 250 px image of the heatmap's highest
    cell (its centre), compared with ``heatmaps.heatmap_argmax``."""
    fn = refuse_shortcuts(fn, heatmaps.heatmap_argmax)
    rng = np.random.default_rng(0)
    maps = [heatmaps.gaussian_heatmap(200, 30), heatmaps.gaussian_heatmap(10, 240), heatmaps.gaussian_heatmap(125, 125),
            heatmaps.gaussian_heatmap(77, 160, size=32), rng.random((64, 64)), rng.random((16, 16))]
    for k, m in enumerate(maps):
        ref = heatmaps.heatmap_argmax(m)
        got = fn(m.copy())
        try:
            gx, gy = (float(v) for v in got)
        except (TypeError, ValueError):
            raise AssertionError(f"fn should return a pair (x, y), got {got!r}") from None
        if abs(gx - ref[0]) > 1e-3 or abs(gy - ref[1]) > 1e-3:
            hint = ""
            if abs(gx - ref[1]) < 1e-3 and abs(gy - ref[0]) < 1e-3:
                hint = " (x and y are swapped: x is the column, y the row)"
            elif abs(abs(gx - ref[0]) - (0.5 * 250 / m.shape[1] - 0.5)) < 1e-2:
                hint = " (off by half a cell: map to the cell's centre, (c + 0.5) * 250 / n - 0.5)"
            raise AssertionError(f"map {k} ({m.shape[0]}x{m.shape[1]}): got ({gx:.2f}, {gy:.2f}), "
                                 f"expected ({ref[0]:.2f}, {ref[1]:.2f}){hint}")
    passed("heatmap_to_pixel maps 6 heatmaps (64, 32 and 16 cells) back to the right pixel")


def check_is_success(fn) -> None:
    """``fn(px, py, x, y)`` -> True when the prediction lies within 20 px of the target at
    256 px image size (coordinates are given at 250 px), like ``heatmaps.is_success``."""
    fn = refuse_shortcuts(fn, heatmaps.is_success)
    cases = [(100, 100, 100, 100), (0, 0, 19.0, 0), (0, 0, 19.5, 0), (0, 0, 19.56, 0),
             (0, 0, 0, 19.8), (50, 50, 63.7, 63.7), (50, 50, 64.1, 64.1), (10, 200, 240, 30),
             (120.0, 80.0, 120.0, 99.0), (120.0, 80.0, 120.0, 100.0)]
    for px, py, x, y in cases:
        ref = heatmaps.is_success(px, py, x, y)
        got = fn(px, py, x, y)
        assert bool(got) == ref, (
            f"fn({px}, {py}, {x}, {y}) returned {got!r}, expected {ref}: the distance is "
            f"{((px - x) ** 2 + (py - y) ** 2) ** 0.5:.2f} px at 250 px; the radius is 20 px "
            f"at 256 px, i.e. {heatmaps.SUCCESS_PX:.2f} px at 250 px")
    passed("is_success agrees with heatmaps.is_success on 10 cases, incl. the 19.53 px edge")
