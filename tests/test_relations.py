"""Relations and ranks over the blocks the robot sees (``interaction.relations``), and the
grammar that reads them (``reading.read_relation``)."""
import pytest

from it2p_lite.interaction.relations import TIE_PX, resolve
from it2p_lite.reading import Relation, read_command, read_relation

# Four blocks: red on the left, blue in the middle, green to its right, yellow above blue.
BLOCKS = [(40.0, 150.0, "red"), (125.0, 150.0, "blue"), (200.0, 150.0, "green"),
          (125.0, 60.0, "yellow")]


@pytest.mark.parametrize("typed, relation", [
    ("pick up the block to the left of the blue block", Relation("left", ("blue",))),
    ("grab the block left of the blue one", Relation("left", ("blue",))),
    ("pick up the block on the right of the blue block", Relation("right", ("blue",))),
    ("pick up the block above the blue block", Relation("above", ("blue",))),
    ("pick up the block under the yellow one", Relation("below", ("yellow",))),
    ("pick up the green block next to the blue block", Relation("near", ("blue",), "green")),
    ("pick up the block closest to the red block", Relation("near", ("red",))),
    ("pick up the block farthest from the red block", Relation("far", ("red",))),
    ("pick up the block between the red block and the green block",
     Relation("between", ("red", "green"))),
    ("pick up the second block from the left", Relation("rank", n=2, side="left")),
    ("pick up the first block from the top", Relation("rank", n=1, side="top")),
    ("pick up the block farthest to the right", Relation("rank", n=1, side="right")),
])
def test_relations_are_read_whole_and_nothing_is_left_unread(typed, relation):
    r = read_command(typed)
    assert r.relation == relation and r.understood, (r.relation, r.unread)


@pytest.mark.parametrize("typed", [
    "pick up the block to the left of the blue block and the red one",  # more than one form says
    "pick up the second block",                                          # from where?
    "pick up the block left of",
])
def test_a_relation_said_in_part_is_not_understood(typed):
    r = read_command(typed)
    assert r.relation is None and not r.understood, r


@pytest.mark.parametrize("relation, block", [
    (Relation("left", ("blue",)), "red"),
    (Relation("right", ("blue",)), "green"),
    (Relation("above", ("blue",)), "yellow"),
    (Relation("below", ("yellow",)), "blue"),
    (Relation("far", ("green",)), "red"),
    (Relation("between", ("red", "green")), "blue"),
    (Relation("rank", n=1, side="left"), "red"),
    (Relation("rank", n=4, side="left"), "green"),  # the 2nd and 3rd tie (x 125)
    (Relation("rank", n=1, side="top"), "yellow"),
    (Relation("near", ("yellow",)), "blue"),
])
def test_a_relation_names_the_block_it_should(relation, block):
    found = resolve(relation, BLOCKS)
    assert found.block is not None and found.block[2] == block, found


def test_near_ties_ask_and_answers_settle_them():
    # red and green lie equally far from blue: "next to the blue block" names neither
    found = resolve(Relation("near", ("blue",)), BLOCKS[:3])
    assert found.block is None and {c for _, _, c in found.candidates} == {"red", "green"}
    assert resolve(Relation("near", ("blue",)), BLOCKS[:3], wanted=["green"]).block[2] == "green"
    assert resolve(Relation("near", ("blue",)), BLOCKS[:3], excluded=["green"]).block[2] == "red"
    # two blocks within TIE_PX of the same rank are a tie too
    tied = BLOCKS + [(40.0 + TIE_PX / 2, 60.0, "purple")]
    assert resolve(Relation("rank", n=1, side="left"), tied).block is None


def test_an_anchor_must_be_one_block_it_sees():
    assert resolve(Relation("left", ("purple",)), BLOCKS).reason == "I see no purple block."
    two_red = BLOCKS + [(40.0, 220.0, "red")]
    found = resolve(Relation("right", ("red",)), two_red)
    assert found.block is None and "more than one red" in found.reason
    assert resolve(Relation("rank", n=6, side="left"), BLOCKS).reason == "I see only 4 blocks."
    # nothing lies left of the red block: no block is made up
    assert resolve(Relation("left", ("red",)), BLOCKS).block is None


def test_read_relation_reads_whole_commands_only():
    assert read_relation("pick up the block above the red block".split()) == Relation("above", ("red",))
    assert read_relation("pick up the block above the red block now".split()) is None
