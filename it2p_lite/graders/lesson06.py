"""Graders for lesson 06 (the interactive loop, the paper's IT2P): used by the notebook as
``from it2p_lite.graders import lesson06 as checks``.
"""
from __future__ import annotations

import numpy as np

from .. import data as D
from ..interaction.dialogue import play
from ..interaction.policy import Policy, one_question
from ..interaction.simulator import answer, repeats
from ..vocabulary import QUESTION_WORDS
from .common import passed, refuse_shortcuts


def _simulator_cases_for_check():
    """Synthetic (case, question, command, valid) tuples covering every rule of the
    answering simulator (DATASET.md): refusals, colours, position "yes" and position
    answers, incl. the dataset's several-label position fields."""
    rng = np.random.default_rng(60)
    positions = ["left", "right", "upper", "lower", "middle", "upperleft upper left",
                 "lowerright lower right", "lowerleft", "middle right", "upper upperright right",
                 "upperleft left upper", "left middle"]
    commands = ["pick up the upper block", "pick up the left block", "pick up the green block",
                "pick up the block on the right", "pick up the lower left block",
                "pick up the blue block at the top", "Pick up the YELLOW block!",
                "pick up the block in the middle", "pick up the block"]
    asks = [q for q in D.QUESTIONS if q != "this"]
    out = []
    for k in range(240):
        case = D.SimulatorCase(k, "", float(rng.integers(20, 230)), float(rng.integers(20, 230)),
                               str(rng.choice(D.COLOURS)), positions[k % len(positions)])
        command = commands[int(rng.integers(len(commands)))]
        valid = [str(q) for q in rng.choice(asks, int(rng.integers(2, 6)), replace=False)]
        if k % 3:  # most questions valid, so that the answers get tested
            question = valid[int(rng.integers(len(valid)))]
        else:
            question = asks[int(rng.integers(len(asks)))]
        out.append((case, question, command, valid))
    # the rules one by one, on image 15's case (purple block on the left)
    case = D.SimulatorCase(15, "pick up the upper block", 37.0, 101.0, "purple", "left")
    valid = ["left", "right", "purple", "yellow"]
    for q in ("yellow", "purple", "left", "right", "red", "upper"):
        out.append((case, q, "pick up the upper block", valid))
    out.append((case, "left", "pick up the upper block left", valid))        # the answer repeated
    case2 = D.SimulatorCase(1, "", 50.0, 50.0, "green", "upperleft upper left")
    for q in ("upperleft", "upper", "lowerright", "right", "middle"):
        out.append((case2, q, "pick up the green block", ["upperleft", "upper", "lowerright", "right", "middle"]))
    return out


def check_simulator_answer(fn) -> None:
    """``fn(case, question, command, valid)`` -> the words the simulated person's answer
    appends to ``command`` (a list of str), or None when the simulator refuses the
    question; for colour and position questions (not "This one?"), compared with
    ``simulator.answer``."""
    fn = refuse_shortcuts(fn, answer)
    cases = _simulator_cases_for_check()
    counts = {"refused": 0, "colour": 0, "position": 0}
    for k, (case, q, command, valid) in enumerate(cases):
        ans = answer(case, q, command, list(valid))
        ref = None if ans.refused else list(ans.words)
        got = fn(case, q, command, list(valid))
        where = (f"case {k}: {q!r} asked after {command!r} (intended block: {case.colour}, "
                 f"position field {case.position!r}; valid: {', '.join(valid)})")
        if got is not None and not isinstance(got, (list, tuple)):
            hint = " (split it into words: ['upper', 'left'])" if isinstance(got, str) else ""
            raise AssertionError(f"{where}: fn should return a list of words or None, got {got!r}{hint}")
        if got is not None:
            got = list(got)
        if got == ref:
            counts["refused" if ref is None else "colour" if q in D.COLOURS else "position"] += 1
            continue
        hint = ""
        if ref is None and got == []:
            hint = " (a refused question appends nothing: return None, not an empty list)"
        elif ref is None:
            if q not in valid:
                hint = f" ({q!r} is not among the questions valid for this command: the simulator refuses it, return None)"
            else:
                hint = (f" ({q!r} would add {' '.join(QUESTION_WORDS[q])!r}, which the command already says: "
                        "the simulator refuses a question that repeats the command, return None"
                        + ("; compare the words as L.tokenize gives them, lower-case and without punctuation)"
                           if not set(QUESTION_WORDS[q]) & set(command.split()) else ")"))
        elif got is None:
            hint = " (the question is valid and adds something new: the person answers it)"
        elif got == []:
            hint = " (an answer always appends words; return None only for a refused question)"
        elif q in D.COLOURS:
            hint = (f" (a colour question is answered with the intended block's colour, "
                    f"{case.colour!r}, whichever colour was asked)") if got != [case.colour] else ""
        else:
            first = case.position.split()[0]
            if got == case.position.split():
                hint = (f" (the position field can hold several labels, {case.position!r}: "
                        f"the answer says the first one, {first!r})")
            elif got == [q] and len(QUESTION_WORDS[q]) > 1:
                hint = f" (append the label's words: {q!r} is said {' '.join(QUESTION_WORDS[q])!r})"
            elif got == [first] and len(QUESTION_WORDS[first]) > 1:
                hint = f" (append the label's words: {first!r} is said {' '.join(QUESTION_WORDS[first])!r})"
            elif q in case.position.split():
                hint = f" ({q!r} is one of the block's position labels: the answer is yes, and the question's words are appended)"
            elif q not in case.position.split() and got == list(QUESTION_WORDS[q]):
                hint = (f" ({q!r} is not among the block's position labels {case.position.split()}: "
                        f"the person says where it is, {' '.join(QUESTION_WORDS[first])!r})")
        raise AssertionError(f"{where}: got {got!r}, expected {ref!r}{hint}")
    passed(f"simulator answer agrees with simulator.answer on {len(cases)} questions "
           f"({counts['refused']} refused, {counts['colour']} colour and {counts['position']} position answers)")


#: Simulator cases (indices into ``ds.simulator_cases()``) that show every way a case ends
#: under the paper's protocol with the shipped F_Q: a position "yes" (5) and a position
#: answer (48), a colour "yes" (64) and a colour answer (0), a refused question (2, and 6
#: where M_p's argmax was on the intended block), "This one?" answered "no" (10), and an
#: answer after which F_T still picks another block (52). "This one?" answered "yes" and a
#: repeated word come from choosers that rank those first (``_RepeatFirst``, cases 3 and 0).
#: Lesson 06 plays 0, 48, 2 and 52 before its exercises.
PLAY_CASES = (5, 48, 64, 0, 2, 6, 10, 52)


def _episode_fields(ep) -> dict:
    try:
        return {"questions": list(ep.questions), "answers": [a.text for a in ep.answers],
                "command": ep.command, "point": tuple(float(v) for v in ep.point),
                "success": bool(ep.success), "refused": bool(ep.refused)}
    except (AttributeError, TypeError, ValueError):
        raise AssertionError(f"fn should return a dialogue.Episode (questions, answers, command, point, "
                             f"success, refused), got {type(ep).__name__}") from None


def _play_hint(got: dict, ref: dict, case, first_pick, looked_elsewhere: bool) -> str:
    if looked_elsewhere:
        return (" (the robot still looked at the image of the case before: show it this case's "
                "image first, robot.look(ds.image(case.image)))")
    if got["questions"] != ref["questions"]:
        q = got["questions"][0] if got["questions"] else None
        if q is not None and q != "this" and repeats(q, case.text):
            return (f" ({q!r} repeats a word of the command: take the best-ranked question that "
                    "does not (simulator.repeats); 'This one?' never repeats)")
        return (" (ask exactly one question: the first of chooser.rank(robot, command, m_p, m_u) "
                "that does not repeat a command word)")
    ans_ref, ans_got = ref["answers"], got["answers"]
    if ans_got != ans_ref:
        if ans_ref == [""]:
            return (" (this question is not on the case's list, so the simulator refuses it: pass "
                    "valid = ds.questions('ambiguous', case.image)[case.text])")
        if ref["questions"] == ["this"]:
            return " ('This one?' needs pointed=, the pixel the robot would pick now: M_p's argmax)"
        return " (the answer is simulator.answer(case, question, command, valid, pointed=...))"
    ended = ref["refused"] or ref["questions"] == ["this"]
    if ended and any(got[key] != ref[key] for key in ("command", "point", "success")):
        return (" (a refused question and 'This one?' end the case: success is the answer's ok, "
                "so a refusal fails even where M_p's argmax was right; F_T does not run again "
                "and the pick stays M_p's argmax before the question)")
    if got["command"] != ref["command"]:
        return (" (append the answer's words to the command, simulator.extend_command(command, "
                "answer), and run F_T on that)")
    if got["point"] != ref["point"]:
        if got["point"] == first_pick:
            return (" (the pick is the argmax of M_p for the extended command: run F_T again "
                    "after the answer)")
        return " (the pick is robot.point(M_p) of the extended command)"
    if got["refused"] != ref["refused"]:
        return " (Episode.refused says whether the simulator refused the question: answer.refused)"
    if got["success"] != ref["success"]:
        return " (success: heatmaps.is_success of the final pick against the intended block (case.x, case.y))"
    return ""


class _RepeatFirst:
    """A chooser whose ranking puts ``label`` first (a word the command repeats, or "this")."""

    def __init__(self, chooser, label):
        self.chooser, self.label, self.name = chooser, label, getattr(chooser, "name", "chooser")

    def rank(self, robot, command, m_p, m_u):
        return [self.label] + [q for q in self.chooser.rank(robot, command, m_p, m_u) if q != self.label]


def check_play_one_question(fn, robot, ds, chooser) -> None:
    """``fn(robot, ds, case, chooser)`` -> the ``dialogue.Episode`` of the paper's protocol on one
    simulator case (one question, its answer, the extended command, F_T once more), compared
    with ``dialogue.play(robot, ds, case, policy.one_question(chooser))`` on the 8 cases of
    ``PLAY_CASES``, on case 0 with a chooser that ranks a repeated word first and on case 3
    with one that asks "This one?" first (M_p's argmax is on the intended block there)."""
    fn = refuse_shortcuts(fn, play, Policy.next_question)
    cases = ds.simulator_cases()
    trials = [(k, chooser) for k in PLAY_CASES] + [(0, _RepeatFirst(chooser, "upper")),
                                                   (3, _RepeatFirst(chooser, "this"))]
    refs = [_episode_fields(play(robot, ds, cases[k], one_question(c))) for k, c in trials]
    firsts = []
    for k, _ in trials:
        robot.look(ds.image(cases[k].image))
        firsts.append(tuple(float(v) for v in robot.point(robot.heatmaps(cases[k].text)[0])))
    for j, ((k, ranker), ref) in enumerate(zip(trials, refs)):
        case = cases[k]
        other = next(cases[i] for i, _ in trials[j + 1:] + trials[:j] if cases[i].image != case.image)
        robot.look(ds.image(other.image))        # as after another case: fn must look itself
        got = _episode_fields(fn(robot, ds, case, ranker))
        if got == ref:
            continue
        robot.look(ds.image(case.image))
        again = _episode_fields(fn(robot, ds, case, ranker))
        hint = _play_hint(got, ref, case, firsts[j], looked_elsewhere=again == ref)
        shown = {key: v for key, v in got.items() if v != ref[key]}
        want = {key: ref[key] for key in shown}
        chooser_said = f" with a chooser that ranks {ranker.label!r} first" if ranker is not chooser else ""
        raise AssertionError(f"case {k} (image {case.image}, {case.text!r}, meant: the {case.colour} "
                             f"block){chooser_said}: got {shown}, expected {want}{hint}")
    ends = sum(r["refused"] for r in refs), sum(r["questions"] == ["this"] for r in refs)
    passed(f"your loop plays {len(trials)} cases as play(..., one_question) does: answered, "
           f"{ends[0]} refused, {ends[1]} ended by 'This one?', and a repeated word skipped")
