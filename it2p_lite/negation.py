"""What a person rules out (past the paper): "not the blue one", "anything but the purple
block", "avoid the red one", "neither the red nor the blue block", "the red block instead of
the blue one", "the red, no wait, the blue block", "scratch that, ...", "the red or blue
block", and the answers people give to the robot's question: "yes", "of course", "no",
"the other one", "not that one, the purple one".

F_T was trained on commands that say which block to take, never which to leave, so the
robot does not let F_T read a negation. A command is split into what F_T reads (the words
that say what is wanted) and the colour and position words the person excluded; the
robot then removes the excluded blocks from M_p (``interaction.exclusion``). Each form is
a construction read whole; a word a construction would drop without reading goes to
``Negation.unread`` and an answer word not followed to ``AnswerWords.unknown``, so that the
robot asks instead of guessing. This module works on words alone; ``reading.read_command``
calls it.

Introduced in lesson 07 (``notebooks/07_beyond_the_paper.ipynb``).
"""
from __future__ import annotations

from dataclasses import dataclass, field

#: The paper's colours, and the words that place a block (reading's attribute words).
COLOURS = ("red", "yellow", "green", "blue", "purple")
PLACES = frozenset("upper lower left right top bottom middle center leftmost rightmost".split())
#: Shades people name the paper's colours by: read as that colour (``reading`` says so).
SHADES = {"navy": "blue", "azure": "blue", "crimson": "red", "scarlet": "red", "maroon": "red",
          "lime": "green", "olive": "green", "emerald": "green", "violet": "purple",
          "lilac": "purple", "lavender": "purple", "golden": "yellow", "lemon": "yellow"}
#: Colours of the language that no block of the dataset has, nor a shade of one.
OTHER_COLOURS = frozenset("""orange pink black white brown gray grey gold silver cyan
magenta indigo turquoise beige teal cream ivory tan""".split())

YES = frozenset("yes yeah yea yep yup ya y sure correct exactly indeed affirmative ok okay".split())
NO = frozenset("no nope nah nay n wrong incorrect negative".split())
#: Words that open a scope of things left out.
TRIGGERS = (("other", "than"), ("apart", "from"), ("rather", "than"), ("except", "for"),
            ("instead", "of"), ("but", "not"), ("isn", "t"), ("aren", "t"), ("i", "don", "t", "want"),
            ("i", "do", "not", "want"), ("i", "dont", "want"), ("don", "t", "want"),
            ("dont", "want"), ("stay", "away", "from"),
            ("not",), ("non",), ("except",), ("but",), ("besides",), ("excluding",), ("never",),
            ("neither",), ("without",), ("avoid",), ("skip",), ("ignore",), ("no",))
#: Words that open a correction: what follows replaces what was said.
CORRECTIONS = (("no", "wait"), ("i", "mean"), ("or", "rather"), ("scratch", "that"), ("wait",),
               ("sorry",), ("actually",), ("no",), ("instead",))
#: Words inside a scope that are neither colours nor places ("not on the left one").
_SCOPE = frozenset("""the a an on at in one ones block blocks side corner that this is s color
colour""".split())
#: Words before a trigger that belong to it ("anything but", "the one that is not").
_LEAD = frozenset("anything any everything all one that which is s just".split())
#: Words a correction's new part may hold besides colours and places ("pick up the red one").
_RESTATED = _SCOPE | {"pick", "up"}
#: Every word this module reads (the slip corrector leaves them alone).
WORDS = frozenset({w for t in TRIGGERS + CORRECTIONS for w in t} | YES | NO | _LEAD
                  | {"don", "t", "dont", "do", "or", "either", "nor"})


def attribute(word: str) -> str | None:
    """"colour", "place" or None."""
    return "colour" if word in COLOURS else "place" if word in PLACES else None


@dataclass
class Negation:
    """A command split: ``words`` F_T reads, ``excluded`` (colour and place words left out),
    ``alternatives`` (colours of "the red or blue block"), ``notes`` for the robot to say,
    and ``unread``: words a construction here took off without reading them ("instead of"'s
    "of" where no exclusion follows), so that no guess is made on what is left."""
    words: list[str]
    excluded: list[str] = field(default_factory=list)
    alternatives: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    unread: list[str] = field(default_factory=list)


def _find(words, phrases, start=0):
    """(index, phrase) of the first of ``phrases`` in ``words`` at or after ``start``."""
    for k in range(start, len(words)):
        for p in phrases:
            if tuple(words[k:k + len(p)]) == p:
                return k, p
    return None, None


def _not_a_correction(words: list[str], k: int, p: tuple) -> bool:
    """Is the correction word at ``k`` part of another construction: "X instead of Y" (Y is
    excluded) or "no red blocks" (red is excluded)?"""
    after = words[k + len(p):]
    if p == ("instead",) and after[:1] == ["of"]:
        return True
    if p == ("no",):
        j = 0
        while j < len(after) and attribute(after[j]):
            j += 1
        return j > 0 and after[j:j + 1] in (["blocks"], ["ones"])
    return False


def _correct(words: list[str], notes: list[str], unread: list[str]) -> list[str]:
    """"X, no wait, Y": the last correction that names a colour or place wins; its words
    replace those of the same kind said before, and go at the end (an answer's place).
    Words of the new part that are not restated parts of a command go to ``unread``."""
    for k in range(len(words) - 1, 0, -1):
        for p in CORRECTIONS:
            if tuple(words[k:k + len(p)]) != p or _not_a_correction(words, k, p):
                continue
            head, tail = words[:k], words[k + len(p):]
            while head and any(head[-1] in c for c in CORRECTIONS):
                head = head[:-1]
            said = [w for w in tail if attribute(w)]
            if not said or tail[:1] == ["not"] or not any(attribute(w) or w.startswith("block")
                                                          for w in head):
                continue
            unread += [w for w in tail if not attribute(w) and w not in _RESTATED]
            head = _correct(head, notes, unread)  # "X, no Y, no wait, X": the earlier one first
            kinds = {attribute(w) for w in said}
            dropped = [w for w in head if attribute(w) in kinds]
            head = [w for w in head if attribute(w) not in kinds]
            notes.append(f"I take your correction: {' '.join(said)}"
                         + (f", not {' '.join(dropped)}." if dropped else "."))
            return head + said
    return words


def _scope(words: list[str], k: int) -> int:
    """The end of the scope that starts at ``k``: colours, places and their small words, up
    to the end of its block ("not the red one, the blue one": the blue one is wanted) or a
    second colour with no "or", "nor" or "and" before it ("not red, blue")."""
    end, colour = k, False
    while end < len(words) and (attribute(words[end]) or words[end] in _SCOPE
                                or words[end] in ("or", "nor", "and")):
        w = words[end]
        if attribute(w) == "colour":
            if colour:
                break
            colour = True
        elif w in ("or", "nor", "and"):
            colour = False
        end += 1
        if w.startswith("block") and words[end:end + 1] not in (["or"], ["nor"], ["and"]):
            break
    while end > k and words[end - 1] in ("or", "nor", "and"):
        end -= 1
    return end


def split_negation(words: list[str]) -> Negation:
    """``words`` (a command's tokens) as F_T should read them, and what they exclude."""
    notes: list[str] = []
    unread: list[str] = []
    words = _correct(list(words), notes, unread)
    excluded: list[str] = []
    # "don't pick up the yellow block[, pick up the blue one]": the first command is left out
    k, p = _find(words, [("don", "t"), ("dont",), ("do", "not")])
    if k is not None and "pick" in words[k + len(p):]:
        rest = words[k + len(p):]
        second = next((j for j in range(1, len(rest)) if rest[j] == "pick"), None)
        part, after = (rest, []) if second is None else (rest[:second], rest[second:])
        excluded += [w for w in part if attribute(w)]
        if after:  # the part left out is read, not dropped: "don't you dare not pick ..."
            unread += [w for w in part if not attribute(w) and w not in _RESTATED]
        kept = after or [w for w in part if not attribute(w)]
        words = words[:k] + kept
    # "not X", "anything but X", "except X", "non-X", "other than X"
    while True:
        k, p = _find(words, TRIGGERS)
        if k is None:
            break
        end = _scope(words, k + len(p))
        scope = words[k + len(p):end]
        said = [w for w in scope if attribute(w)]
        start = k
        while start > 0 and words[start - 1] in _LEAD:
            start -= 1
        if not said:  # "but" with nothing after it, say: leave the words as they are
            words = words[:k] + ["_" + w for w in p] + words[k + len(p):]
            continue
        excluded += said
        if end < len(words) and words[end] == "but" and p in (("not",), ("never",)):
            end += 1  # "not the red one but the blue one": what follows "but" is wanted
        elif words[end:end + 1] == ["and"] and _find(words[end + 1:end + 5], TRIGGERS)[0] == 0:
            end += 1  # "no red blocks and no blue blocks": two scopes, one list
        blocks = [w for w in scope if w.startswith("block")]
        outside = [w for w in words[:start] + words[end:] if w.startswith("block")]
        words = words[:start] + (blocks[:1] if blocks and not outside else []) + words[end:]
    words = [w[1:] if w.startswith("_") else w for w in words]
    # "the red or blue block": alternatives (colours); "left or right": the first one said
    alternatives: list[str] = []
    while True:
        k, _ = _find(words, [("or",)])
        if k is None or k == 0 or k + 1 >= len(words):
            break
        a, b = words[k - 1], words[k + 1]
        if attribute(a) == "colour" and attribute(b) == "colour":
            alternatives += [c for c in (a, b) if c not in alternatives]
            words = words[:k - 1] + words[k + 2:]
        elif attribute(a) and attribute(b):  # "left or right": not a choice to guess
            unread += [a, "or", b]
            words = words[:k - 1] + words[k + 2:]
        else:
            break
    if alternatives:
        words = [w for w in words if w != "either"]
    if excluded or alternatives or notes:
        words = _complete(words)
    for w in dict.fromkeys(excluded):
        notes.append(f"I will not pick the {w} block." if attribute(w) == "colour"
                     else f"I will not pick the {w} one.")
    return Negation(words, list(dict.fromkeys(excluded)), alternatives, notes, unread)


def _complete(words: list[str]) -> list[str]:
    """A command left without its verb or object by what was taken out, completed:
    "the one" -> "pick up the block"."""
    words = ["block" if w == "one" else "blocks" if w == "ones" else w for w in words]
    while words and words[-1] in ("the", "a", "an", "that", "is", "which"):
        words = words[:-1]
    if "pick" not in words:
        words = ["pick", "up"] + words
    if words[:2] == ["pick", "up"] and words[2:3] not in (["the"], ["two"]):
        words.insert(2, "the")
    if not any(w.startswith("block") for w in words):
        words.append("block")
    return words


@dataclass(frozen=True)
class AnswerWords:
    """A person's answer to a question, read: ``polarity`` "yes", "no" or None (neither was
    said), ``words`` (colour and place words to add), ``excluded`` (what the answer rules
    out besides a "no"'s question), ``unknown`` (words not understood) and
    ``other_colours`` (colours no block has: "the orange one")."""
    polarity: str | None
    words: tuple[str, ...] = ()
    excluded: tuple[str, ...] = ()
    unknown: tuple[str, ...] = ()
    other_colours: tuple[str, ...] = ()


_FILLER = frozenset("the a an it its s is one ones that this block please i think it thanks "
                    "thank you on at in side corner".split())
#: Ways of saying yes and no besides YES and NO (longest first). "right" is a yes only to a
#: question that is not about a place, where it would name one.
YES_PHRASES = [tuple(p.split()) for p in (
    "that s the one", "you got it", "that s right", "that s it", "that is right", "of course",
    "mm hmm", "uh huh", "absolutely", "definitely", "certainly", "mhm", "right")]
NO_PHRASES = [tuple(p.split()) for p in (
    "not that one", "not this one", "the other one", "the other", "wrong one", "not it",
    "no way", "not really", "other")]


def _opening(words: list[str], phrases) -> tuple | None:
    return next((p for p in phrases if tuple(words[:len(p)]) == p), None)


def read_answer(words: list[str], kind: str | None = None) -> AnswerWords:
    """An answer's tokens to a question of ``kind`` ("colour", "position", "this" or None):
    "yes", "yeah, the left one" (yes + left), "of course", "no", "nope", "not that one",
    "the other one", "no, the purple one" (no + purple), "not that one, the purple one"
    (no + purple), "purple", "not the left one" (left excluded). Every other word is
    ``unknown``, and so is a second yes or no ("yes no"): the robot does not act on an
    answer it did not follow."""
    words = list(words)
    polarity = None
    if words[:1] and words[0] in YES:
        polarity, words = "yes", words[1:]
    elif words[:1] and words[0] in NO:
        polarity, words = "no", words[1:]
    elif (p := _opening(words, NO_PHRASES)) is not None:
        polarity, words = "no", words[len(p):]
    elif (p := _opening(words, YES_PHRASES)) is not None and (p != ("right",) or kind != "position"):
        polarity, words = "yes", words[len(p):]
    elif words[:1] == ["not"] and all(w in _FILLER for w in words[1:]):
        polarity, words = "no", []  # "not it"; "not sure" is no "no"
    if polarity == "no":  # "no, the other yellow one": "other" says the same as the "no"
        words = [w for w in words if w != "other"]
    if polarity is not None and any(w in YES or w in NO for w in words):
        return AnswerWords(polarity, unknown=tuple(w for w in words if w in YES or w in NO))
    words = [SHADES.get(w, w) for w in words]
    other = tuple(w for w in words if w in OTHER_COLOURS)
    neg = split_negation(words)
    said = [w for w in neg.words if attribute(w)]
    unknown = [w for w in neg.words if not attribute(w) and w not in _FILLER
               and w not in _RESTATED and w not in YES and w not in NO and w not in OTHER_COLOURS] + neg.unread
    return AnswerWords(polarity, tuple(said), tuple(neg.excluded), tuple(unknown), other)
