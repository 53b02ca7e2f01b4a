"""The look-ahead, the confident stopping rule and the one loop (``interaction.dialogue.play``)."""
import pytest
import torch

from it2p_lite import data as D
from it2p_lite import heatmaps
from it2p_lite.interaction import lookahead
from it2p_lite.interaction.dialogue import play as play_case
from it2p_lite.interaction.maps import augmented_heatmaps, peak_share
from it2p_lite.interaction.policy import ConfidentStop, Policy, confident, multi_turn
from it2p_lite.interaction.robot import Robot
from it2p_lite.interaction.simulator import repeats
from it2p_lite.vocabulary import PAPER


@pytest.fixture(scope="module")
def robot():
    return Robot()


# ---------------------------------------------------------------- the look-ahead
def test_lookahead_never_proposes_a_repeated_word(dataset, robot):
    robot.look(dataset.image(15))
    for command in ("pick up the upper block", "pick up the left green block",
                    "pick up the block on the upper right", "pick up the block which color is red"):
        ranked = lookahead.lookahead(robot, command).ranked()
        assert ranked and "this" in ranked
        assert not [q for q in ranked if repeats(q, command)], command
        assert set(ranked) <= set(D.QUESTIONS) and len(set(ranked)) == len(ranked)


def test_lookahead_prefers_this_on_an_unambiguous_command(dataset, robot):
    case = next(c for c in dataset.commands[15] if c.text == "pick up the purple block")
    robot.look(dataset.image(15))
    m_p, _ = robot.heatmaps(case.text)
    assert heatmaps.is_success(*robot.point(m_p), case.x, case.y)
    la = lookahead.lookahead(robot, case.text)
    assert la.ranked()[0] == "this" and confident(*robot.heatmaps(case.text))


def test_lookahead_asks_about_the_other_kind_on_an_ambiguous_command(dataset, robot):
    robot.look(dataset.image(15))  # "the upper block": a purple one on the left, a yellow one on the right
    la = lookahead.lookahead(robot, "pick up the upper block")
    questions = [q for q in la.ranked() if q != "this"]
    # the command names a place, so its best question is a colour, one of the two candidates'
    assert questions[0] in ("purple", "yellow")
    # and acting now is far from sure: U(now) is near that of two blocks (0.5), not of one (0)
    assert la.expected["this"] + lookahead.QUESTION_MARGIN > 0.3


def test_batched_lookahead_pass_equals_one_pass_per_command(dataset, robot):
    robot.look(dataset.image(26))
    texts = ["pick up the lower block"] + [f"pick up the lower block {w}"
                                           for w in ("purple", "upper left", "middle", "red")]
    batched = augmented_heatmaps(robot.t2p, robot.features(), robot.bank, texts)
    single = torch.cat([augmented_heatmaps(robot.t2p, robot.features(), robot.bank, [t])
                        for t in texts])
    assert torch.allclose(batched, single, atol=1e-5)


def test_peak_share_is_one_for_one_block_and_a_half_for_two():
    one = torch.from_numpy(heatmaps.gaussian_heatmap(60, 60))
    two = torch.from_numpy(heatmaps.gaussian_heatmap(60, 60) + heatmaps.gaussian_heatmap(190, 190))
    assert abs(float(peak_share(one)) - 1) < 0.03 and abs(float(peak_share(two)) - 0.5) < 0.03
    assert confident(one, torch.zeros(64, 64)) and not confident(two, torch.zeros(64, 64))
    assert not confident(one, torch.full((64, 64), 0.2))


# ---------------------------------------------------------------- the dialogue loop
class FakeData:
    def __init__(self, valid):
        self.valid = valid

    def questions(self, kind, image):
        return {"pick up the block": self.valid}

    def image(self, i):
        return torch.zeros(8, 8, 3, dtype=torch.uint8).numpy()


class FakeChooser:
    """Ranks the questions ``order`` first, then the rest in the vocabulary's order."""
    name = "fake"

    def __init__(self, order):
        self.order = list(order)

    def rank(self, robot, command, m_p, m_u):
        return self.order + [q for q in PAPER.labels if q not in self.order]


class FakeRobot:
    """Two equal blocks until the command holds ``resolve`` (then only the target)."""
    vocabulary = PAPER

    def __init__(self, resolve="never"):
        self.resolve = resolve

    def look(self, image):
        pass

    def heatmaps(self, command, exact=False):
        self.asked = command
        target = heatmaps.gaussian_heatmap(60, 60)
        other = heatmaps.gaussian_heatmap(190, 190) * (0.0 if self.resolve in command.split() else 0.99)
        m_p = torch.from_numpy(target + other)
        return m_p, torch.zeros_like(m_p)

    def point(self, m_p):
        return heatmaps.heatmap_argmax(m_p.numpy())

    def canonical_maps(self):  # F_T finds no block of any colour (nothing to rule out)
        return torch.zeros(len(PAPER) - 1, 64, 64)

    def augmented_maps(self, command, rows=None):  # a place asked about is the other block
        return torch.from_numpy(heatmaps.gaussian_heatmap(190, 190))[None].expand(len(PAPER), 64, 64)


CASE = D.SimulatorCase(0, "pick up the block", 60.0, 60.0, "purple", "upperleft upper left")


def play(order, valid, resolve="never", **kw):
    policy = Policy(FakeChooser(order), **{**dict(stop=ConfidentStop(), max_questions=3,
                                                  confirm=False, skip_known=True), **kw})
    return play_case(FakeRobot(resolve), FakeData(valid), CASE, policy)


def test_dialogue_asks_at_most_three_and_stops_when_nothing_new_can_be_learnt():
    ep = play(["red", "upper", "this"], ["red", "upper"])  # never confident
    assert ep.questions == ["red", "upper"] and ep.command == "pick up the block purple upper"
    assert ep.success and not ep.refused  # the target's peak is (just) the highest
    ep = play(["red", "upper", "this"], ["red", "upper"], max_questions=1)
    assert ep.questions == ["red"]


def test_dialogue_stops_when_confident():
    ep = play(["red", "left"], ["red", "left"], resolve="purple")
    assert ep.questions == ["red"] and ep.success and ep.command == "pick up the block purple"


def test_dialogue_skips_repeats_and_known_kinds_and_ends_on_refusal():
    ep = play(["purple", "right", "red"], ["purple", "red"])
    assert ep.questions == ["purple", "right"] and ep.refused and not ep.success
    case = D.SimulatorCase(0, "pick up the purple block", 60.0, 60.0, "purple", "upper")
    data = FakeData(["red", "upper"])
    data.questions = lambda kind, image: {case.text: ["red", "upper"]}
    ep = play_case(FakeRobot(), data, case, multi_turn(FakeChooser(["red", "upper"])))
    assert ep.questions == ["upper"]  # the colour is known: "Red one?" would tell nothing


def test_dialogue_ends_on_this():
    ep = play(["this"], ["this"], confirm=True)
    assert ep.questions == ["this"] and ep.answers[0].text == "yes" and ep.success
    ep = play(["this"], ["red"], confirm=True)
    assert ep.questions == ["this"] and ep.refused and not ep.success
    ep = play(["this", "red"], ["red"], resolve="purple")  # no confirm: a question
    assert ep.questions == ["red"] and ep.success


def test_a_policy_needs_a_chooser_object():
    with pytest.raises(TypeError, match="rank"):
        Policy("combined")
    with pytest.raises(ValueError, match="max_questions"):
        Policy(FakeChooser([]), max_questions=-1)
