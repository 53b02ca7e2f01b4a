"""The graders of lesson 06 pass on the reference answers and fail on planted errors."""
import pytest

from it2p_lite import data as D
from it2p_lite import heatmaps
from it2p_lite.graders import lesson06
from it2p_lite.interaction.dialogue import Episode, play
from it2p_lite.interaction.policy import one_question
from it2p_lite.interaction.simulator import answer, extend_command, repeats
from it2p_lite.language import tokenize
from it2p_lite.vocabulary import QUESTION_WORDS

from helpers import notebook_answer


# ---- the answering simulator
def _reference_answer(case, question, command, valid):
    words = QUESTION_WORDS[question]
    if question not in valid or set(words) & set(tokenize(command)):
        return None
    if question in D.COLOURS:
        return [case.colour]
    labels = case.position.split()
    return list(words) if question in labels else list(QUESTION_WORDS[labels[0]])


def test_simulator_answer_passes_on_reference(passes):
    passes(lesson06.check_simulator_answer, _reference_answer)


def test_simulator_answer_refuses_the_packages_own():
    from it2p_lite.interaction.simulator import answer as reply

    def via_package(case, question, command, valid):
        ans = reply(case, question, command, valid)
        return None if ans.refused else ans.words
    with pytest.raises(AssertionError, match="package's interaction.simulator.answer"):
        lesson06.check_simulator_answer(via_package)


def _without(rule):
    """The reference with a refusal rule left out: ``valid``, ``repeats`` or ``both``."""
    def fn(case, question, command, valid):
        if rule == "valid" and set(QUESTION_WORDS[question]) & set(tokenize(command)):
            return None
        if rule == "repeats" and question not in valid:
            return None
        if question in D.COLOURS:
            return [case.colour]
        labels = case.position.split()
        return list(QUESTION_WORDS[question]) if question in labels else list(QUESTION_WORDS[labels[0]])
    return fn


@pytest.mark.parametrize("rule, message", [("valid", "not among the questions valid"),
                                           ("repeats", "repeats the command")])
def test_simulator_answer_fails_without_a_refusal_rule(rule, message):
    with pytest.raises(AssertionError, match=message):
        lesson06.check_simulator_answer(_without(rule))


def test_simulator_answer_fails_with_split_instead_of_tokenize():
    def split_words(case, question, command, valid):
        if question not in valid or set(QUESTION_WORDS[question]) & set(command.split()):
            return None
        return _without("both")(case, question, command, valid)
    with pytest.raises(AssertionError, match="L.tokenize"):
        lesson06.check_simulator_answer(split_words)


def test_simulator_answer_fails_when_echoing_the_colour_asked():
    def echo(case, question, command, valid):
        ref = _reference_answer(case, question, command, valid)
        return [question] if ref is not None and question in D.COLOURS else ref
    with pytest.raises(AssertionError, match="intended block's colour"):
        lesson06.check_simulator_answer(echo)


def test_simulator_answer_fails_with_the_whole_position_field():
    def whole(case, question, command, valid):
        ref = _reference_answer(case, question, command, valid)
        if ref is None or question in D.COLOURS or question in case.position.split():
            return ref
        return case.position.split()
    with pytest.raises(AssertionError, match="several labels"):
        lesson06.check_simulator_answer(whole)


def test_simulator_answer_fails_with_labels_for_words():
    def labels(case, question, command, valid):
        ref = _reference_answer(case, question, command, valid)
        if ref is None or question in D.COLOURS:
            return ref
        return [question] if question in case.position.split() else [case.position.split()[0]]
    with pytest.raises(AssertionError, match="label's words"):
        lesson06.check_simulator_answer(labels)


def test_simulator_answer_fails_with_empty_refusal():
    with pytest.raises(AssertionError, match="not an empty list"):
        lesson06.check_simulator_answer(lambda *a: _reference_answer(*a) or [])


def test_simulator_answer_fails_with_a_string():
    with pytest.raises(AssertionError, match="list of words"):
        lesson06.check_simulator_answer(
            lambda *a: None if _reference_answer(*a) is None else " ".join(_reference_answer(*a)))


# ---- the paper's protocol on one case
@pytest.fixture(scope="module")
def robot_and_fq():
    from it2p_lite.interaction.choosers import FQChooser
    from it2p_lite.interaction.robot import Robot
    return Robot(), FQChooser()


def _one_question(*, look=True, skip_repeats=True, valid="list", extend=True, again=True,
                  stop_at_end=True, success="ok"):
    """The reference answer, with one of its steps changed by the flag named."""
    def fn(robot, ds, case, chooser):
        allowed = (ds.questions("ambiguous", case.image).get(case.text, []) if valid == "list"
                   else list(D.QUESTIONS))
        if look:
            robot.look(ds.image(case.image))
        m_p, m_u = robot.heatmaps(case.text)
        ranked = chooser.rank(robot, case.text, m_p, m_u)
        q = next(q for q in ranked if q == "this" or not skip_repeats or not repeats(q, case.text))
        pick = robot.point(m_p)
        ans = answer(case, q, case.text, allowed, pointed=pick)
        ep = Episode(case, questions=[q], answers=[ans], command=case.text)
        if stop_at_end and (not ans.ok or ans.done):
            ep.point, ep.refused = pick, ans.refused
            ep.success = ans.ok if success == "ok" else heatmaps.is_success(*pick, case.x, case.y)
            return ep
        ep.command = extend_command(case.text, ans) if extend else case.text
        ep.point = robot.point(robot.heatmaps(ep.command)[0]) if again else pick
        ep.success = heatmaps.is_success(*ep.point, case.x, case.y)
        ep.refused = ans.refused
        return ep
    return fn


def test_play_one_question_passes_on_reference(passes, dataset, robot_and_fq):
    robot, fq = robot_and_fq
    passes(lesson06.check_play_one_question, _one_question(), robot, dataset, fq)
    passes(lesson06.check_play_one_question, notebook_answer("06", "my_play_one_question"),
           robot, dataset, fq)


@pytest.mark.parametrize("planted, hint", [
    (dict(look=False), "robot.look"),
    (dict(skip_repeats=False), "repeats a word of the command"),
    (dict(valid="all"), "valid = ds.questions"),
    (dict(extend=False), "simulator.extend_command"),
    (dict(again=False), "run F_T again"),
    (dict(stop_at_end=False), "end the case"),
    (dict(success="pick"), "the answer's ok"),
], ids=lambda v: next(iter(v)) if isinstance(v, dict) else "")
def test_play_one_question_fails_planted_errors_with_their_hint(dataset, robot_and_fq, planted, hint):
    robot, fq = robot_and_fq
    with pytest.raises(AssertionError, match=hint):
        lesson06.check_play_one_question(_one_question(**planted), robot, dataset, fq)


def test_play_one_question_refuses_play_itself(dataset, robot_and_fq):
    robot, fq = robot_and_fq
    with pytest.raises(AssertionError, match="package's interaction.dialogue.play"):
        lesson06.check_play_one_question(
            lambda robot, ds, case, chooser: play(robot, ds, case, one_question(chooser)), robot, dataset, fq)
    with pytest.raises(AssertionError, match="Policy.next_question"):
        lesson06.check_play_one_question(_via_next_question, robot, dataset, fq)


def _via_next_question(robot, ds, case, chooser):
    robot.look(ds.image(case.image))
    m_p, m_u = robot.heatmaps(case.text)
    q = one_question(chooser).next_question(robot, case.text, m_p, m_u)
    return _one_question()(robot, ds, case, type("Fixed", (), {"rank": lambda self, *a: [q]})())
