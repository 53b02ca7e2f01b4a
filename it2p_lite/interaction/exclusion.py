"""What the person ruled out, taken out of M_p (past the paper). "Not the blue one", a
"no" to "Yellow one?", "anything but the left block": F_T reads only what is wanted
(``negation``), and the robot then removes from M_p and M_u (eqs. 3-5) the cells of every
block ruled out, so its argmax can only land on a block that is left:

- a colour: every block F_T finds for "pick up the <colour> block" (the canonical map's
  peaks: its highest, and any other ``SEPARATION_PX`` away holding ``SAME_COLOUR_SHARE``
  of it, at most ``MAX_SAME_COLOUR``);
- a place: the block F_T picks for the command said then with the place's words
  appended (what "yes" would have picked);
- "This one?": the block the robot pointed at.

A block is removed as a disk of ``RULED_OUT_PX`` around its peak. ``Heard`` holds what
a whole dialogue said, ``hear`` reads it from the command and the answers, and
``ruled_out_maps`` gives the maps the policy decides on.

Introduced in lesson 07 (``notebooks/07_beyond_the_paper.ipynb``).
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import torch

from .. import data as D
from .. import heatmaps
from ..language import tokenize
from ..negation import NO, YES, attribute, read_answer
from ..reading import read_command
from ..vocabulary import PAPER, Vocabulary
from .maps import augmented_heatmaps, question_labels

RULED_OUT_PX = 26.0  #: radius (px at 256) removed around a ruled-out block's peak
SAME_COLOUR_SHARE = 0.45  #: a second peak of a colour's map this high is a block of it too
MAX_SAME_COLOUR = 3
SEPARATION_PX = 36.0  #: px (at 256) between two blocks' centres (they are ~30 px wide)
RULE_OUT_PLACE_ON_NO = True  #: a "no" to a place question rules out the block "yes" would pick
PRESENT = 0.5  #: a colour's map peaking lower shows no block of it: nothing to remove
#: Place words as the position labels of the questions.
PLACE_LABEL = {"top": "upper", "bottom": "lower", "leftmost": "left", "rightmost": "right",
               "center": "middle"}


@dataclass(frozen=True)
class Heard:
    """A dialogue as the robot reads it: ``command`` (what F_T reads: the wanted words and
    the answers' words appended), ``excluded`` ((what, the command then): a colour, place
    words, or "this"), ``alternatives`` (colours offered: "the red or blue block"),
    ``denied`` (the questions answered "no"), ``confirmed`` ("yes" to "This one?"), what the
    reading doubted or could not read, and ``notes`` for the robot to say."""
    command: str
    excluded: tuple = ()
    alternatives: tuple = ()
    denied: tuple = ()          #: the questions answered "no"
    confirmed: bool = False
    doubtful: tuple = ()        #: (word, attribute) a real word one slip from it
    other_colours: tuple = ()   #: colours no block of the dataset has ("gold")
    foreign: bool = False       #: no word the robot reads
    unknown: tuple = ()         #: words of a foreign command
    notes: tuple = ()
    unread: tuple = ()          #: what the robot did not follow in the command (``reading``)
    guess: "Heard | None" = None  #: the command as read were every word followed
    unanswered: bool = False    #: the last answer was not understood (it counts for nothing)
    not_answered: tuple = ()    #: every question whose answer was not understood
    relation: object = None     #: a ``reading.Relation``: the block named through others


#: What F_T reads of a command the robot did not follow: nothing about which block.
NOTHING_SAID = "pick up the block"


def heard_command(typed: str) -> Heard:
    """A typed command, read (``reading.read_command``). A command with words the robot did
    not follow (``Reading.unread``) is heard as saying nothing about which block
    (NOTHING_SAID): its reading is kept only as the ``guess`` the robot asks about first."""
    r = read_command(typed)
    heard = Heard(r.text, tuple((w, r.text) for w in r.excluded), tuple(r.alternatives),
                  doubtful=tuple(r.doubtful), other_colours=tuple(r.other_colours),
                  foreign=r.foreign, unknown=tuple(r.unknown), notes=tuple(r.notes),
                  relation=r.relation)
    if r.understood and r.relation is not None:  # F_T reads the target; answers add to it
        colour = r.relation.colour
        return replace(heard, command=f"pick up the {colour} block" if colour else NOTHING_SAID)
    if r.understood:
        return heard
    if r.foreign:  # nothing to read: F_T is not shown the words (the robot refuses them)
        return replace(heard, command=NOTHING_SAID, unread=tuple(r.unknown or r.unreadable))
    return Heard(NOTHING_SAID, other_colours=heard.other_colours, notes=tuple(r.word_notes),
                 unread=tuple(r.unread), guess=heard)


def with_answer(heard: Heard, question: str, typed: str, vocabulary: Vocabulary = PAPER) -> Heard:
    """``heard`` after the person answered ``question`` with ``typed``: "yes" adds the
    question's words (or confirms "This one?"), "no" rules out what was asked, and the
    colour and place words said are added ("no, the purple one"). An answer with a word
    the robot does not follow counts for nothing (``Heard.unanswered``); one naming a
    colour no block has is kept for the refusal."""
    kind = vocabulary.kind(question) if question in vocabulary else None
    a = read_answer(tokenize(typed), kind)
    command, excluded, notes = heard.command, list(heard.excluded), list(heard.notes)
    denied, confirmed = heard.denied, heard.confirmed
    if a.other_colours:
        return replace(heard, other_colours=heard.other_colours + a.other_colours,
                       unanswered=False)
    said_else = a.polarity == "yes" and kind in ("colour", "position") and any(  # "yes, green" to red
        (attribute(w) == "colour") == (kind == "colour") and w not in vocabulary.words(question)
        for w in a.words)
    if a.unknown or said_else or (a.polarity is None and not a.words and not a.excluded):
        said = f" ({', '.join(repr(w) for w in a.unknown)})" if a.unknown else ""
        notes.append(f"I did not understand the answer {typed[:40]!r}{said}.")
        return replace(heard, notes=tuple(notes), unanswered=True,
                       not_answered=heard.not_answered + (question,))
    if a.polarity == "yes":
        if question == "this":
            confirmed = True
        else:
            command = " ".join([command, *vocabulary.words(question)])
    elif a.polarity == "no":
        if question == "this" or vocabulary.kind(question) == "colour":
            excluded.append((question, command))
        elif RULE_OUT_PLACE_ON_NO:
            excluded.append((" ".join(vocabulary.words(question)), command))
        denied += (question,)
    excluded += [(w, command) for w in a.excluded]
    words = [w for w in a.words if not (a.polarity == "no" and question != "this"
                                        and w in vocabulary.words(question))]
    if words:
        command = " ".join([command, *words])
    return replace(heard, command=command, excluded=tuple(excluded), denied=denied,
                   confirmed=confirmed, notes=tuple(notes), unanswered=False)


def split_answers(typed: str, asked) -> tuple[str, list[str]]:
    """A dialogue given as one command with the answers appended (README's way): the
    command before its first "yes"/"no" word, and the answers from each such word on,
    the last ones answering the last questions ``asked`` (the words of answers like
    "purple" stay in the command)."""
    words = tokenize(typed)
    marks = [k for k, w in enumerate(words) if w in YES or w in NO
             or (w == "not" and words[k + 1:k + 2] in (["that"], ["this"], ["it"]))]
    if not asked or not marks:
        return typed, []
    answers = [" ".join(words[a:b]) for a, b in zip(marks, marks[1:] + [len(words)])]
    return " ".join(words[:marks[0]]), answers[-len(asked):]


def hear(typed: str, asked=(), answers=None, vocabulary: Vocabulary = PAPER) -> Heard:
    """A dialogue read: the command ``typed``, the questions ``asked`` and the person's
    ``answers`` (one a question; None: any appended to the command, ``split_answers``)."""
    if answers is None:
        typed, answers = split_answers(typed, asked)
        questions = list(asked)[len(asked) - len(answers):]
    else:
        if len(answers) != len(asked):
            raise ValueError(f"'answers' must hold one answer a question asked: {len(asked)} "
                             f"asked, {len(answers)} answers")
        questions = list(asked)
    heard = heard_command(typed)
    for q, a in zip(questions, answers):
        heard = with_answer(heard, q, a, vocabulary)
    return heard


# ------------------------------------------------------------------ the maps
_C = torch.tensor(heatmaps.cell_centres(), dtype=torch.float32)


def disk(x: float, y: float, radius_px: float | None = None) -> torch.Tensor:
    """(64, 64) bool: the cells within ``radius_px`` (at 256 px; default RULED_OUT_PX) of
    pixel (x, y) (at 250)."""
    r = (RULED_OUT_PX if radius_px is None else radius_px) * D.IMAGE_SIZE / 256
    return ((_C[:, None] - y) ** 2 + (_C[None, :] - x) ** 2) <= r * r


def _cell_point(heat: torch.Tensor) -> tuple[float, float]:
    k = int(heat.flatten().argmax())
    return float(_C[k % heat.shape[-1]]), float(_C[k // heat.shape[-1]])


def _cell_of(x: float, y: float) -> tuple[int, int]:
    """(row, column) of the heatmap cell whose centre is nearest pixel (x, y): the inverse
    of ``_cell_point``."""
    return int((_C - y).abs().argmin()), int((_C - x).abs().argmin())


def colour_peaks(canonical_map: torch.Tensor,
                 share: float = SAME_COLOUR_SHARE) -> list[tuple[float, float, float]]:
    """(x, y, height) of every block of one colour, from F_T's map of "pick up the <colour>
    block" (module docstring): its highest cell and each next highest cell SEPARATION_PX or
    more from the peaks so far that holds SAME_COLOUR_SHARE of the highest; none when the
    map peaks below PRESENT."""
    heat = canonical_map.float()
    top = float(heat.max())
    if top < PRESENT:
        return []
    near = torch.zeros_like(heat, dtype=torch.bool)
    peaks = []
    for _ in range(MAX_SAME_COLOUR):
        rest = heat.masked_fill(near, float("-inf"))
        height = float(rest.max())
        if height < share * top:
            break
        x, y = _cell_point(rest)
        peaks.append((x, y, height))
        near |= disk(x, y, SEPARATION_PX)
    return peaks


def colour_blocks(canonical_map: torch.Tensor) -> torch.Tensor:
    """(64, 64) bool: the cells of every block of one colour (``colour_peaks``), as disks."""
    mask = torch.zeros(canonical_map.shape[-2:], dtype=torch.bool)
    for x, y, _ in colour_peaks(canonical_map):
        mask |= disk(x, y)
    return mask


def seen_blocks(robot, share: float = SAME_COLOUR_SHARE) -> list[tuple[float, float, str]]:
    """(x, y, colour) of every block the robot sees: the peaks of each colour's canonical
    map (``colour_peaks``, a second one holding ``share`` of the first); of two peaks of
    different colours closer than SEPARATION_PX (one block both maps find) the higher one
    is kept."""
    vocab = robot.vocabulary
    canonical, labels = robot.canonical_maps(), question_labels(vocab)
    peaks = sorted(((h, x, y, c) for c in vocab.colours
                    for x, y, h in colour_peaks(canonical[labels.index(c)], share)), reverse=True)
    sep = SEPARATION_PX * D.IMAGE_SIZE / 256  # px at 250, as the peaks are
    kept = []
    for h, x, y, c in peaks:
        if all((x - a) ** 2 + (y - b) ** 2 >= sep * sep for a, b, _ in kept):
            kept.append((x, y, c))
    return kept


def kept_cells(m_p) -> torch.Tensor:
    """(64, 64) bool: the cells ``ruled_out_maps`` kept in M_p (it sets those it rules out to
    exactly 0)."""
    return torch.as_tensor(m_p) != 0


def blocks_left(robot, m_p) -> list[tuple[float, float, float, str]]:
    """(share, x, y, colour) of each block the robot sees (``seen_blocks``) and that is not
    ruled out, most first: the share of M_p's positive mass (what is left once blocks are
    ruled out) within a RULED_OUT_PX disk of it. A block whose centre cell ``ruled_out_maps``
    set to 0 is ruled out, even where its disk still holds some mass."""
    m = torch.as_tensor(m_p).float().clamp_min(0)
    total = float(m.sum())
    if total <= 0:
        return []
    kept = kept_cells(m_p)
    return sorted(((float(m[disk(x, y)].sum()) / total, x, y, c) for x, y, c in seen_blocks(robot)
                   if kept[_cell_of(x, y)]), reverse=True)


def place_label(words: str) -> str:
    """Place words as a question label: "upper left" -> "upperleft", "top" -> "upper"."""
    w = [PLACE_LABEL.get(x, x) for x in words.split()]
    v = [x for x in w if x in ("upper", "lower")]
    h = [x for x in w if x in ("left", "right")]
    return (v[0] if v else "") + (h[0] if h else "") or (w[0] if w else "")


def ruled_out(robot, heard: Heard, m_p) -> torch.Tensor:
    """(64, 64) bool: the cells of the blocks ``heard`` rules out on the robot's image
    (``m_p``: the maps' M_p, where "This one?" pointed)."""
    vocab = robot.vocabulary
    mask = torch.zeros(m_p.shape[-2:], dtype=torch.bool)
    labels = question_labels(vocab)
    colours = [w for w, _ in heard.excluded if w in vocab.colours]
    if heard.alternatives:
        colours += [c for c in vocab.colours if c not in heard.alternatives]
    if colours:
        canonical = robot.canonical_maps()
        for c in dict.fromkeys(colours):
            mask |= colour_blocks(canonical[labels.index(c)])
    for w, said in heard.excluded:
        if w == "this" or w in vocab.colours:
            continue
        label = place_label(w)
        if label in vocab:  # the row of that question in the command's augmented maps
            rows = torch.zeros(len(labels) + 1, dtype=torch.bool)
            rows[1 + labels.index(label)] = True
            heat = robot.augmented_maps(said, rows=rows)[1 + labels.index(label)]
        else:
            heat = augmented_heatmaps(robot.t2p, robot.features(), robot.bank, [f"{said} {w}"])[0]
        mask |= disk(*_cell_point(heat))
    for w, said in heard.excluded:
        if w == "this":  # the block pointed at then: M_p's argmax then, less what came before
            then = m_p if said == heard.command else robot.heatmaps(said, exact=True)[0]
            mask |= disk(*_cell_point(torch.as_tensor(then).masked_fill(mask, float("-inf"))))
    return mask


def ruled_out_maps(robot, heard: Heard):
    """(M_p, M_u) of ``heard.command`` with the blocks ``heard`` rules out set to 0 (all T
    samples when anything is ruled out), and the share of M_p's mass that was left."""
    if not heard.excluded and not heard.alternatives:
        m_p, m_u = robot.heatmaps(heard.command)
        return m_p, m_u, 1.0
    m_p, m_u = robot.heatmaps(heard.command, exact=True)
    mask = ruled_out(robot, heard, m_p)
    total = float(m_p.clamp_min(0).sum())
    m_p, m_u = m_p.masked_fill(mask, 0.0), m_u.masked_fill(mask, 0.0)
    left = float(m_p.clamp_min(0).sum()) / total if total > 0 else 0.0
    return m_p, m_u, left
