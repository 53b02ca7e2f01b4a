"""The questions are defined once (``it2p_lite.vocabulary``): a 16th question runs through
F_Q, the grounded chooser, the simulator, the policy and predict."""
import json

import pytest
import torch

from it2p_lite import data as D
from it2p_lite.app.predict import Predictor, predict_cases
from it2p_lite.interaction.choosers import (CombinedChooser, FQChooser, GroundedChooser,
                                            LookaheadChooser)
from it2p_lite.interaction.grounded import GroundedNet
from it2p_lite.interaction.dialogue import play
from it2p_lite.interaction.policy import ask_or_act, multi_turn, one_question
from it2p_lite.interaction.robot import Robot
from it2p_lite.interaction.simulator import answer, question_text
from it2p_lite.questions import QuestionGenerationNet
from it2p_lite.vocabulary import PAPER, QUESTION_WORDS, Question, Vocabulary

CENTRE = Question("centre", ("centre",), "position")
V16 = PAPER.with_question(CENTRE)


def test_the_papers_vocabulary():
    assert len(PAPER) == 15 and PAPER.labels == D.QUESTIONS and PAPER.colours == D.COLOURS
    assert PAPER.text("upperright") == "Upper right one?" and PAPER.text("this") == "This one?"
    assert QUESTION_WORDS["lowerleft"] == ["lower", "left"] and QUESTION_WORDS["this"] == []
    assert PAPER.mirror("upperleft", True, False) == "upperright"
    assert PAPER.mirror("upperleft", True, True) == "lowerright" and PAPER.mirror("red", True, True) == "red"


def test_a_bad_vocabulary_is_refused():
    with pytest.raises(ValueError, match="starts with the question 'this'"):
        Vocabulary([Question("red", ("red",), "colour")])
    with pytest.raises(ValueError, match="repeat"):
        PAPER.with_question(Question("red", ("red",), "colour"))
    with pytest.raises(ValueError, match="mirror 'nowhere'"):
        PAPER.with_question(Question("near", ("near",), "position", hmirror="nowhere"))
    with pytest.raises(ValueError, match="kind"):
        Question("big", ("big",), "size")
    with pytest.raises(ValueError, match="unknown question 'near'; the 15 are"):
        question_text("near")


@pytest.fixture(scope="module")
def robot16(dataset):
    robot = Robot(samples=4, vocabulary=V16)
    robot.look(dataset.image(15))
    return robot


def choosers16():
    torch.manual_seed(0)
    fq = FQChooser(QuestionGenerationNet(n_questions=len(V16)).eval())
    grounded = GroundedChooser(GroundedNet(n_questions=len(V16)).eval())
    return fq, grounded


def test_a_16th_question_runs_through_the_choosers_and_the_policy(dataset, robot16):
    fq, grounded = choosers16()
    command = "pick up the upper block"
    m_p, m_u = robot16.heatmaps(command)
    assert robot16.augmented_maps(command).shape == (16, 64, 64)
    assert robot16.canonical_maps().shape == (15, 64, 64)
    for chooser in (fq, grounded, CombinedChooser(fq, grounded), LookaheadChooser()):
        ranked = chooser.rank(robot16, command, m_p, m_u)
        assert "centre" in ranked and set(ranked) <= set(V16.labels), chooser.name
    assert fq.scores(robot16, command, m_p, m_u).shape == (16,)
    assert grounded.scores(robot16, command, m_p, m_u).shape == (16,)
    policy = ask_or_act(CombinedChooser(fq, grounded), grounded, tau=-1.0)
    assert policy.next_question(robot16, command, m_p, m_u) in V16.labels
    # "centre" repeats this command's word: never asked
    assert multi_turn(FQChooser(fq.qgn)).next_question(robot16, "pick up the centre block",
                                                       m_p, m_u) != "centre"


def test_the_simulator_answers_the_16th_question(dataset, robot16):
    case = next(c for c in dataset.simulator_cases() if c.image == 15)
    said = answer(case, "centre", case.text, ["centre"], vocabulary=V16)
    assert said.ok and said.words == V16.words(case.position.split()[0])
    assert answer(case, "centre", case.text, ["red"], vocabulary=V16).refused
    assert question_text("centre", V16) == "Centre one?"
    fq, grounded = choosers16()

    class CentreFirst:
        name = "centre first"

        def rank(self, robot, command, m_p, m_u):
            return ["centre"] + [q for q in V16.labels if q != "centre"]

    ep = play(robot16, dataset, case, one_question(CentreFirst()), valid=["centre"])
    assert ep.questions == ["centre"] and ep.answers[0].ok


def test_predict_ranks_a_16th_question(dataset, tmp_path):
    fq, grounded = choosers16()
    predictor = Predictor(samples=2, vocabulary=V16, policy=one_question(CombinedChooser(fq, grounded)))
    result = predictor.predict(str(dataset.image_path(15)), "pick up the upper block")
    assert sorted(result["questions"]) == sorted(V16.labels)
    cases = tmp_path / "cases.jsonl"
    cases.write_text(json.dumps({"image": str(dataset.image_path(15)),
                                 "command": "pick up the upper block"}) + "\n")
    assert predict_cases(cases, tmp_path / "out.jsonl", predictor=predictor) == 1
    assert json.loads((tmp_path / "out.jsonl").read_text())["questions"] == result["questions"]
