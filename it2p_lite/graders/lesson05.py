"""Graders for lesson 05 (the UCB map and the question network): used by the notebook as
``from it2p_lite.graders import lesson05 as checks``.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F

from .. import data as D
from ..questions import QuestionNet
from ..uncertainty import BETA, ucb_map
from .common import passed


def check_qgn_input(fn) -> None:
    """``fn(m_p, m_u, image, beta=2.0)`` -> the 4-channel input T of F_Q (Fig. 3): the UCB map
    M_c = M_p + beta * M_u (eq. 6) as channel 0, the image's red, green and blue channels
    (already resized to the heatmap size) as channels 1-3. Batched: m_p, m_u (N, n, n),
    image (N, 3, n, n) -> (N, 4, n, n), as ``QuestionNet.forward`` builds it."""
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
