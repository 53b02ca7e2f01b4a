import numpy as np
import pytest
import torch

from it2p_lite import data as D
from it2p_lite.table import Row, format_table
from it2p_lite.interaction import ask_or_act as ask_or_act_module
from it2p_lite.interaction.choosers import CombinedChooser, FQChooser, GroundedChooser, load_grounded
from it2p_lite.interaction.evaluation import (ask_or_act_cases, ask_or_act_curve, curve_table,
                                              evaluate_ask_or_act, interactive_rows, level_text,
                                              plot_curve, table_policies)
from it2p_lite.interaction.dialogue import play
from it2p_lite.interaction.policy import ask_or_act
from it2p_lite.interaction.robot import Robot
from it2p_lite.training.calibration import calibration_set, split_train_images
from it2p_lite.weights import load_t2p

from helpers import brute_force_threshold


@pytest.mark.parametrize("seed", range(20))
def test_conformal_threshold_matches_brute_force(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(5, 400))
    scores = np.round(rng.random(n), int(rng.integers(1, 4)))  # ties too
    wrong = rng.random(n) < scores * rng.random()               # confident ones are right
    for level in (0.5, 0.8, 0.9, 0.98):
        assert ask_or_act_module.conformal_threshold(scores, wrong, level) == brute_force_threshold(scores, wrong, level)


def test_threshold_keeps_the_risk_below_the_level_on_fresh_draws():
    rng = np.random.default_rng(0)
    def draw(n):
        s = rng.random(n)
        return s, rng.random(n) < s ** 3
    risks = []
    for _ in range(200):
        tau = ask_or_act_module.conformal_threshold(*draw(300), level=0.9)
        s, w = draw(2000)
        risks.append(np.mean((s <= tau) & w))
    assert np.mean(risks) <= 0.1  # the guarantee holds on average over calibration sets
    assert np.mean(risks) > 0.07  # ... and is not met by asking far too often


def test_threshold_edge_cases():
    assert ask_or_act_module.conformal_threshold([0.1, 0.2], [True, True], 0.9) == -np.inf
    assert ask_or_act_module.conformal_threshold(np.linspace(0, 1, 200), np.zeros(200, bool), 0.98) == 1.0
    for bad in (dict(scores=[], wrong=[]), dict(scores=[0.1], wrong=[True, False])):
        with pytest.raises(ValueError, match="same"):
            ask_or_act_module.conformal_threshold(bad["scores"], bad["wrong"])
    with pytest.raises(ValueError, match="level"):
        ask_or_act_module.conformal_threshold([0.1], [False], 1.0)


def test_act_score_is_one_minus_the_chance_of_this_among_allowed_questions():
    logits = torch.zeros(15)
    assert abs(ask_or_act_module.act_score(logits, "pick up the block") - 14 / 15) < 1e-6
    logits[0] = 20.0
    assert ask_or_act_module.act_score(logits, "pick up the block") < 1e-6
    logits = torch.zeros(15)
    logits[D.QUESTIONS.index("red")] = 50.0  # a question the command repeats does not count
    assert abs(ask_or_act_module.act_score(logits, "pick up the red block") - 13 / 14) < 1e-6


def test_calibration_defaults_to_the_images_the_chooser_never_saw(dataset):
    fit, held = split_train_images(dataset)
    assert not set(fit) & set(held) and sorted(fit + held) == sorted(dataset.train_ids)
    assert len(held) == len(dataset.train_ids[::5])


def test_calibration_uses_training_images_in_the_test_mixture(dataset):
    with pytest.raises(ValueError, match="training images only"):
        calibration_set(dataset, load_t2p(), load_grounded(), images=[dataset.test_ids[0]])
    cal = calibration_set(dataset, load_t2p(), load_grounded(), images=dataset.train_ids[:6],
                          progress=False)
    share = cal.ambiguous.mean()
    assert len(cal.scores) == len(cal.wrong) == len(cal.ambiguous) > 10
    assert abs(share - ask_or_act_module.AMBIGUOUS_SHARE) < 0.1 and cal.wrong[cal.ambiguous].all()
    assert np.mean(cal.scores[cal.ambiguous]) > np.mean(cal.scores[~cal.ambiguous])


def test_held_out_choices_count_valid_best_questions_on_training_images(dataset):
    from it2p_lite.training.calibration import held_out_choices
    from it2p_lite.weights import load_qgn
    with pytest.raises(ValueError, match="training images only"):
        held_out_choices(dataset, load_t2p(), load_grounded(), {}, images=[dataset.test_ids[0]])
    ids = split_train_images(dataset)[1][:6]
    qgn = load_qgn()
    got = held_out_choices(dataset, load_t2p(), load_grounded(), {"a": qgn, "b": qgn},
                           images=ids, progress=False)
    assert got["commands"] == sum(len(dataset.questions("ambiguous", i)) for i in ids) > 5
    assert got["a"] == got["b"]  # the same network scores the same
    assert 0.5 < got["a"]["fq"] <= 1 and 0.5 < got["a"]["combined"] <= 1


def test_all_test_cases_and_what_the_simulator_accepts(dataset):
    cases = ask_or_act_cases(dataset)
    assert len(cases) == 1259 and sum(a for _, _, a in cases) == 265
    assert all(v == ["this"] for _, v, a in cases if not a)


def test_ask_or_act_acts_below_the_threshold_and_asks_above(dataset):
    robot = Robot(samples=8)
    case, valid, _ = next(c for c in ask_or_act_cases(dataset) if c[2])
    grounded = GroundedChooser()
    acted = play(robot, dataset, case, ask_or_act(grounded, grounded, tau=np.inf), valid)
    assert acted.questions == [] and acted.command == case.text
    asked = play(robot, dataset, case, ask_or_act(grounded, grounded, tau=-np.inf), valid)
    assert len(asked.questions) == 1


def test_table_rows_on_a_few_cases_count_questions_and_refusals(dataset):
    robot = Robot(samples=8)
    cases = dataset.simulator_cases()[:6]
    grounded = GroundedChooser()
    policies = table_policies(FQChooser(), grounded, tau=0.5)
    chosen = [policies[0], policies[2], policies[4]]
    rows = interactive_rows(dataset, robot, chosen, cases=cases)
    assert [(r.system, r.cases) for r in rows] == [
        ("it2p", "one question"), ("it2p-combined", "one question"), ("it2p-combined", "multi-turn")]
    for r in rows:
        assert r.n == 6 and 0 <= r.hits <= 6 and 0 <= r.refused <= 6
    assert rows[0].questions == rows[1].questions == 1.0 and rows[2].questions <= 3
    always_act = ask_or_act_module.CalibratedStop(grounded, np.inf)
    assert always_act(robot, cases[0].text, *robot.heatmaps(cases[0].text))
    assert "ask or act" in format_table(rows + [Row("ask-or-act", "all", 4, 3, 0.5, 1)])


def test_the_curve_equals_ask_or_act_played_at_each_levels_threshold(dataset, tmp_path):
    robot = Robot(samples=8)
    all_cases = ask_or_act_cases(dataset)
    cases = all_cases[:5] + [c for c in all_cases if c[2]][:5]
    grounded, fq = GroundedChooser(), FQChooser()
    chooser = CombinedChooser(fq, grounded)
    # scores spread so that the levels give different thresholds on these cases
    scores = []
    for c, _, _ in cases:
        robot.look(dataset.image(c.image))
        scores.append(ask_or_act_module.act_score(grounded.scores(robot, c.text, *robot.heatmaps(c.text)), c.text))
    cal = ask_or_act_module.Calibration(np.array(scores), np.array([amb for *_, amb in cases]),
                        np.array([amb for *_, amb in cases]))
    points = ask_or_act_curve(robot, dataset, chooser, grounded, cal, levels=(0.5, 0.8, 0.95),
                              cases=cases)
    for p in points:
        res = evaluate_ask_or_act(robot, dataset, ask_or_act(chooser, grounded, p.tau), cases)
        assert (p.success, p.asked, p.needless) == (
            res.success, res.asked_ambiguous + res.asked_unambiguous, res.asked_unambiguous)
        assert p.overstep == res.acted_wrong and p.n == 10 and p.n_unambiguous == 5
    assert [p.asked for p in points] == sorted(p.asked for p in points)  # a higher level asks more
    assert "| 0.80 |" in curve_table(points)
    assert [level_text(v) for v in (0.8, 0.98, 0.985, 0.99)] == ["0.80", "0.98", "0.985", "0.99"]
    assert plot_curve(points, tmp_path / "curve.png").stat().st_size > 5000


@pytest.mark.parametrize("level", [0.8, 0.9, 0.95, 0.98])
def test_the_conformal_threshold_agrees_with_mapie(dataset, level):
    """The hand-written threshold against MAPIE's conformal risk control (its CRC bound and
    its search for the largest safe parameter) on the same calibration scores."""
    from mapie.risk_control.methods import find_best_predict_param, get_r_hat_plus
    cal = calibration_set(dataset, load_t2p(), load_grounded(), images=dataset.train_ids[:6],
                          progress=False)
    rng = np.random.default_rng(int(100 * level))
    synthetic = rng.random(400), rng.random(400)
    for scores, wrong in ((cal.scores, cal.wrong),
                          (synthetic[0], synthetic[1] < 0.6 * synthetic[0])):
        lambdas = np.unique(scores)
        risks = (wrong[:, None] & (scores[:, None] <= lambdas[None, :])).astype(float)
        _, r_hat_plus = get_r_hat_plus(risks, lambdas, "crc", None, None, None)
        ours = ask_or_act_module.conformal_threshold(scores, wrong, level)
        if (r_hat_plus > 1 - level + 1e-12).all():  # no safe parameter: MAPIE returns its edge
            assert ours == -np.inf
            continue
        theirs = find_best_predict_param(lambdas, r_hat_plus, np.array([1 - level]))[0]
        assert ours == pytest.approx(theirs), (level, ours, theirs)
