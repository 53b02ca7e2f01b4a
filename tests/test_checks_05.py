"""The graders of lesson 05 pass on the reference answers and fail on planted errors."""
import pytest
import torch
import torch.nn.functional as F

from helpers import notebook_answer

from it2p_lite import data as D
from it2p_lite.graders import lesson05
from it2p_lite.questions import QuestionGenerationNet
from it2p_lite.uncertainty import ucb_map


# ---- the 4-channel input of F_Q
def _reference_input(m_p, m_u, image, beta=2.0):
    return torch.cat([ucb_map(m_p, m_u, beta)[:, None], image], dim=1)


def test_qgn_input_passes_on_reference(passes):
    passes(lesson05.check_qgn_input, _reference_input)


def test_qgn_input_fails_with_image_first():
    with pytest.raises(AssertionError, match="comes first"):
        lesson05.check_qgn_input(lambda p, u, im, beta=2.0: torch.cat([im, ucb_map(p, u, beta)[:, None]], 1))


def test_qgn_input_fails_with_beta_on_m_p():
    with pytest.raises(AssertionError, match="not M_p"):
        lesson05.check_qgn_input(lambda p, u, im, beta=2.0: torch.cat([(beta * p + u)[:, None], im], 1))


def test_qgn_input_fails_without_uncertainty():
    with pytest.raises(AssertionError, match="M_p alone"):
        lesson05.check_qgn_input(lambda p, u, im, beta=2.0: torch.cat([p[:, None], im], 1))


def test_qgn_input_fails_with_wrong_default_beta():
    with pytest.raises(AssertionError, match="default beta"):
        lesson05.check_qgn_input(lambda p, u, im, beta=1.0: _reference_input(p, u, im, beta))


def test_qgn_input_fails_with_channels_last():
    with pytest.raises(AssertionError, match="axis 1"):
        lesson05.check_qgn_input(lambda p, u, im, beta=2.0: _reference_input(p, u, im, beta).permute(0, 2, 3, 1))


def test_qgn_input_fails_without_batch_axis():
    with pytest.raises(AssertionError, match="batch axis"):
        lesson05.check_qgn_input(lambda p, u, im, beta=2.0: _reference_input(p, u, im, beta)[0])


# ---- F_Q's forward pass (Fig. 3)
def _forward(cat_first=True, relu3=True, product=True, relu2=True, pool=True, conv_relu=True,
             m_c_first=True, softmax=False, dropout=False):
    def qgn_forward(net, m_c, image, words, lengths):
        x = torch.cat([m_c[:, None], image] if m_c_first else [image, m_c[:, None]], dim=1)
        for k in range(0, len(net.cnn), 3):
            x = net.cnn[k](x)
            x = F.relu(x) if conv_relu else x
            x = F.max_pool2d(x, 2) if pool else x
        f2 = net.f2(x.flatten(1))
        f2 = F.relu(f2) if relu2 else f2
        f2 = F.dropout(f2, 0.2, True) if dropout else f2
        g = net.encoder(words, lengths)
        f3 = net.f3(torch.cat([f2, g] if cat_first else [g, f2], dim=1))
        f3 = F.relu(f3) if relu3 else f3
        v = net.out(f3 * g if product else f3 + g)
        return F.softmax(v, 1) if softmax else v
    return qgn_forward


def test_qgn_forward_passes_on_reference(passes):
    passes(lesson05.check_qgn_forward, notebook_answer("05", "qgn_forward"))


def test_qgn_forward_passes_through_the_cnn_module(passes):
    def via_modules(net, m_c, image, words, lengths):
        f2 = torch.relu(net.f2(net.cnn(torch.cat([m_c.unsqueeze(1), image], 1)).flatten(1)))
        g = net.encoder(words, lengths)
        return net.out(torch.relu(net.f3(torch.cat((f2, g), dim=-1))).mul(g))
    passes(lesson05.check_qgn_forward, via_modules)


@pytest.mark.parametrize("kw, message", [
    ({"cat_first": False}, "in that order"),
    ({"product": False}, "not a sum"),
    ({"relu3": False}, "ReLU before the product"),
    ({"relu2": False}, "ReLU after the first fully connected"),
    ({"pool": False}, "max-pool"),
    ({"conv_relu": False}, "each convolution is followed by a ReLU"),
    ({"m_c_first": False}, "M_c comes first"),
    ({"softmax": True}, "no softmax"),
    ({"dropout": True}, "call to call"),
], ids=lambda v: ",".join(v) if isinstance(v, dict) else "")
def test_qgn_forward_fails_on_planted_errors(kw, message):
    planted = _forward(**kw)
    with pytest.raises(AssertionError, match=message):
        lesson05.check_qgn_forward(planted)


def test_qgn_forward_fails_with_one_score():
    with pytest.raises(AssertionError, match="shape"):
        lesson05.check_qgn_forward(lambda *a: _forward()(*a).max(1).values)


def test_qgn_forward_refuses_the_package():
    for shortcut in (lambda net, *a: net(*a), lambda net, *a: QuestionGenerationNet.forward(net, *a)):
        with pytest.raises(AssertionError, match="questions.QuestionGenerationNet.forward"):
            lesson05.check_qgn_forward(shortcut)


# ---- the best valid question
def _reference_best_valid(scores, valid):
    return max(valid, key=lambda q: float(scores[D.QUESTIONS.index(q)]))


def test_best_valid_question_passes_on_reference(passes):
    passes(lesson05.check_best_valid_question, _reference_best_valid)


def test_best_valid_question_passes_with_rank_questions(passes):
    from it2p_lite.questions import rank_questions
    passes(lesson05.check_best_valid_question,
           lambda scores, valid: next(q for q in rank_questions(scores) if q in valid))


def test_best_valid_question_fails_when_ignoring_valid():
    with pytest.raises(AssertionError, match="best question overall"):
        lesson05.check_best_valid_question(lambda scores, valid: D.QUESTIONS[int(scores.argmax())])


def test_best_valid_question_fails_with_lowest():
    with pytest.raises(AssertionError, match="lowest-scored"):
        lesson05.check_best_valid_question(
            lambda scores, valid: min(valid, key=lambda q: float(scores[D.QUESTIONS.index(q)])))


def test_best_valid_question_fails_with_first_valid():
    with pytest.raises(AssertionError, match="first valid"):
        lesson05.check_best_valid_question(lambda scores, valid: valid[0])


def test_best_valid_question_fails_with_index():
    with pytest.raises(AssertionError, match="label"):
        lesson05.check_best_valid_question(
            lambda scores, valid: D.QUESTIONS.index(_reference_best_valid(scores, valid)))
