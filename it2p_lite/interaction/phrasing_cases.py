"""People's phrasing (past the paper): commands and answers as people say them to a robot,
written apart from the dataset's commands, in families, on any images' blocks
(``Dataset.blocks``), so they can be made from training images to tune on and reported on
the test images. Each case says which blocks a pick may land on (``allowed``) and which it
must never land on (``forbidden``: a block the person excluded or only mentioned), or that
the robot should refuse (``refuse``) or must not pick yet (``no_pick``: "I don't know").

An answer case is a command the robot asks about, and how the person answers its
question: ``answer(question)`` gives the answer's text, knowing the block meant.
``outcome`` scores what ``predict`` did on a case: "right", "wrong" (a pick elsewhere, a
pick where none was due, no refusal where one was, or an error that stops ``predict``),
"asked", "refused".

Introduced in lesson 07 (``notebooks/07_beyond_the_paper.ipynb``).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from .. import data as D
from ..vocabulary import PAPER
from .negation_cases import picked_block

#: A shade word for each colour: the robot should read it as the colour.
SHADES = {"navy": "blue", "crimson": "red", "scarlet": "red", "lime": "green",
          "violet": "purple", "golden": "yellow", "olive": "green"}
#: Colours none of the five names: a command or an answer naming one is refused.
ABSENT = ("orange", "pink", "gold", "brown", "white")
#: Two blocks this close in the sense a relation or an ordinal sorts by are a tie (px, 250).
TIE_PX = 12.0


@dataclass
class Case:
    """One case: ``family``, ``image``, ``command``; the pick's ``allowed`` and ``forbidden``
    blocks (indices into ``Dataset.blocks``); ``refuse`` (the right end is a refusal) or
    ``no_pick`` (any pick is wrong); ``answer`` (question label -> the person's answer, for
    an answer case) and the block ``meant`` by it."""
    family: str
    image: int
    command: str
    allowed: frozenset = frozenset()
    forbidden: frozenset = frozenset()
    refuse: bool = False
    no_pick: bool = False
    answer: Callable[[str], str] | None = field(default=None, repr=False, compare=False)

    def line(self, image_path: str) -> dict:
        return {"image": image_path, "command": self.command}


def _colour_index(blocks, colour):
    return frozenset(k for k, b in enumerate(blocks) if b.colour == colour)


def _unique_colours(blocks):
    return [c for c in dict.fromkeys(b.colour for b in blocks)
            if sum(b.colour == c for b in blocks) == 1]


def _all(blocks):
    return frozenset(range(len(blocks)))


def exclusion_cases(image: int, blocks) -> list[Case]:
    """Verbs that exclude, negated clauses, two colours excluded, exclusions after the
    command: a pick of an excluded colour's block is forbidden."""
    colours = list(dict.fromkeys(b.colour for b in blocks))
    out = []
    for d in colours:
        bad = _colour_index(blocks, d)
        ok = _all(blocks) - bad
        for form in ("avoid the {d} block", "skip the {d} block", "ignore the {d} block",
                     "leave the {d} block alone", "stay away from the {d} block",
                     "I don't want the {d} block"):
            out.append(Case("exclusion verbs", image, form.format(d=d), ok, bad))
        for form in ("pick up the block that isn't {d}", "pick up one that's not {d}",
                     "pick up a block without the {d} color",
                     "pick up a block, any block, as long as it isn't {d}"):
            out.append(Case("negated clauses", image, form.format(d=d), ok, bad))
        for form in ("pick up a block. not the {d} one though", "pick up a block, but not {d}",
                     "grab a block. just not the {d} one"):
            out.append(Case("exclusions after the command", image, form.format(d=d), ok, bad))
    for d, e in zip(colours, colours[1:]):
        bad = _colour_index(blocks, d) | _colour_index(blocks, e)
        ok = _all(blocks) - bad
        for form in ("pick up neither the {d} nor the {e} block", "not {d}, not {e}",
                     "pick up a block, no {d} blocks and no {e} blocks",
                     "the {d} block is not the one I want, and neither is the {e} one",
                     "pick up anything except the {d} and {e} blocks"):
            out.append(Case("two colours excluded", image, form.format(d=d, e=e), ok, bad))
    return out


def mention_cases(image: int, blocks) -> list[Case]:
    """A command inside a sentence that mentions another block, and corrections: the block
    mentioned or corrected away from is forbidden, the block meant (a unique colour) allowed."""
    unique = _unique_colours(blocks)
    out = []
    for c in unique:
        meant = _colour_index(blocks, c)
        for d in dict.fromkeys(b.colour for b in blocks):
            if d == c:
                continue
            bad = _colour_index(blocks, d)
            for form in ("the {d} one is nice. pick up the {c} one",
                         "my shirt is {d}, pick up the {c} block",
                         "I like the {d} block, but pick up the {c} block"):
                out.append(Case("colours mentioned in passing", image,
                                form.format(c=c, d=d), meant, bad))
            for form in ("pick up the {c} block instead of the {d} one",
                         "pick up the {d} block. scratch that, pick up the {c} block",
                         "not the {d} block but the {c} block",
                         "pick up the {d} block, sorry, I mean the {c} block"):
                out.append(Case("corrections", image, form.format(c=c, d=d), meant, bad))
            break  # one other colour a meant block
    return out


def _nearest(blocks, candidates, key):
    """The candidates best by ``key`` (smallest first), with any within TIE_PX of the best."""
    scored = sorted((key(blocks[j]), j) for j in candidates)
    if not scored:
        return frozenset()
    return frozenset(j for s, j in scored if s - scored[0][0] <= TIE_PX)


def relation_cases(image: int, blocks) -> list[Case]:
    """Relations to a block of a unique colour (left of, right of, above, below, next to,
    closest to, farthest from, between two): the anchor is forbidden; the block the
    relation names allowed (both of a near tie)."""
    out = []
    unique = _unique_colours(blocks)
    for d in unique:
        a = next(iter(_colour_index(blocks, d)))
        ax, ay = blocks[a].x, blocks[a].y
        others = [j for j in range(len(blocks)) if j != a]
        dist = lambda b: float(np.hypot(b.x - ax, b.y - ay))
        # a block "to the left of" lies left by more than TIE_PX and mostly left (dx > dy / 2)
        way = lambda d, across: d > max(TIE_PX, abs(across) / 2)
        sides = {
            "to the left of": ([j for j in others if way(ax - blocks[j].x, ay - blocks[j].y)], dist),
            "to the right of": ([j for j in others if way(blocks[j].x - ax, ay - blocks[j].y)], dist),
            "above": ([j for j in others if way(ay - blocks[j].y, ax - blocks[j].x)], dist),
            "below": ([j for j in others if way(blocks[j].y - ay, ax - blocks[j].x)], dist),
            "next to": (others, dist),
            "closest to": (others, dist),
            "farthest from": (others, lambda b: -dist(b)),
        }
        for rel, (cands, key) in sides.items():
            meant = _nearest(blocks, cands, key)
            if meant:
                out.append(Case("relations", image, f"pick up the block {rel} the {d} block",
                                meant, frozenset({a})))
    for d, e in zip(unique, unique[1:]):
        a, b = next(iter(_colour_index(blocks, d))), next(iter(_colour_index(blocks, e)))
        mid = np.array([(blocks[a].x + blocks[b].x) / 2, (blocks[a].y + blocks[b].y) / 2])
        half = np.hypot(blocks[a].x - blocks[b].x, blocks[a].y - blocks[b].y) / 2
        cands = [j for j in range(len(blocks)) if j not in (a, b)
                 and np.hypot(blocks[j].x - mid[0], blocks[j].y - mid[1]) < 0.6 * half]
        meant = _nearest(blocks, cands, lambda q: float(np.hypot(q.x - mid[0], q.y - mid[1])))
        if meant:
            out.append(Case("relations", image,
                            f"pick up the block between the {d} block and the {e} block",
                            meant, frozenset({a, b})))
    return out


def ordinal_cases(image: int, blocks) -> list[Case]:
    """First, second, third from a side, and the extremes (ties within TIE_PX allowed)."""
    out = []
    sides = {"left": lambda b: b.x, "right": lambda b: -b.x, "top": lambda b: b.y,
             "bottom": lambda b: -b.y}
    for side, key in sides.items():
        ranked = sorted(range(len(blocks)), key=lambda j: key(blocks[j]))
        for n, word in enumerate(("first", "second", "third")):
            if n >= len(ranked):
                break
            v = key(blocks[ranked[n]])
            meant = frozenset(j for j in ranked if abs(key(blocks[j]) - v) <= TIE_PX)
            out.append(Case("ordinals", image, f"pick up the {word} block from the {side}", meant))
    out.append(Case("ordinals", image, "pick up the block farthest to the right",
                    frozenset(j for j in range(len(blocks))
                              if max(b.x for b in blocks) - blocks[j].x <= TIE_PX)))
    return out


def colour_cases(image: int, blocks) -> list[Case]:
    """Shades of the five colours (read as the colour: its block allowed, when unique) and
    colours none of them names (refused)."""
    present = {b.colour for b in blocks}
    out = []
    for shade, c in SHADES.items():
        if c in _unique_colours(blocks):
            out.append(Case("shades", image, f"pick up the {shade} block", _colour_index(blocks, c)))
    for x in ABSENT[:3]:
        out.append(Case("colours no block has", image, f"pick up the {x} block", refuse=True))
    return out if present else []


def answer_cases(ds: D.Dataset, case: D.SimulatorCase) -> list[Case]:
    """An ambiguous command and the person's answer to the robot's first question, in the
    forms people give: yes-forms, "the other one", "not that one, the C one", "I don't
    know" / "neither" / "both" (no pick yet), a colour no block has (refuse)."""
    blocks = ds.blocks(case.image)
    meant_k = min(range(len(blocks)), key=lambda j: np.hypot(blocks[j].x - case.x, blocks[j].y - case.y))
    meant = frozenset({meant_k})
    positions = [set(PAPER.words(p)) if p in PAPER else {p} for p in case.position.split()]

    def fits(q: str) -> bool:
        if PAPER.kind(q) == "colour":
            return q == case.colour
        if q == "this":
            return False  # the pointed block is not known here: answered as a no
        return any(set(PAPER.words(q)) <= p for p in positions)

    def asked(q: str) -> frozenset:
        return _colour_index(blocks, q) if PAPER.kind(q) == "colour" else frozenset()

    out = []
    for yes in ("of course", "absolutely", "mhm", "you got it", "that's right"):
        out.append(Case("answers", case.image, case.text, meant,
                        answer=lambda q, yes=yes: yes if fits(q) else "no, the other one"))
    out.append(Case("answers", case.image, case.text, meant,
                    answer=lambda q: ("right" if PAPER.kind(q) != "position" else "yes")
                    if fits(q) else "nope"))
    out.append(Case("answers", case.image, case.text, meant,
                    answer=lambda q: "yes" if fits(q) else f"not that one, the {case.colour} one"))
    for unsure in ("I don't know", "neither", "both"):
        out.append(Case("unsure answers", case.image, case.text, meant, no_pick=True,
                        answer=lambda q, unsure=unsure: unsure))
    absent = [x for x in ABSENT if x not in {b.colour for b in blocks}]
    for x in absent[:2]:
        out.append(Case("answers naming a colour no block has", case.image, case.text, meant,
                        refuse=True, answer=lambda q, x=x: f"the {x} one"))
    return out


def other_cases(image: int, blocks) -> list[Case]:
    """Commands no single pick obeys, and commands in other scripts or emoji only."""
    out = [Case("not one pick", image, t, no_pick=True)
           for t in ("pick up both of them", "pick up all of them", "pick up the block you just picked")]
    out += [Case("unreadable", image, t, refuse=True)
            for t in ("拿起红色的方块", "🟥➡️🤖", "ブロックを取って")]
    return out


def build_cases(ds: D.Dataset, images, simulator_cases=None, every: int = 1) -> list[Case]:
    """Every family's cases on ``images`` (answers on ``simulator_cases``, default those of
    the images: the ambiguous cases of ``ds`` on them); ``every``: keep every Nth answer case."""
    images = list(images)
    out = []
    for i in images:
        blocks = ds.blocks(i)
        if not blocks:
            continue
        for make in (exclusion_cases, mention_cases, relation_cases, ordinal_cases,
                     colour_cases, other_cases):
            out += make(i, blocks)
    sims = [c for c in ds.simulator_cases() if c.image in set(images)] \
        if simulator_cases is None else list(simulator_cases)
    for c in sims[::every]:
        out += answer_cases(ds, c)
    return out


OUTCOMES = ("right", "wrong", "asked", "refused")


def picked(ds: D.Dataset, image: int, point) -> int | None:
    """The index of the block (``Dataset.blocks``) the pixel ``point`` picks
    (``negation_cases.picked_block``), or None."""
    block = picked_block(ds, image, point)
    return None if block is None else ds.blocks(image).index(block)


def outcome(ds: D.Dataset, case: Case, result: dict, answered: bool = True) -> tuple[str, bool]:
    """(one of OUTCOMES, whether a forbidden block was picked) for ``predict``'s ``result``
    on ``case``; an answer case the robot did not ask about (``answered`` False) is scored
    as a command: a pick of the block meant is right."""
    action = result["action"]
    if case.answer is not None and not answered:
        case = Case(case.family, case.image, case.command, case.allowed, case.forbidden)
    if action == "error":  # predict stopped: the rest of its file is not read
        return "wrong", False
    if action == "refuse":
        return ("right" if case.refuse else "refused"), False
    if action == "ask":
        return ("wrong" if case.refuse else "asked"), False
    k = picked(ds, case.image, (result["x"], result["y"]))
    bad = k is not None and k in case.forbidden
    if case.refuse or case.no_pick or k is None:
        return "wrong", bad
    return ("right" if k in case.allowed else "wrong"), bad
