"""Negations, corrections, alternatives and answers, as words (``negation``, ``reading``)."""
import random

import pytest

from it2p_lite import language as L
from it2p_lite.interaction.exclusion import heard_command, with_answer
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
    left_or_right = read_command("pick up the left or right block")  # no choice to guess
    assert left_or_right.unread == ["left", "or", "right"] and not left_or_right.understood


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


@pytest.mark.parametrize("typed, read, excluded", [
    ("avoid the yellow block", "pick up the block", ["yellow"]),
    ("skip the red one", "pick up the block", ["red"]),
    ("I don't want the green block", "pick up the block", ["green"]),
    ("stay away from the blue block", "pick up the block", ["blue"]),
    ("pick up the block that isn't green", "pick up the block", ["green"]),
    ("pick up neither the red nor the blue block", "pick up the block", ["red", "blue"]),
    ("not red, not blue", "pick up the block", ["red", "blue"]),
    ("pick up a block, no red blocks and no blue blocks", "pick up the block", ["red", "blue"]),
    ("pick up a block but not the green one", "pick up the block", ["green"]),
    ("grab a block. just not the red one", "pick up the block", ["red"]),
    ("pick up the red block instead of the blue one", "pick up the red block", ["blue"]),
    ("not the blue block but the red block", "pick up the red block", ["blue"]),
])
def test_exclusions_in_the_forms_people_use(typed, read, excluded):
    r = read_command(typed)
    assert (r.text, r.excluded, r.understood) == (read, excluded, True), r


@pytest.mark.parametrize("typed, read", [
    ("pick up the blue block. scratch that, pick up the red block", "pick up the block red"),
    ("pick up the blue block, sorry, I mean the red block", "pick up the block red"),
    ("pick up the left block, no, the right one", "pick up the block right"),
])
def test_corrections_in_the_forms_people_use(typed, read):
    r = read_command(typed)
    assert (r.text, r.excluded, r.understood) == (read, [], True), r


@pytest.mark.parametrize("typed", [
    "avoid the yellow block, whatever you do",       # words the robot does not know
    "the red one is nice. pick up the blue one",      # a clause before the command
    "pick up the blue block instead of",              # a construction with nothing after it
    "pick up the red block, or not",
    "pick up the red blue block",                     # two colours for one block
    "don't you dare not pick the red block on the left",  # what "don't" covers, unread
    "don't not pick the yellow block on the top",
])
def test_what_is_not_read_whole_is_not_understood(typed):
    assert not read_command(typed).understood


@pytest.mark.parametrize("answer, kind, polarity, words, unknown", [
    ("of course", "colour", "yes", (), ()),
    ("mhm", "colour", "yes", (), ()),
    ("you got it", "position", "yes", (), ()),
    ("that's right", "position", "yes", (), ()),
    ("right", "colour", "yes", (), ()),           # "right" is a yes to a colour question ...
    ("right", "position", None, ("right",), ()),   # ... and a place to a place question
    ("the other one", "colour", "no", (), ()),
    ("not that one, the blue one", "colour", "no", ("blue",), ()),
    ("no, the navy one", "colour", "no", ("blue",), ()),
    ("I don't know", "colour", None, (), ("don", "t", "know")),
    ("neither", "colour", None, (), ("neither",)),
    ("both", "colour", None, (), ("both",)),
    ("yes, the one next to the red one", "colour", "yes", ("red",), ("next", "to")),
])
def test_answers_as_people_give_them(answer, kind, polarity, words, unknown):
    a = read_answer(L.tokenize(answer), kind)
    assert (a.polarity, a.words, a.unknown) == (polarity, words, unknown), a


def test_an_answer_naming_a_colour_no_block_has_is_kept_for_the_refusal():
    assert read_answer(L.tokenize("the orange one"), "colour").other_colours == ("orange",)
    heard = with_answer(heard_command("pick up the upper block"), "yellow", "pink")
    assert heard.other_colours == ("pink",)


def test_an_answer_not_followed_counts_for_nothing():
    before = heard_command("pick up the upper block")
    for said in ("I don't know", "both", "yes, the one next to the red one"):
        heard = with_answer(before, "yellow", said)
        assert heard.unanswered and heard.command == before.command and not heard.excluded
    assert not with_answer(before, "yellow", "nope").unanswered
