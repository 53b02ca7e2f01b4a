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


def test_answered_variants_are_shorter_commands_with_the_answer_at_the_end():
    from it2p_lite.interaction.simulator import answered_variants
    assert answered_variants("pick up the upper left green block") == [
        "pick up the upper left block green", "pick up the green block upper left",
        "pick up the left green block upper", "pick up the upper green block left"]
    assert answered_variants("pick up the upper left block which color is green")[:2] == [
        "pick up the upper left block green", "pick up the block which color is green upper left"]
    # a place phrase goes whole ("at the ... corner"), its words as the answer says them
    assert answered_variants("pick up the green block at the top right corner")[1] == \
        "pick up the green block upper right"
    # the form the simulator makes: an ambiguous test command + the answer's words
    a = answer(CASE, "yellow", CASE.text, VALID)
    assert extend_command(CASE.text, a) in answered_variants("pick up the upper purple block")
    for nothing in ("pick up the red block", "pick up the block on the upper left",
                    "pick up the red block between the green block and the blue block"):
        assert answered_variants(nothing) == []


def test_pickup_task_trains_the_share_answered_of_commands_as_variants(dataset):
    import numpy as np
    from it2p_lite.interaction.simulator import answered_variants
    from it2p_lite.training.configs import TrainConfig, check_config
    from it2p_lite.training.tasks import PickupTask, build_model

    def texts(answered):
        cfg = TrainConfig(max_train_images=4, commands_per_image=64, flip=False, answered=answered)
        task = PickupTask(cfg, dataset, build_model(cfg))
        rng = np.random.default_rng(0)
        task.start_epoch(rng)
        return task, task.examples(0, rng)[1]
    task, plain = texts(0.0)
    originals = {c.text for i in task.ids for c in dataset.commands[i]}
    assert set(plain) <= originals
    _, moved = texts(1.0)
    variants = {v for t in originals for v in answered_variants(t)}
    assert sum(t in variants for t in moved) > len(moved) / 2
    assert set(moved) <= originals | variants
    with pytest.raises(ValueError, match="answered"):
        check_config(TrainConfig(answered=1.5))
    with pytest.raises(ValueError, match="only t2p"):
        check_config(TrainConfig(model="qgn", answered=0.3))
