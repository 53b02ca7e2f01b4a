import pytest

from it2p_lite import table
from it2p_lite import language as L
from it2p_lite.reading import SHAPES_FILE, known_shape, training_shapes, KNOWN, correct_slip, read_command, slips


def test_known_words_are_the_training_commands_words(dataset):
    words = {w for c in dataset.train_commands() for w in L.tokenize(c.text)}
    assert KNOWN == words


def test_every_command_of_the_dataset_reads_as_itself(dataset):
    texts = [c.text for i in dataset.commands for c in dataset.commands[i]]
    texts += [t for i in dataset.ambiguous for t in dataset.ambiguous[i]]
    texts += [c.text for c in dataset.simulator_cases()]
    for t in texts:
        r = read_command(t)
        assert r.text == " ".join(L.tokenize(t)) and r.corrected == [], t


@pytest.mark.parametrize("typed, read, notes", [
    ("Please pick up the red block.", "pick up the red block", ["I left out 'Please'."]),
    ("Could you pick up the bule block?", "pick up the blue block",
     ["I read 'bule' as blue.", "I left out 'Could you'."]),
    ("grab the left cube for me", "pick up the left block", ["I left out 'for me'."]),
    ("Hand me the yelow block, please!", "pick up the yellow block",
     ["I read 'yelow' as yellow.", "I left out 'please'."]),
    ("Pick the rigth blok", "pick up the right block",
     ["I read 'rigth' as right.", "I read 'blok' as block."]),
    ("I'd like you to take the box at the uper left corner. Thanks!",
     "pick up the block at the upper left corner",
     ["I read 'uper' as upper.", "I left out 'I'd like you to' and 'Thanks'."]),
    ("pick up the purpel blocks", "pick up the purple blocks",
     ["I read 'purpel' as purple.", "I don't follow 'pick up the purple blocks'."]),
    ("seize the purple tile", "the purple block", ["I don't know the words 'seize' and 'tile'."]),
    ("pick up the tile between two yellow squares", "pick up the block between two yellow",
     ["I don't know the words 'squares' and 'tile'."]),
    ("pick up the purple block gently", "pick up the purple block",
     ["I don't know the word 'gently'."]),
])
def test_typed_commands_are_read_in_the_datasets_phrasing(typed, read, notes):
    r = read_command(typed)
    assert (r.text, r.notes) == (read, notes)


def test_polite_words_inside_the_command_and_alone_are_kept():
    assert read_command("please").text == "please"      # nothing else to read
    r = read_command("hey robot, could you please pick up the block for me please")
    assert r.text == "pick up the block"  # said in the order typed (issue 29: say names them)
    assert r.notes == ["I left out 'hey robot', 'could you please' and 'for me please'."]
    with pytest.raises(ValueError, match="no words"):
        read_command("  ")
    assert read_command("?!").nothing_read and not read_command("?!").understood


def _reference_slips(a, b):
    """Optimal string alignment distance, the textbook recursion."""
    from functools import lru_cache

    @lru_cache(None)
    def d(i, j):
        if min(i, j) == 0:
            return max(i, j)
        best = min(d(i - 1, j) + 1, d(i, j - 1) + 1, d(i - 1, j - 1) + (a[i - 1] != b[j - 1]))
        if i > 1 and j > 1 and a[i - 1] == b[j - 2] and a[i - 2] == b[j - 1]:
            best = min(best, d(i - 2, j - 2) + 1)
        return best
    return d(len(a), len(b))


@pytest.mark.parametrize("a, b", [("bule", "blue"), ("yelow", "yellow"), ("rigth", "right"),
                                  ("purpel", "purple"), ("gren", "green"), ("abc", "xyz"),
                                  ("left", "leftmost"), ("", "red"), ("ca", "abc")])
def test_slips_match_the_textbook_recursion(a, b):
    want = _reference_slips(a, b)
    assert slips(a, b, limit=9) == want
    assert slips(a, b, limit=1) == min(want, 2)


def test_a_slip_is_read_only_when_its_word_is_unique():
    assert correct_slip("bleu") == "blue" and correct_slip("blue") is None
    assert correct_slip("xyzzy") is None and correct_slip("te") is None
    assert correct_slip("lft") == "left"
    assert correct_slip("ot") is None   # two letters: too short to tell "to" from "on"


def test_typed_variants_change_what_their_kind_says(dataset):
    cmds = [c.text for c in dataset.test_commands()[:200]]
    polite = table.typed_variants(cmds, "polite")
    assert all(p is not None and L.tokenize(p) != L.tokenize(c) for p, c in zip(polite, cmds))
    slip = table.typed_variants(cmds, "slip")
    for s, c in zip(slip, cmds):
        if s is not None:
            diff = [(a, b) for a, b in zip(s.split(), c.split()) if a != b]
            assert len(s.split()) == len(c.split()) and len(diff) == 1
    assert sum(s is not None for s in slip) > 100
    unseen = [u for u in table.typed_variants(cmds, "unseen") if u is not None]
    assert unseen and all(set(L.tokenize(u)) - KNOWN for u in unseen)
    with pytest.raises(ValueError, match="unknown kind"):
        table.typed_variants(cmds, "shouted")


@pytest.mark.slow
def test_reading_brings_typed_commands_back_to_the_datasets_accuracy(dataset):
    from it2p_lite.weights import load_t2p
    t2p, cmds = load_t2p(), dataset.test_commands()[::20]
    raw = {r.cases: r for r in table.typed_rows(dataset, t2p, cmds)}
    read = {r.cases: r for r in table.typed_rows(dataset, t2p, cmds, read=True)}
    assert set(read) == {f"typed: {k}" for k in table.TYPED_KINDS}
    assert read["typed: polite"].n == len(cmds) and read["typed: slip"].n < len(cmds)
    for kind, r in read.items():
        assert r.system == "t2p-read" and r.accuracy >= 95, (kind, r.accuracy)
    assert raw["typed: slip"].accuracy < 85 < read["typed: slip"].accuracy


def test_the_shipped_shapes_are_the_training_commands_shapes(dataset):
    from importlib import resources
    shipped = resources.files("it2p_lite").joinpath(SHAPES_FILE).read_text(encoding="utf-8")
    lines = [line for line in shipped.splitlines() if line and not line.startswith("#")]
    assert lines == training_shapes(dataset)
    # every test command is in a shape the training commands have
    for t in [c.text for c in dataset.test_commands()] + [c.text for c in dataset.simulator_cases()]:
        assert known_shape(t.split()), t


@pytest.mark.parametrize("typed, read, note", [
    ("pick up the navy block", "pick up the blue block", "I read 'navy' as blue."),
    ("grab the crimson cube", "pick up the red block", "I read 'crimson' as red."),
    ("pick up the lime one", "pick up the green block", "I read 'lime' as green."),
])
def test_shades_read_as_the_colour_they_name(typed, read, note):
    r = read_command(typed)
    assert r.text == read and note in r.notes and r.understood


@pytest.mark.parametrize("typed", ["拿起红色的方块", "🟥➡️🤖", "?!", "123"])
def test_a_command_with_no_word_is_read_as_nothing(typed):
    r = read_command(typed)
    assert r.nothing_read and r.foreign and not r.understood


def test_an_unknown_verb_is_not_read_as_pick_up():
    r = read_command("seize the purple block")
    assert r.unread == ["seize"] and not r.understood
    assert read_command("pikc up the purple block").understood  # a slip of it is
