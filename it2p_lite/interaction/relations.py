"""Blocks named through other blocks, and by rank (past the paper): "the block to the left of
the red block", "next to", "above", "below", "closest to", "farthest from", "between the
red block and the blue block", "the second block from the left". ``reading.read_relation``
reads the words; here the relation is resolved over the blocks the robot sees
(``exclusion.seen_blocks``: the peaks of F_T's map of each colour), not by F_T, which never
learnt most of these forms:

- an anchor is the one seen block of its colour (none: refuse; two: ask which);
- "left of", "right of", "above", "below": the nearest block whose centre lies more than
  TIE_PX that way, and more that way than CONE times across (a block near that edge and
  nearer is a tie); "next to", "closest to": the nearest block; "farthest from": the farthest;
- "between A and B": the block nearest the middle of A and B, within BETWEEN_SHARE of half
  their distance from it;
- a rank: the blocks sorted along the side's axis, from that side.

When the best two candidates are within TIE_PX (or TIE_SHARE of the distance) of each other,
the relation does not name one block: the robot asks. Distances are in pixels at 250.

Introduced in lesson 07 (``notebooks/07_beyond_the_paper.ipynb``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from ..reading import Relation
from .exclusion import seen_blocks

TIE_PX = 12.0        #: two blocks closer than this in the relation's measure are a tie
TIE_SHARE = 0.25     #: ... or whose distances differ by less than this share of the best
#                      (the blocks' centres the robot sees are a few pixels off)
BETWEEN_SHARE = 0.6  #: "between": within this share of half the anchors' distance from the middle
CONE = 0.5           #: "left of": at least this share as far left as it is up or down (63 degrees)
# A second peak of a colour's map is a second block of that colour when it holds this share of
# the first: on every 3rd training image, 4 of about 160 true second blocks were lower, and 1
# of about 250 peaks on no block of that colour was higher (most hold 0.44-0.55).
SECOND_BLOCK_SHARE = 0.65


def distinct_blocks(robot) -> list[tuple[float, float, str]]:
    """The blocks the robot counts when it places one through others or ranks them: those
    of ``exclusion.seen_blocks``, a second block of a colour only where its map's second
    peak holds SECOND_BLOCK_SHARE of its first (lower ones are mostly one block's spread)."""
    return seen_blocks(robot, SECOND_BLOCK_SHARE)


@dataclass(frozen=True)
class Resolved:
    """A relation over the seen blocks: ``block`` (x, y, colour) when one block fits;
    else ``candidates`` (the blocks still in question, best first) and ``reason`` (what
    the robot says when it cannot ask: "I see no red block.")."""
    block: tuple | None = None
    candidates: tuple = ()
    reason: str = ""


def _distance(a, b) -> float:
    return math.hypot(a[0] - b[0], a[1] - b[1])


def _ties(score: float, best: float) -> bool:
    """Is ``score`` within the tie margins of the ``best`` one (TIE_PX, TIE_SHARE)?"""
    return score - best < max(TIE_PX, TIE_SHARE * abs(best))


def _best(scored) -> Resolved:
    """The lowest-scored candidate, unless the next one is within the tie margins."""
    scored = sorted(scored, key=lambda sb: sb[0])
    if not scored:
        return Resolved(reason="I see no block placed that way.")
    tied = tuple(b for s, b in scored if _ties(s, scored[0][0]))
    return Resolved(block=scored[0][1]) if len(tied) == 1 else Resolved(candidates=tied)


def _with_edge(found: Resolved, edge, score) -> Resolved:
    """``found``, unless a block on the edge of the relation (``edge``: it may or may not be
    meant) scores better or within the tie margins: then every one of them is in question."""
    if found.block is None:
        near = list(edge)
    else:
        near = [b for b in edge if _ties(score(b), score(found.block))]
    if not near:
        return found
    return Resolved(candidates=(*found.candidates, *([found.block] if found.block else []), *near))


def resolve(relation: Relation, blocks, wanted=(), excluded=()) -> Resolved:
    """``relation`` over ``blocks`` ((x, y, colour) each, as ``exclusion.seen_blocks``
    gives them): the target must have the relation's colour, or one of ``wanted`` (the
    answers' colours), and none of ``excluded``."""
    blocks = [tuple(b) for b in blocks]
    anchors = []
    for colour in relation.anchors:
        of = [b for b in blocks if b[2] == colour]
        if not of:
            return Resolved(reason=f"I see no {colour} block.")
        if len(of) > 1:
            return Resolved(candidates=tuple(of), reason=f"I see more than one {colour} block.")
        anchors.append(of[0])
    colours = {relation.colour} if relation.colour else set()
    colours |= set(wanted)
    cands = [b for b in blocks if b not in anchors and b[2] not in excluded
             and (not colours or b[2] in colours)]
    kind = relation.kind
    if kind == "rank":
        axis = {"left": (0, 1), "right": (0, -1), "top": (1, 1), "bottom": (1, -1)}[relation.side]
        ranked = sorted(blocks, key=lambda b: axis[1] * b[axis[0]])
        if relation.n > len(ranked):
            return Resolved(reason=f"I see only {len(ranked)} blocks.")
        k = relation.n - 1
        at = axis[1] * ranked[k][axis[0]]
        tied = [b for b in ranked if abs(axis[1] * b[axis[0]] - at) < TIE_PX]
        keep = [b for b in tied if b in cands]
        if len(tied) > 1:
            return Resolved(block=keep[0]) if len(keep) == 1 and colours else \
                Resolved(candidates=tuple(tied))
        return Resolved(block=ranked[k]) if ranked[k] in cands else \
            Resolved(reason="The block that way is one you ruled out.")
    if kind == "between":  # near the middle; a block just outside that and as near is a tie
        (ax, ay, _), (bx, by, _) = anchors
        mid, half = ((ax + bx) / 2, (ay + by) / 2), _distance(anchors[0], anchors[1]) / 2
        inside = [b for b in cands if _distance(b, mid) < BETWEEN_SHARE * half]
        edge = [b for b in cands if 0 <= _distance(b, mid) - BETWEEN_SHARE * half < TIE_PX]
        return _with_edge(_best((_distance(b, mid), b) for b in inside), edge,
                          lambda b: _distance(b, mid))
    anchor = anchors[0]
    dx = lambda b: b[0] - anchor[0]
    dy = lambda b: b[1] - anchor[1]
    if kind in ("left", "right", "above", "below"):
        # that way by TIE_PX, and more that way than CONE times across; a block within
        # TIE_PX / 2 of that edge may or may not be meant: nearer than the best, it is a tie
        way = -1 if kind in ("left", "above") else 1
        along, across = (dx, dy) if kind in ("left", "right") else (dy, dx)
        margin = lambda b: way * along(b) - max(TIE_PX, CONE * abs(across(b)))
        inside = [b for b in cands if margin(b) > TIE_PX / 2]
        edge = [b for b in cands if abs(margin(b)) <= TIE_PX / 2]
        return _with_edge(_best((_distance(b, anchor), b) for b in inside), edge,
                          lambda b: _distance(b, anchor))
    sign = -1.0 if kind == "far" else 1.0
    return _best((sign * _distance(b, anchor), b) for b in cands)
