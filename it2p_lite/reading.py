"""How the robot reads a command typed by a person (past the paper). The dataset's commands
use 41 words; people add capitals, punctuation and polite words, use other words for the
verb and the object, and make typing slips. ``read_command`` turns such a command into the
dataset's phrasing before F_T reads it, and says what it guessed:

1. capitals and punctuation go (``language.tokenize``);
2. polite words around the command go ("please", "could you", "for me", "thanks", ...);
3. another verb or object word becomes the dataset's ("grab" -> "pick up", "cube" ->
   "block"; ``VERBS``, ``OBJECTS``);
4. a word the training commands never use, within one or two typing slips (letters
   swapped, missing, extra or wrong) of one they do, is read as that word, and the robot
   says so ("I read 'bule' as blue.").

5. a word never seen in training where the dataset has its verb or its object is read as
   "pick up" or "block", and the robot says so ("I read 'seize' as pick up.").

A word is not read as a slip when it is a word of its own (one of GloVe's
``REAL_WORD_RANK`` most frequent: "read", "blew", "stop"), nor in a command with no
training word at all (another language's sentence). A real word one slip from a colour or
place is left out and doubted (the robot asks about it); a colour no block of the dataset
has ("gold") is left out and refused; any other word is kept, F_T reads it through its
GloVe vector (lesson 01), and the robot says it does not know it. Negations,
corrections and alternatives are split off by ``negation``. A command in the dataset's
phrasing comes out unchanged.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import re

from .language import MAX_WORDS, glove, plain_letters, tokenize
from .negation import OTHER_COLOURS, WORDS as NEGATION_WORDS, split_negation
from .vocabulary import PAPER

#: Every word of the dataset's training commands (``tests/test_reading.py`` checks the list).
KNOWN = frozenset("""above among and another at below beneath between block blocks blue bottom
center color corner green in is just left leftmost lower middle near next on other others pick
purple red right rightmost the to top two up upper which yellow""".split())

#: Polite words a command may start with, and end with (longest first).
LEADING = [tuple(p.split()) for p in (
    "i would like you to", "i d like you to", "i want you to", "i need you to",
    "would you please", "could you please", "can you please", "will you please",
    "would you", "could you", "can you", "will you", "go ahead and", "please", "kindly",
    "hey robot", "robot", "hey", "ok", "okay", "now")]
TRAILING = [tuple(p.split()) for p in (
    "for me please", "please thanks", "thank you", "for me", "please", "thanks", "now")]

#: Other words for the verb and the object, read as the dataset's.
VERBS = {("grab",): ("pick", "up"), ("take",): ("pick", "up"), ("get",): ("pick", "up"),
         ("lift",): ("pick", "up"), ("fetch",): ("pick", "up"), ("grasp",): ("pick", "up"),
         ("select",): ("pick", "up"), ("collect",): ("pick", "up"), ("choose",): ("pick", "up"),
         ("hand", "me"): ("pick", "up"), ("give", "me"): ("pick", "up"),
         ("bring", "me"): ("pick", "up"), ("pick",): ("pick", "up"), ("pick", "out"): ("pick", "up"),
         ("take", "up"): ("pick", "up"), ("lift", "up"): ("pick", "up")}
OBJECTS = {"cube": "block", "box": "block", "brick": "block", "piece": "block",
           "object": "block", "thing": "block", "cubes": "blocks", "boxes": "blocks",
           "bricks": "blocks", "pieces": "blocks", "objects": "blocks", "things": "blocks",
           "centre": "center", "colour": "color", "one": "block", "ones": "blocks"}
#: Words the reader knows besides KNOWN: a command mostly of others is not in its language.
_READ = KNOWN | NEGATION_WORDS | set(OBJECTS) | {w for k in VERBS for w in k}
REAL_WORD_RANK = 20_000  #: a word among GloVe's this many most frequent is a word of its own

#: Words a slip is read as first: the colours and positions, which decide the block.
_ATTRIBUTES = frozenset([*PAPER.colours, "left", "right", "upper", "lower", "top", "bottom",
                         "middle", "center", "leftmost", "rightmost"])


@dataclass
class Reading:
    """A typed command as the robot reads it: ``text`` in the dataset's phrasing (what F_T
    reads), the colour and place words ``excluded`` and the colours offered as
    ``alternatives`` (``negation``), and what it had to guess or leave out: ``corrected``
    (typed word, read as), ``doubtful`` (a real word one slip from an attribute: (word,
    attribute)), ``unknown`` (kept, read by GloVe), ``other_colours`` (no block has them),
    ``unreadable`` (words of another script), ``polite`` (left out). ``notes`` says all of it."""
    typed: str
    text: str
    corrected: list[tuple[str, str]] = field(default_factory=list)
    excluded: list[str] = field(default_factory=list)
    alternatives: list[str] = field(default_factory=list)
    doubtful: list[tuple[str, str]] = field(default_factory=list)
    unknown: list[str] = field(default_factory=list)
    other_colours: list[str] = field(default_factory=list)
    unreadable: list[str] = field(default_factory=list)
    said: list[str] = field(default_factory=list)  #: negation's own notes
    polite: list[str] = field(default_factory=list)  #: polite words left out ("please")

    @property
    def foreign(self) -> bool:
        """No word of the command is one the training commands use: nothing to read."""
        return not KNOWN.intersection(self.text.split())

    @property
    def notes(self) -> list[str]:
        out = [f"I read '{a}' as {b}." for a, b in self.corrected]
        out += [f"I don't know '{w}': did you mean {a}?" for w, a in self.doubtful]
        if self.unknown:
            out.append(f"I don't know {_words(self.unknown)}" + (
                "." if self.foreign else f"; I left {'it' if len(set(self.unknown)) == 1 else 'them'} out."))
        if self.unreadable:
            out.append(f"I can't read {_words(self.unreadable)}.")
        if self.polite:
            said = [f"'{w}'" for w in dict.fromkeys(self.polite)]
            out.append("I left out " + (said[0] if len(said) == 1 else
                                        ", ".join(said[:-1]) + " and " + said[-1]) + ".")
        return out + self.said


def slips(a: str, b: str, limit: int = 2) -> int:
    """The typing slips between ``a`` and ``b``: letters inserted, deleted, replaced or two
    neighbours swapped (optimal string alignment distance); ``limit + 1`` once past ``limit``."""
    if abs(len(a) - len(b)) > limit:
        return limit + 1
    prev2, prev = None, list(range(len(b) + 1))
    for i in range(1, len(a) + 1):
        cur = [i] + [0] * len(b)
        for j in range(1, len(b) + 1):
            cur[j] = min(prev[j] + 1, cur[j - 1] + 1, prev[j - 1] + (a[i - 1] != b[j - 1]))
            if i > 1 and j > 1 and a[i - 1] == b[j - 2] and a[i - 2] == b[j - 1]:
                cur[j] = min(cur[j], prev2[j - 2] + 1)
        prev2, prev = prev, cur
    return min(prev[-1], limit + 1)


def _words(words) -> str:
    words = [f"'{w}'" for w in dict.fromkeys(words)]
    return ("the word " + words[0]) if len(words) == 1 else \
        "the words " + ", ".join(words[:-1]) + " and " + words[-1]


def real_word(word: str) -> bool:
    """Is ``word`` a word of its own: among GloVe's REAL_WORD_RANK most frequent?"""
    return glove().index.get(word, REAL_WORD_RANK) < REAL_WORD_RANK


def correct_slip(word: str) -> str | None:
    """The known word ``word`` is a slip of: one slip away (two for words of 6 letters or
    more), a colour or position before other words, and only if that choice is unique."""
    if word in KNOWN or word in NEGATION_WORDS or len(word) < 3:
        return None
    limit = 2 if len(word) >= 6 else 1
    best = {}
    for known in KNOWN:
        d = slips(word, known, limit)
        if d <= limit:
            best.setdefault((d, known not in _ATTRIBUTES), []).append(known)
    if not best:
        return None
    first = best[min(best)]
    return first[0] if len(first) == 1 else None


def _strip(words: list[str], phrases, leading: bool, removed: list[str]) -> list[str]:
    """``words`` without the ``phrases`` they start (``leading``) or end with, each phrase
    taken off added to ``removed`` in the order typed."""
    changed, taken = True, []
    while changed and words:
        changed = False
        for p in phrases:
            n = len(p)
            part = words[:n] if leading else words[-n:]
            if len(words) > n and tuple(part) == p:
                words = words[n:] if leading else words[:-n]
                taken.append(" ".join(p))
                changed = True
                break
    removed.extend(taken if leading else taken[::-1])
    return words


def _as_typed(phrase: str, typed: str, which: int) -> str:
    """A phrase of tokens as the person typed it ("i d like you to" -> "I'd like you to"):
    its first (``which`` 0) or last (-1) occurrence in the typed command."""
    text = plain_letters(typed)
    found = list(re.finditer(r"(?<![a-z])" + r"[^a-z]+".join(map(re.escape, phrase.split()))
                             + r"(?![a-z])", text, re.IGNORECASE))
    return found[which].group(0) if found else phrase


_SCRIPT_WORD = re.compile(r"[^\W\d_]+")


def read_command(typed: str) -> Reading:
    """``typed`` as the robot reads it (the module's steps); raises ``ValueError`` for
    a command with no word left."""
    words = tokenize(typed)
    unreadable = [w for w in _SCRIPT_WORD.findall(plain_letters(typed.lower()))
                  if not re.fullmatch("[a-z]+", w)]
    if len(words) > MAX_WORDS:
        raise ValueError(f"the command has {len(words)} words; at most {MAX_WORDS} are allowed")
    lead, trail = [], []
    words = _strip(_strip(words, LEADING, True, lead), TRAILING, False, trail)
    polite = [_as_typed(p, typed, 0) for p in lead] + [_as_typed(p, typed, -1) for p in trail]
    english = 2 * sum(w in _READ for w in words) >= len(words) or len(words) <= 2
    out, corrected, k = [], [], 0
    doubtful, other = [], []
    while k < len(words):
        for n in (2, 1):
            key = tuple(words[k:k + n])
            if len(key) == n and key in VERBS:
                if key == ("pick",) and words[k + 1:k + 2] == ["up"]:
                    continue
                out.extend(VERBS[key])
                k += n
                break
        else:
            w = words[k]
            if w in OBJECTS:
                out.append(OBJECTS[w])
            elif w in OTHER_COLOURS:
                other.append(w)
            elif english and w not in KNOWN and (fixed := correct_slip(w)) is not None:
                if not real_word(w):
                    out.append(fixed)
                    corrected.append((w, fixed))
                elif fixed in _ATTRIBUTES and _attribute_slot(words, k):
                    doubtful.append((w, fixed))
                else:
                    out.append(w)
            else:
                out.append(w)
            k += 1
    if not out and not other and not doubtful:
        raise ValueError(f"the command {typed[:60]!r} has no words")
    neg = split_negation(out)
    out = neg.words
    if not KNOWN.intersection(out):  # nothing of the dataset's language: nothing to guess by
        return Reading(typed, " ".join(out or words), corrected, neg.excluded, neg.alternatives,
                       doubtful, [w for w in out if w not in KNOWN], other, unreadable, neg.notes,
                       polite)
    _fill_slots(out, corrected)
    if "pick" in out and out.index("pick") > 0 and not any(w in _ATTRIBUTES for w in out[:out.index("pick")]):
        out = [w for w in out[:out.index("pick")] if w not in KNOWN] + out[out.index("pick"):]
    unknown = [w for w in out if w not in KNOWN]
    out = [w for w in out if w in KNOWN] or ["pick", "up", "the", "block"]
    return Reading(typed, " ".join(out), corrected, neg.excluded, neg.alternatives, doubtful,
                   unknown, other, unreadable, neg.notes, polite)


def _attribute_slot(words: list[str], k: int) -> bool:
    """Does word ``k`` stand where a colour or place would: before a block word or another
    attribute, or after "the"?"""
    after = words[k + 1] if k + 1 < len(words) else ""
    before = words[k - 1] if k else ""
    return after.startswith("block") or after in _ATTRIBUTES or after in OBJECTS \
        or before in ("the",) or before in _ATTRIBUTES


def _fill_slots(words: list[str], corrected: list) -> None:
    """In a command with some of the training words, a word never seen in training where
    the dataset's commands have their verb (the first of several words, when no "pick"
    follows) or their object (the first unknown word after "the", when no "block" is
    named) is read as "pick up" or "block"."""
    if not KNOWN.intersection(words):
        return  # not the dataset's language at all: nothing to place the words by
    if len(words) > 1 and words[0] not in KNOWN and "pick" not in words:
        corrected.append((words[0], "pick up"))
        words[0:1] = ["pick", "up"]
    if "block" not in words and "blocks" not in words and "the" in words:
        for k in range(words.index("the") + 1, len(words)):
            if words[k] not in KNOWN:
                noun = "blocks" if words[k].endswith("s") and words[k - 1] in ("two", "other") else "block"
                corrected.append((words[k], noun))
                words[k] = noun
                break
