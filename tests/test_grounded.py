"""The grounded question chooser: features from F_T, the network, its training, its use."""
import os

import pytest
import torch

from it2p_lite import data as D
from it2p_lite import heatmaps
from it2p_lite.interaction import grounded as grounded_module
from it2p_lite.interaction.choosers import CombinedChooser, GroundedChooser
from it2p_lite.interaction.maps import LABELS
from it2p_lite.interaction.policy import one_question
from it2p_lite.interaction.robot import Robot
from it2p_lite.training.tasks import targets


def two_blocks():
    return torch.from_numpy(heatmaps.gaussian_heatmap(60, 60) + heatmaps.gaussian_heatmap(190, 60))


def test_features_say_which_question_resolves_and_which_block_is_a_candidate():
    m_p, m_u = two_blocks(), torch.zeros(64, 64)
    one = torch.from_numpy(heatmaps.gaussian_heatmap(60, 60))           # the block at the upper left
    far = torch.from_numpy(heatmaps.gaussian_heatmap(200, 220))         # a block that is no candidate
    flat = torch.full((64, 64), 0.1)
    k = {q: j for j, q in enumerate(LABELS)}
    aug = torch.stack([m_p] + [one if q == "red" else flat for q in LABELS])
    canon = torch.stack([one if q == "red" else far if q == "blue" else flat for q in LABELS])
    f, g = grounded_module.question_features("pick up the upper block", m_p, m_u, aug, canon)
    assert f.shape == (15, len(grounded_module.PER_QUESTION)) and g.shape == (len(grounded_module.PER_COMMAND),)
    red, blue = 1 + k["red"], 1 + k["blue"]
    col = {n: j for j, n in enumerate(grounded_module.PER_QUESTION)}
    # "red": one block, a candidate (half of M_p, of which a third lies within 20 px of a peak)
    assert f[red, col["resolves"]] > 0.9 and f[red, col["agrees"]] > 0.12
    assert f[blue, col["exists"]] > 0.9 and f[blue, col["overlaps"]] < 0.01  # a blue block elsewhere
    assert f[red, col["overlaps"]] > 0.12
    assert f[1 + k["left"], col["on_axis"]] == 1 and f[1 + k["upper"], col["on_axis"]] == 0
    assert f[1 + k["lower"], col["same_kind"]] == 1 and f[red, col["same_kind"]] == 0
    assert 0.45 < float(g[0]) < 0.55 and g[2] == 0 and g[3] == 1


def test_combined_scores_never_rank_a_repeating_question_first():
    v = torch.zeros(15)
    v[D.QUESTIONS.index("upper")] = 9
    s = grounded_module.combined_scores(v, torch.zeros(15), "pick up the upper block")
    assert torch.isinf(s[D.QUESTIONS.index("upper")]) and s.argmax() != D.QUESTIONS.index("upper")


def test_targets_leave_out_this_on_ambiguous_commands():
    t = targets("pick up the upper block", ["this", "red"], ambiguous=True)
    assert t[0] == 0 and t[D.QUESTIONS.index("red")] == 1 and t.sum() == 1
    assert targets("pick up the red block", ["this"], ambiguous=False)[0] == 1


def test_clear_commands_join_the_question_lists_as_this_one(dataset):
    """``train chooser --clear-every N``: every Nth clear command of an image (never one of
    its ambiguous commands, never one its lists already hold) is a case "This one?" settles."""
    from it2p_lite.training.calibration import split_train_images
    from it2p_lite.training.tasks import chooser_rows, clear_commands
    i = split_train_images(dataset)[0][0]
    clear = clear_commands(dataset, i)
    ambiguous = set(dataset.ambiguous[i])
    assert clear and ambiguous and not ambiguous & set(clear)
    assert set(clear) == {c.text for c in dataset.commands[i]} - ambiguous
    assert clear_commands(dataset, i, 4) == clear[::4] and len(set(clear)) == len(clear)
    listed = chooser_rows(dataset, dataset.questions, [i])
    assert len(listed) == sum(len(dataset.questions(k, i)) for k in ("ambiguous", "certain"))
    more = chooser_rows(dataset, dataset.questions, [i], clear_every=1)
    assert more[:len(listed)] == listed
    added = more[len(listed):]
    assert added and all(labels == ["this"] and not amb for _, _, labels, amb in added)
    assert {c for _, c, _, _ in added} == set(clear) - {c for _, c, _, _ in listed}
    assert len(chooser_rows(dataset, dataset.questions, [i], clear_every=3)) < len(more)


@pytest.mark.slow
def test_chooser_trains_with_the_common_loop(dataset, tmp_path, monkeypatch):
    from it2p_lite.training.loop import TrainConfig, train
    monkeypatch.setenv("IT2P_CACHE", str(tmp_path / "cache"))
    cfg = TrainConfig(model="chooser", epochs=2, max_train_images=3, commands_per_image=4,
                      warmup_steps=2, lr=5e-3)
    out = train(cfg, tmp_path / "run", dataset, progress=False, log=lambda s: None)
    assert out["history"][-1]["loss"] < out["history"][0]["loss"]
    assert 0 <= out["test_accuracy"] <= 1
    cached = sorted(n.split("-")[0] for n in os.listdir(tmp_path / "cache") if n.endswith(".pt"))
    assert cached == ["grounded", "heatmaps"]  # the maps and the features, cached


def test_shipped_chooser_asks_about_the_candidates(dataset):
    robot = Robot(samples=20)
    robot.look(dataset.image(15))  # "the upper block": a purple one on the left, a yellow one on the right
    m_p, m_u = robot.heatmaps("pick up the upper block")
    grounded = GroundedChooser()
    s = grounded.scores(robot, "pick up the upper block", m_p, m_u)
    assert s.shape == (15,) and torch.isfinite(s).all()
    combined = CombinedChooser(grounded=grounded)
    for chooser in (grounded, combined):
        q = one_question(chooser).next_question(robot, "pick up the upper block", m_p, m_u)
        assert q in ("purple", "yellow", "left", "right")
    cmd = "pick up the purple block"  # unambiguous: point and confirm
    assert one_question(combined).next_question(robot, cmd, *robot.heatmaps(cmd)) == "this"


def test_canonical_features_follow_an_in_place_change_and_allowed_is_a_copy():
    m_p, m_u = two_blocks(), torch.zeros(64, 64)
    one = torch.from_numpy(heatmaps.gaussian_heatmap(60, 60))
    flat = torch.full((64, 64), 0.1)
    aug = torch.stack([m_p] + [flat for _ in LABELS])
    canon = torch.stack([flat for _ in LABELS])
    col = grounded_module.PER_QUESTION.index("exists")
    before, _ = grounded_module.question_features("pick up the upper block", m_p, m_u, aug, canon)
    canon[LABELS.index("red")] = one  # the same tensor, changed in place: no stale features
    after, _ = grounded_module.question_features("pick up the upper block", m_p, m_u, aug, canon)
    red = 1 + LABELS.index("red")
    assert before[red, col] < 0.5 < after[red, col]
    want = grounded_module.allowed("pick up the upper block")
    assert int(want.sum()) == 12  # not "upper", "upper right", "upper left"
    ok = grounded_module.allowed("pick up the upper block")
    ok[:] = False  # a caller's change does not reach the next call
    assert torch.equal(grounded_module.allowed("pick up the upper block"), want)


def test_choosers_keep_the_scores_of_several_commands():
    """The quick stop scores every command of an image first, predict then asks again."""
    robot = Robot(samples=4)
    robot.look(D.read_image(D.find_data_root() / "train_img" / "0015.jpg"))
    chooser = GroundedChooser()
    commands = ["pick up the upper block", "pick up the red block", "pick up the left block"]
    maps = {c: robot.heatmaps(c) for c in commands}
    first = {c: chooser.scores(robot, c, *maps[c]) for c in commands}
    calls = []
    net_forward = chooser.net.forward
    chooser.net.forward = lambda *a, **k: calls.append(1) or net_forward(*a, **k)
    for c in commands:
        assert chooser.scores(robot, c, *maps[c]) is first[c]
    assert not calls
    m_p, m_u = maps[commands[0]]
    chooser.scores(robot, commands[0], m_p.clone(), m_u)  # other maps: scored anew
    assert calls == [1]
