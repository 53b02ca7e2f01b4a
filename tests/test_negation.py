"""Negations, corrections, alternatives and answers, as words (``negation``, ``reading``)."""
import random

import pytest

from it2p_lite import language as L
from it2p_lite.negation import read_answer, split_negation
from it2p_lite.reading import _ATTRIBUTES, read_command


@pytest.mark.parametrize("typed, read, excluded", [
    ("not the blue one", "pick up the block", ["blue"]),
    ("pick up anything but the purple block", "pick up the block", ["purple"]),
    ("Pick up the non-blue block", "pick up the block", ["blue"]),
    ("Don't pick up the yellow block", "pick up the block", ["yellow"]),
    ("do not pick up the yellow block, pick up the blue one", "pick up the blue block", ["yellow"]),
    ("pick up the yellow block that is not on the left", "pick up the yellow block", ["left"]),
    ("pick up any block except the green one", "pick up the block", ["green"]),
    ("pick up a block other than the red block", "pick up the block", ["red"]),
    ("pick up every block except for the blue and the red", "pick up the block", ["blue", "red"]),
])
def test_a_negation_is_split_from_what_f_t_reads(typed, read, excluded):
    r = read_command(typed)
    assert (r.text, r.excluded) == (read, excluded)
    assert "not" not in r.text.split() and not set(excluded) & set(r.text.split())
    assert all(f"I will not pick the {w}" in " ".join(r.notes) for w in excluded)


def test_corrections_win_and_alternatives_are_kept_apart():
    r = read_command("pick up the red block, no wait, the blue one")
    assert r.text == "pick up the block blue" and r.excluded == []
    assert "I take your correction: blue, not red." in r.notes
    r = read_command("pick up the left block, no, the right one")
    assert r.text == "pick up the block right"
    r = read_command("pick up the red or blue block")
    assert (r.text, r.alternatives) == ("pick up the block", ["red", "blue"])
    assert read_command("pick up the left or right block").text == "pick up the left block"


def test_no_command_of_the_dataset_is_read_as_a_negation(dataset):
    texts = {c.text for i in dataset.commands for c in dataset.commands[i]}
    texts |= {t for i in dataset.ambiguous for t in dataset.ambiguous[i]}
    for t in texts:
        n = split_negation(L.tokenize(t))
        assert (n.words, n.excluded, n.alternatives, n.notes) == (L.tokenize(t), [], [], []), t


@pytest.mark.parametrize("said, polarity, words, excluded", [
    ("yes", "yes", (), ()), ("Yeah!", "yes", (), ()), ("yep", "yes", (), ()),
    ("no", "no", (), ()), ("Nope.", "no", (), ()), ("not that one", "no", (), ()),
    ("no, the purple one", "no", ("purple",), ()), ("yes, the left one", "yes", ("left",), ()),
    ("purple", None, ("purple",), ()), ("lower left", None, ("lower", "left"), ()),
    ("not the left one", None, (), ("left",)),
])
def test_answers_are_read(said, polarity, words, excluded):
    a = read_answer(L.tokenize(said))
    assert (a.polarity, a.words, a.excluded) == (polarity, words, excluded)


@pytest.mark.parametrize("typed, doubtful, unknown", [
    ("pick up the bed block", [("bed", "red")], []),     # a real word one slip from red: asked
    ("pick up the blew block", [], ["blew"]),           # a real word: not read as a colour
    ("read the command and pick up the blue block", [], ["read", "command"]),
])
def test_real_words_are_not_read_as_colours(typed, doubtful, unknown):
    r = read_command(typed)
    assert r.corrected == [] and r.doubtful == doubtful and r.unknown == unknown
    assert not {"red", "purple"} & set(r.text.split())
    for w in unknown:
        assert w in " ".join(r.notes)


def test_foreign_commands_other_scripts_and_other_colours_are_said():
    r = read_command("coge el bloque amarillo")
    assert r.foreign and r.corrected == [] and "'bloque'" in " ".join(r.notes)
    assert read_command("stop").foreign                      # not "top"
    assert read_command("pick up the ｂｌｕｅ block").text == "pick up the blue block"
    r = read_command("pick up the блок block")
    assert r.text == "pick up the block" and r.notes == ["I can't read the word 'блок'."]
    r = read_command("pick up the gold block")
    assert r.other_colours == ["gold"] and "gold" not in r.text


def _slip(word, rng, letters="abcdefghijklmnopqrstuvwxyz"):
    i, kind = rng.randrange(len(word)), rng.randrange(4)
    if kind == 0 and len(word) > 3:
        return word[:i] + word[i + 1:]
    if kind == 1:
        return word[:i] + rng.choice(letters) + word[i:]
    if kind == 3 and i < len(word) - 1 and word[i] != word[i + 1]:
        return word[:i] + word[i + 1] + word[i] + word[i + 2:]
    return word[:i] + rng.choice(letters.replace(word[i], "")) + word[i + 1:]


def test_one_slip_commands_are_still_read(dataset):
    """A colour or place word of each test command with one typing slip: read back, or
    doubted (the robot asks about it), on >= 95% (measured 97.7% read, 99.6% with doubts)."""
    rng, n, read, doubted = random.Random(0), 0, 0, 0
    for c in dataset.test_commands()[::3]:
        words = c.text.split()
        for k in [k for k, w in enumerate(words) if w in _ATTRIBUTES]:
            typed = " ".join(words[:k] + [_slip(words[k], rng)] + words[k + 1:])
            r = read_command(typed)
            n += 1
            read += r.text == c.text
            doubted += any(a == words[k] for _, a in r.doubtful)
    assert n > 300 and read / n >= 0.95 and (read + doubted) / n >= 0.98, (n, read, doubted)
