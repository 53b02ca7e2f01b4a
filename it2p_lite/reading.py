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

Any other word is kept: F_T reads it through its GloVe vector (lesson 01), as it reads
every word. A command in the dataset's phrasing comes out unchanged.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from .language import MAX_WORDS, tokenize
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
           "centre": "center", "colour": "color"}

#: Words a slip is read as first: the colours and positions, which decide the block.
_ATTRIBUTES = frozenset([*PAPER.colours, "left", "right", "upper", "lower", "top", "bottom",
                         "middle", "center", "leftmost", "rightmost"])


@dataclass
class Reading:
    """A typed command as the robot reads it: ``text`` in the dataset's phrasing, and
    ``notes``, the robot's own words for each word it had to guess (slips, unknown words)."""
    typed: str
    text: str
    corrected: list[tuple[str, str]] = field(default_factory=list)  #: (typed word, read as)

    @property
    def notes(self) -> list[str]:
        return [f"I read '{a}' as {b}." for a, b in self.corrected]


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


def correct_slip(word: str) -> str | None:
    """The known word ``word`` is a slip of: one slip away (two for words of 6 letters or
    more), a colour or position before other words, and only if that choice is unique."""
    if word in KNOWN or len(word) < 3:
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


def _strip(words: list[str], phrases, leading: bool) -> list[str]:
    changed = True
    while changed and words:
        changed = False
        for p in phrases:
            n = len(p)
            part = words[:n] if leading else words[-n:]
            if len(words) > n and tuple(part) == p:
                words = words[n:] if leading else words[:-n]
                changed = True
                break
    return words


def read_command(typed: str) -> Reading:
    """``typed`` as the robot reads it (the module's four steps); raises ``ValueError`` for
    a command with no word left."""
    words = tokenize(typed)
    if len(words) > MAX_WORDS:
        raise ValueError(f"the command has {len(words)} words; at most {MAX_WORDS} are allowed")
    words = _strip(_strip(words, LEADING, True), TRAILING, False)
    out, corrected, k = [], [], 0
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
            elif w not in KNOWN and (fixed := correct_slip(w)) is not None:
                out.append(fixed)
                corrected.append((w, fixed))
            else:
                out.append(w)
            k += 1
    if not out:
        raise ValueError(f"the command {typed[:60]!r} has no words")
    _fill_slots(out, corrected)
    return Reading(typed, " ".join(out), corrected)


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
