import pytest
import torch

from it2p_lite.interaction.panel import Conversation, ConversationError, Panel
from it2p_lite.interaction.policy import ConfidentStop, Policy
from test_dialogue import FakeChooser, FakeRobot


class FakeData:
    test_ids = [0, 1]
    commands = {0: [], 1: []}
    simulator = {}

    def image(self, i):
        return torch.zeros(8, 8, 3, dtype=torch.uint8).numpy()


def dialogue_policy(order=("purple", "upper", "this")):
    """At most three questions, "This one?" allowed, stop when confident (``test_dialogue``)."""
    return Policy(FakeChooser(order), ConfidentStop(), max_questions=3, confirm=True,
                  skip_known=True)


def conversation(order=("purple", "upper", "this"), resolve="purple"):
    c = Conversation(FakeRobot(resolve), dialogue_policy(order))
    c.look(0, FakeData())
    return c


def test_yes_appends_the_question_and_the_robot_picks():
    c = conversation()
    assert c.command("pick up the block") == "Purple one?" and c.waiting == "purple"
    said = c.answer("yes")
    assert said.startswith("Picking") and c.done and c.waiting is None
    assert c.turns[-1].command == "pick up the block purple"


def test_an_other_answer_is_appended_and_no_leads_to_the_next_question():
    c = conversation(order=("red", "upper", "this"))
    assert c.command("pick up the block") == "Red one?"
    assert c.answer("no") == "Upper one?"       # "no" tells nothing: the next question
    c2 = conversation(order=("red", "this"))
    c2.command("pick up the block")
    assert c2.answer("purple").startswith("Picking")  # the colour said instead
    assert c2.turns[-1].command == "pick up the block purple"


def test_this_one_yes_picks_and_at_most_three_questions(monkeypatch):
    c = conversation(order=("this", "red"), resolve="never")
    assert c.command("pick up the block") == "This one?"
    assert c.answer("yes").startswith("Picking") and c.done
    c = conversation(order=("red", "upper", "left", "this"), resolve="never")
    said = [c.command("pick up the block")]
    while c.waiting:
        said.append(c.answer("no"))
    assert said[:3] == ["Red one?", "Upper one?", "Left one?"] and said[-1].startswith("Picking")


def test_bad_actions_get_clear_errors():
    c = Conversation(FakeRobot("purple"), dialogue_policy())
    with pytest.raises(ConversationError, match="image first"):
        c.command("pick up the block")
    with pytest.raises(ConversationError, match="no image 7"):
        c.look(7, FakeData())
    c.look(0, FakeData())
    with pytest.raises(ConversationError, match="type a command"):
        c.command("   ")
    with pytest.raises(ConversationError, match="not asking"):
        c.answer("yes")
    c.command("pick up the block")
    with pytest.raises(ConversationError, match="answer one of"):
        c.answer("maybe")


def test_the_widget_panel_is_driven_by_its_buttons():
    pytest.importorskip("ipywidgets")
    p = Panel(FakeRobot("purple"), FakeData(), policy=dialogue_policy())
    assert all(b.disabled for b in p.buttons.values())
    p.command_box.value = "pick up the block"
    p.go_button.click()
    assert p.transcript == ["You: pick up the block", "Robot: Purple one?"]
    assert not p.buttons["yes"].disabled
    p.buttons["yes"].click()
    assert p.transcript[-1].startswith("Robot: Picking") and p.buttons["yes"].disabled


def test_a_typed_command_is_read_and_the_robot_says_what_it_guessed():
    c = conversation()
    said = c.command("Could you pick up the bule blok, please?")
    assert said == ("I read 'bule' as blue. I read 'blok' as block. I left out 'Could you' and "
                    "'please'. Upper one?")  # colour known
    assert c.turns[0].command == "pick up the blue block"
    with pytest.raises(ConversationError, match="type a command"):
        c.command("   ")


def test_the_shipped_policy_refuses_a_colour_the_image_has_not(dataset):
    from it2p_lite.interaction.robot import Robot
    c = Conversation(Robot(samples=10))
    c.look(15, dataset)
    assert "red" not in {b.colour for b in dataset.blocks(15)}
    assert c.command("pick up the red block") == "I see no red block." and c.done
    with pytest.raises(ConversationError, match="not asking"):
        c.answer("yes")
