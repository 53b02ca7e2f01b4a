import pytest

from it2p_lite import data as D
from it2p_lite.interaction.simulator import answer, extend_command, question_text

CASE = D.SimulatorCase(15, "pick up the upper block", 37, 101, "purple", "upperleft upper left")
VALID = ["left", "right", "purple", "yellow", "upperleft", "lowerright", "this"]


def test_question_text():
    assert question_text("upperright") == "Upper right one?"
    assert question_text("this") == "This one?" and question_text("red") == "Red one?"
    with pytest.raises(ValueError, match="unknown question"):
        question_text("bigger")


def test_colour_question_answers_with_the_intended_colour():
    a = answer(CASE, "yellow", CASE.text, VALID)
    assert a.ok and a.words == ["purple"] and a.text == "purple"
    a = answer(CASE, "purple", CASE.text, VALID)
    assert a.ok and a.words == ["purple"] and a.text == "yes"
    assert extend_command(CASE.text, a) == "pick up the upper block purple"


def test_position_question_yes_or_the_first_position_word():
    assert answer(CASE, "left", CASE.text, VALID).words == ["left"]
    no = answer(CASE, "right", CASE.text, VALID)
    assert no.ok and no.words == ["upper", "left"] and no.text == "upper left"


def test_invalid_or_repeating_questions_fail_the_case():
    assert not answer(CASE, "green", CASE.text, VALID).ok          # not in the valid list
    assert not answer(CASE, "upperleft", CASE.text, VALID).ok      # repeats "upper"


def test_this_one_succeeds_only_on_the_intended_block():
    assert answer(CASE, "this", CASE.text, VALID, pointed=(40, 98)).ok
    miss = answer(CASE, "this", CASE.text, VALID, pointed=(217, 81))
    assert not miss.ok and miss.done
