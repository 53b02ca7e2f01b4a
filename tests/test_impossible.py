"""Impossible commands: the robot refuses a command naming a colour it sees no block of,
and the policy's decide() says so."""
import json
import shutil

import numpy as np
import pytest

from it2p_lite import weights
from it2p_lite.app.reproduce import beyond_the_paper
from it2p_lite.interaction import impossible as I
from it2p_lite.interaction.choosers import FQChooser, GroundedChooser
from it2p_lite.interaction.evaluation import evaluate_refusal, format_refusal, truthful_cases
from it2p_lite.interaction.dialogue import play
from it2p_lite.interaction.policy import Policy, ask_or_act, shipped_policy
from it2p_lite.interaction.robot import Robot
from it2p_lite.interaction.simulator import question_text, unambiguous_case

IMAGE = 15  # a test image with purple, blue and yellow blocks: no red, no green


@pytest.fixture(scope="module")
def robot(dataset):
    r = Robot(samples=8)
    r.look(dataset.image(IMAGE))
    return r


def test_the_image_lacks_red_and_green(dataset):
    assert {b.colour for b in dataset.blocks(IMAGE)} == {"purple", "blue", "yellow"}


def test_refuses_an_absent_colour_and_not_a_present_one(robot):
    rule = I.RefuseAbsentColour(weights.refusal_threshold()["tau"])
    assert rule.absent(robot, "pick up the red block") == "red"
    assert rule.absent(robot, "pick up the left green block") == "green"
    assert rule.absent(robot, "pick up the block between the red block and the blue block") == "red"
    for ok in ("pick up the purple block", "pick up the left yellow block", "pick up the upper block"):
        assert rule.absent(robot, ok) is None
    scores = I.colour_scores(robot)
    assert min(scores[c] for c in ("purple", "blue", "yellow")) > max(scores["red"], scores["green"])


def test_decide_refuses_asks_and_picks(dataset, robot):
    policy = shipped_policy()
    assert policy.refuse is not None
    cmd = "pick up the red block"
    d = policy.decide(robot, cmd, *robot.heatmaps(cmd))
    assert (d.action, d.question, d.say, d.colour, d.point) == (
        "refuse", None, "I see no red block.", "red", None)
    target = next(c for c in dataset.commands[IMAGE] if c.text == "pick up the blue block")
    d = policy.decide(robot, target.text, *robot.heatmaps(target.text))
    assert d.action == "pick" and d.question is None and d.colour is None
    assert np.hypot(d.point[0] - target.x, d.point[1] - target.y) < 20
    assert d.say == f"Picking the block at ({d.point[0]:.0f}, {d.point[1]:.0f})."
    grounded = GroundedChooser()
    asking = ask_or_act(grounded, grounded, tau=-np.inf)  # always asks, never refuses
    d = asking.decide(robot, cmd, *robot.heatmaps(cmd))
    assert d.action == "ask" and d.question is not None and d.say == question_text(d.question)
    with pytest.raises(ValueError, match="non-empty str"):
        policy.decide(robot, "  ", *robot.heatmaps(cmd))
    with pytest.raises(TypeError, match="absent"):
        Policy(grounded, refuse=0.5)


def test_play_ends_on_a_refusal(dataset):
    target = next(c for c in dataset.commands[IMAGE] if c.text == "pick up the left purple block")
    case = unambiguous_case(dataset, target)
    case.text = "pick up the left green block"
    ep = play(Robot(samples=8), dataset, case, shipped_policy(), mode="truthful")
    assert ep.refused_command and not ep.success and ep.said == "I see no green block."
    assert ep.questions == []


def test_generated_impossible_commands():
    cmds = ["pick up the red block", "pick up the block between the red block and the blue block",
            "pick up the left block"]
    out = I.impossible_commands(cmds, {"red", "blue"})
    assert len(out) == 3 + 2 * 3 and len({t for t, _ in out}) == len(out)
    for text, colour in out:
        assert colour in ("yellow", "green", "purple") and colour in text.split()
    assert ("pick up the block between the red block and the green block", "green") in out
    with pytest.raises(ValueError, match="no colour word number 1"):
        I.swap_colour("pick up the red block", 1, "blue")


def test_threshold_sits_in_the_widest_gap():
    assert I.refusal_threshold([0.9, 0.95, 1.0, np.inf], [0.1, 0.2, 0.5]) == pytest.approx(0.7)
    # one impossible command scores high: missing it costs less than refusing two possible ones
    tau = I.refusal_threshold([0.6, 0.65, 0.9, 1.0], [0.1, 0.2, 0.7])
    assert 0.2 < tau < 0.6
    with pytest.raises(ValueError, match="possible and impossible"):
        I.refusal_threshold([np.inf], [0.1])
    with pytest.raises(ValueError, match="finite"):
        I.RefuseAbsentColour(float("nan"))


def test_the_shipped_threshold_is_checked(tmp_path):
    t = weights.refusal_threshold()
    assert t["t2p_sha256"] == weights.manifest()["t2p"]["sha256"] and 0 < t["tau"] < 1
    shutil.copy(weights.WEIGHTS_DIR / "manifest.json", tmp_path / "manifest.json")
    with pytest.raises(weights.WeightsError, match="refusal.json is missing"):
        weights.refusal_threshold(tmp_path)
    (tmp_path / "refusal.json").write_text(json.dumps(weights.with_digest({**t, "t2p_sha256": "0" * 64})))
    with pytest.raises(weights.WeightsError, match="another F_T"):
        weights.refusal_threshold(tmp_path)
    (tmp_path / "refusal.json").write_text(json.dumps({**t, "tau": "low"}))
    with pytest.raises(weights.WeightsError, match="tau must be a finite number"):
        weights.refusal_threshold(tmp_path)
    (tmp_path / "refusal.json").write_text(json.dumps({**t, "tau": -5.0}))  # it would never refuse
    with pytest.raises(weights.WeightsError, match="refusal.json is not the one calibrate wrote"):
        weights.refusal_threshold(tmp_path)


def test_refusal_rows_on_two_test_images(dataset, robot):
    rule = I.RefuseAbsentColour(weights.refusal_threshold()["tau"])
    res = evaluate_refusal(dataset, robot, rule, images=[IMAGE, 76])  # 76 has all 5 colours
    n15 = len(I.image_impossible_commands(dataset, IMAGE))
    assert res.n_impossible == n15 > 0 and len(I.image_impossible_commands(dataset, 76)) == 0
    assert res.n_unambiguous == len(dataset.commands[IMAGE]) + len(dataset.commands[76])
    assert res.impossible_refused == n15 and res.unambiguous_refused == 0
    assert "impossible commands" in format_refusal(res)


def test_reproduce_prints_the_new_rows(dataset):
    cases = truthful_cases(dataset)
    blocks = beyond_the_paper(dataset, Robot(samples=8), FQChooser(), GroundedChooser(), tau=0.5,
                              cases=cases[:2] + cases[994:996], images=[IMAGE])
    text = "\n".join(blocks)
    for line in ("impossible commands", "unambiguous (false)", "ambiguous (false)",
                 "Truthful: F_Q x grounded, one question", "Truthful: ask or act, <=1 question",
                 "Truthful: ask or act, <=3 (shipped)", "Yes/no person: ask or act (shipped policy)",
                 "2 ambiguous", "negated (not, but, except, non-, don't)", "answers naming an absent colour"):
        assert line in text
