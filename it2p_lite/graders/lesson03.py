"""Graders for lesson 03 (the hourglass and Text2Pickup): used by the notebook as
``from it2p_lite.graders import lesson03 as checks``.
"""
from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F

from .. import data as D
from .. import language as L
from ..hourglass import upsample2x
from .common import first_hint, passed, refuse_shortcuts


def check_upsample2x(fn) -> None:
    """``fn(x)`` -> nearest-neighbour 2x upsampling of a (N, C, H, W) tensor: every cell
    becomes a 2 x 2 block of copies, like ``hourglass.upsample2x`` and
    ``F.interpolate(x, scale_factor=2, mode="nearest")``."""
    fn = refuse_shortcuts(fn, upsample2x)
    g = torch.Generator().manual_seed(3)
    shapes = [(1, 1, 2, 2), (2, 3, 4, 5), (1, 32, 8, 8), (3, 2, 1, 1), (1, 1, 1, 7), (4, 1, 6, 3)]
    for shape in shapes:
        x = torch.randn(*shape, generator=g)
        ref = upsample2x(x)
        got = fn(x.clone())
        try:
            got = torch.as_tensor(got, dtype=ref.dtype)
        except (TypeError, ValueError, RuntimeError):
            raise AssertionError(f"fn should return a tensor, got {type(got).__name__}") from None
        assert tuple(got.shape) == tuple(ref.shape), (
            f"input {shape}: output shape {tuple(got.shape)}, expected {tuple(ref.shape)} "
            "(height and width double, batch and channels stay)")
        if not torch.allclose(got, ref, atol=1e-6):
            hint = ""
            if min(shape[2:]) > 1:
                bil = F.interpolate(x, scale_factor=2, mode="bilinear", align_corners=False)
                if torch.allclose(got, bil, atol=1e-5):
                    hint = " (that is bilinear interpolation: nearest copies each value, it mixes none)"
            if not hint and torch.allclose(got, x.repeat(1, 1, 2, 2), atol=1e-6):
                hint = (" (that tiles the whole map twice; each cell must become a 2 x 2 block: "
                        "repeat_interleave, not repeat)")
            raise AssertionError(f"input {shape}: values differ from nearest 2x upsampling{hint}")
    passed("upsample2x equals nearest 2x upsampling on 6 shapes, incl. 1 x 1 and non-square maps")


def check_heatmap_loss(fn) -> None:
    """``fn(pred, xs, ys)`` -> the training loss: the mean squared difference between the
    predicted heatmaps ``pred`` (N, 64, 64) and the Gaussian targets of ``data.gaussian_heatmap``
    centred on (xs[k], ys[k]) (250 px coordinates), as ``train.train`` computes it. The
    result must be a scalar tensor that carries the gradient back to ``pred``."""
    g = torch.Generator().manual_seed(4)
    cases = [([125.0], [125.0]), ([30.0, 200.0, 77.5], [60.0, 10.0, 249.0]),
             ([0.0, 249.0], [249.0, 0.0]), ([100.0, 100.0, 180.0, 40.0], [20.0, 20.0, 90.0, 240.0])]
    for k, (xs, ys) in enumerate(cases):
        target = torch.from_numpy(D.gaussian_heatmap(np.array(xs), np.array(ys)))
        # the first case is a perfect prediction (loss 0), the others are noisy
        pred = target.clone() if k == 0 else target + 0.3 * torch.randn(target.shape, generator=g)
        pred.requires_grad_(True)
        ref = F.mse_loss(pred.detach(), target)
        got = fn(pred, list(xs), list(ys))
        assert isinstance(got, torch.Tensor), \
            f"case {k}: fn should return a torch tensor (so that it can be back-propagated), " \
            f"got {type(got).__name__}"
        assert got.numel() == 1, f"case {k}: the loss should be one number, got shape {tuple(got.shape)}"
        assert got.requires_grad, f"case {k}: the loss carries no gradient: compute it from pred " \
                                  "with torch operations (no .numpy(), no .detach())"
        got = float(got.detach())
        if abs(got - float(ref)) > 1e-5 * max(1.0, float(ref)):
            n = target.numel()
            swapped = F.mse_loss(pred.detach(), torch.from_numpy(D.gaussian_heatmap(np.array(ys), np.array(xs))))
            hint = first_hint(
                (k > 0 and abs(got - float(ref) * n) < 1e-3 * float(ref) * n,
                 f" (that is the sum, the paper's squared norm; the loop takes the mean, "
                 f"{n} times smaller, so the learning rate does not depend on the batch size)"),
                (k > 0 and abs(got - float(ref) ** 0.5) < 1e-5,
                 " (that is the root of the mean squared error: leave out the sqrt)"),
                (k > 0 and abs(got - float((pred.detach() - target).abs().mean())) < 1e-5,
                 " (that is the mean absolute error: square the differences)"),
                (abs(got - float(swapped)) < 1e-5, " (x and y are swapped: x is the column, y the row)"))
            raise AssertionError(f"case {k} ({len(xs)} heatmaps): loss {got:.6f}, "
                                 f"expected {float(ref):.6f}{hint}")
    passed("heatmap_loss matches F.mse_loss to the Gaussian targets on 4 batches, incl. a perfect prediction")


def check_mirror_example(fn) -> None:
    """``fn(command, x, y, hflip, vflip)`` -> (command', x', y'): the training example as
    the mirrored image shows it. A left-right flip swaps left/right words and sends column
    x to 249 - x; an up-down flip swaps upper/lower words and row y to 249 - y (pixels are
    numbered 0..249). Compared with ``language.mirror_command``."""
    cases = [("pick up the upper left block", 40.0, 30.0, True, False),
             ("pick up the upper left block", 40.0, 30.0, False, True),
             ("pick up the upper left block", 40.0, 30.0, True, True),
             ("pick up the red block", 125.0, 200.0, True, True),
             ("pick up the leftmost block at the bottom", 0.0, 249.0, True, True),
             ("pick up the block on the right", 210.5, 99.0, False, False),
             ("pick up the lower right block which color is blue", 180.0, 170.0, False, True)]
    for command, x, y, hflip, vflip in cases:
        ref = (L.mirror_command(command, hflip, vflip) if (hflip or vflip) else command,
               249.0 - x if hflip else x, 249.0 - y if vflip else y)
        got = fn(command, x, y, hflip, vflip)
        where = f"fn({command!r}, {x}, {y}, hflip={hflip}, vflip={vflip})"
        try:
            gc, gx, gy = got
            gx, gy = float(gx), float(gy)
        except (TypeError, ValueError):
            raise AssertionError(f"{where} should return (command, x, y), got {got!r}") from None
        if L.tokenize(str(gc)) != L.tokenize(ref[0]):
            raise AssertionError(f"{where}: command {gc!r}, expected {ref[0]!r} "
                                 "(language.mirror_command swaps the words of the flipped axis)")
        if abs(gx - ref[1]) > 1e-6 or abs(gy - ref[2]) > 1e-6:
            hint = ""
            if abs(gx - ref[1]) == 1.0 or abs(gy - ref[2]) == 1.0:
                hint = " (off by one: pixels run from 0 to 249, so the mirror of x is 249 - x)"
            elif (hflip != vflip) and abs(gx - ref[2]) < 1e-6 and abs(gy - ref[1]) < 1e-6:
                hint = " (x and y are swapped)"
            elif hflip != vflip:
                hint = " (a left-right flip changes only x, an up-down flip only y)"
            raise AssertionError(f"{where}: target ({gx}, {gy}), expected ({ref[1]}, {ref[2]}){hint}")
    passed("mirror_example rewrites the command and the target for 7 flips, incl. none and both")
