"""The graders of lesson 07 pass on the reference answers and fail on planted errors."""
import numpy as np
import pytest
import torch

from it2p_lite import data as D
from it2p_lite import heatmaps
from it2p_lite.graders import lesson07
from it2p_lite.interaction.maps import as_mass, near_peak, peak_share

from helpers import brute_force_threshold


# ---- the look-ahead's expected uncertainty
def _reference_expected(m_p, answer_maps):
    u = 1 - peak_share(answer_maps)
    p = (near_peak(answer_maps) * as_mass(m_p[None])[0]).sum(1)
    p = p / p.sum() if p.sum() > 0 else torch.full_like(p, 1 / len(p))
    return float((p * u).sum())


def test_expected_uncertainty_passes_on_reference(passes):
    passes(lesson07.check_expected_uncertainty, _reference_expected)


def test_expected_uncertainty_matches_the_lookahead(capsys):
    # the package's own computation, through score_maps on a made-up batch of maps
    from it2p_lite.interaction.lookahead import LABELS, score_maps
    heat = torch.from_numpy(np.stack([heatmaps.gaussian_heatmap(60 + 9 * k, 60 + 5 * k) for k in range(1 + len(LABELS))]))
    m_p = torch.from_numpy(heatmaps.gaussian_heatmap(60, 60) + 0.8 * heatmaps.gaussian_heatmap(190, 190))
    la = score_maps("pick up the block", heat.float(), m_p.float(), torch.zeros(64, 64))
    k = {q: j for j, q in enumerate(LABELS)}
    got = _reference_expected(m_p.float(), heat[[1 + k[a] for a in D.COLOURS]].float())
    assert abs(got - la.expected["red"]) < 1e-6


@pytest.mark.parametrize("wrong, message", [
    (lambda m_p, maps: float((1 - peak_share(maps)).mean()), "not equally"),
    (lambda m_p, maps: 1 - _reference_expected(m_p, maps), "1 - its peak share"),
    (lambda m_p, maps: float(((near_peak(maps) * as_mass(m_p[None])[0]).sum(1) * (1 - peak_share(maps))).sum()),
     "normalise p"),
])
def test_expected_uncertainty_fails_on_planted_errors(wrong, message):
    with pytest.raises(AssertionError, match=message):
        lesson07.check_expected_uncertainty(wrong)


def test_expected_uncertainty_fails_without_the_uniform_fallback():
    def no_fallback(m_p, maps):
        p = (near_peak(maps) * as_mass(m_p[None])[0]).sum(1)
        return float((p / p.sum() * (1 - peak_share(maps))).sum())
    with pytest.raises(AssertionError, match="equal weights"):
        lesson07.check_expected_uncertainty(no_fallback)


# ---- conformal risk control
def test_conformal_threshold_passes_on_reference(passes):
    passes(lesson07.check_conformal_threshold, brute_force_threshold)


def test_conformal_threshold_refuses_the_packages_own():
    from it2p_lite.interaction.ask_or_act import conformal_threshold
    with pytest.raises(AssertionError, match="itself"):
        lesson07.check_conformal_threshold(conformal_threshold)


def _no_correction(scores, wrong, level):
    n, best = len(scores), -np.inf
    for tau in np.unique(scores):
        if np.sum(wrong & (scores <= tau)) / n > 1 - level:
            break
        best = float(tau)
    return best


def _risk_of_acted(scores, wrong, level):
    n, best = len(scores), -np.inf
    for tau in np.unique(scores):
        acted = scores <= tau
        if (n * np.sum(wrong & acted) / acted.sum() + 1) / (n + 1) > 1 - level + 1e-12:
            break
        best = float(tau)
    return best


def _ignoring_ties(scores, wrong, level):
    n, order = len(scores), np.argsort(scores, kind="stable")
    best = -np.inf
    for k, j in enumerate(order):
        if (np.sum(wrong[order[:k + 1]]) + 1) / (n + 1) > 1 - level + 1e-12:
            break
        best = float(scores[j])
    return best


@pytest.mark.parametrize("wrong_fn, message", [
    (_no_correction, "finite-sample correction"),
    (_risk_of_acted, "over all n"),
    (_ignoring_ties, "every equal score"),
    (lambda s, w, level: max(brute_force_threshold(s, w, level), float(np.min(s))), "always asks"),
    (lambda s, w, level: None if brute_force_threshold(s, w, level) == -np.inf else brute_force_threshold(s, w, level),
     "return -np.inf"),
])
def test_conformal_threshold_fails_on_planted_errors(wrong_fn, message):
    with pytest.raises(AssertionError, match=message):
        lesson07.check_conformal_threshold(wrong_fn)


# ---- a new question type
def _top():
    from it2p_lite.vocabulary import Question
    return Question("top", ("top",), "position", vmirror="lower")


def _with_top(labels):
    return labels + ["top"] if "upper" in labels else labels


def test_new_question_passes_on_reference(passes):
    passes(lesson07.check_new_question, _top, _with_top)


@pytest.mark.parametrize("question, labels, hint", [
    (lambda: __import__("it2p_lite.vocabulary", fromlist=["Question"]).Question(
        "top", ("top",), "position", vmirror="upper"), _with_top, "becomes the lowest"),
    (lambda: __import__("it2p_lite.vocabulary", fromlist=["Question"]).Question(
        "top", ("upper",), "position", vmirror="lower"), _with_top, "append the word 'top'"),
    (lambda: __import__("it2p_lite.vocabulary", fromlist=["Question"]).Question(
        "top", ("top",), "colour"), _with_top, "where the block is"),
    (_top, lambda labels: labels + ["top"], "only where 'upper' is valid"),
    (_top, lambda labels: ["top"] if "upper" in labels else labels, "keep the labels"),
    (lambda: ("top", ("top",)), _with_top, "vocabulary.Question"),
])
def test_new_question_fails_planted_errors(question, labels, hint):
    with pytest.raises(AssertionError, match=hint):
        lesson07.check_new_question(question, labels)


# ---- typing slips (the reading of typed commands)
def _my_slips(a, b):
    d = [[max(i, j) if min(i, j) == 0 else 0 for j in range(len(b) + 1)] for i in range(len(a) + 1)]
    for i in range(1, len(a) + 1):
        for j in range(1, len(b) + 1):
            d[i][j] = min(d[i - 1][j] + 1, d[i][j - 1] + 1, d[i - 1][j - 1] + (a[i - 1] != b[j - 1]))
            if i > 1 and j > 1 and a[i - 1] == b[j - 2] and a[i - 2] == b[j - 1]:
                d[i][j] = min(d[i][j], d[i - 2][j - 2] + 1)
    return d[len(a)][len(b)]


def test_slips_passes_on_reference(passes):
    passes(lesson07.check_slips, _my_slips)


@pytest.mark.parametrize("wrong, hint", [
    (lesson07._levenshtein, "count as one slip"),
    (lambda a, b: sum(x != y for x, y in zip(a, b)) + abs(len(a) - len(b)), "expected"),
])
def test_slips_fails_on_planted_errors(wrong, hint):
    with pytest.raises(AssertionError, match=hint):
        lesson07.check_slips(wrong)


def test_slips_refuses_the_packages_own():
    from it2p_lite.reading import slips
    with pytest.raises(AssertionError, match="slips"):
        lesson07.check_slips(lambda a, b: slips(a, b, limit=99))


# ---- one point of the ask-or-act curve
def _my_curve_point(scores, act_ok, ask_ok, ambiguous, tau):
    act = scores <= tau
    return {"success": int(np.where(act, act_ok, ask_ok).sum()), "asked": int((~act).sum()),
            "needless": int((~act & ~ambiguous).sum()), "overstep": int((act & ~act_ok).sum())}


def _strict(scores, act_ok, ask_ok, ambiguous, tau):
    """The planted error: acting only below tau."""
    act = scores < tau
    return {"success": int(np.where(act, act_ok, ask_ok).sum()), "asked": int((~act).sum()),
            "needless": int((~act & ~ambiguous).sum()), "overstep": int((act & ~act_ok).sum())}


def test_curve_point_passes_on_reference(passes):
    passes(lesson07.check_curve_point, _my_curve_point)


@pytest.mark.parametrize("wrong, hint", [
    (lambda *args: _strict(*args), "at most tau"),
    (lambda s, a, q, amb, tau: {**_my_curve_point(s, a, q, amb, tau),
                                "needless": int((~(s <= tau) & amb).sum())}, "unambiguous command"),
    (lambda s, a, q, amb, tau: {**_my_curve_point(s, a, q, amb, tau), "success": int(a.sum())},
     "as the robot plays it"),
    (lambda s, a, q, amb, tau: [1, 2, 3, 4], "a dict"),
])
def test_curve_point_fails_on_planted_errors(wrong, hint):
    with pytest.raises(AssertionError, match=hint):
        lesson07.check_curve_point(wrong)


# ---- the colour a command names that the image has no block of
def _my_absent_colour(command, scores, tau):
    for w in command.split():
        if w in D.COLOURS and scores[w] < tau:
            return w
    return None


def test_absent_colour_passes_on_reference(dataset, passes):
    passes(lesson07.check_absent_colour, _my_absent_colour, dataset)


@pytest.mark.parametrize("wrong, hint", [
    (lambda c, s, tau: next((w for w in c.split() if w in D.COLOURS and s[w] <= tau), None), "not at it"),
    (lambda c, s, tau: (lambda col: col if col and s[col] < tau else None)(D.command_colour(c)),
     "several colours"),
    (lambda c, s, tau: next((w for w in reversed(c.split()) if w in D.COLOURS and s[w] < tau), None),
     "the first one below tau"),
])
def test_absent_colour_fails_on_planted_errors(dataset, wrong, hint):
    with pytest.raises(AssertionError, match=hint):
        lesson07.check_absent_colour(wrong, dataset)


# ---- ruling a colour out of M_p
_C = heatmaps.cell_centres()


def _rule_out(m_p, colour_map, share=0.45, present=0.5, far=36.0, most=3):
    from it2p_lite.interaction.exclusion import disk
    top, out = float(colour_map.max()), m_p.clone()
    if top < present:
        return out
    near = torch.zeros(64, 64, dtype=torch.bool)
    for _ in range(most):
        rest = colour_map.masked_fill(near, -1e9)
        if float(rest.max()) < share * top:
            break
        k = int(rest.argmax())
        x, y = _C[k % 64], _C[k // 64]
        out[disk(x, y)] = 0
        near |= disk(x, y, far)
    return out


def _only_the_highest(m_p, colour_map):
    return _rule_out(m_p, colour_map, most=1)


def _next_peak_just_outside(m_p, colour_map):
    return _rule_out(m_p, colour_map, far=26.0)


def test_rule_out_passes_on_reference(passes):
    passes(lesson07.check_rule_out, _rule_out)


@pytest.mark.parametrize("wrong, hint", [
    (_only_the_highest, "every block of the colour goes"),
    (_next_peak_just_outside, "36 px or more from the peaks so far"),
    (lambda m_p, c: _rule_out(m_p, c, present=0.0), "has no block: remove nothing"),
    (lambda m_p, c: _rule_out(m_p, c, share=0.25), "another colour's block"),
    (lambda m_p, c: _rule_out(m_p, c, most=4), "at most 3"),
    (lambda m_p, c: m_p, "nothing was removed"),
    (lambda m_p, c: _rule_out(m_p, c) * 0.5, "keep M_p's values unchanged"),
])
def test_rule_out_fails_on_planted_errors(wrong, hint):
    with pytest.raises(AssertionError, match=hint):
        lesson07.check_rule_out(wrong)


def test_rule_out_refuses_the_packages_own(capsys):
    from it2p_lite.interaction.exclusion import colour_blocks
    with pytest.raises(AssertionError):
        lesson07.check_rule_out(lambda m_p, c: m_p.masked_fill(colour_blocks(c), 0.0))
