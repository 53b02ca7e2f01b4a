"""One dialogue: the interactive loop of IT2P (Sec. III, Fig. 1) on one simulator case, the
one loop every row of the table plays: predict M_p and M_u, and until the policy stops, ask its question,
append the (simulated) answer to the command and run F_T again; then pick M_p's argmax.

Introduced in lesson 06 (``notebooks/06_interactive_loop.ipynb``).
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from .. import data as D
from .. import heatmaps
from .exclusion import heard_command, with_answer
from .policy import Policy
from .simulator import Answer, answer, extend_command, question_text


@dataclass
class Episode:
    """One simulator case played out: the questions asked, the answers, the result."""
    case: D.SimulatorCase
    questions: list[str] = field(default_factory=list)
    answers: list[Answer] = field(default_factory=list)
    command: str = ""
    point: tuple[float, float] = (np.nan, np.nan)
    success: bool = False
    refused: bool = False  #: the simulator refused a question (``Answer.refused``)
    refused_command: bool = False  #: the robot refused the command (``Decision``: "refuse")
    said: str = ""  #: the robot's last sentence (``Decision.say``)


def play(robot, ds: D.Dataset, case: D.SimulatorCase, policy: Policy,
         valid: list[str] | None = None, mode: str = "paper") -> Episode:
    """IT2P on one case under ``policy`` (each step ``Policy.respond``). "This one?" ends
    the case ("yes" = success, "no" or refused = failure), as does a refused question, or
    the robot refusing the command. ``valid``: the questions the paper's simulator accepts
    (default: the case's list in ``question_ambiguous``); ``mode``: the simulator's mode
    (``simulator.MODES``; "truthful" refuses no question)."""
    if mode == "paper" and valid is None:  # the simulator's secret, never shown to the robot
        valid = ds.questions("ambiguous", case.image).get(case.text, [])
    robot.look(ds.image(case.image))
    ep = Episode(case, command=case.text)
    heard = heard_command(case.text)
    while True:
        d, m_p, m_u = policy.respond(robot, heard, asked=ep.questions)
        ep.said = d.say
        if d.action == "refuse":
            ep.refused_command = True
            return ep
        if d.action == "pick":
            break
        q = d.question
        ep.questions.append(q)
        pointed = robot.point(m_p)
        ans = answer(case, q, ep.command, valid, pointed=pointed, vocabulary=robot.vocabulary,
                     mode=mode)
        ep.answers.append(ans)
        if not ans.ok or ans.done:
            ep.refused = ans.refused
            ep.point, ep.success = pointed, ans.ok
            return ep
        if mode == "yesno":  # "no" rules out what was asked (``exclusion``)
            heard = with_answer(heard, q, ans.text, robot.vocabulary)
        else:
            heard = replace(heard, command=extend_command(heard.command, ans))
        ep.command = heard.command
    ep.point = robot.point(m_p)
    ep.success = heatmaps.is_success(*ep.point, case.x, case.y)
    return ep


def transcript(ep: Episode) -> str:
    """One played case as a dialogue: the command and the block meant, a line a question,
    and how it ended (the pick after the last answer, or the end the simulator called)."""
    case = ep.case
    lines = [f"image {case.image}, {case.text!r} (meant: the {case.colour} block, {case.position})"]
    for q, a in zip(ep.questions, ep.answers):
        said = a.text if a.text else f"(refuses: {a.reason})"
        lines.append(f"   Robot: {question_text(q):18s} Human: {said}")
    if ep.refused_command:
        lines.append(f"   Robot: {ep.said}   -> the robot refuses the command")
    elif ep.answers and (ep.answers[-1].done or not ep.answers[-1].ok):
        lines.append(f"   -> the case ends: {'success' if ep.success else 'failure'}")
    else:
        verdict = "the intended block" if ep.success else "another block"
        lines.append(f"   -> F_T on {ep.command!r}: picks ({ep.point[0]:.0f}, {ep.point[1]:.0f}), {verdict}")
    return "\n".join(lines)
