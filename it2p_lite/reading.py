"""How the robot reads a command typed by a person (past the paper). The dataset's commands
use 41 words; people add capitals, punctuation and polite words, use other words for the
verb and the object, and make typing slips. ``read_command`` turns such a command into the
dataset's phrasing before F_T reads it, and says what it guessed:

1. capitals and punctuation go (``language.tokenize``);
2. polite words around the command go ("please", "could you", "for me", "thanks", ...);
3. another verb, object or article becomes the dataset's ("grab" -> "pick up", "cube" ->
   "block", "a" -> "the"; ``VERBS``, ``OBJECTS``), a shade the colour it names ("navy" ->
   blue, ``negation.SHADES``);
4. a word the training commands never use, within one or two typing slips (letters
   swapped, missing, extra or wrong) of one they do, is read as that word, and the robot
   says so ("I read 'bule' as blue.");
5. a word never seen in training where the dataset has its object is read as "block" for the
   robot's first guess, and asked about ("the tile" may be a block; "the third" is not).

A word is not read as a slip when it is a word of its own (one of GloVe's
``REAL_WORD_RANK`` most frequent: "read", "blew", "stop"), nor in a command with no
training word at all (another language's sentence). A real word one slip from a colour or
place is left out and doubted (the robot asks about it); a colour no block of the dataset
has ("gold") is left out and refused. Negations, corrections and alternatives are split
off by ``negation``; a block named through others or by its rank ("left of the red
block", "the second from the left") is read by ``read_relation``.

**What is not read is never guessed.** An unknown word (a verb that is not a slip of
"pick up" included: "avoid" may mean the opposite), a word a construction took off
unread, or words in an order no training command has (``known_shape``: "the red blue
block") make the reading ``unread``; the robot then does not pick on it
(``interaction.policy``: it asks). What the robot can follow is listed here, so what it
misses costs a question, never a pick. A command in the dataset's phrasing comes out
unchanged.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache
from importlib import resources

import re

from .language import MAX_WORDS, glove, plain_letters, tokenize
from .negation import COLOURS, OTHER_COLOURS, PLACES, SHADES, WORDS as NEGATION_WORDS, split_negation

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
           "centre": "center", "colour": "color", "one": "block", "ones": "blocks",
           "a": "the", "an": "the", "any": "the"}
#: Words the reader knows besides KNOWN: a command mostly of others is not in its language.
_READ = KNOWN | NEGATION_WORDS | set(OBJECTS) | set(SHADES) | {w for k in VERBS for w in k}
#   (and the relations' words, RELATION_WORDS, below)
REAL_WORD_RANK = 20_000  #: a word among GloVe's this many most frequent is a word of its own

#: Words a slip is read as first: the colours and positions, which decide the block.
_ATTRIBUTES = frozenset(COLOURS) | PLACES


@dataclass
class Reading:
    """A typed command as the robot reads it: ``text`` in the dataset's phrasing (what F_T
    reads), the colour and place words ``excluded`` and the colours offered as
    ``alternatives`` (``negation``), and what it had to guess or leave out: ``corrected``
    (typed word, read as), ``doubtful`` (a real word one slip from an attribute: (word,
    attribute)), ``unknown`` (kept, read by GloVe), ``other_colours`` (no block has them),
    ``unreadable`` (words of another script), ``polite`` (left out). ``unread``: what it did
    not follow (an unknown word, a word a construction took off unread, or the whole command
    when its words are not in an order of the training commands, ``known_shape``): the robot
    must not pick on such a reading (``understood``). ``notes`` says all of it."""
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
    unread: list[str] = field(default_factory=list)
    nothing_read: bool = False  #: no word at all (another script, emoji, digits)
    relation: "Relation | None" = None  #: a block named through others or its rank

    @property
    def foreign(self) -> bool:
        """No word of the command is one the training commands use: nothing to read."""
        return self.nothing_read or not KNOWN.intersection(self.text.split())

    @property
    def understood(self) -> bool:
        """Every word was read, in an order of the training commands."""
        return not self.unread and not self.foreign

    @property
    def notes(self) -> list[str]:
        return self.word_notes + self.said

    @property
    def word_notes(self) -> list[str]:
        """What the robot says of the words (guessed, not known, left out), without what the
        command was read to rule out (``said``)."""
        out = [f"I read '{a}' as {b}." for a, b in self.corrected]
        out += [f"I don't know '{w}': did you mean {a}?" for w, a in self.doubtful]
        if self.unknown:
            out.append(f"I don't know {_words(self.unknown)}.")
        elif self.unread and not self.foreign:
            out.append(f"I don't follow '{' '.join(self.unread)}'.")
        if self.unreadable:
            out.append(f"I can't read {_words(self.unreadable)}.")
        if self.polite:
            said = [f"'{w}'" for w in dict.fromkeys(self.polite)]
            out.append("I left out " + (said[0] if len(said) == 1 else
                                        ", ".join(said[:-1]) + " and " + said[-1]) + ".")
        return out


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
    if word in KNOWN or word in NEGATION_WORDS or word in RELATION_WORDS or len(word) < 3:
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


@dataclass(frozen=True)
class Relation:
    """A block named through other blocks or its rank (past the paper's grammar; resolved
    over the blocks the robot sees by ``interaction.relations``): ``kind`` is a direction
    ("left", "right", "above", "below": the nearest block that way), "near", "far",
    "between" or "rank" (the ``n``-th block from ``side``); ``anchors`` the colours of the
    blocks it is placed by; ``colour`` the target's own colour, if said."""
    kind: str
    anchors: tuple[str, ...] = ()
    colour: str | None = None
    n: int = 0
    side: str = ""


_C = "(red|yellow|green|blue|purple)"
_TARGET = rf"pick up the (?:{_C} )?block"
_KINDS = [(r"(?:just )?(?:to the |on the )?left of", "left"),
          (r"(?:just )?(?:to the |on the )?right of", "right"),
          (r"(?:just )?(?:above|over)", "above"),
          (r"(?:just )?(?:below|beneath|under|underneath)", "below"),
          (r"(?:just )?(?:next to|beside|near|closest to|nearest to|nearest|closest)", "near"),
          (r"(?:farthest|furthest) (?:away )?from", "far")]
_RELATIONS = [(re.compile(rf"{_TARGET} {rel} the {_C} block"), kind) for rel, kind in _KINDS]
_BETWEEN = re.compile(rf"{_TARGET} between the {_C} block and the {_C} block")
_ORDINALS = {"first": 1, "second": 2, "third": 3, "fourth": 4, "fifth": 5}
_SIDES = {"left": "left", "right": "right", "top": "top", "bottom": "bottom",
          "upper": "top", "lower": "bottom"}
_RANK = re.compile(rf"pick up the ({'|'.join(_ORDINALS)}) block (?:from|on) the ({'|'.join(_SIDES)})")
_EXTREME = re.compile(rf"pick up the block (?:farthest|furthest) to the ({'|'.join(_SIDES)})")
#: The words the relations read besides the training commands' (never read as slips).
RELATION_WORDS = frozenset("""of over under underneath beside nearest closest farthest furthest
away from first second third fourth fifth""".split())


def read_relation(words: list[str]) -> Relation | None:
    """The relation ``words`` (a command in the dataset's phrasing, verb and object read)
    state, when the whole command is one of the forms above, else None."""
    text = " ".join(words)
    for pattern, kind in _RELATIONS:
        if m := pattern.fullmatch(text):
            return Relation(kind, (m.group(2),), m.group(1))
    if m := _BETWEEN.fullmatch(text):
        return Relation("between", (m.group(2), m.group(3)), m.group(1))
    if m := _RANK.fullmatch(text):
        return Relation("rank", n=_ORDINALS[m.group(1)], side=_SIDES[m.group(2)])
    if m := _EXTREME.fullmatch(text):
        return Relation("rank", n=1, side=_SIDES[m.group(1)])
    return None


def read_command(typed: str) -> Reading:
    """``typed`` as the robot reads it (the module's steps); raises ``ValueError`` for an
    empty command. A command with no word in the Latin script (another script, emoji) is
    read as nothing (``Reading.nothing_read``), which the robot refuses."""
    words = tokenize(typed)
    unreadable = [w for w in _SCRIPT_WORD.findall(plain_letters(typed.lower()))
                  if not re.fullmatch("[a-z]+", w)]
    if len(words) > MAX_WORDS:
        raise ValueError(f"the command has {len(words)} words; at most {MAX_WORDS} are allowed")
    if not words:
        if not typed.strip():
            raise ValueError(f"the command {typed[:60]!r} has no words")
        return Reading(typed, "pick up the block", unreadable=unreadable or [typed.strip()[:40]],
                       nothing_read=True)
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
            elif w in SHADES:
                out.append(SHADES[w])
                corrected.append((w, SHADES[w]))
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
        unknown = [w for w in out if w not in KNOWN]
        return Reading(typed, " ".join(out or words), corrected, neg.excluded, neg.alternatives,
                       doubtful, unknown, other, unreadable, neg.notes, polite,
                       unread=unknown + neg.unread)
    guessed = _fill_object(out)
    relation = read_relation(out)  # understood, and resolved apart from F_T (which reads
    unknown = [] if relation else [w for w in out if w not in KNOWN]  # its known words)
    unknown += guessed  # a guessed object may not be a block at all ("the third")
    out = [w for w in out if w in KNOWN] or ["pick", "up", "the", "block"]
    unread = unknown + neg.unread
    if not unread and not relation and not known_shape(out):
        unread = [" ".join(out)]
    return Reading(typed, " ".join(out), corrected, neg.excluded, neg.alternatives, doubtful,
                   unknown, other, unreadable, neg.notes, polite, unread, relation=relation)


#: The training commands' shapes, one a line (``command_shape``): ``command_shapes.txt``,
#: made from the training images' commands (``tests/test_reading.py`` checks it).
SHAPES_FILE = "command_shapes.txt"


def command_shape(words) -> str:
    """A command's words with each run of colour and place words as one token: ``P`` (places
    only), ``C`` (one colour), ``PC`` (places and one colour), ``CC`` (two colours, which no
    block has): "pick up the upper left red block" -> "pick up the PC block"."""
    out, run = [], []
    for w in [*words, ""]:
        if w in COLOURS or w in PLACES:
            run.append(w)
            continue
        if run:
            colours = sum(x in COLOURS for x in run)
            out.append("CC" if colours > 1 else ("P" if colours < len(run) else "") + ("C" if colours else ""))
            run = []
        if w:
            out.append(w)
    return " ".join(out)


def training_shapes(ds) -> list[str]:
    """Every shape (``command_shape``) of the commands of ``ds``'s training images, the
    unambiguous and the ambiguous ones, sorted: what ``SHAPES_FILE`` holds."""
    texts = [c.text for i in ds.train_ids for c in ds.commands.get(i, [])]
    texts += [t for i in ds.train_ids for t in ds.ambiguous.get(i, [])]
    return sorted({command_shape(t.split()) for t in texts})


#: Words standing for each run token when shapes are spelt out (``known_shapes``).
_SPELT = {"P": ["left"], "C": ["red"], "PC": ["left", "red"]}


def _variants(shape: str) -> set[str]:
    """A training shape, and the same with its target's colour and place words left out
    ("pick up the PC block" -> "pick up the block"), each also with an answer's words
    appended (a colour, a place, or both: the paper's C + answer)."""
    t = shape.split()
    first = next((k for k, w in enumerate(t) if w.startswith("block")), None)
    forms = [t]
    if first and t[first - 1] in _SPELT:
        forms.append(t[:first - 1] + t[first:])
    out = set()
    for form in forms:
        words = [x for w in form for x in _SPELT.get(w, [w])]
        for answer in ([], ["blue"], ["upper"], ["upper", "blue"]):
            out.add(command_shape(words + answer))
    return out


@lru_cache(maxsize=1)
def known_shapes() -> frozenset[str]:
    """The shapes of the training commands (``SHAPES_FILE``) and their ``_variants``."""
    text = resources.files(__package__).joinpath(SHAPES_FILE).read_text(encoding="utf-8")
    return frozenset(v for line in text.splitlines() if line.strip() and not line.startswith("#")
                     for v in _variants(line.strip()))


def known_shape(words) -> bool:
    """Are ``words`` in an order the training commands use (``command_shape``), perhaps with
    the target's colour and place words left out, or an answer's words appended?"""
    return command_shape(words) in known_shapes()


def _attribute_slot(words: list[str], k: int) -> bool:
    """Does word ``k`` stand where a colour or place would: before a block word or another
    attribute, or after "the"?"""
    after = words[k + 1] if k + 1 < len(words) else ""
    before = words[k - 1] if k else ""
    return after.startswith("block") or after in _ATTRIBUTES or after in OBJECTS \
        or before in ("the",) or before in _ATTRIBUTES


def _fill_object(words: list[str]) -> list[str]:
    """In a command with some of the training words, a word never seen in training where
    the dataset's commands have their object (the first unknown word after "the", when no
    "block" is named) is read as "block" for F_T's guess; the words so guessed, which the
    robot then asks about rather than trusts ("the third" is no block). An unknown verb is
    not guessed: it may say the opposite of "pick up" ("avoid")."""
    if not KNOWN.intersection(words):
        return []  # not the dataset's language at all: nothing to place the words by
    if "block" not in words and "blocks" not in words and "the" in words:
        for k in range(words.index("the") + 1, len(words)):
            if words[k] not in KNOWN:
                noun = "blocks" if words[k].endswith("s") and words[k - 1] in ("two", "other") else "block"
                guessed, words[k] = words[k], noun
                return [guessed]
    return []
