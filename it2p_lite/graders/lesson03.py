"""Graders for lesson 03 (the hourglass and Text2Pickup): used by the notebook as
``from it2p_lite.graders import lesson03 as checks``.
"""
from __future__ import annotations

import copy

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from .. import heatmaps
from .. import language as L
from ..table import case_set, score, t2p_predictions
from ..hourglass import ModelConfig, Residual, Text2Pickup, upsample2x
from ..settings import fast_mode
from ..training.configs import TrainConfig
from ..training.tasks import PickupTask
from .common import first_hint, passed, refuse_shortcuts


def check_upsample2x(fn) -> None:
    """``fn(x)`` -> nearest-neighbour 2x upsampling of a (N, C, H, W) tensor: every cell
    becomes a 2 x 2 block of copies, like ``hourglass.upsample2x`` and
    ``F.interpolate(x, scale_factor=2, mode="nearest")``."""
    fn = refuse_shortcuts(fn, upsample2x, F.interpolate)  # the lesson asks for it by hand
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
    predicted heatmaps ``pred`` (N, 64, 64) and the Gaussian targets of ``heatmaps.gaussian_heatmap``
    centred on (xs[k], ys[k]) (250 px coordinates), as ``training.loop.train`` computes it. The
    result must be a scalar tensor that carries the gradient back to ``pred``."""
    g = torch.Generator().manual_seed(4)
    cases = [([125.0], [125.0]), ([30.0, 200.0, 77.5], [60.0, 10.0, 249.0]),
             ([0.0, 249.0], [249.0, 0.0]), ([100.0, 100.0, 180.0, 40.0], [20.0, 20.0, 90.0, 240.0])]
    for k, (xs, ys) in enumerate(cases):
        target = torch.from_numpy(heatmaps.gaussian_heatmap(np.array(xs), np.array(ys)))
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
            swapped = F.mse_loss(pred.detach(), torch.from_numpy(heatmaps.gaussian_heatmap(np.array(ys), np.array(xs))))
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


# ---------------------------------------------------------------- the core, written by the student
def _randomised(module: nn.Module, seed: int) -> nn.Module:
    """``module`` with random weights and batch-norm statistics (none left at 1 or 0, so
    that a layer left out or taken in another order shows), in eval mode."""
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for name, t in module.state_dict().items():
            if t.is_floating_point():
                r = torch.rand(t.shape, generator=g)
                if t.dim() > 1:  # uniform, variance 1 / fan-in: the signal keeps its size
                    t.copy_((2 * r - 1) * (3 / (t[0].numel())) ** 0.5)
                else:
                    t.copy_(0.5 + r if name.endswith(("running_var", "weight")) else r - 0.5)
    return module.eval()


def _residual_variants(ref: Residual, x: torch.Tensor) -> list[tuple[torch.Tensor, str]]:
    """What the likely mistakes compute, with their hints."""
    def relu(t):
        return F.relu(t)
    skip = ref.skip(x)
    inner = ref.conv2(relu(ref.bn2(ref.conv1(relu(ref.bn1(x))))))
    post = relu(ref.bn2(ref.conv2(relu(ref.bn1(ref.conv1(x)))))) if ref.conv1.in_channels == ref.conv2.in_channels else None
    out = [(inner, " (the skip is missing: the module returns x + g(x), or its 1x1 projection + g(x))"),
           (relu(inner + skip), " (a ReLU after the addition: the pre-activation module adds and stops there)"),
           (ref.conv2(ref.bn2(relu(ref.conv1(ref.bn1(relu(x)))))) + skip,
            " (ReLU before batch norm: the order is batch norm, then ReLU, then the convolution)"),
           (inner + ref.skip(relu(ref.bn1(x))),
            " (the skip adds the normalised, activated x: it must carry x itself, untouched)")]
    if post is not None:
        out.append((post + skip, " (that is the post-activation order conv -> norm -> ReLU: here "
                                 "norm and ReLU come before each convolution)"))
    out.append((ref.conv2(ref.bn2(ref.conv1(ref.bn1(x)))) + skip,
                " (the ReLUs are missing: batch norm -> ReLU -> convolution, twice)"))
    return out


def check_residual(cls) -> None:
    """``cls(cin, cout)`` -> a pre-activation residual module with the parameters of
    ``hourglass.Residual`` (bn1, conv1, bn2, conv2, skip: a 1x1 convolution when cin != cout);
    loaded with the same weights, it must compute the same as the package's, in train and
    eval mode."""
    if cls is Residual:
        raise AssertionError("this is the package's hourglass.Residual itself: the exercise is "
                             "to write it yourself")
    for cin, cout, seed in ((32, 32, 0), (33, 32, 1), (4, 8, 2), (6, 3, 3)):
        torch.manual_seed(seed)
        ref = _randomised(Residual(cin, cout), seed)
        mine = cls(cin, cout)
        assert isinstance(mine, nn.Module), f"cls({cin}, {cout}) should be an nn.Module"
        if isinstance(mine, Residual):
            raise AssertionError("your module is (a subclass of) the package's hourglass.Residual: "
                                 "write its layers and forward yourself")
        want = {k: tuple(v.shape) for k, v in ref.state_dict().items()}
        have = {k: tuple(v.shape) for k, v in mine.state_dict().items()}
        if want != have:
            missing, extra = sorted(set(want) - set(have)), sorted(set(have) - set(want))
            wrong = sorted(k for k in set(want) & set(have) if want[k] != have[k])
            hint = first_hint(
                (any(k.startswith("skip") for k in missing) and cin != cout,
                 " (when cin != cout the skip is nn.Conv2d(cin, cout, 1, bias=False))"),
                (any(k.startswith("skip") for k in extra) and cin == cout,
                 " (when cin == cout the skip is nn.Identity(): no parameters)"),
                (any(k.endswith("bias") and k.startswith("conv") for k in extra),
                 " (the convolutions have bias=False: the batch norm after them shifts anyway)"),
                (any(k.startswith("bn2") for k in wrong),
                 " (bn2 normalises conv1's output: cout channels)"))
            raise AssertionError(f"Residual({cin}, {cout}): parameters differ from the package's: "
                                 f"missing {missing}, unexpected {extra}, other shapes {wrong}{hint}")
        mine.load_state_dict(ref.state_dict())
        g = torch.Generator().manual_seed(10 + seed)
        x = torch.randn(2, cin, 8, 6, generator=g)
        run = refuse_shortcuts(lambda m, t: m(t), Residual.forward)
        for mode in ("eval", "train"):
            ref.train(mode == "train")
            mine.train(mode == "train")
            with torch.no_grad():
                want_y = ref(x.clone())
                try:
                    got = run(mine, x.clone())
                except NotImplementedError:
                    raise AssertionError(f"{cls.__name__}.forward is still the release's stub (it "
                                         "raises NotImplementedError): write the forward pass") from None
                except RuntimeError as e:
                    said = (str(e).splitlines() or [type(e).__name__])[0][:160]
                    raise AssertionError(f"Residual({cin}, {cout}) failed on a {tuple(x.shape)} input: "
                                         f"{said} (is the skip a 1x1 convolution when the channels "
                                         "change?)") from None
                if not isinstance(got, torch.Tensor) or tuple(got.shape) != tuple(want_y.shape):
                    raise AssertionError(f"Residual({cin}, {cout}): output shape "
                                         f"{tuple(getattr(got, 'shape', ()))}, expected {tuple(want_y.shape)}")
                if not torch.allclose(got, want_y, atol=1e-4, rtol=1e-4):
                    hint = first_hint(*((tuple(v.shape) == tuple(got.shape) and torch.allclose(got, v, atol=1e-4, rtol=1e-4), h)
                                        for v, h in _residual_variants(ref, x)))
                    raise AssertionError(f"Residual({cin}, {cout}) in {mode} mode: outputs differ from "
                                         f"the package's with the same weights{hint}")
    passed("your residual module equals hourglass.Residual with the same weights, with and "
           "without the 1x1 skip, in train and eval mode")


def _hourglass_variant(m: Text2Pickup, images, h, skip=True, film=True, view="rows",
                       first="features", up="nearest", fine=True, film_gain="1+g"):
    """F_T's forward (eval mode) with one of the likely mistakes switched in."""
    def up2(t):
        return upsample2x(t) if up == "nearest" else F.interpolate(t, scale_factor=2, mode="bilinear")
    x = m.stem(images)
    feats = []
    for sk, down in zip(m.skips, m.downs):
        feats.append(sk(x))
        x = down(F.max_pool2d(x, 2))
    x = m.bottom(x)
    n = h.shape[0]
    for d in reversed(range(m.config.depth)):
        s = m.map_sizes[d]
        if m.films is not None and film:
            g, b = m.films[d](h).chunk(2, dim=-1)
            gain = (1 + g) if film_gain == "1+g" else g
            x = x * gain[:, :, None, None] + b[:, :, None, None]
        t = m.text_maps[d](h).view(n, 1, s, s)
        if view == "columns":
            t = t.transpose(2, 3)
        x = m.fuse[d](torch.cat([x, t] if first == "features" else [t, x], dim=1))
        if d > 0:
            x = up2(x) + (feats[d] if skip else 0)
    out = up2(m.head(x))
    return (out + m.fine(feats[0]) if fine else out)[:, 0]


def check_hourglass(fn) -> None:
    """``fn(model, images, h)`` -> F_T's heatmap logits (N, n_m, n_m) for N images and N
    command states h (N, hidden), computed from ``model``'s own layers in eval mode: the
    bottom-up path with a skip branch at each scale, then before each upsampling h mapped to
    an s x s map (and FiLM, where the config has it), concatenated, fused; nearest 2x up, plus
    the skip. Compared with ``Text2Pickup.decode(encode_image(...))``."""
    fn = refuse_shortcuts(fn, Text2Pickup.forward, Text2Pickup.encode_image, Text2Pickup.decode)
    configs = [ModelConfig(input_size=32, heatmap_size=32, channels=8, depth=3, lstm_hidden=12, film=False),
               ModelConfig(input_size=32, heatmap_size=32, channels=8, depth=3, lstm_hidden=12, film=True),
               ModelConfig(input_size=16, heatmap_size=16, channels=4, depth=2, lstm_hidden=6, film=True)]
    for k, cfg in enumerate(configs):
        torch.manual_seed(k)
        m = _randomised(Text2Pickup(cfg), 20 + k)
        g = torch.Generator().manual_seed(30 + k)
        images = torch.rand(3, 3, cfg.input_size, cfg.input_size, generator=g)
        h = torch.randn(3, cfg.lstm_hidden, generator=g)
        with torch.no_grad():
            want = m.decode(m.encode_image(images), h)
            what = f"config {k} (side {cfg.input_size}, depth {cfg.depth}, FiLM {'on' if cfg.film else 'off'})"
            try:
                got = fn(m, images.clone(), h.clone())
            except RuntimeError as e:
                raise AssertionError(
                    f"{what}: your forward failed: {str(e).splitlines()[0][:160]} (at step d the "
                    "features have side model.map_sizes[d]: the command map is fused there, "
                    "before the upsampling, then x is upsampled and the skip of the new side "
                    "added)") from None
            if not isinstance(got, torch.Tensor) or tuple(got.shape) != tuple(want.shape):
                shape = tuple(getattr(got, "shape", ()))
                raise AssertionError(f"{what}: output shape {shape}, expected {tuple(want.shape)} "
                                     "(N heatmaps: drop the channel axis of the last map)")
            if not torch.allclose(got, want, atol=1e-4, rtol=1e-4):
                variants = [(dict(skip=False), " (no skip branch: after each upsampling add the "
                             "skip branch of that side)"),
                            (dict(view="columns"), " (the command map is transposed: "
                             "view(n, 1, s, s) fills it row by row)"),
                            (dict(first="map"), " (the command map comes after the features: "
                             "torch.cat([x, map], dim=1), as the fuser's weights expect)"),
                            (dict(up="bilinear"), " (that is bilinear upsampling: nearest copies "
                             "each cell into a 2 x 2 block)"),
                            (dict(fine=False), " (the finest skip is missing: add model.fine of "
                             "the first skip branch to the upsampled head)"),
                            (dict(film=False), " (FiLM is missing: this config has it, "
                             "x * (1 + gain) + bias before each fusion)"),
                            (dict(film_gain="g"), " (FiLM scales by 1 + gain, not by gain)")]
                hint = first_hint(*((torch.allclose(got, _hourglass_variant(m, images, h, **v),
                                                    atol=1e-4, rtol=1e-4), hint)
                                    for v, hint in variants))
                raise AssertionError(f"{what}: heatmaps differ from the package's forward with "
                                     f"the same weights{hint}")
    passed("your hourglass forward equals Text2Pickup's on 3 configurations, with FiLM and "
           "without")


def training_batches(ds, images: int = 16, epochs: int = 1, seed: int = 0, images_per_batch: int = 4,
                     commands_per_image: int = 16, flip: bool = True) -> list[tuple]:
    """The batches ``training.loop.train`` would draw from the first ``images`` training images:
    a list of (images, words, lengths, index, xs, ys), mirrored at random (``PickupTask.batch``)."""
    cfg = TrainConfig(max_train_images=images, images_per_batch=images_per_batch,
                      commands_per_image=commands_per_image, flip=flip)
    task = PickupTask(cfg, ds, None)
    out = []
    for epoch in range(epochs):
        rng = np.random.default_rng([seed, epoch])
        task.start_epoch(rng)
        out += [task.batch(s, rng) for s in range(task.steps_per_epoch)]
    return out


def _reference_training(model, batches, lr, zero_grad=True, once=True, train_mode=True,
                        reduce="mean", swap=False):
    """The loop of the exercise, with one of the likely mistakes switched in."""
    if train_mode:
        model.train()
    opt = torch.optim.Adam(model.parameters(), lr=lr)
    history = []
    for ims, words, lengths, index, xs, ys in batches:
        if not once:
            opt = torch.optim.Adam(model.parameters(), lr=lr)
        heat = model(ims, words, lengths, index)
        target = torch.from_numpy(heatmaps.gaussian_heatmap(np.asarray(ys if swap else xs),
                                                     np.asarray(xs if swap else ys)))
        loss = ((heat - target) ** 2).mean() if reduce == "mean" else ((heat - target) ** 2).sum()
        if zero_grad:
            opt.zero_grad()
        loss.backward()
        opt.step()
        history.append(loss.item())
    return history


#: Held-out accuracy (``held_out_accuracy``) that the reference loop's fast-mode run (LITE,
#: seed 0, 32 images x 8 commands, 2 epochs: 16 steps) exceeds with a margin: it reached
#: 20.3% (an untrained network: about 1%).
ACCURACY_FLOOR = 0.10


def held_out_accuracy(model, ds, images: int = 8) -> float:
    """Share (0-1) of the unambiguous test commands of the first ``images`` test images that
    ``model`` gets right (one deterministic pass; the paper's 20 px rule)."""
    keep = set(ds.test_ids[:images])
    cases = [c for c in case_set(ds, "unambiguous") if c[0] in keep]
    return score("t2p", "unambiguous", t2p_predictions(model, ds, cases, 0), cases).hits / len(cases)


def _history(got, steps, what):
    try:
        hist = [float(v) for v in got]
    except (TypeError, ValueError):
        raise AssertionError(f"{what}: fn should return the list of the losses, one float per "
                             f"step, got {type(got).__name__}") from None
    assert len(hist) == steps, (f"{what}: {len(hist)} losses for {steps} batches: record one "
                                "loss per step (loss.item())")
    return hist


def check_training_loop(fn, ds, run: dict | None = None) -> None:
    """``fn(model, batches, lr)`` trains ``model`` in place, one Adam step a batch, on eq. (2)'s
    mean squared error to the Gaussian heatmaps, and returns the losses. First compared step
    by step with the reference on a tiny network; then it trains the LITE F_T (seed 0) and
    must lower the loss and reach ``ACCURACY_FLOOR`` on the held-out test commands. ``run``,
    if given, receives that run's loss history and accuracy (for the notebook's plot)."""
    torch.manual_seed(0)
    tiny = Text2Pickup(ModelConfig(channels=4, depth=4, lstm_hidden=8, dropout=0.0)).eval()
    batches = training_batches(ds, images=4, epochs=2, images_per_batch=2, commands_per_image=3)
    want = _reference_training(copy.deepcopy(tiny), batches, 1e-2)
    mine = copy.deepcopy(tiny)
    got = _history(fn(mine, batches, 1e-2), len(batches), "tiny network")
    same_params = all(torch.allclose(a, b) for a, b in zip(mine.parameters(), tiny.parameters()))
    if same_params:
        raise AssertionError("tiny network: the weights never changed: call optimizer.step() "
                             "after loss.backward(), at every step")
    if not np.allclose(got, want, rtol=1e-4, atol=1e-7):
        variants = [(dict(reduce="sum"), " (that is the summed squared error; take the mean, "
                     "as training.loop.train does)"),
                    (dict(swap=True), " (x and y are swapped: x is the column, y the row)"),
                    (dict(zero_grad=False), " (the gradients pile up: call optimizer.zero_grad() "
                     "at every step)"),
                    (dict(once=False), " (the optimiser is created anew at every step, so Adam "
                     "forgets its averages: create it once, before the loop)"),
                    (dict(train_mode=False), " (call model.train() first: in training batch norm "
                     "uses the batch's own statistics)")]
        hint = first_hint(*((np.allclose(got, _reference_training(copy.deepcopy(tiny), batches, 1e-2, **v),
                                         rtol=1e-4, atol=1e-7), h) for v, h in variants))
        if not hint and abs(got[0] - want[0]) > 1e-4 * want[0]:
            hint = " (already the first loss differs: the loss is the mean squared error to heatmaps.gaussian_heatmap(xs, ys))"
        raise AssertionError(f"tiny network: losses {np.round(got, 5).tolist()}, expected "
                             f"{np.round(want, 5).tolist()}{hint}")
    # the learning curve of the LITE network
    images, commands = (32, 8) if fast_mode() else (128, 16)
    torch.manual_seed(0)
    model = Text2Pickup()
    batches = training_batches(ds, images=images, epochs=2, commands_per_image=commands)
    hist = _history(fn(model, batches, 2e-3), len(batches), "LITE network")
    k = max(2, len(hist) // 4)
    first, last = float(np.mean(hist[:k])), float(np.mean(hist[-k:]))
    accuracy = held_out_accuracy(model, ds)
    if run is not None:
        run.update(history=hist, accuracy=accuracy, images=images, epochs=2)
    assert all(np.isfinite(hist)), "LITE network: the loss is not finite"
    assert last < 0.5 * first, (f"LITE network: the mean loss of the last {k} steps ({last:.4f}) is not "
                                f"half that of the first {k} ({first:.4f}): it does not learn")
    assert accuracy >= ACCURACY_FLOOR, (f"LITE network: held-out accuracy {100 * accuracy:.1f}%, "
                                        f"below the floor of {100 * ACCURACY_FLOOR:.0f}%")
    passed(f"your loop matches the reference step by step on a tiny network, and trains the "
           f"LITE F_T: the loss falls, held-out accuracy above {100 * ACCURACY_FLOOR:.0f}%")
