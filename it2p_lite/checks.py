"""Graders for the lessons' exercises. Each ``check_*`` takes the student's answer,
compares it with the package's reference, and either prints a one-line pass message or
raises ``AssertionError`` saying what is off. ``tests/test_checks_*.py`` prove that every
check passes on the reference answer and fails on a planted wrong one.
"""
from __future__ import annotations


def passed(what: str) -> None:
    print(f"passed: {what}")


# ---- lesson 00: the task and the data
def _as_float_array(a, what):
    import numpy as np
    try:
        return np.asarray(a, dtype=np.float64)
    except (TypeError, ValueError):
        raise AssertionError(f"{what} should be a numeric array, got {type(a).__name__}") from None


def check_gaussian_heatmap(fn) -> None:
    """``fn(x, y, size)`` -> the (size, size) ground-truth heatmap M_p^gt of eq. (2): a Gaussian
    of variance 500 px^2 around (x, y) in the 250 px image, peak 1, sampled at the centres
    of a size x size grid (compared with ``data.gaussian_heatmap``)."""
    import numpy as np

    from . import data as D
    cases = [(125.0, 125.0, 64), (0.0, 0.0, 64), (249.0, 10.0, 64), (100.3, 57.0, 64),
             (60.0, 200.0, 32), (-30.0, 300.0, 16)]
    for x, y, size in cases:
        ref = D.gaussian_heatmap(x, y, size=size).astype(np.float64)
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
    passed("gaussian_heatmap matches data.gaussian_heatmap on 6 targets, incl. corners and off-image")


def check_heatmap_to_pixel(fn) -> None:
    """``fn(heatmap)`` -> (x column, y row) in the 250 px image of the heatmap's highest
    cell (its centre), compared with ``data.heatmap_argmax``."""
    import numpy as np

    from . import data as D
    rng = np.random.default_rng(0)
    maps = [D.gaussian_heatmap(200, 30), D.gaussian_heatmap(10, 240), D.gaussian_heatmap(125, 125),
            D.gaussian_heatmap(77, 160, size=32), rng.random((64, 64)), rng.random((16, 16))]
    for k, m in enumerate(maps):
        ref = D.heatmap_argmax(m)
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
    256 px image size (coordinates are given at 250 px), like ``data.is_success``."""
    from . import data as D
    cases = [(100, 100, 100, 100), (0, 0, 19.0, 0), (0, 0, 19.5, 0), (0, 0, 19.56, 0),
             (0, 0, 0, 19.8), (50, 50, 63.7, 63.7), (50, 50, 64.1, 64.1), (10, 200, 240, 30),
             (120.0, 80.0, 120.0, 99.0), (120.0, 80.0, 120.0, 100.0)]
    for px, py, x, y in cases:
        ref = D.is_success(px, py, x, y)
        got = fn(px, py, x, y)
        assert bool(got) == ref, (
            f"fn({px}, {py}, {x}, {y}) returned {got!r}, expected {ref}: the distance is "
            f"{((px - x) ** 2 + (py - y) ** 2) ** 0.5:.2f} px at 250 px; the radius is 20 px "
            f"at 256 px, i.e. {D.SUCCESS_PX:.2f} px at 250 px")
    passed("is_success agrees with data.is_success on 10 cases, incl. the 19.53 px edge")


# ---- lesson 01: word embeddings
def check_tokenize(fn) -> None:
    """``fn(command)`` -> lower-case alphabetic words, like ``language.tokenize``."""
    from . import language as L
    cases = ["pick up the red block", "Pick up the RED block!", "  pick   up\tthe block \n",
             "pick up the block, on the left.", "the 2nd block from the left", "",
             "don't pick the upper-left one", "PURPLE"]
    for c in cases:
        ref = L.tokenize(c)
        got = fn(c)
        assert isinstance(got, list), f"fn({c!r}) should return a list, got {type(got).__name__}"
        assert got == ref, f"fn({c!r}) returned {got}, expected {ref}"
    passed("tokenize agrees with language.tokenize on 8 commands, incl. punctuation, digits and ''")


def check_cosine_similarity(fn) -> None:
    """``fn(a, b)`` -> the cosine of the angle between two vectors (a float in [-1, 1])."""
    import numpy as np
    rng = np.random.default_rng(1)
    a, b = rng.normal(size=50), rng.normal(size=50)
    cases = [(a, b), (a, 3.0 * a), (a, -a), (5.0 * a, b), (np.array([1.0, 0.0]), np.array([0.0, 2.0])),
             (np.array([3.0, 4.0]), np.array([4.0, 3.0])), (rng.normal(size=300), rng.normal(size=300))]
    for k, (u, v) in enumerate(cases):
        ref = float(u @ v / (np.linalg.norm(u) * np.linalg.norm(v)))
        got = fn(u.copy(), v.copy())
        try:
            got = float(got)
        except (TypeError, ValueError):
            raise AssertionError(f"case {k}: fn should return one number, got {got!r}") from None
        if abs(got - ref) > 1e-5:
            hint = ""
            if abs(got - float(u @ v)) < 1e-5:
                hint = " (that is the plain dot product: divide by both vectors' lengths)"
            raise AssertionError(f"case {k}: got {got:.4f}, expected {ref:.4f}{hint}")
    passed("cosine_similarity is right on 7 pairs, incl. scaled, opposite and orthogonal vectors")


def check_pca_2d(fn) -> None:
    """``fn(X)`` -> (n, 2): the rows of X projected on its two main principal directions
    (X centred first). A column's sign is free."""
    import numpy as np
    rng = np.random.default_rng(2)
    xs = [rng.normal(size=(30, 5)) * np.array([5.0, 2.0, 1.0, 0.5, 0.1]) + 10.0,
          rng.normal(size=(41, 50)) + rng.normal(size=50) * 3]
    for k, x in enumerate(xs):
        xc = x - x.mean(0)
        _, _, vt = np.linalg.svd(xc, full_matrices=False)
        ref = xc @ vt[:2].T
        got = np.asarray(fn(x.copy()), dtype=np.float64)
        assert got.shape == ref.shape, f"case {k}: shape {got.shape}, expected {ref.shape}"
        for j in range(2):
            err = min(np.abs(got[:, j] - ref[:, j]).max(), np.abs(got[:, j] + ref[:, j]).max())
            if err > 1e-4:
                hint = ""
                if abs(got[:, j].mean()) > 1e-3:
                    hint = " (the projected points do not have mean 0: centre X first)"
                raise AssertionError(f"case {k}: component {j + 1} is off by up to {err:.4f} "
                                     f"(signs are ignored){hint}")
    passed("pca_2d matches an SVD of the centred data on 2 sets, up to the sign of each axis")


# ---- lesson 02: the LSTM
def check_lstm_cell(fn) -> None:
    """``fn(x, h, c, w_ih, w_hh, b_ih, b_hh)`` -> (h_t, c_t): one LSTM step with torch's
    gate order (input, forget, cell, output), compared with ``lstm.lstm_cell``."""
    import torch

    from .lstm import lstm_cell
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
    import torch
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
    from torch import nn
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


# ---- lesson 03: the hourglass and Text2Pickup
def check_upsample2x(fn) -> None:
    """``fn(x)`` -> nearest-neighbour 2x upsampling of a (N, C, H, W) tensor: every cell
    becomes a 2 x 2 block of copies, like ``hourglass.upsample2x`` and
    ``F.interpolate(x, scale_factor=2, mode="nearest")``."""
    import torch
    import torch.nn.functional as F

    from .hourglass import upsample2x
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
    import numpy as np
    import torch
    import torch.nn.functional as F

    from . import data as D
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
            if k > 0 and abs(got - float(ref) * n) < 1e-3 * float(ref) * n:
                hint = (f" (that is the sum, the paper's squared norm; the loop takes the mean, "
                        f"{n} times smaller, so the learning rate does not depend on the batch size)")
            elif k > 0 and abs(got - float(ref) ** 0.5) < 1e-5:
                hint = " (that is the root of the mean squared error: leave out the sqrt)"
            elif k > 0 and abs(got - float((pred.detach() - target).abs().mean())) < 1e-5:
                hint = " (that is the mean absolute error: square the differences)"
            elif abs(got - float(swapped)) < 1e-5:
                hint = " (x and y are swapped: x is the column, y the row)"
            else:
                hint = ""
            raise AssertionError(f"case {k} ({len(xs)} heatmaps): loss {got:.6f}, "
                                 f"expected {float(ref):.6f}{hint}")
    passed("heatmap_loss matches F.mse_loss to the Gaussian targets on 4 batches, incl. a perfect prediction")


def check_mirror_example(fn) -> None:
    """``fn(command, x, y, hflip, vflip)`` -> (command', x', y'): the training example as
    the mirrored image shows it. A left-right flip swaps left/right words and sends column
    x to 249 - x; an up-down flip swaps upper/lower words and row y to 249 - y (pixels are
    numbered 0..249). Compared with ``language.mirror_command``."""
    from . import language as L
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


# ---- lesson 04: MC-dropout uncertainty
def check_mean_and_std(fn) -> None:
    """``fn(samples)`` -> (M_p, M_u) over the first axis of a (T, H, W) tensor of T sampled
    heatmaps: the mean (eq. 3) and the square root of the predictive variance
    E[M^2] - M_p^2 (eqs. 4-5), i.e. the standard deviation that divides by T, not T - 1."""
    import torch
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
    import torch

    from .uncertainty import BETA, ucb_map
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
    import numpy as np

    from . import data as D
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


# ---- lesson 05: the UCB map and the question network
def check_qgn_input(fn) -> None:
    """``fn(m_p, m_u, image, beta=2.0)`` -> the 4-channel input T of F_Q (Fig. 4): the UCB map
    M_c = M_p + beta * M_u (eq. 6) as channel 0, the image's red, green and blue channels
    (already resized to the heatmap size) as channels 1-3. Batched: m_p, m_u (N, n, n),
    image (N, 3, n, n) -> (N, 4, n, n), as ``QuestionNet.forward`` builds it."""
    import torch

    from .uncertainty import BETA, ucb_map
    g = torch.Generator().manual_seed(50)
    cases = []
    for n_batch, side, beta in ((1, 64, 2.0), (3, 64, 2.0), (2, 16, 0.5), (1, 8, 0.0), (2, 32, None)):
        m_p = torch.rand(n_batch, side, side, generator=g)
        m_u = torch.rand(n_batch, side, side, generator=g) * 0.3
        image = torch.rand(n_batch, 3, side, side, generator=g)
        cases.append((m_p, m_u, image, beta))
    for k, (m_p, m_u, image, beta) in enumerate(cases):
        b = BETA if beta is None else beta
        ref = torch.cat([ucb_map(m_p, m_u, b)[:, None], image], dim=1)
        call = "fn(m_p, m_u, image)" if beta is None else f"fn(m_p, m_u, image, beta={beta})"
        where = f"case {k}, {call} with N = {m_p.shape[0]}, {m_p.shape[1]}x{m_p.shape[2]} maps"
        args = (m_p.clone(), m_u.clone(), image.clone())
        got = fn(*args) if beta is None else fn(*args, beta)
        try:
            got = torch.as_tensor(got, dtype=ref.dtype)
        except (TypeError, ValueError, RuntimeError):
            raise AssertionError(f"{where}: fn should return a tensor, got {type(got).__name__}") from None
        if got.shape != ref.shape:
            hint = ""
            if got.shape == (ref.shape[0], ref.shape[2], ref.shape[3], 4):
                hint = " (channels go on axis 1, as torch's convolutions expect: (N, 4, n, n))"
            elif tuple(got.shape) == tuple(ref.shape[1:]):
                hint = " (keep the batch axis: (N, 4, n, n))"
            raise AssertionError(f"{where}: shape {tuple(got.shape)}, expected {tuple(ref.shape)}{hint}")
        if torch.allclose(got, ref, atol=1e-5):
            continue
        hint = ""
        if torch.allclose(got[:, :3], image, atol=1e-5):
            hint = " (the UCB map comes first, channel 0, then the image's three channels)"
        elif torch.allclose(got[:, 1:], image, atol=1e-5):
            m_c = got[:, 0]
            if torch.allclose(m_c, m_p, atol=1e-5) and b != 0:
                hint = " (channel 0 is M_p alone: add beta * M_u, eq. 6)"
            elif torch.allclose(m_c, b * m_p + m_u, atol=1e-5):
                hint = " (beta multiplies the uncertainty M_u, not M_p)"
            elif beta is None:
                hint = " (the default beta should be the paper's 2)"
            else:
                hint = " (channel 0 should be M_p + beta * M_u)"
        elif torch.allclose(got[:, 0], ref[:, 0], atol=1e-5):
            hint = " (channels 1-3 should be the image, unchanged and in its R, G, B order)"
        raise AssertionError(f"{where}: differs from the reference by up to "
                             f"{float((got - ref).abs().max()):.3f}{hint}")
    passed("qgn_input stacks M_c = M_p + beta * M_u with the image for 5 batches, incl. beta = 0 "
           "and the default beta = 2")


def check_question_head(fn) -> None:
    """``fn(f2, g, f3_layer, out_layer)`` -> V_Q (N, 15): f3 = ReLU(f3_layer([f2, g])) (the
    image feature first), then V_Q = out_layer(f3 * g), as in ``QuestionNet.forward``."""
    import torch
    import torch.nn.functional as F

    from .questions import QuestionNet
    torch.manual_seed(51)
    nets = [QuestionNet().eval(), QuestionNet(hidden=32).eval()]
    g_ = torch.Generator().manual_seed(52)
    for k, (net, n_batch) in enumerate(zip(nets * 2, (1, 4, 3, 2))):
        hidden = net.f3.out_features
        f2 = torch.relu(torch.randn(n_batch, hidden, generator=g_))
        g = torch.tanh(torch.randn(n_batch, hidden, generator=g_))
        with torch.no_grad():
            ref = net.out(F.relu(net.f3(torch.cat([f2, g], 1))) * g)
            got = fn(f2.clone(), g.clone(), net.f3, net.out)
        where = f"case {k} (N = {n_batch}, hidden size {hidden})"
        try:
            got = torch.as_tensor(got, dtype=ref.dtype).detach()
        except (TypeError, ValueError, RuntimeError):
            raise AssertionError(f"{where}: fn should return a tensor, got {type(got).__name__}") from None
        assert got.shape == ref.shape, \
            f"{where}: V_Q has shape {tuple(got.shape)}, expected {tuple(ref.shape)} (one score per question)"
        if torch.allclose(got, ref, atol=1e-4):
            continue
        with torch.no_grad():
            wrong = {
                " (concatenate [f2, g] in that order: the image feature first)":
                    net.out(F.relu(net.f3(torch.cat([g, f2], 1))) * g),
                " (f3 is followed by a ReLU before the product)":
                    net.out(net.f3(torch.cat([f2, g], 1)) * g),
                " (f3 and g are combined by an element-wise product, not a sum)":
                    net.out(F.relu(net.f3(torch.cat([f2, g], 1))) + g),
                " (multiply f3 by g before the last layer)":
                    net.out(F.relu(net.f3(torch.cat([f2, g], 1)))),
                " (V_Q is the output layer's raw scores: no softmax here, the loss applies it)":
                    F.softmax(ref, dim=1),
            }
        hint = next((h for h, v in wrong.items() if v.shape == got.shape and torch.allclose(got, v, atol=1e-4)), "")
        raise AssertionError(f"{where}: V_Q differs from the reference by up to "
                             f"{float((got - ref).abs().max()):.3f}{hint}")
    passed("question_head gives V_Q = FC(ReLU(FC([f2, g])) * g) for 4 batches and 2 network sizes")


def check_best_valid_question(fn) -> None:
    """``fn(scores, valid)`` -> the label (a string of ``data.QUESTIONS``) with the highest
    score among the labels in ``valid``; ``scores`` is V_Q, 15 numbers in QUESTIONS' order."""
    import torch

    from . import data as D
    g = torch.Generator().manual_seed(53)
    cases = [(torch.randn(15, generator=g), ["left", "right", "purple", "yellow"]),
             (torch.randn(15, generator=g), ["this"]),
             (torch.tensor([5.0] + [0.0] * 13 + [-1.0]), ["middle"]),
             (torch.randn(15, generator=g) - 10.0, ["upperleft", "lowerright"]),
             (torch.arange(15.0), ["this", "red", "middle"])]
    v = torch.randn(15, generator=g)
    valid = [D.QUESTIONS[int(i)] for i in torch.argsort(v)[:3]]  # the three lowest
    cases.append((v, valid))
    best_all = torch.randn(15, generator=g)
    top = D.QUESTIONS[int(best_all.argmax())]
    cases.append((best_all, [q for q in ("blue", "green", "upper", "lower") if q != top][:3]))
    for k, (scores, valid) in enumerate(cases):
        ref = max(valid, key=lambda q: float(scores[D.QUESTIONS.index(q)]))
        got = fn(scores.clone(), list(valid))
        where = f"case {k} (valid: {', '.join(valid)})"
        if not isinstance(got, str):
            hint = " (return the label, e.g. D.QUESTIONS[index])" if isinstance(got, (int, torch.Tensor)) else ""
            raise AssertionError(f"{where}: fn should return a label string, got {got!r}{hint}")
        if got == ref:
            continue
        hint = ""
        if got not in valid:
            if got == D.QUESTIONS[int(scores.argmax())]:
                hint = " (that is the best question overall; keep only the valid ones)"
            else:
                hint = " (that label is not among the valid ones)"
        else:
            lowest = min(valid, key=lambda q: float(scores[D.QUESTIONS.index(q)]))
            notes = (["the first valid label"] if got == valid[0] else []) + \
                (["the lowest-scored valid one"] if got == lowest else [])
            if notes:
                hint = f" (that is {' and '.join(notes)}: take the valid label with the highest score)"
        raise AssertionError(f"{where}: got {got!r}, expected {ref!r}{hint}")
    passed("best_valid_question picks the top-scored valid question in 7 cases, incl. negative scores")


# ---- lesson 06: the interactive loop
def _simulator_cases_for_check():
    """Synthetic (case, question, command, valid) tuples covering every rule of the
    answering simulator (DATASET.md): refusals, colours, position "yes" and position
    answers, incl. the dataset's several-label position fields."""
    import numpy as np

    from . import data as D
    rng = np.random.default_rng(60)
    positions = ["left", "right", "upper", "lower", "middle", "upperleft upper left",
                 "lowerright lower right", "lowerleft", "middle right", "upper upperright right",
                 "upperleft left upper", "left middle"]
    commands = ["pick up the upper block", "pick up the left block", "pick up the green block",
                "pick up the block on the right", "pick up the lower left block",
                "pick up the blue block at the top", "Pick up the YELLOW block!",
                "pick up the block in the middle", "pick up the block"]
    asks = [q for q in D.QUESTIONS if q != "this"]
    out = []
    for k in range(240):
        case = D.SimulatorCase(k, "", float(rng.integers(20, 230)), float(rng.integers(20, 230)),
                               str(rng.choice(D.COLOURS)), positions[k % len(positions)])
        command = commands[int(rng.integers(len(commands)))]
        valid = [str(q) for q in rng.choice(asks, int(rng.integers(2, 6)), replace=False)]
        if k % 3:  # most questions valid, so that the answers get tested
            question = valid[int(rng.integers(len(valid)))]
        else:
            question = asks[int(rng.integers(len(asks)))]
        out.append((case, question, command, valid))
    # the rules one by one, on image 15's case (purple block on the left)
    case = D.SimulatorCase(15, "pick up the upper block", 37.0, 101.0, "purple", "left")
    valid = ["left", "right", "purple", "yellow"]
    for q in ("yellow", "purple", "left", "right", "red", "upper"):
        out.append((case, q, "pick up the upper block", valid))
    out.append((case, "left", "pick up the upper block left", valid))        # the answer repeated
    case2 = D.SimulatorCase(1, "", 50.0, 50.0, "green", "upperleft upper left")
    for q in ("upperleft", "upper", "lowerright", "right", "middle"):
        out.append((case2, q, "pick up the green block", ["upperleft", "upper", "lowerright", "right", "middle"]))
    return out


def check_simulator_answer(fn) -> None:
    """``fn(case, question, command, valid)`` -> the words the simulated person's answer
    appends to ``command`` (a list of str), or None when the simulator refuses the
    question; for colour and position questions (not "This one?"), compared with
    ``simulator.answer``."""
    from . import data as D
    from .simulator import QUESTION_WORDS, answer
    cases = _simulator_cases_for_check()
    counts = {"refused": 0, "colour": 0, "position": 0}
    for k, (case, q, command, valid) in enumerate(cases):
        ans = answer(case, q, command, list(valid))
        ref = None if ans.refused else list(ans.words)
        got = fn(case, q, command, list(valid))
        where = (f"case {k}: {q!r} asked after {command!r} (intended block: {case.colour}, "
                 f"position field {case.position!r}; valid: {', '.join(valid)})")
        if got is not None and not isinstance(got, (list, tuple)):
            hint = " (split it into words: ['upper', 'left'])" if isinstance(got, str) else ""
            raise AssertionError(f"{where}: fn should return a list of words or None, got {got!r}{hint}")
        if got is not None:
            got = list(got)
        if got == ref:
            counts["refused" if ref is None else "colour" if q in D.COLOURS else "position"] += 1
            continue
        hint = ""
        if ref is None and got == []:
            hint = " (a refused question appends nothing: return None, not an empty list)"
        elif ref is None:
            if q not in valid:
                hint = f" ({q!r} is not among the questions valid for this command: the simulator refuses it, return None)"
            else:
                hint = (f" ({q!r} would add {' '.join(QUESTION_WORDS[q])!r}, which the command already says: "
                        "the simulator refuses a question that repeats the command, return None"
                        + ("; compare the words as L.tokenize gives them, lower-case and without punctuation)"
                           if not set(QUESTION_WORDS[q]) & set(command.split()) else ")"))
        elif got is None:
            hint = " (the question is valid and adds something new: the person answers it)"
        elif got == []:
            hint = " (an answer always appends words; return None only for a refused question)"
        elif q in D.COLOURS:
            hint = (f" (a colour question is answered with the intended block's colour, "
                    f"{case.colour!r}, whichever colour was asked)") if got != [case.colour] else ""
        else:
            first = case.position.split()[0]
            if got == case.position.split():
                hint = (f" (the position field can hold several labels, {case.position!r}: "
                        f"the answer says the first one, {first!r})")
            elif got == [q] and len(QUESTION_WORDS[q]) > 1:
                hint = f" (append the label's words: {q!r} is said {' '.join(QUESTION_WORDS[q])!r})"
            elif got == [first] and len(QUESTION_WORDS[first]) > 1:
                hint = f" (append the label's words: {first!r} is said {' '.join(QUESTION_WORDS[first])!r})"
            elif q in case.position.split():
                hint = f" ({q!r} is one of the block's position labels: the answer is yes, and the question's words are appended)"
            elif q not in case.position.split() and got == list(QUESTION_WORDS[q]):
                hint = (f" ({q!r} is not among the block's position labels {case.position.split()}: "
                        f"the person says where it is, {' '.join(QUESTION_WORDS[first])!r})")
        raise AssertionError(f"{where}: got {got!r}, expected {ref!r}{hint}")
    passed(f"simulator answer agrees with simulator.answer on {len(cases)} questions "
           f"({counts['refused']} refused, {counts['colour']} colour and {counts['position']} position answers)")


def _expected_uncertainty_reference(m_p, answer_maps):
    import torch

    from .dialogue import as_mass, near_peak, peak_share
    m_p, answer_maps = torch.as_tensor(m_p).float(), torch.as_tensor(answer_maps).float()
    u = (1 - peak_share(answer_maps)).double()
    raw = (near_peak(answer_maps) * as_mass(m_p[None])[0]).sum(1)
    p = raw / raw.sum() if float(raw.sum()) > 0 else torch.full_like(raw, 1 / len(raw))
    return float((p * u).sum()), p, u, raw


def check_expected_uncertainty(fn) -> None:
    """``fn(m_p, answer_maps)`` -> the look-ahead's expected uncertainty of one question
    (``dialogue.score_maps``): sum over the answers a of p(a) * (1 - peak_share(map_a)),
    with p(a) the share of the current M_p's mass (``as_mass``) within 20 px of map_a's
    peak (``near_peak``), normalised over the answers (equal weights if all are 0)."""
    import numpy as np
    import torch

    from . import data as D
    from .dialogue import peak_share

    def blob(*blocks):
        return torch.from_numpy(sum(w * D.gaussian_heatmap(x, y) for x, y, w in blocks)).float()

    two = blob((60, 60, 1.0), (190, 190, 0.8))
    near_only = blob((60, 60, 1.0))
    yy, xx = np.mgrid[0:64, 0:64]
    near_only[torch.from_numpy(np.hypot(yy - 15, xx - 15) > 12)] = 0.0  # no mass far away
    g = torch.Generator().manual_seed(61)
    noisy = two + 0.05 * torch.randn(64, 64, generator=g)                # negative cells too
    cases = [
        ("two candidates, one answer each", two, torch.stack([blob((60, 60, 1.0)), blob((190, 190, 1.0))])),
        ("two candidates, an answer that leaves both", two,
         torch.stack([blob((60, 60, 1.0)), blob((60, 60, 1.0), (190, 190, 1.0)), blob((120, 200, 1.0))])),
        ("noisy M_p with negative cells", noisy,
         torch.stack([blob((60, 60, 1.0)), blob((190, 190, 0.7), (60, 60, 0.3)), blob((200, 40, 1.0))])),
        ("no M_p mass near any answer's peak", near_only,
         torch.stack([blob((190, 190, 1.0)), blob((200, 40, 1.0), (40, 200, 0.9))])),
        ("one answer", two, blob((190, 190, 1.0), (60, 60, 0.5))[None]),
    ]
    for k, (name, m_p, maps) in enumerate(cases):
        ref, p, u, raw_p = _expected_uncertainty_reference(m_p, maps)
        got = fn(m_p.clone(), maps.clone())
        where = f"case {k} ({name}; {len(maps)} answers)"
        try:
            got = float(got)
        except (TypeError, ValueError, RuntimeError):
            raise AssertionError(f"{where}: fn should return one number, got {got!r}") from None
        if np.isfinite(got) and abs(got - ref) < 1e-4:
            continue
        share = peak_share(maps).double()
        variants = {
            " (weigh each answer by p(a), M_p's mass near that answer's peak, not equally)": float(u.mean()),
            " (the uncertainty of a map is 1 - its peak share, not the peak share)": float((p * share).sum()),
            " (normalise p(a) over the answers so that the weights sum to 1)": float((raw_p * u).sum()),
        }
        raw = (torch.as_tensor(maps).float().flatten(1).clamp_min(0).sum(1)).double()
        variants[" (p(a) comes from the current M_p, not from the answer's own map)"] = float(
            (raw / raw.sum() * u).sum())
        if not np.isfinite(got):
            hint = (" (when M_p has no mass near any answer's peak, give the answers equal weights)"
                    if k == 3 else " (is a sum over zero weights divided by zero?)")
        else:
            hint = next((h for h, v in variants.items() if np.isfinite(v) and abs(got - v) < 1e-4), "")
            if not hint and k == 3:
                hint = " (when M_p has no mass near any answer's peak, give the answers equal weights)"
        raise AssertionError(f"{where}: got {got:.4f}, expected {ref:.4f}{hint}")
    passed("expected_uncertainty agrees with the look-ahead on 5 questions, incl. negative cells "
           "and answers far from M_p")


def _conformal_cases_for_check():
    import numpy as np
    rng = np.random.default_rng(62)
    cases = [(np.array([0.1, 0.2, 0.3, 0.4, 0.5]), np.array([0, 0, 0, 0, 1], bool), 0.8),
             (np.array([0.3, 0.1, 0.3, 0.6, 0.3]), np.array([0, 0, 1, 1, 0], bool), 0.7),  # a tie breaks the bound
             (np.array([0.3, 0.3, 0.3, 0.6]), np.array([0, 0, 1, 1], bool), 0.65),  # ... at the lowest score
             (np.array([0.2, 0.1, 0.4, 0.3]), np.array([1, 0, 0, 0], bool), 0.7),  # unsorted, wrong at 0.2
             (np.array([0.5, 0.5, 0.5]), np.array([0, 0, 0], bool), 0.7),
             (np.array([0.2, 0.4]), np.array([0, 0], bool), 0.9)]                    # too few: always ask
    for n, level in ((20, 0.83), (50, 0.91), (120, 0.97), (37, 0.88), (200, 0.985), (12, 0.74)):
        scores = np.round(rng.random(n) * 0.6, 2)                                 # ties
        wrong = rng.random(n) < np.clip(scores * 1.5 - 0.2, 0, 1)
        cases.append((scores, wrong, level))
    out = []
    for scores, wrong, level in cases:  # leave out exact boundaries: 1 - level is not exact in floats
        n = len(scores)
        if all(abs((j + 1) / (n + 1) - (1 - level)) > 1e-9 for j in range(n + 1)):
            out.append((scores, wrong, level))
    return out


def check_conformal_threshold(fn) -> None:
    """``fn(scores, wrong, level)`` -> tau, the largest calibration score with
    (n * risk(tau) + 1) / (n + 1) <= 1 - level, risk(tau) = (1/n) * #{wrong with score <= tau};
    acting on a score acts on all equal ones; -inf when no tau qualifies (compared with
    ``ask_or_act.conformal_threshold``)."""
    import numpy as np

    from .ask_or_act import conformal_threshold
    cases = _conformal_cases_for_check()
    refs = [conformal_threshold(s, w, level) for s, w, level in cases]
    gots = []
    for k, (scores, wrong, level) in enumerate(cases):
        got = fn(scores.copy(), wrong.copy(), level)
        try:
            gots.append(float(got))
        except (TypeError, ValueError):
            hint = " (return -np.inf when no threshold qualifies: then the robot always asks)" if got is None else ""
            raise AssertionError(f"case {k} (n = {len(scores)}, {int(wrong.sum())} wrong, level {level}): "
                                 f"fn should return one number, got {got!r}{hint}") from None
    same = [g == r or (np.isfinite(r) and abs(g - r) < 1e-9) for g, r in zip(gots, refs)]
    if all(same):
        n_inf = sum(r == -np.inf for r in refs)
        passed(f"conformal_threshold agrees with ask_or_act.conformal_threshold on {len(cases)} calibration "
               f"sets, incl. ties and {n_inf} with no safe threshold")
        return
    hints = {
        " (the bound is (n * risk + 1) / (n + 1) <= 1 - level: the +1 is the finite-sample "
        "correction that makes the guarantee hold)": _threshold_without_correction,
        " (risk(tau) counts the wrong acts over all n calibration commands, not over the acted ones)":
            _threshold_risk_of_acted,
        " (acting on a score acts on every equal score: a tie that breaks the bound rules that "
        "score out)": _threshold_ignoring_ties,
        " (the robot acts when its score is <= tau, not < tau)": _threshold_strict,
    }
    wrong_cases = [k for k, ok in enumerate(same) if not ok]
    k = wrong_cases[0]
    hint = ""
    for h, variant in hints.items():  # the planted error that explains every wrong answer
        vals = [variant(*cases[j]) for j in wrong_cases]
        if all(v == gots[j] for v, j in zip(vals, wrong_cases)):
            hint = h
            break
    if not hint and refs[k] == -np.inf:
        hint = (" (no threshold keeps the bound here, not even the lowest score: return -np.inf, "
                "so that the robot always asks)")
    scores, wrong, level = cases[k]
    raise AssertionError(f"case {k} (n = {len(scores)}, {int(wrong.sum())} wrong, level {level}): "
                         f"got {gots[k]!r}, expected {refs[k]!r}{hint}")


def _threshold_scan(scores, wrong, level, ok):
    """Scanning the distinct scores upwards, the last one before ``ok`` first fails."""
    import numpy as np
    n, best = len(scores), -np.inf
    for t in np.unique(scores):
        if not ok(t, n, 1 - level):
            break
        best = float(t)
    return best


def _threshold_without_correction(scores, wrong, level):
    return _threshold_scan(scores, wrong, level, lambda t, n, a: (wrong & (scores <= t)).sum() / n <= a)


def _threshold_risk_of_acted(scores, wrong, level):
    return _threshold_scan(scores, wrong, level, lambda t, n, a: (
        n * (wrong & (scores <= t)).sum() / max(1, (scores <= t).sum()) + 1) / (n + 1) <= a + 1e-12)


def _threshold_strict(scores, wrong, level):
    return _threshold_scan(scores, wrong, level,
                           lambda t, n, a: ((wrong & (scores < t)).sum() + 1) / (n + 1) <= a + 1e-12)


def _threshold_ignoring_ties(scores, wrong, level):
    """The prefix of the sorted scores, cut between equal scores."""
    import numpy as np
    n, order = len(scores), np.argsort(scores, kind="stable")
    ok = (np.cumsum(wrong[order]) + 1) / (n + 1) <= 1 - level + 1e-12
    last = int(np.flatnonzero(~np.r_[ok, False])[0])
    return float(scores[order][last - 1]) if last else -np.inf

# ---- lesson 07: from pixel to pick
def _cameras():
    from . import robot as R
    return [R.Camera(), R.Camera(height=0.9), R.Camera(x_range=(0.5, 0.7), y_range=(-0.1, 0.3)),
            R.Camera(height=0.4, table_z=-0.2)]


def check_pixel_to_table(fn) -> None:
    """``fn(camera, u, v)`` -> the table point (x, y, z) (a 3-vector, base frame) that pixel
    (u column, v row) sees: the ray K^-1 [u, v, 1], turned into the base frame by
    ``camera.rotation``, from ``camera.position`` to the plane z = ``camera.table_z``
    (compared with ``robot.Camera.pixel_to_table``)."""
    import numpy as np
    pixels = [(124.5, 124.5), (-0.5, -0.5), (249.5, -0.5), (30.0, 200.0), (200.0, 41.0)]
    for c, cam in enumerate(_cameras()):
        for u, v in pixels:
            ref = cam.pixel_to_table(u, v)
            got = _as_float_array(fn(cam, u, v), f"fn(camera {c}, {u}, {v})").reshape(-1)
            assert got.shape == (3,), f"fn(camera {c}, {u}, {v}) should give 3 numbers, got {got.shape}"
            err = float(np.abs(got - ref).max())
            if err < 1e-6:
                continue
            swapped = cam.pixel_to_table(v, u)
            hint = ""
            if np.allclose(got, swapped, atol=1e-6):
                hint = " (u is the column, v the row: [u, v, 1])"
            elif abs(got[2] - cam.table_z) > 1e-6:
                hint = (f" (the point should lie on the table, z = {cam.table_z}; scale the ray "
                        "so that it ends there)")
            else:
                ray = np.linalg.solve(cam.K, [u, v, 1.0])      # still in camera coordinates
                unturned = cam.position + (cam.table_z - cam.position[2]) / ray[2] * ray
                if np.allclose(got, unturned, atol=1e-6):
                    hint = " (turn the ray into the base frame with camera.rotation first)"
            raise AssertionError(f"camera {c}, pixel ({u}, {v}): got {np.round(got, 4)}, "
                                 f"expected {np.round(ref, 4)}{hint}")
    passed("pixel_to_table matches robot.Camera on 4 cameras x 5 pixels, incl. the image's corners")


def check_dls_step(fn) -> None:
    """``fn(J, e, damping)`` -> the damped-least-squares step dq = J^T (J J^T + damping I)^-1 e
    (equivalently (J^T J + damping I)^-1 J^T e) for a task Jacobian J (m x n) and error e (m)."""
    import numpy as np
    rng = np.random.default_rng(7)
    J_sing = rng.normal(size=(5, 7))
    J_sing[4] = J_sing[3]                          # two equal rows: J J^T is singular
    cases = [(rng.normal(size=(5, 7)), rng.normal(size=5), 1e-4),
             (rng.normal(size=(6, 7)), rng.normal(size=6), 0.1),
             (rng.normal(size=(3, 3)), rng.normal(size=3), 0.0),
             (J_sing, rng.normal(size=5), 1e-2),
             (rng.normal(size=(2, 4)), rng.normal(size=2), 5.0)]
    for k, (J, e, lam) in enumerate(cases):
        ref = J.T @ np.linalg.solve(J @ J.T + lam * np.eye(len(e)), e)
        try:
            got = _as_float_array(fn(J.copy(), e.copy(), lam), f"case {k}").reshape(-1)
        except np.linalg.LinAlgError:
            raise AssertionError(f"case {k}: fn raised LinAlgError (singular matrix) with damping "
                                 f"{lam}: that is what the damping is for - add it before inverting") from None
        assert got.shape == (J.shape[1],), \
            f"case {k}: dq should have one entry per joint ({J.shape[1]}), got shape {got.shape}"
        if np.allclose(got, ref, atol=1e-8, rtol=1e-6):
            continue
        hint = ""
        if np.allclose(got, J.T @ e, atol=1e-8):
            hint = " (that is the gradient step J^T e: the inverse of J J^T + damping I is missing)"
        elif lam > 0 and np.allclose(got, J.T @ np.linalg.solve(J @ J.T + lam ** 2 * np.eye(len(e)), e), atol=1e-8):
            hint = " (here damping is added as it is, not squared)"
        elif np.isfinite(got).all() and np.allclose(got, np.linalg.pinv(J) @ e, atol=1e-6):
            hint = " (that is the plain pseudo-inverse: add the damping)"
        raise AssertionError(f"case {k} (J {J.shape[0]}x{J.shape[1]}, damping {lam}): dq differs "
                             f"from the reference by up to {float(np.abs(got - ref).max()):.3g}{hint}")
    passed("dls_step matches J^T (J J^T + damping I)^-1 e in 5 cases, incl. a singular J")


def check_block_follows(fn) -> None:
    """``fn(grippers, k0, block)`` -> (N, 4, 4): the block's pose at each step once it is held.
    ``grippers`` (N, 4, 4) are the gripper's poses, ``k0`` the step the fingers close, and
    ``block`` the block's pose then; the block keeps its pose in the gripper's frame:
    B_k = G_k G_k0^-1 block for k >= k0, and ``block`` before."""
    import numpy as np

    from . import robot as R
    tr = R.pick_trajectory(R.Camera().pixel_to_table(70, 180), steps=6)
    G = np.array([R.frame_pose(q, f"{tr.arm}_gripper") for q in tr.q])
    k0 = int(tr.grasped.argmax())
    blocks = [tr.block[k0]]
    B = np.eye(4)
    B[:3, 3] = G[k0, :3, 3] + [0.01, -0.005, 0.002]
    a = 0.3
    B[:3, :3] = [[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]]
    blocks.append(B)
    for b, block in enumerate(blocks):
        for start in (k0, 0, len(G) - 3):
            ref = np.array([block if k < start else G[k] @ np.linalg.solve(G[start], block)
                            for k in range(len(G))])
            got = _as_float_array(fn(G.copy(), start, block.copy()), f"block {b}, k0 = {start}")
            where = f"block {b}, fingers closing at step {start}"
            assert got.shape == ref.shape, f"{where}: expected shape {ref.shape}, got {got.shape}"
            if np.allclose(got, ref, atol=1e-9):
                continue
            bad = [k for k in range(len(G)) if not np.allclose(got[k], ref[k], atol=1e-9)]
            hint = ""
            if all(k < start for k in bad):
                hint = " (before the grasp the block stays where it is)"
            elif np.allclose(got[-1], np.linalg.solve(G[start], block) @ G[-1], atol=1e-9):
                hint = " (order matters: G_k (G_k0^-1 B), the gripper's pose on the left)"
            elif np.allclose(got[-1][:3, 3], block[:3, 3] + G[-1, :3, 3] - G[start, :3, 3], atol=1e-9):
                hint = (" (the positions move with the gripper but the block must also turn "
                        "with it: use the whole 4x4 poses)")
            raise AssertionError(f"{where}: steps {bad[:5]} differ from the reference{hint}")
    passed("block_follows keeps the block rigidly in the gripper for 2 blocks x 3 grasp steps")
