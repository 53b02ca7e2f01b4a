"""Graders for lesson 04 (MC-dropout uncertainty): used by the notebook as
``from it2p_lite.graders import lesson04 as checks``.
"""
from __future__ import annotations

import numpy as np
import torch

from .. import baseline as B
from .. import heatmaps
from .. import hourglass as H
from ..uncertainty import BETA, mc_dropout_heatmaps, mean_and_std, ucb_map
from .common import first_hint, passed, refuse_shortcuts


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
    at 250 px, so the radius there is 20 * 250 / 256 = 19.53 px (``heatmaps.is_success``)."""
    fn = refuse_shortcuts(fn, heatmaps.is_success)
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
        hits = [heatmaps.is_success(px, py, x, y) for (px, py), (x, y) in zip(preds, targets)]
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
                        f"where it is {heatmaps.SUCCESS_PX:.2f} px)")
            raise AssertionError(f"case {k} ({len(preds)} predictions): {got:.2f}%, expected {ref:.2f}%{hint}")
    passed("success_rate agrees with the 20 px rule on 5 lists, incl. the 19.53 px edge")


def _small_t2p(seed: int):
    """A small F_T with random weights (and random BatchNorm statistics): fast to sample."""
    torch.manual_seed(seed)
    net = H.Text2Pickup(H.ModelConfig(input_size=32, heatmap_size=32, channels=8, depth=3,
                                      lstm_hidden=16, dropout=0.3))
    for m in net.modules():
        if isinstance(m, torch.nn.BatchNorm2d):
            m.running_mean.uniform_(-0.2, 0.2)
            m.running_var.uniform_(0.5, 1.5)
    return net.eval()


def _counted(net):
    """``net`` with its image encoder, LSTM and top-down path counted: calls[name] = [batch, ...]."""
    calls = {"encode_image": [], "encoder": [], "decode": []}
    encode, decode = net.encode_image, net.decode

    def encode_image(images, *a, **k):
        calls["encode_image"].append(images.shape[0])
        return encode(images, *a, **k)

    def decode_(feats, h, *a, **k):
        calls["decode"].append(h.shape[0])
        return decode(feats, h, *a, **k)

    net.encode_image, net.decode = encode_image, decode_   # instance attributes: the net's own code sees them
    net.encoder.register_forward_hook(lambda _m, inp, _out: calls["encoder"].append(inp[0].shape[0]))
    return net, calls


def check_mc_dropout_heatmaps(fn) -> None:
    """``fn(model, image, words, lengths, samples=100, seed=None)`` -> (M_p, M_u), like
    ``uncertainty.mc_dropout_heatmaps``: the bottom-up path and the LSTM once, the top-down
    path once on a batch of T copies of h with dropout on (eq. 3), the masks drawn right after
    ``torch.manual_seed(seed)`` inside ``torch.random.fork_rng`` (the global generator is left
    as it was), then the mean (eq. 4) and the standard deviation dividing by T (eq. 5).

    Compared with the reference under the same seed: the same masks give the same samples, so
    M_p agrees to float rounding (1e-5) and M_u's square to 1e-6 (E[M^2] - M_p^2 and
    torch.std round differently; the square root would magnify that where M_u is near 0)."""
    fn = refuse_shortcuts(fn, mc_dropout_heatmaps)
    g = torch.Generator().manual_seed(40)
    cases = [(0, 20, 3, 1), (1, 7, 5, 2), (2, 2, 2, 3), (3, 30, 4, 4)]  # (net seed, T, words, mask seed)
    for k, (net_seed, T, n_words, seed) in enumerate(cases):
        image = torch.rand(1, 3, 32, 32, generator=g)
        words = torch.randn(1, n_words + 2, 50, generator=g)
        words[:, n_words:] = 0                                # padding after the command
        lengths = torch.tensor([n_words])
        ref_p, ref_u = mc_dropout_heatmaps(_small_t2p(net_seed), image, words, lengths, T, seed=seed)
        net, calls = _counted(_small_t2p(net_seed))
        if k == 1:
            net.train()   # handed over in training mode: BatchNorm must still use its statistics
        where = f"case {k} (T = {T}, seed = {seed})"
        state = torch.get_rng_state()
        with torch.no_grad():
            out = fn(net, image.clone(), words.clone(), lengths.clone(), T, seed=seed)
        if not (isinstance(out, (tuple, list)) and len(out) == 2):
            raise AssertionError(f"{where}: fn should return a pair (M_p, M_u)")
        gp, gu = (torch.as_tensor(v).detach().float() for v in out)
        enc, lstm, dec = calls["encode_image"], calls["encoder"], calls["decode"]
        if len(enc) != 1 or enc[0] != 1:
            raise AssertionError(
                f"{where}: the image encoder ran {len(enc)} time(s) on batches of {sorted(set(enc))} "
                "image(s): the bottom-up features do not depend on dropout, so compute them once, "
                "for the one image (model.encode_image(image)), and reuse them for every sample")
        if len(lstm) != 1 or lstm[0] != 1:
            raise AssertionError(f"{where}: the LSTM ran {len(lstm)} time(s) on batches of {sorted(set(lstm))}: "
                                 "it has no dropout either, so encode the command once")
        if dec != [T]:
            raise AssertionError(
                f"{where}: the top-down path ran on batches of {dec}: run it once on a batch of "
                f"T = {T} copies of h (h.expand(T, -1)), so the masks are drawn as the reference draws them")
        if not torch.equal(state, torch.get_rng_state()):
            raise AssertionError(f"{where}: torch's global random state changed: seed inside "
                                 "torch.random.fork_rng() (or restore the state afterwards)")
        if gp.shape != ref_p.shape or gu.shape != ref_u.shape:
            raise AssertionError(
                f"{where}: shapes {tuple(gp.shape)} and {tuple(gu.shape)}, expected {tuple(ref_p.shape)} "
                "for both (average over the T samples, axis 0)")
        if float(gu.abs().max()) < 1e-7:
            raise AssertionError(f"{where}: M_u is zero everywhere: the passes are all alike, so "
                                 "dropout is off; decode with mc=True (eq. 3)")
        if not torch.allclose(gp, ref_p, atol=1e-5):
            hint = ""
            if k == 1:
                hint = (" (the model came in training mode: call model.eval() so BatchNorm uses "
                        "its running statistics; mc=True keeps dropout on)")
            else:
                hint = " (draw the masks right after torch.manual_seed(seed), in the one batched call)"
            raise AssertionError(f"{where}: M_p differs from the reference by up to "
                                 f"{float((gp - ref_p).abs().max()):.2e}{hint}")
        # compared as variances: where the T samples nearly agree, the square root turns a
        # rounding difference of 1e-8 in the variance into 1e-4 in M_u
        var, ref_var = gu * gu, ref_u * ref_u
        if not torch.allclose(var, ref_var, atol=1e-6):
            hint = ""
            if torch.allclose(var, ref_var * T / (T - 1), atol=1e-6):
                hint = " (that is the unbiased std, divided by T - 1: eq. 5 divides by T)"
            elif torch.allclose(gu, ref_var, atol=1e-5):
                hint = " (that is the variance: M_u is its square root)"
            raise AssertionError(f"{where}: M_u differs from the reference by up to "
                                 f"{float((gu - ref_u).abs().max()):.2e}{hint}")
    passed("mc_dropout_heatmaps matches the reference on 4 seeded runs (T = 2 to 30), "
           "the features once and one batched top-down pass")


def check_baseline(build) -> None:
    """``build()`` -> the paper's baseline (Sec. IV-D, Fig. 7a) as an ``nn.Module`` with the
    parameter names of ``baseline.Baseline`` (``cnn.0``, ``cnn.3``, ``cnn.6``: 3x3 conv + ReLU +
    2x2 max-pool with 16, 32, 64 filters; ``fc.0``, ``fc.2``, ``fc.4``: 4096 + 50 -> 256 -> 256 -> 2
    with ReLUs), whose ``forward(images, summed_words)`` gives sigmoid([CNN(image) flattened,
    e_s]) through fc: (B, 2) in [0, 1]. The reference's weights are loaded into it and the
    outputs compared; then a fresh one is trained 20 Adam steps on a fixed batch and its
    squared error must fall."""
    refuse = (B.Baseline.__init__, B.Baseline.forward, B.conv_pool_stack)
    build = refuse_shortcuts(build, *refuse)
    torch.manual_seed(41)
    ref = B.Baseline().eval()
    net = build()
    if not isinstance(net, torch.nn.Module):
        raise AssertionError(f"build() should return an nn.Module, got {type(net).__name__}")
    forward = refuse_shortcuts(lambda *a: net(*a), *refuse)
    want = {k: tuple(v.shape) for k, v in ref.state_dict().items()}
    have = {k: tuple(v.shape) for k, v in net.state_dict().items()}
    if set(have) != set(want):
        missing, extra = sorted(set(want) - set(have)), sorted(set(have) - set(want))
        raise AssertionError(f"parameter names differ from baseline.Baseline's: missing {missing}, "
                             f"unexpected {extra} (self.cnn = nn.Sequential(conv, ReLU, pool, ...) "
                             "and self.fc = nn.Sequential(linear, ReLU, linear, ReLU, linear))")
    bad = {k: (have[k], want[k]) for k in want if have[k] != want[k]}
    if bad:
        hint = ""
        if "fc.0.weight" in bad:
            hint = (" (fc.0 reads the flattened 64 x 8 x 8 features of the three pooled layers "
                    "and the 50 numbers of e_s: 4146 inputs)")
        raise AssertionError(f"parameter shapes (yours, expected): {bad}{hint}")
    net.load_state_dict(ref.state_dict())
    net.eval()
    g = torch.Generator().manual_seed(42)
    images = torch.rand(6, 3, 64, 64, generator=g)
    words = torch.randn(6, 50, generator=g)
    with torch.no_grad():
        want_out = ref(images, words)
        got = forward(images.clone(), words.clone())
    got = torch.as_tensor(got).detach()
    if got.shape != want_out.shape:
        raise AssertionError(f"forward gives shape {tuple(got.shape)}, expected {tuple(want_out.shape)} "
                             "(x, y for each image)")
    if not torch.allclose(got, want_out, atol=1e-5):
        with torch.no_grad():
            f = ref.cnn(images).flatten(1)
            fc = ref.fc
            wrong = {
                " (the output is a position in [0, 1]: end with a sigmoid)": fc(torch.cat([f, words], 1)),
                " (concatenate [image features, e_s] in that order: the image first)":
                    torch.sigmoid(fc(torch.cat([words, f], 1))) if f.shape[1] == 4096 else None,
                " (a ReLU follows each of the first two fully connected layers)":
                    torch.sigmoid(fc[4](fc[2](fc[0](torch.cat([f, words], 1))))),
            }
        hint = first_hint(*((v is not None and torch.allclose(got, v, atol=1e-5), h) for h, v in wrong.items()))
        if not hint and float(got.min()) < 0:
            hint = " (the output is a position in [0, 1]: end with a sigmoid)"
        raise AssertionError(f"with the reference's weights, forward differs by up to "
                             f"{float((got - want_out).abs().max()):.3f}{hint}")
    torch.manual_seed(43)
    fresh = build()
    fresh.train()
    opt = torch.optim.Adam(fresh.parameters(), lr=1e-3)
    targets = torch.rand(6, 2, generator=g)
    losses = []
    for step in range(20):   # the forward was checked for shortcuts above: train it as it is
        loss = B.baseline_loss(fresh(images, words), targets)
        if not loss.requires_grad:
            raise AssertionError("the output carries no gradient (a torch.no_grad() or .detach() "
                                 "inside forward?): it could not be trained")
        opt.zero_grad()
        loss.backward()
        if step == 0:
            dead = [k for k, p in fresh.named_parameters() if p.grad is None or not bool(p.grad.abs().sum() > 0)]
            if dead:
                raise AssertionError(f"no gradient reaches {', '.join(dead[:3])}: is the image feature "
                                     "detached (or computed under torch.no_grad())?")
        opt.step()
        losses.append(float(loss.detach()))
    if not losses[-1] < 0.5 * losses[0]:
        raise AssertionError(f"20 Adam steps on one batch took the loss from {losses[0]:.4f} to "
                             f"{losses[-1]:.4f}: it should fall by half at least (do all layers train?)")
    passed(f"the baseline has baseline.Baseline's layers and output, and 20 training steps take "
           f"its loss down ({losses[0]:.3f} -> {losses[-1]:.4f})")
