"""The truthful answerer (simulator mode "truthful"): it answers every question about the
block meant, refuses none, and a wrong "This one?" still fails the case."""
from pathlib import Path

import pytest

from it2p_lite import data as D
from it2p_lite.interaction import simulator
from it2p_lite.interaction.choosers import FQChooser, GroundedChooser
from it2p_lite.interaction.evaluation import (format_truthful, truthful_cases, truthful_policies,
                                              truthful_rows)
from it2p_lite.interaction.robot import Robot

CASE = D.SimulatorCase(0, "pick up the block", 100.0, 100.0, "red", "left upperleft")


def truthful(question, command="pick up the block", pointed=None):
    return simulator.answer(CASE, question, command, None, pointed=pointed, mode="truthful")


def test_colour_questions_get_the_blocks_colour():
    yes, other = truthful("red"), truthful("blue")
    assert (yes.text, yes.words, yes.ok, yes.done) == ("yes", ["red"], True, False)
    assert (other.text, other.words, other.ok) == ("red", ["red"], True)


def test_position_questions_get_yes_or_the_blocks_position_word():
    assert (truthful("left").text, truthful("left").words) == ("yes", ["left"])
    assert (truthful("upperleft").text, truthful("upperleft").words) == ("yes", ["upper", "left"])
    right = truthful("right")
    assert (right.text, right.words, right.ok) == ("left", ["left"], True)


def test_this_one_is_yes_on_the_block_meant_and_fails_the_case_elsewhere():
    hit, miss = truthful("this", pointed=(105.0, 98.0)), truthful("this", pointed=(180.0, 40.0))
    assert hit.ok and hit.done and hit.text == "yes"
    assert not miss.ok and miss.done and miss.text == "no" and not miss.refused
    with pytest.raises(ValueError, match="pixel"):
        truthful("this")


def test_it_never_refuses_what_the_paper_simulator_refuses():
    command = "pick up the red block"  # "Red one?" repeats it, and "blue" is not on the list
    for q in ("red", "blue", "lowerright"):
        paper = simulator.answer(CASE, q, command, ["left"], mode="paper")
        assert paper.refused
        ans = truthful(q, command)
        assert ans.ok and not ans.refused and ans.words
    assert truthful("red", command).text == "yes"


def test_bad_mode_and_missing_attributes_are_one_line_errors():
    with pytest.raises(ValueError, match="unknown simulator mode 'honest'"):
        simulator.answer(CASE, "red", "pick up the block", None, mode="honest")
    with pytest.raises(ValueError, match="needs the questions valid"):
        simulator.answer(CASE, "red", "pick up the block", None)
    bare = D.SimulatorCase(0, "pick up the block", 1.0, 1.0, "", "")
    for q in ("red", "left"):
        with pytest.raises(ValueError, match="no colour") as e:
            simulator.answer(bare, q, "pick up the block", None, mode="truthful")
        assert "\n" not in str(e.value)


def test_position_words_from_the_commands_that_place_the_block():
    assert simulator._place_labels("pick up the red block at the lower right corner") == ["lowerright"]
    assert simulator._place_labels("pick up the top block which color is purple") == ["upper"]
    assert simulator._place_labels("pick up the lower center block") == ["lower", "middle"]
    assert simulator._place_labels("pick up the block between the blue block and the red block") == []
    assert simulator._place_labels("pick up the red block") == []


def test_position_falls_back_to_the_blocks_place_among_the_others():
    cmds = [D.Command(0, "pick up the red block", 10.0, 10.0),
            D.Command(0, "pick up the blue block", 200.0, 100.0),
            D.Command(0, "pick up the green block", 100.0, 200.0)]
    ds = D.Dataset(Path("."), commands={0: cmds})
    assert simulator.block_position(ds, 0, 10.0, 10.0) == "upperleft"
    assert simulator.block_position(ds, 0, 200.0, 100.0) == "right"
    assert simulator.block_position(ds, 0, 100.0, 200.0) == "lower"
    assert simulator.unambiguous_case(ds, cmds[1]).colour == "blue"


def test_unambiguous_cases_of_a_real_image(dataset):
    cmd = next(c for c in dataset.commands[76] if c.text == "pick up the left purple block")
    case = simulator.unambiguous_case(dataset, cmd)
    assert case.colour == "purple" and set(case.position.split()) == {"upper", "left"}
    cases = truthful_cases(dataset)
    assert len(cases) == 1259 and sum(a for _, a in cases) == 265
    assert all(c.colour in D.COLOURS and c.position.split() for c, _ in cases)


def test_truthful_rows_on_a_few_cases(dataset):
    cases = truthful_cases(dataset)
    few = cases[:3] + cases[994:998]
    rows = truthful_rows(dataset, Robot(samples=8),
                         truthful_policies(FQChooser(), GroundedChooser(), tau=0.5, refusal_tau=0.5),
                         cases=few)
    assert [(r.system, r.cases) for r in rows] == [
        ("it2p-combined", "one question"), ("ask-or-act", "one question at most"),
        ("shipped", "ask-or-act")]
    one, once, shipped = rows
    assert all(r.n == 7 and r.n_ambiguous == 4 and r.n_unambiguous == 3 for r in rows)
    assert one.questions_ambiguous == 1.0 and one.asked_unambiguous == 3  # it always asks
    assert once.questions_ambiguous <= 1 and 0 <= shipped.questions_ambiguous <= 3
    # the first decision is the same rule: the same unambiguous commands are asked about
    assert shipped.asked_unambiguous == once.asked_unambiguous
    text = format_truthful(rows)
    assert "Truthful: ask or act, <=3 (shipped)" in text and "<=1 question" in text
