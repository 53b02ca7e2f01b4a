"""One policy for every entry point: predict's first question is the one the demo asks."""
import pytest

from it2p_lite.app import demo
from it2p_lite.app.predict import Predictor
from it2p_lite.interaction.choosers import CombinedChooser
from it2p_lite.interaction.policy import MAX_QUESTIONS, Policy, shipped_policy
from it2p_lite.interaction.robot import Robot
from it2p_lite.weights import act_threshold


def test_the_shipped_policy_is_f_q_x_grounded_with_the_calibrated_stop_after_each_answer():
    policy = shipped_policy()
    assert isinstance(policy, Policy) and isinstance(policy.chooser, CombinedChooser)
    assert policy.stop.tau == act_threshold()["tau"] and policy.max_questions == MAX_QUESTIONS
    assert not policy.confirm and policy.skip_known and policy.refuse is not None


@pytest.mark.parametrize("k", [0, 40, 96, 150, 201, 264])
def test_predicts_first_question_is_the_one_the_demo_asks(dataset, tmp_path, k):
    case = dataset.simulator_cases()[k]
    first = Predictor(samples=10).predict(str(dataset.image_path(case.image)), case.text)
    said = []
    result = demo.run(case.image, case.text, samples=10, figures=tmp_path, browser=False,
                      ds=dataset, say=said.append)
    robot = Robot(samples=10)
    robot.look(dataset.image(case.image))
    m_p, m_u = robot.heatmaps(case.text)
    policy = shipped_policy()
    if policy.wants_to_stop(robot, case.text, m_p, m_u):
        assert result.question is None
    else:
        assert result.question == first["questions"][0]
        assert any(line.startswith("Robot: ") and line.endswith("one?") for line in said)


def test_the_demo_refuses_a_colour_it_sees_no_block_of(dataset, tmp_path):
    """The demo plays the same policy as predict and the panel: image 15 has no red block."""
    said = []
    def listen(prompt):
        raise AssertionError(f"the robot asked: {prompt}")

    result = demo.run(15, "pick up the red block", ask=True, samples=10, figures=tmp_path,
                      browser=False, ds=dataset, say=said.append, listen=listen)
    assert "Robot: I see no red block." in said, said
    assert result.question is None and result.arm is None and result.block is None
    assert not any(line.startswith("Robot: picking") for line in said)
    assert [p.name for p in result.figures] == ["demo_heatmaps.png"]
