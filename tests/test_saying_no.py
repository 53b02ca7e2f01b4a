"""The robot on people who say no: answers of "no", negated commands, refusal at every
turn, scenes with no blocks (``exclusion``, ``Policy.respond``, ``negation_cases``)."""
import numpy as np
import pytest

from it2p_lite import data as D
from it2p_lite import heatmaps
from it2p_lite.app.predict import Predictor
from it2p_lite.interaction import negation_cases as N
from it2p_lite.interaction import simulator
from it2p_lite.interaction.exclusion import (blocks_left, colour_blocks, disk, hear, seen_blocks,
                                             split_answers)
from it2p_lite.interaction.dialogue import play
from it2p_lite.interaction.maps import question_labels
from it2p_lite.interaction.policy import shipped_policy
from it2p_lite.vocabulary import PAPER


@pytest.fixture(scope="module")
def predictor():
    return Predictor()


def _colour_at(dataset, image, r):
    b = N.picked_block(dataset, image, (r["x"], r["y"]))
    return None if b is None else b.colour


def test_a_no_rules_out_the_colour_asked(dataset, predictor):
    image = str(dataset.image_path(15))
    first = predictor.predict(image, "pick up the upper block")
    assert first["action"] == "ask" and first["question"] in dataset_colours(dataset, 15)
    q = first["question"]
    for kw in ({"answers": ["no"]}, {"answers": ["Nope."]}, {"answers": ["not that one"]}):
        r = predictor.predict(image, "pick up the upper block", [q], **kw)
        assert _colour_at(dataset, 15, r) != q, (kw, r)   # whatever it does, never the block denied
    appended = predictor.predict(image, "pick up the upper block no", [q])
    assert (appended["x"], appended["y"]) == (r["x"], r["y"]) and appended["read"] == r["read"]
    other = next(c for c in ("purple", "yellow") if c != q)
    r = predictor.predict(image, "pick up the upper block", [q], ["no, the %s one" % other])
    assert r["action"] == "pick" and _colour_at(dataset, 15, r) == other
    r = predictor.predict(image, "pick up the upper block", [q], ["yes"])
    assert r["action"] == "pick" and _colour_at(dataset, 15, r) == q


def dataset_colours(dataset, image):
    return {b.colour for b in dataset.blocks(image)}


def test_refusal_at_every_turn_and_no_blocks(dataset, predictor):
    image = str(dataset.image_path(15))
    assert "red" not in dataset_colours(dataset, 15)
    for asked, answers, command in ((["yellow"], ["no, the red one"], "pick up the upper block"),
                                    (["left"], None, "pick up the upper block red"),
                                    (["yellow", "left"], None, "pick up the block red")):
        r = predictor.predict(image, command, asked, answers)
        assert (r["action"], r["say"]) == ("refuse", "I see no red block."), (asked, command)
    rng = np.random.default_rng(0)
    for scene in (np.zeros((250, 250, 3), np.uint8), np.full((250, 250, 3), 255, np.uint8),
                  rng.integers(0, 256, (250, 250, 3)).astype(np.uint8), np.zeros((1, 1, 3), np.uint8)):
        r = predictor.predict(scene, "pick up the blue block")
        assert (r["action"], r["say"]) == ("refuse", "I see no blocks.")


def test_commands_it_cannot_read_are_not_picked(dataset, predictor):
    image = str(dataset.image_path(15))
    for command, action, said in (("coge el bloque amarillo", "refuse", "I can't read the command"),
                                  ("pick up the gold block", "refuse", "I see no gold block."),
                                  ("stop", "refuse", "I can't read the command"),
                                  ("pick up the blew block", "ask", "I don't know the word 'blew'"),
                                  ("pick up the bed block", "ask", "did you mean red?")):
        r = predictor.predict(image, command)
        assert r["action"] == action and said in r["say"], (command, r)


def test_alternatives_take_the_one_there(dataset, predictor):
    image = str(dataset.image_path(15))
    blue = [b for b in dataset.blocks(15) if b.colour == "blue"]
    assert len(blue) == 1
    r = predictor.predict(image, "pick up the red or blue block")
    assert r["action"] == "pick" and _colour_at(dataset, 15, r) == "blue"
    assert r["read"] == "pick up the block"
    r = predictor.predict(image, "pick up the red block or the orange block")
    assert r["action"] == "refuse"


def test_split_answers_and_hear():
    assert split_answers("pick up the upper block no", ["yellow"]) == ("pick up the upper block", ["no"])
    assert split_answers("pick up the upper block purple no", ["upper", "yellow"]) == \
        ("pick up the upper block purple", ["no"])
    assert split_answers("pick up the block", []) == ("pick up the block", [])
    h = hear("pick up the upper block", ["yellow", "left"], ["no", "yes"])
    assert h.command == "pick up the upper block left" and h.denied == ("yellow",)
    assert [w for w, _ in h.excluded] == ["yellow"]
    with pytest.raises(ValueError, match="one answer a question"):
        hear("pick up the block", ["yellow"], [])


def test_yes_no_person(dataset):
    case = D.SimulatorCase(15, "pick up the upper block", 44.0, 99.0, "purple", "upperleft upper left")
    assert simulator.answer(case, "purple", case.text, None, mode="yesno").text == "yes"
    assert simulator.answer(case, "yellow", case.text, None, mode="yesno").text == "no"
    assert simulator.answer(case, "left", case.text, None, mode="yesno").text == "yes"
    assert simulator.answer(case, "right", case.text, None, mode="yesno").text == "no"
    no = simulator.answer(case, "this", case.text, None, pointed=(216.0, 80.0), mode="yesno")
    assert (no.text, no.ok, no.done) == ("no", True, False)     # the dialogue goes on


@pytest.mark.slow
def test_the_yes_no_person_and_negated_commands_never_get_an_excluded_block(dataset):
    """On three test images: no pick of a block whose colour was said "no" to or
    excluded by the command; the yes/no person is helped as often as the paper's."""
    from it2p_lite.interaction.robot import Robot
    robot, policy = Robot(samples=100), shipped_policy()
    images = list(dataset.test_ids)[:3]
    neg = N.negated_outcomes(dataset, robot, policy, images)
    assert neg.n >= 3 * len(N.NEGATED) and neg.excluded == 0 and neg.missed == 0, neg.errors
    cases = [c for c in dataset.simulator_cases() if c.image in images]
    yn = N.yes_no_result(dataset, robot, policy, cases)
    assert yn.denied_picks == 0 and yn.success >= 0.75 * yn.n and yn.questions <= 2.0, yn
    paper = sum(play(robot, dataset, c, policy).success for c in cases)
    assert yn.success >= paper - 2


def test_every_place_said_no_to_leaves_nothing_to_pick(dataset, predictor):
    """Image 15's three blocks are the upper, lower, left and right one: "no" to all four
    leaves none. A spurious second peak of the purple map, beside the purple block, used to
    count as a block left, and the forced pick landed on the purple block said no to."""
    image = str(dataset.image_path(15))
    places = ["upper", "lower", "left", "right"]
    r = predictor.predict(image, "pick up the block", places, ["no"] * 4)
    assert r["action"] == "refuse" and r["say"] == "Every block I see is one you ruled out.", r
    for k in range(1, 4):   # fewer "no"s: whatever it does, no block said no to
        r = predictor.predict(image, "pick up the block", places[:k], ["no"] * k)
        if r["action"] == "pick":
            ruled = {predictor.predict(image, f"pick up the block {p}")["x"] for p in places[:k]}
            b = N.picked_block(dataset, 15, (r["x"], r["y"]))
            assert b is not None and all(abs(b.x - x) > 20 for x in ruled), (k, r)


def test_a_pick_on_a_negated_command_is_a_block_left(dataset, predictor):
    """Test image 422, "pick up any block except the yellow one": the robot picks at once.
    With the yellow block ruled out, M_p's argmax lay between blocks, on none; the pick is
    now the centre of a block left, as after a "no"."""
    for command in ("pick up any block except the yellow one",
                    "pick up a block other than the yellow block"):
        r = predictor.predict(str(dataset.image_path(422)), command)
        b = N.picked_block(dataset, 422, (r["x"], r["y"]))
        assert r["action"] == "pick" and b is not None and b.colour != "yellow", r
        assert np.hypot(r["x"] - b.x, r["y"] - b.y) < 8


def test_a_colour_is_ruled_out_with_every_block_of_it():
    heat = np.zeros((64, 64), np.float32)
    heat += heatmaps.gaussian_heatmap(60, 60)
    heat += 0.7 * heatmaps.gaussian_heatmap(190, 60)
    heat += 0.2 * heatmaps.gaussian_heatmap(125, 190)    # another colour's block, seen faintly
    import torch
    mask = colour_blocks(torch.from_numpy(heat))
    assert mask[disk(60, 60, 15)].all() and mask[disk(190, 60, 15)].all() and not mask[disk(125, 190)].any()
    assert not colour_blocks(torch.from_numpy(0.3 * heat)).any()   # no block of it at all


def test_a_no_that_leaves_one_block_picks_its_centre_without_asking_again(dataset, predictor):
    """Issue 29: after "Yellow one?" -> "no" one of the two blocks meant is left: the robot
    picks it at once, at the block's centre, not at the edge of the disk ruled out."""
    for image, command, candidates in ((26, "pick up the left block", {"yellow", "purple"}),
                                       (66, "pick up the upper block", {"yellow", "blue"})):
        path = str(dataset.image_path(image))
        first = predictor.predict(path, command)
        assert first["action"] == "ask" and first["question"] in candidates, first
        (kept,) = candidates - {first["question"]}
        r = predictor.predict(path, command, [first["question"]], ["no"])
        b = N.picked_block(dataset, image, (r["x"], r["y"]))
        assert r["action"] == "pick" and b is not None and b.colour == kept, r
        assert np.hypot(r["x"] - b.x, r["y"] - b.y) < 8


class _Seen:
    """A robot whose canonical maps hold the given (colour, x, y, height) blocks."""
    vocabulary = PAPER

    def __init__(self, blocks):
        self.maps = np.zeros((len(question_labels(PAPER)), 64, 64), np.float32)
        for colour, x, y, h in blocks:
            self.maps[question_labels(PAPER).index(colour)] += h * heatmaps.gaussian_heatmap(x, y)

    def canonical_maps(self):
        import torch
        return torch.from_numpy(self.maps)


def test_the_blocks_seen_and_their_share_of_what_is_left():
    import torch
    robot = _Seen([("red", 60, 60, 1.0), ("blue", 190, 190, 0.9),
                   ("green", 66, 64, 0.6)])   # green's map finds the red block too: one block
    seen = seen_blocks(robot)
    assert [c for _, _, c in seen] == ["red", "blue"]
    assert all(np.hypot(x - bx, y - by) < 5 for (x, y, _), (bx, by) in zip(seen, [(60, 60), (190, 190)]))
    m_p = torch.from_numpy(0.9 * heatmaps.gaussian_heatmap(190, 190) + 0.05 * heatmaps.gaussian_heatmap(60, 60))
    left = blocks_left(robot, m_p)
    assert [c for *_, c in left] == ["blue", "red"] and left[0][0] > 10 * left[1][0]
    assert blocks_left(robot, torch.zeros(64, 64)) == []          # nothing left: no block
    # a block ruled out by a disk a little off its centre keeps some mass at its edge: not left
    ruled = m_p.masked_fill(disk(186, 186), 0.0)
    assert float(ruled[disk(190, 190)].sum()) > 0
    assert [c for *_, c in blocks_left(robot, ruled)] == ["red"]
    assert seen_blocks(_Seen([])) == []
