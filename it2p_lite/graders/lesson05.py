"""Graders for lesson 05 (the UCB map and the question network): used by the notebook as
``from it2p_lite.graders import lesson05 as checks``.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F

from .. import data as D
from ..questions import QuestionGenerationNet
from ..uncertainty import BETA, ucb_map
from .common import passed, refuse_shortcuts


def check_qgn_input(fn) -> None:
    """``fn(m_p, m_u, image, beta=2.0)`` -> the 4-channel input T of F_Q (Fig. 3): the UCB map
    M_c = M_p + beta * M_u (eq. 6) as channel 0, the image's red, green and blue channels
    (already resized to the heatmap size) as channels 1-3. Batched: m_p, m_u (N, n, n),
    image (N, 3, n, n) -> (N, 4, n, n), as ``QuestionGenerationNet.forward`` builds it."""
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


def _variants(net, m_c, image, words, lengths):
    """F_Q's forward with one planted mistake each: {hint: V_Q}."""
    x = torch.cat([m_c[:, None], image], dim=1)
    g = net.encoder(words, lengths)

    def head(f2, cat_first=True, relu=True, product=True):
        f3 = net.f3(torch.cat([f2, g] if cat_first else [g, f2], 1))
        f3 = F.relu(f3) if relu else f3
        return net.out(f3 * g if product else f3 + g)

    def cnn(no_pool=False, no_relu=False):
        y = x
        for k in range(0, len(net.cnn), 3):
            y = net.cnn[k](y)
            y = y if no_relu else F.relu(y)
            y = y if no_pool else F.max_pool2d(y, 2)
        return y.flatten(1)

    f2 = F.relu(net.f2(cnn()))
    return {
        " (concatenate [f2, g] in that order: the image feature first)": lambda: head(f2, cat_first=False),
        " (f3 and g are combined by an element-wise product, not a sum)": lambda: head(f2, product=False),
        " (f3 is followed by a ReLU before the product)": lambda: head(f2, relu=False),
        " (f2 = ReLU(FC(f1)): the ReLU after the first fully connected layer is missing)":
            lambda: head(net.f2(cnn())),
        " (each convolution is followed by a ReLU, then the 2x2 max-pool)": lambda: head(F.relu(net.f2(cnn(no_relu=True)))),
        " (multiply f3 by g before the last layer)": lambda: net.out(F.relu(net.f3(torch.cat([f2, g], 1)))),
        " (M_c comes first, channel 0, then the image)":
            lambda: head(F.relu(net.f2(_cnn_of(net, torch.cat([image, m_c[:, None]], 1))))),
        " (V_Q is the output layer's raw scores: no softmax here, the loss applies it)":
            lambda: F.softmax(head(f2), dim=1),
    }


def _cnn_of(net, x):
    return net.cnn(x).flatten(1)


def check_qgn_forward(fn) -> None:
    """``fn(net, m_c, image, words, lengths)`` -> V_Q (N, 15), F_Q's forward pass (Fig. 3)
    over the layers of ``net``, a ``questions.QuestionGenerationNet``: T = [M_c, image] (4 channels),
    net.cnn (3 conv + ReLU + 2x2 max-pool), flatten, f2 = ReLU(net.f2(.)), g =
    net.encoder(words, lengths), f3 = ReLU(net.f3([f2, g])), V_Q = net.out(f3 * g); compared
    with ``QuestionGenerationNet.forward`` (in eval mode: no dropout) on 4 batches and 2 sizes."""
    fn = refuse_shortcuts(fn, QuestionGenerationNet.forward)
    torch.manual_seed(54)
    nets = [QuestionGenerationNet(hidden=32, heatmap_size=16).eval(), QuestionGenerationNet().eval()]
    with torch.no_grad():   # larger weights than torch's initialisation: every mistake shows
        for p in (p for net in nets for p in net.parameters()):
            p.mul_(2.0)
    g_ = torch.Generator().manual_seed(55)
    for k, (net, n_batch) in enumerate(zip(nets * 2, (1, 2, 3, 1))):
        side = net.heatmap_size
        m_c = torch.rand(n_batch, side, side, generator=g_) * 1.4
        image = torch.rand(n_batch, 3, side, side, generator=g_)
        lengths = torch.randint(2, 7, (n_batch,), generator=g_)
        words = torch.randn(n_batch, int(lengths.max()), 50, generator=g_)
        for b, n in enumerate(lengths.tolist()):
            words[b, n:] = 0
        where = f"case {k} (N = {n_batch}, {side}x{side} maps, hidden size {net.f3.out_features})"
        with torch.no_grad():
            ref = net(m_c, image, words, lengths)
            try:
                got = fn(net, m_c.clone(), image.clone(), words.clone(), lengths.clone())
            except RuntimeError as e:
                hint = ""
                if "mat1 and mat2" in str(e):
                    hint = (f" (the flattened features do not fit net.f2, which takes {net.f2.in_features}: "
                            "each convolution is followed by a ReLU and a 2x2 max-pool, 3 halvings)")
                raise AssertionError(f"{where}: your forward fails: {str(e).splitlines()[0]}{hint}") from None
        try:
            got = torch.as_tensor(got, dtype=ref.dtype).detach()
        except (TypeError, ValueError, RuntimeError):
            raise AssertionError(f"{where}: fn should return a tensor, got {type(got).__name__}") from None
        assert got.shape == ref.shape, \
            f"{where}: V_Q has shape {tuple(got.shape)}, expected {tuple(ref.shape)} (one score per question)"
        if torch.allclose(got, ref, atol=1e-4):
            continue
        with torch.no_grad():
            hint = ""
            for h, make in _variants(net, m_c, image, words, lengths).items():
                try:
                    v = make()
                except RuntimeError:   # a shape the network cannot take
                    continue
                if v.shape == got.shape and torch.allclose(got, v, atol=1e-4):
                    hint = h
                    break
            if not hint:
                again = torch.as_tensor(fn(net, m_c.clone(), image.clone(), words.clone(), lengths.clone()))
                if not torch.allclose(again.detach(), got, atol=1e-6):
                    hint = (" (V_Q changes from call to call: dropout on f2 follows the network's mode, "
                            "F.dropout(f2, net.dropout, net.training), and is off in eval mode)")
        raise AssertionError(f"{where}: V_Q differs from QuestionGenerationNet's by up to "
                             f"{float((got - ref).abs().max()):.2e}{hint}")
    passed("qgn_forward gives QuestionGenerationNet's V_Q = FC(ReLU(FC([f2, g])) * g) for 4 batches and 2 network sizes")


def check_best_valid_question(fn) -> None:
    """``fn(scores, valid)`` -> the label (a string of ``data.QUESTIONS``) with the highest
    score among the labels in ``valid``; ``scores`` is V_Q, 15 numbers in QUESTIONS' order."""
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
