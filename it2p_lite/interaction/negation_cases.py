"""The cases of people who say no (past the paper), and how the robot does on them:

- the yes/no person (``simulator``'s "yesno" mode) on the 265 ambiguous test cases;
- negated commands ("not the blue one", "anything but the blue block", "the non-blue
  block", "don't pick up the blue block", ...), one per colour of the image's blocks: a
  pick of a block of that colour is the error that must not happen;
- alternatives ("the red or blue block", one colour there, one not: pick the one there;
  neither there: refuse) and corrections ("the red block, no wait, the blue one": the
  blue block);
- an answer naming a colour no block has ("no, the red one"): refuse.

A block is picked when the pick is within the success radius of it (``Dataset.blocks``).
Built from any images' blocks, so they can be made from training images to tune on and
reported on the test images.

Introduced in lesson 07 (``notebooks/07_beyond_the_paper.ipynb``).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .. import data as D
from .. import heatmaps
from .exclusion import hear
from .dialogue import play

#: The negated commands made for each colour C the image has.
NEGATED = ("pick up the block that is not {c}", "not the {c} one",
           "pick up anything but the {c} block", "pick up the non-{c} block",
           "don't pick up the {c} block", "pick up any block except the {c} one",
           "pick up a block other than the {c} block")


def picked_block(ds: D.Dataset, image: int, point) -> D.Block | None:
    """The block of ``image`` the pixel ``point`` picks (within the success radius), or None."""
    near = [b for b in ds.blocks(image) if heatmaps.is_success(point[0], point[1], b.x, b.y)]
    return min(near, key=lambda b: np.hypot(b.x - point[0], b.y - point[1])) if near else None


@dataclass
class Outcomes:
    """How the robot ended a set of commands: counts by outcome, and examples of errors."""
    n: int = 0
    right: int = 0          #: picked a block the command allows (or refused when it should)
    excluded: int = 0       #: picked a block the command rules out: the error
    asked: int = 0          #: asked a question instead
    refused: int = 0
    missed: int = 0         #: picked where there is no block
    errors: list = field(default_factory=list)

    def add(self, outcome: str, example=None) -> None:
        self.n += 1
        setattr(self, outcome, getattr(self, outcome) + 1)
        if outcome == "excluded" and example is not None and len(self.errors) < 10:
            self.errors.append(example)


def _respond(robot, policy, ds, image, command, asked=(), answers=None):
    robot.look(ds.image(image))
    heard = hear(command, asked, answers, robot.vocabulary)
    return policy.respond(robot, heard, asked=asked)[0]


def negated_outcomes(ds: D.Dataset, robot, policy, images) -> Outcomes:
    """Each of NEGATED for each colour of each of ``images``: a pick of a block of that
    colour is "excluded", of another block "right"."""
    out = Outcomes()
    for i in images:
        for c in dict.fromkeys(b.colour for b in ds.blocks(i)):
            for form in NEGATED:
                command = form.format(c=c)
                d = _respond(robot, policy, ds, i, command)
                if d.action != "pick":
                    out.add("asked" if d.action == "ask" else "refused")
                    continue
                b = picked_block(ds, i, d.point)
                out.add("missed" if b is None else "excluded" if b.colour == c else "right",
                        (i, command, d.point))
    return out


def alternative_outcomes(ds: D.Dataset, robot, policy, images, colours) -> Outcomes:
    """"the A or B block" with A there and B not (pick an A block: "right"; a block of
    another colour: "excluded"), with neither there (refuse: "right"; a pick: "excluded"),
    and "the A block, no wait, the B one" with one B block (the B block: "right")."""
    out = Outcomes()
    for i in images:
        there = [c for c in colours if any(b.colour == c for b in ds.blocks(i))]
        absent = [c for c in colours if c not in there]
        single = [c for c in there if sum(b.colour == c for b in ds.blocks(i)) == 1]
        tests = [(f"pick up the {a} or {b} block", {a}) for a in there[:2] for b in absent[:1]]
        tests += [(f"pick up the {b} or {a} block", {a}) for a in there[:1] for b in absent[1:2]]
        if len(absent) >= 2:
            tests.append((f"pick up the {absent[0]} or {absent[1]} block", set()))
        tests += [(f"pick up the {a} block, no wait, the {b} one", {b})
                  for a in there[:1] for b in single if b != a][:2]
        for command, allowed in tests:
            d = _respond(robot, policy, ds, i, command)
            if not allowed:
                out.add("right" if d.action == "refuse" else "excluded", (i, command, d.point))
            elif d.action != "pick":
                out.add("asked" if d.action == "ask" else "refused")
            else:
                b = picked_block(ds, i, d.point)
                out.add("missed" if b is None else "right" if b.colour in allowed else "excluded",
                        (i, command, d.point))
    return out


def absent_answer_outcomes(ds: D.Dataset, robot, policy, cases, colours) -> Outcomes:
    """Each ambiguous case's first question answered "no, the X one" with X a colour the
    image has no block of: refusing is "right", anything else "excluded"."""
    out = Outcomes()
    for case in cases:
        absent = [c for c in colours if all(b.colour != c for b in ds.blocks(case.image))]
        d = _respond(robot, policy, ds, case.image, case.text)
        if d.action != "ask" or not absent:
            continue
        said = _respond(robot, policy, ds, case.image, case.text, [d.question],
                        [f"no, the {absent[0]} one"])
        out.add("right" if said.action == "refuse" else "excluded",
                (case.image, case.text, d.question, absent[0]))
    return out


@dataclass
class YesNoResult:
    """The yes/no person on the ambiguous cases: success, mean questions, and picks of a
    block whose colour the person had said "no" to."""
    n: int
    success: int
    questions: float
    denied_picks: int


def yes_no_result(ds: D.Dataset, robot, policy, cases=None) -> YesNoResult:
    """``policy`` played with the yes/no person on ``cases`` (default the 265 ambiguous)."""
    cases = ds.simulator_cases() if cases is None else cases
    success, questions, denied = 0, [], 0
    for case in cases:
        ep = play(robot, ds, case, policy, mode="yesno")
        success += ep.success
        questions.append(len(ep.questions))
        said_no = {q for q, a in zip(ep.questions, ep.answers) if a.text == "no"}
        b = picked_block(ds, case.image, ep.point) if not ep.refused_command else None
        denied += b is not None and b.colour in said_no
    return YesNoResult(len(cases), success, float(np.mean(questions)) if questions else 0.0, denied)


def format_outcomes(name: str, o: Outcomes) -> str:
    pct = lambda k: f"{100 * k / max(o.n, 1):5.1f}%"
    return (f"{name:44s} {o.n:5d}  right {pct(o.right)}  excluded picked {o.excluded:3d}  "
            f"asked {pct(o.asked)}  refused {pct(o.refused)}  no block {o.missed}")


def format_yes_no(res: YesNoResult, name: str = "Yes/no person: ask or act (shipped policy)") -> str:
    """The yes/no person's row, in the truthful rows' columns."""
    return (f"{name:40s} {f'{res.n} ambiguous':28s} {100 * res.success / max(res.n, 1):7.2f}%  "
            f"{res.questions:6.2f}  picks of a block said no to: {res.denied_picks}")


def people_who_say_no(ds: D.Dataset, robot, policy, images=None, cases=None) -> list[str]:
    """The tables of this module on the test images (or ``images``, ``cases``), as text."""
    images = list(ds.test_ids) if images is None else list(images)
    cases = ds.simulator_cases() if cases is None else cases
    return [format_yes_no(yes_no_result(ds, robot, policy, cases)), "",
            f"{'commands that rule blocks out':44s} {'cases':>5s}",
            format_outcomes("negated (not, but, except, non-, don't)",
                            negated_outcomes(ds, robot, policy, images)),
            format_outcomes("alternatives (or) and corrections (no wait)",
                            alternative_outcomes(ds, robot, policy, images, robot.vocabulary.colours)),
            format_outcomes("answers naming an absent colour",
                            absent_answer_outcomes(ds, robot, policy, cases, robot.vocabulary.colours))]


def training_cases(ds: D.Dataset, images) -> list[D.SimulatorCase]:
    """Ambiguous cases with a known target, from images' own files, to tune on: each
    ``train_script`` command that names its block's colour once, with the colour left out,
    kept when that shorter command is one of the image's ``script_ambiguous`` commands
    (so the image's own lists call it ambiguous); the target's colour and position as
    ``simulator.unambiguous_case`` gives them. Each (image, command, target) once."""
    from .simulator import unambiguous_case
    out, seen = [], set()
    for i in images:
        ambiguous = set(ds.ambiguous.get(i, []))
        for c in ds.commands.get(i, []):
            words = c.text.split()
            colours = [k for k, w in enumerate(words) if w in D.COLOURS]
            if len(colours) != 1:
                continue
            k = colours[0]
            drop = {k - 3, k - 2, k - 1, k} if words[k - 3:k] == ["which", "color", "is"] else {k}
            text = " ".join(w for j, w in enumerate(words) if j not in drop)
            key = (i, text, c.x, c.y)
            if text in ambiguous and key not in seen:
                seen.add(key)
                case = unambiguous_case(ds, c)
                out.append(D.SimulatorCase(i, text, c.x, c.y, case.colour, case.position))
    return out
