"""Graders for lesson 07 (beyond the paper: the look-ahead, ask-or-act, a new question): used
by the notebook as ``from it2p_lite.graders import lesson07 as checks``.
"""
from __future__ import annotations

import numpy as np
import torch

from .. import heatmaps
from ..interaction.ask_or_act import conformal_threshold
from ..interaction.exclusion import colour_blocks, ruled_out, ruled_out_maps
from ..interaction.lookahead import score_maps
from ..interaction.maps import as_mass, near_peak, peak_share
from ..vocabulary import PAPER, Question
from .common import passed, refuse_shortcuts


def _expected_uncertainty_reference(m_p, answer_maps):
    m_p, answer_maps = torch.as_tensor(m_p).float(), torch.as_tensor(answer_maps).float()
    u = (1 - peak_share(answer_maps)).double()
    raw = (near_peak(answer_maps) * as_mass(m_p[None])[0]).sum(1)
    p = raw / raw.sum() if float(raw.sum()) > 0 else torch.full_like(raw, 1 / len(raw))
    return float((p * u).sum()), p, u, raw


def check_expected_uncertainty(fn) -> None:
    """``fn(m_p, answer_maps)`` -> the look-ahead's expected uncertainty of one question
    (``lookahead.score_maps``): sum over the answers a of p(a) * (1 - peak_share(map_a)),
    with p(a) the share of the current M_p's mass (``as_mass``) within 20 px of map_a's
    peak (``near_peak``), normalised over the answers (equal weights if all are 0)."""
    fn = refuse_shortcuts(fn, score_maps)
    def blob(*blocks):
        return torch.from_numpy(sum(w * heatmaps.gaussian_heatmap(x, y) for x, y, w in blocks)).float()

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
    fn = refuse_shortcuts(fn, conformal_threshold)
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
    n, order = len(scores), np.argsort(scores, kind="stable")
    ok = (np.cumsum(wrong[order]) + 1) / (n + 1) <= 1 - level + 1e-12
    last = int(np.flatnonzero(~np.r_[ok, False])[0])
    return float(scores[order][last - 1]) if last else -np.inf


def _label_lists_for_check():
    """Question lists as the dataset holds them: with and without "upper", "this" alone."""
    return [["upper", "purple"], ["yellow", "blue"], ["this"], ["upper"], ["left", "upper", "red"],
            ["lower", "lowerleft"], ["upperleft", "upperright"], [], ["middle", "upper", "green"]]


def check_new_question(make_question, with_new_labels) -> None:
    """``make_question()`` -> the vocabulary entry of "Top one?" (``vocabulary.Question``: label
    "top", the words a "yes" appends, its kind, its label after a left-right and an up-down
    flip), and ``with_new_labels(labels)`` -> a command's valid questions with "top" added
    wherever "upper" is one (the two ask the same thing)."""
    q = make_question()
    assert isinstance(q, Question), f"make_question() should return a vocabulary.Question, got {type(q).__name__}"
    assert q.label == "top", f"the label is {q.label!r}: call it 'top'"
    assert q.words == ("top",), (
        f"a 'yes' would append {' '.join(q.words)!r}: it should append the word 'top' (the "
        "command then says 'the ... block top', as 'Upper one?' appends 'upper')")
    assert q.kind == "position", f"its kind is {q.kind!r}: 'Top one?' asks where the block is ('position')"
    assert q.hmirror == "top", (f"after a left-right flip it is {q.hmirror!r}: the top block stays "
                                "the top one ('top')")
    hint = " (the top block becomes the lowest one: 'lower')" if q.vmirror in ("top", "upper") else ""
    assert q.vmirror == "lower", f"after an up-down flip it is {q.vmirror!r}{hint}"
    PAPER.with_question(q)  # a valid vocabulary entry
    for labels in _label_lists_for_check():
        before = list(labels)
        got = with_new_labels(list(labels))
        want = labels + ["top"] if "upper" in labels else labels
        assert isinstance(got, list), f"with_new_labels({before}) should return a list, got {type(got).__name__}"
        if "upper" not in labels and "top" in got:
            raise AssertionError(f"with_new_labels({before}) adds 'top' although 'upper' does not settle "
                                 "that command: add it only where 'upper' is valid")
        assert sorted(got) == sorted(want), (f"with_new_labels({before}) gives {got}, expected {want}"
                                             + (" (keep the labels that were there)" if not set(labels) <= set(got) else ""))
    passed("'Top one?' is a position question with its mirror images, valid wherever 'Upper one?' is")


def _levenshtein(a: str, b: str) -> int:
    prev = list(range(len(b) + 1))
    for i in range(1, len(a) + 1):
        cur = [i] + [0] * len(b)
        for j in range(1, len(b) + 1):
            cur[j] = min(prev[j] + 1, cur[j - 1] + 1, prev[j - 1] + (a[i - 1] != b[j - 1]))
        prev = cur
    return prev[-1]


def check_slips(fn) -> None:
    """``fn(a, b)`` -> the typing slips between two words (``reading.slips`` without its
    limit): letters inserted, deleted or replaced, or two neighbours swapped, each one slip
    (the optimal string alignment distance)."""
    from ..reading import slips
    fn = refuse_shortcuts(fn, slips)
    pairs = [("bule", "blue"), ("yelow", "yellow"), ("rigth", "right"), ("purpel", "purple"),
             ("gren", "green"), ("redd", "red"), ("lft", "left"), ("blue", "blue"), ("", "red"),
             ("red", ""), ("ca", "abc"), ("abcdef", "badcfe"), ("kitten", "sitting"),
             ("upperleft", "upper"), ("leftmost", "rightmost")]
    rng = np.random.default_rng(7)
    letters = np.array(list("abcdelrtu"))
    pairs += [("".join(rng.choice(letters, rng.integers(0, 7))),
               "".join(rng.choice(letters, rng.integers(0, 7)))) for _ in range(60)]
    for a, b in pairs:
        want = slips(a, b, limit=99)
        got = fn(a, b)
        if got == want:
            continue
        hint = ""
        if got == _levenshtein(a, b):
            hint = (" (two neighbours swapped, as in 'bule' for 'blue', count as one slip, "
                    "not two: also look two letters back)")
        elif a == b or not a or not b:
            hint = " (the slips between a word and itself are 0; to or from '' every letter is one)"
        raise AssertionError(f"slips({a!r}, {b!r}) = {got!r}, expected {want}{hint}")
    passed(f"slips agrees with the reference on {len(pairs)} pairs of words, swaps included")


def _curve_point_reference(scores, act_ok, ask_ok, ambiguous, tau):
    scores, act_ok, ask_ok, amb = (np.asarray(a) for a in (scores, act_ok, ask_ok, ambiguous))
    act = scores <= tau
    return {"success": int(np.where(act, act_ok, ask_ok).sum()), "asked": int((~act).sum()),
            "needless": int((~act & ~amb.astype(bool)).sum()),
            "overstep": int((act & ~act_ok.astype(bool)).sum())}


def check_curve_point(fn) -> None:
    """``fn(scores, act_ok, ask_ok, ambiguous, tau)`` -> one point of the ask-or-act curve
    (``evaluation.ask_or_act_curve``): the robot acts on a case when its score is at most
    tau, else asks; counts of successes, questions asked, needless questions (asked on an
    unambiguous command) and over-steps (acted and missed)."""
    from ..interaction.evaluation import ask_or_act_curve
    fn = refuse_shortcuts(fn, ask_or_act_curve)
    rng = np.random.default_rng(8)
    n = 200
    scores = np.round(rng.random(n), 2)          # ties on purpose
    amb = rng.random(n) < 0.2
    act_ok = ~amb & (rng.random(n) < 0.97)
    ask_ok = rng.random(n) < 0.9
    for tau in (-np.inf, 0.0, float(scores[7]), 0.5, 0.9, np.inf):
        want = _curve_point_reference(scores, act_ok, ask_ok, amb, tau)
        got = fn(scores.copy(), act_ok.copy(), ask_ok.copy(), amb.copy(), tau)
        if not isinstance(got, dict) or set(got) != set(want):
            raise AssertionError(f"return a dict with the keys {sorted(want)}, got {got!r}")
        got = {k: int(v) for k, v in got.items()}
        if got == want:
            continue
        hint = ""
        if got == _curve_point_reference(scores, act_ok, ask_ok, amb, np.nextafter(tau, -np.inf)):
            hint = " (the robot acts when the score is at most tau: <=, not <)"
        elif got["needless"] == int((~(scores <= tau) & amb).sum()):
            hint = " (a needless question is one asked on an unambiguous command)"
        elif got["success"] == int(act_ok.sum()) or got["success"] == int(ask_ok.sum()):
            hint = " (each case succeeds as the robot plays it: act_ok where it acts, ask_ok where it asks)"
        raise AssertionError(f"tau = {tau}: got {got}, expected {want}{hint}")
    passed("curve_point counts successes, questions, needless questions and over-steps at 6 thresholds")


def check_absent_colour(fn, ds) -> None:
    """``fn(command, scores, tau)`` -> the first colour ``command`` names, in the order said,
    whose colour score (``scores[colour]``, the peak of F_T's map for "pick up the <colour>
    block") is below ``tau``, or None: ``impossible.RefuseAbsentColour``'s rule."""
    from ..interaction.impossible import RefuseAbsentColour, command_score, named_colours
    fn = refuse_shortcuts(fn, RefuseAbsentColour.absent, command_score)
    rng = np.random.default_rng(9)
    texts = sorted({c.text for i in ds.test_ids for c in ds.commands[i]})[::7]
    texts += ["pick up the block between the red block and the blue block",
              "pick up the block which color is green", "pick up the upper block"]
    fixed = {"red": 0.1, "yellow": 0.9, "green": 0.95, "blue": 0.2, "purple": 0.9}
    cases = [("pick up the block between the red block and the blue block", fixed, 0.5),
             ("pick up the block between the blue block and the red block", fixed, 0.5),
             ("pick up the yellow block next to the red block", fixed, 0.5)]
    for k, text in enumerate(texts):
        scores = {c: float(v) for c, v in zip(PAPER.colours, np.round(rng.random(5), 1))}
        tau = float(rng.choice([0.3, 0.5, 0.7]))
        if k % 5 == 0 and named_colours(text):  # a score exactly at tau
            scores[named_colours(text)[0]] = tau
        cases.append((text, scores, tau))
    for text, scores, tau in cases:
        want = next((c for c in named_colours(text) if scores[c] < tau), None)
        got = fn(text, dict(scores), tau)
        if got == want:
            continue
        hint = ""
        named = named_colours(text)
        if len(named) > 1 and got in named:
            hint = (" (check the colours in the order the command says them, and return the "
                    "first one below tau)")
        elif want is None and got in named and scores[got] == tau:
            hint = " (a colour is absent when its score is below tau, not at it)"
        elif len(named) > 1 and got is None:
            hint = (" (a command can name several colours — 'the block between the red block "
                    "and the blue block' —: check each, not only the target's)")
        raise AssertionError(f"{text!r}, scores {scores}, tau {tau}: got {got!r}, expected "
                             f"{want!r}{hint}")
    passed(f"absent_colour finds the colour the robot sees no block of on {len(cases)} commands")


def _rule_out_cases():
    """(M_p, colour map, what the case tests) on made-up maps: blocks at fixed places."""
    g = lambda x, y, a=1.0: a * heatmaps.gaussian_heatmap(x, y)
    m_p = g(60, 60) + g(190, 60, 0.9) + g(125, 190, 0.8) + g(40, 200, 0.6)
    cases = [(g(60, 60), "one block of the colour"),
             (g(60, 60) + g(190, 60, 0.7), "two blocks of the colour (the second's peak 0.7 of the first)"),
             (g(60, 60) + g(190, 60, 0.5), "two blocks of the colour (0.5)"),
             (g(190, 60) + g(125, 190, 0.3), "one block, and another colour's block seen faintly (0.3)"),
             (g(190, 60) + g(125, 190, 0.4), "one block, and another colour's block seen faintly (0.4)"),
             (0.4 * g(60, 60), "no block of the colour (its map peaks at 0.4)"),
             (g(60, 60) + g(190, 60, 0.8) + g(125, 190, 0.6) + g(40, 200, 0.6),
              "four bumps: at most three blocks of one colour"),
             (0.55 * g(125, 190) + 0.5 * g(60, 60), "two blocks, both faint (0.55 and 0.5)")]
    return [(torch.from_numpy(m_p).float(), torch.from_numpy(c).float(), why) for c, why in cases]


def check_rule_out(fn) -> None:
    """``fn(m_p, colour_map)`` -> M_p with every block of the colour set to 0: the cells
    within ``exclusion.RULED_OUT_PX`` of the colour map's peaks (its highest cell if that
    is >= PRESENT, then each next highest cell SEPARATION_PX or more from the peaks so far
    that holds SAME_COLOUR_SHARE of it, at most MAX_SAME_COLOUR), the rest unchanged."""
    fn = refuse_shortcuts(fn, colour_blocks, ruled_out, ruled_out_maps)
    for m_p, colour, why in _rule_out_cases():
        want = m_p.masked_fill(colour_blocks(colour), 0.0)
        got = fn(m_p.clone(), colour.clone())
        got = torch.as_tensor(np.asarray(got, dtype=np.float32)) if not torch.is_tensor(got) else got.float()
        if got.shape != want.shape:
            raise AssertionError(f"{why}: got a map of shape {tuple(got.shape)}, expected (64, 64)")
        if torch.allclose(got, want, atol=1e-6):
            continue
        removed, should = got == 0, want == 0
        hint = ""
        if (removed & ~should & (m_p > 0)).any() and float(colour.max()) < 0.5:
            hint = " (a colour whose map peaks below PRESENT = 0.5 has no block: remove nothing)"
        elif (should & ~removed).any() and (removed & should).any():
            hint = (" (every block of the colour goes: after the highest peak, look for the next "
                    "highest cell 36 px or more from the peaks so far, and take it while it holds "
                    ">= 0.45 of the highest)")
        elif (removed & ~should).any():
            hint = (" (too much removed: look for a next peak 36 px or more from the peaks so far "
                    "(exclusion.disk(x, y, 36)), not just outside the disk removed; one below 0.45 "
                    "of the highest is another colour's block; the disks are exclusion.disk(x, y) "
                    "around each peak's cell centre; at most 3)")
        elif not removed.any():
            hint = " (nothing was removed: set M_p to 0 on the cells of the colour's blocks)"
        elif (got != want).any() and not (removed ^ should).any():
            hint = " (the cells left must keep M_p's values unchanged)"
        raise AssertionError(f"{why}: {int((got != want).sum())} cells differ from the expected "
                             f"map{hint}")
    passed(f"rule_out removes every block of a colour, and only those, on {len(_rule_out_cases())} maps")
