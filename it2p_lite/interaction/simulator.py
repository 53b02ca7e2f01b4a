"""The answering simulator of the paper (Sec. IV-C; rules in DATASET.md), which plays the
human for the 265 ambiguous test cases: it answers the robot's question about the block
it meant, and its answer's words are appended to the command.

A second mode, ``"truthful"`` (past the paper), answers every question about the block
the person meant, refusing none: the paper's simulator fails a case whose question is not
on the dataset's list for the command or repeats one of its words; the truthful one
answers it (its colour; "yes", or its position word). A wrong "This one?" still fails.
A third, ``"yesno"``, is a person who says only "yes" or "no": "yes" when the question
fits the block meant (its colour; a place whose words its position has), else "no"; a
"no" to "This one?" does not end the case (the robot rules that block out,
``exclusion``).
``unambiguous_case`` gives the 994 unambiguous commands the colour and position words it
needs (``block_position``).

Introduced in lesson 06 (``notebooks/06_interactive_loop.ipynb``).
"""
from __future__ import annotations

from dataclasses import dataclass

from .. import data as D
from .. import heatmaps
from ..language import tokenize
from ..vocabulary import PAPER, Vocabulary


def repeats(label: str, command: str, vocabulary: Vocabulary = PAPER) -> bool:
    """Would asking ``label`` repeat a word of ``command`` (the simulator refuses those)?"""
    return bool(set(vocabulary.words(label)) & set(tokenize(command)))


def question_text(label: str, vocabulary: Vocabulary = PAPER) -> str:
    """How the robot asks: ``"upperright"`` -> ``"Upper right one?"``."""
    return vocabulary.text(label)


@dataclass
class Answer:
    """What the simulated human says: ``words`` to append, or the end of the case."""
    question: str
    words: list[str]
    text: str            #: the answer as said ("yes", "purple", "lower left", ...)
    ok: bool             #: False: the case has failed
    done: bool = False   #: True: no more network runs ("This one?" ends the case)
    reason: str = ""

    @property
    def refused(self) -> bool:
        """The simulator refused the question: not valid for the command, or repeating it
        (a "no" to "This one?" fails the case too, but the question itself was fine)."""
        return not self.ok and not self.text


MODES = ("paper", "truthful", "yesno")  #: the simulator's modes (module docstring)


def answer(case: D.SimulatorCase, question: str, command: str, valid: list[str] | None,
           pointed: tuple[float, float] | None = None, vocabulary: Vocabulary = PAPER,
           mode: str = "paper") -> Answer:
    """Answer ``question`` for ``case`` given the current ``command`` and the questions
    ``valid`` for the original command (``question_ambiguous``; not read in the
    ``"truthful"`` mode). ``pointed`` is the pixel the robot would pick now (needed for
    "This one?")."""
    if mode not in MODES:
        raise ValueError(f"unknown simulator mode {mode!r} (known: {', '.join(MODES)})")
    if question not in vocabulary:
        raise ValueError(f"unknown question {question!r}")
    qwords = vocabulary.words(question)
    if mode == "paper":
        if valid is None:
            raise ValueError("the paper's simulator needs the questions valid for the command")
        if question not in valid:
            return Answer(question, [], "", False, True, "not a question that resolves this command")
        if repeats(question, command, vocabulary):
            return Answer(question, [], "", False, True, "repeats what the command already says")
    if question == "this":
        if pointed is None:
            raise ValueError("'This one?' needs the pixel the robot points at")
        hit = heatmaps.is_success(pointed[0], pointed[1], case.x, case.y)
        if mode == "yesno" and not hit:
            return Answer(question, [], "no", True)
        return Answer(question, [], "yes" if hit else "no", hit, True,
                      "" if hit else "the robot pointed at another block")
    if mode == "yesno":
        return _yes_or_no(case, question, vocabulary)
    if vocabulary.kind(question) == "colour":
        if not case.colour:
            raise ValueError(f"case {case.text!r} of image {case.image} has no colour to answer "
                             "with (see unambiguous_case)")
        said = "yes" if question == case.colour else case.colour
        return Answer(question, [case.colour], said, True)
    positions = case.position.split()
    if not positions or not case.colour:
        raise ValueError(f"case {case.text!r} of image {case.image} has no colour or position "
                         "word to answer with (see unambiguous_case)")
    if question in positions:
        return Answer(question, list(qwords), "yes", True)
    words = vocabulary.words(positions[0])
    return Answer(question, list(words), " ".join(words), True)


def _yes_or_no(case: D.SimulatorCase, question: str, vocabulary: Vocabulary) -> Answer:
    """The yes/no person's answer to a colour or position question."""
    if not case.colour or (vocabulary.kind(question) != "colour" and not case.position):
        raise ValueError(f"case {case.text!r} of image {case.image} has no colour or position "
                         "word to answer with (see unambiguous_case)")
    if vocabulary.kind(question) == "colour":
        fits = question == case.colour
    else:
        places = [set(vocabulary.words(p)) if p in vocabulary else {p} for p in case.position.split()]
        fits = any(set(vocabulary.words(question)) <= p for p in places)
    return Answer(question, list(vocabulary.words(question)), "yes", True) if fits \
        else Answer(question, [], "no", True)


def extend_command(command: str, ans: Answer) -> str:
    """The command with the answer's words appended (the paper's C + answer)."""
    return " ".join([command.strip(), *ans.words]) if ans.words else command.strip()


#: Words of the dataset's commands that place a block, as position labels.
_PLACE = {"upper": "upper", "top": "upper", "lower": "lower", "bottom": "lower",
          "left": "left", "leftmost": "left", "right": "right", "rightmost": "right",
          "middle": "middle", "center": "middle", "centre": "middle"}
#: Words of commands that describe a block through other blocks (skipped).
_RELATIONAL = {"between", "among", "next", "below", "beneath", "others"}


def _place_labels(text: str) -> list[str]:
    """Position labels a command gives its target, when it places it on the table alone
    ("the upper left red block", "the red block at the bottom"): [] for commands that
    place it through other blocks ("between the red block and ...")."""
    words = tokenize(text)
    if sum(w.startswith("block") for w in words) != 1 or _RELATIONAL & set(words):
        return []
    placed = {_PLACE[w] for w in words if w in _PLACE}
    v = next((p for p in ("upper", "lower") if p in placed), "")
    h = next((p for p in ("left", "right") if p in placed), "")
    if v and h:
        return [v + h]
    return [p for p in (v, h) if p] + (["middle"] if "middle" in placed else [])


def block_position(ds: D.Dataset, image: int, x: float, y: float) -> str:
    """The position words of the block at (x, y) of ``image``, as ``SimulatorCase.position``
    holds them (labels, the one said first): the labels the dataset's own commands about
    that block give it (``train_script`` lines with its centre that place it alone on the
    table), most used first. A block no such command places gets its place among the
    image's blocks: left/right, upper/lower of their bounding box's middle third, else middle."""
    from collections import Counter
    votes = Counter()
    for c in ds.commands.get(image, []):
        if (c.x, c.y) == (x, y):
            votes.update(_place_labels(c.text))
    if votes:
        return " ".join(label for label, _ in votes.most_common())
    blocks = ds.blocks(image)
    if not blocks:
        raise ValueError(f"image {image} has no blocks in its train_script")
    xs, ys = [b.x for b in blocks], [b.y for b in blocks]
    def third(v, lo, hi, low, high):
        span = hi - lo
        return "" if span <= 0 or abs(v - (lo + hi) / 2) <= span / 6 else (low if v < (lo + hi) / 2 else high)
    v = third(y, min(ys), max(ys), "upper", "lower")
    h = third(x, min(xs), max(xs), "left", "right")
    return (v + h) if v and h else (v or h or "middle")


def unambiguous_case(ds: D.Dataset, command: D.Command) -> D.SimulatorCase:
    """An unambiguous command as a case the truthful simulator can answer: its target
    block's colour (the nearest block of ``Dataset.blocks``) and ``block_position``."""
    blocks = ds.blocks(command.image)
    if not blocks:
        raise ValueError(f"image {command.image} has no blocks in its train_script")
    b = min(blocks, key=lambda b: (b.x - command.x) ** 2 + (b.y - command.y) ** 2)
    return D.SimulatorCase(command.image, command.text, command.x, command.y, b.colour,
                           block_position(ds, command.image, b.x, b.y))


#: Words that lead into a place phrase ("on the left", "at the upper right corner").
_PLACE_LEAD = {"on", "at", "in", "near"}


def answered_variants(command: str, vocabulary: Vocabulary = PAPER) -> list[str]:
    """The same block's command as a shorter command extended by an answer: the colour, or
    the place, moved from inside the command to its end as the answer's words
    (``extend_command``'s form), e.g. "pick up the upper left green block" ->
    "pick up the upper left block green", "pick up the green block upper left",
    "pick up the upper green block left". [] when the command names no colour and place
    of its block alone (relational commands, "pick up the red block"). F_T trains on
    these (``TrainConfig.answered``): the commands the robot runs after an answer."""
    words = tokenize(command)
    colours = [k for k, w in enumerate(words) if w in vocabulary.colours]
    places = [k for k, w in enumerate(words) if w in _PLACE]
    if sum(w.startswith("block") for w in words) != 1 or _RELATIONAL & set(words) \
            or len(colours) > 1 or not places:
        return []
    labels = sorted({_PLACE[words[k]] for k in places}, key=["upper", "lower", "left", "right",
                                                             "middle"].index)
    out = []
    if colours:  # the colour as the answer: "... which color is C" or the word C goes
        c = colours[0]
        drop = {c - 3, c - 2, c - 1, c} if words[c - 3:c] == ["which", "color", "is"] else {c}
        out.append([w for k, w in enumerate(words) if k not in drop] + [words[c]])
        # the place as the answer: its words, and "on the"/"at the" before them, "corner" after
        drop = set(places)
        first, last = places[0], places[-1]
        if first >= 2 and words[first - 1] == "the" and words[first - 2] in _PLACE_LEAD:
            drop |= {first - 2, first - 1}
        if last + 1 < len(words) and words[last + 1] == "corner":
            drop.add(last + 1)
        out.append([w for k, w in enumerate(words) if k not in drop] + labels)
    # one of two place words before "block" as the answer ("upper left block" -> "upper block left")
    block = next(k for k, w in enumerate(words) if w.startswith("block"))
    before = [k for k in places if k < block]
    if len(before) == 2 and len(labels) == 2:
        out += [[w for j, w in enumerate(words) if j != k] + [_PLACE[words[k]]] for k in before]
    return [" ".join(v) for v in out]
