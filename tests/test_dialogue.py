import pytest
import torch

from it2p_lite import data as D
from it2p_lite import dialogue as G


@pytest.fixture(scope="module")
def robot():
    from it2p_lite.interact import Robot
    return Robot(qgn=False)


# ---------------------------------------------------------------- the look-ahead
def test_lookahead_never_proposes_a_repeated_word(dataset, robot):
    robot.look(dataset.image(15))
    for command in ("pick up the upper block", "pick up the left green block",
                    "pick up the block on the upper right", "pick up the block which color is red"):
        ranked = G.lookahead(robot, command).ranked()
        assert ranked and "this" in ranked
        assert not [q for q in ranked if G.repeats(q, command)], command
        assert set(ranked) <= set(D.QUESTIONS) and len(set(ranked)) == len(ranked)


def test_lookahead_prefers_this_on_an_unambiguous_command(dataset, robot):
    case = next(c for c in dataset.commands[15] if c.text == "pick up the purple block")
    robot.look(dataset.image(15))
    m_p, _ = robot.heatmaps(case.text)
    assert D.is_success(*robot.point(m_p), case.x, case.y)
    la = G.lookahead(robot, case.text)
    assert la.ranked()[0] == "this" and G.confident(*robot.heatmaps(case.text))


def test_lookahead_asks_on_an_ambiguous_command(dataset, robot):
    robot.look(dataset.image(15))  # "the upper block": a purple one on the left, a yellow one on the right
    ranked = G.lookahead(robot, "pick up the upper block").ranked()
    assert ranked[0] in ("purple", "yellow")


def test_batched_lookahead_pass_equals_one_pass_per_command(dataset, robot):
    robot.look(dataset.image(26))
    texts = ["pick up the lower block"] + [f"pick up the lower block {w}"
                                           for w in ("purple", "upper left", "middle", "red")]
    batched = G.augmented_heatmaps(robot.t2p, robot.features(), robot.bank, texts)
    single = torch.cat([G.augmented_heatmaps(robot.t2p, robot.features(), robot.bank, [t])
                        for t in texts])
    assert torch.allclose(batched, single, atol=1e-5)


def test_peak_share_is_one_for_one_block_and_a_half_for_two():
    one = torch.from_numpy(D.gaussian_heatmap(60, 60))
    two = torch.from_numpy(D.gaussian_heatmap(60, 60) + D.gaussian_heatmap(190, 190))
    assert abs(float(G.peak_share(one)) - 1) < 0.03 and abs(float(G.peak_share(two)) - 0.5) < 0.03
    assert G.confident(one, torch.zeros(64, 64)) and not G.confident(two, torch.zeros(64, 64))
    assert not G.confident(one, torch.full((64, 64), 0.2))


# ---------------------------------------------------------------- the dialogue loop
class FakeData:
    def __init__(self, valid):
        self.valid = valid

    def questions(self, kind, image):
        return {"pick up the block": self.valid}

    def image(self, i):
        return torch.zeros(8, 8, 3, dtype=torch.uint8).numpy()


class FakeRobot:
    """Two equal blocks until the command holds ``resolve`` (then only the target);
    F_Q's scores favour ``order``."""

    def __init__(self, order, resolve="never"):
        self.order, self.resolve = order, resolve

    def look(self, image):
        pass

    def heatmaps(self, command):
        self.asked = command
        target = D.gaussian_heatmap(60, 60)
        other = D.gaussian_heatmap(190, 190) * (0.0 if self.resolve in command.split() else 0.99)
        m_p = torch.from_numpy(target + other)
        return m_p, torch.zeros_like(m_p)

    def question_scores(self, command, m_p, m_u):
        s = torch.zeros(len(D.QUESTIONS))
        for k, q in enumerate(self.order):
            s[D.QUESTIONS.index(q)] = len(self.order) - k
        return s

    def point(self, m_p):
        return D.heatmap_argmax(m_p.numpy())


CASE = D.SimulatorCase(0, "pick up the block", 60.0, 60.0, "purple", "upperleft upper left")


def play(robot, valid, **kw):
    return G.play_dialogue(robot, FakeData(valid), CASE, "learned", **kw)


def test_dialogue_asks_at_most_three_and_stops_when_nothing_new_can_be_learnt():
    ep = play(FakeRobot(["red", "upper", "this"]), ["red", "upper"])  # never confident
    assert ep.questions == ["red", "upper"] and ep.command == "pick up the block purple upper"
    assert ep.success and not ep.refused  # the target's peak is (just) the highest
    ep = play(FakeRobot(["red", "upper", "this"]), ["red", "upper"], max_questions=1)
    assert ep.questions == ["red"]


def test_dialogue_stops_when_confident():
    ep = play(FakeRobot(["red", "left"], resolve="purple"), ["red", "left"])
    assert ep.questions == ["red"] and ep.success and ep.command == "pick up the block purple"


def test_dialogue_skips_repeats_and_known_kinds_and_ends_on_refusal():
    ep = play(FakeRobot(["purple", "right", "red"]), ["purple", "red"])
    assert ep.questions == ["purple", "right"] and ep.refused and not ep.success
    case = D.SimulatorCase(0, "pick up the purple block", 60.0, 60.0, "purple", "upper")
    data = FakeData(["red", "upper"])
    data.questions = lambda kind, image: {case.text: ["red", "upper"]}
    ep = G.play_dialogue(FakeRobot(["red", "upper"]), data, case, "learned")
    assert ep.questions == ["upper"]  # the colour is known: "Red one?" would tell nothing


def test_dialogue_ends_on_this():
    ep = play(FakeRobot(["this"]), ["this"], confirm=True)
    assert ep.questions == ["this"] and ep.answers[0].text == "yes" and ep.success
    ep = play(FakeRobot(["this"]), ["red"], confirm=True)
    assert ep.questions == ["this"] and ep.refused and not ep.success
    ep = play(FakeRobot(["this", "red"], resolve="purple"), ["red"])  # no confirm: a question
    assert ep.questions == ["red"] and ep.success
