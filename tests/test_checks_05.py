"""The graders of lesson 05 pass on the reference answers and fail on planted errors."""
import pytest
import torch
import torch.nn.functional as F

from it2p_lite import data as D
from it2p_lite.graders import lesson05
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


# ---- the scoring head f3 * g
def _reference_head(f2, g, f3, out):
    return out(F.relu(f3(torch.cat([f2, g], 1))) * g)


def test_question_head_passes_on_reference(passes):
    passes(lesson05.check_question_head, _reference_head)


def test_question_head_passes_on_the_network_itself(passes):
    # the same computation written out through QuestionNet's own modules
    def via_modules(f2, g, f3, out):
        return out(torch.relu(f3(torch.cat((f2, g), dim=-1))).mul(g))
    passes(lesson05.check_question_head, via_modules)


@pytest.mark.parametrize("wrong, message", [
    (lambda f2, g, f3, out: out(F.relu(f3(torch.cat([g, f2], 1))) * g), "in that order"),
    (lambda f2, g, f3, out: out(f3(torch.cat([f2, g], 1)) * g), "ReLU"),
    (lambda f2, g, f3, out: out(F.relu(f3(torch.cat([f2, g], 1))) + g), "not a sum"),
    (lambda f2, g, f3, out: out(F.relu(f3(torch.cat([f2, g], 1)))), "before the last layer"),
    (lambda f2, g, f3, out: F.softmax(_reference_head(f2, g, f3, out), 1), "no softmax"),
])
def test_question_head_fails_on_planted_errors(wrong, message):
    with pytest.raises(AssertionError, match=message):
        lesson05.check_question_head(wrong)


def test_question_head_fails_with_one_score():
    with pytest.raises(AssertionError, match="shape"):
        lesson05.check_question_head(lambda f2, g, f3, out: _reference_head(f2, g, f3, out).max(1).values)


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
