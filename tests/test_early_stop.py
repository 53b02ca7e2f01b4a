"""The fast turn (``fast.early_stop``, ``FastRobot.sample_heat``): the same MC samples as the
lessons' path, an early stop only when its rule says so, and the agreement check."""
import json
import math

import pytest
import torch

from it2p_lite import data as D
from it2p_lite import heatmaps
from it2p_lite.interaction import maps as M
from it2p_lite.fast.early_stop import EarlyStop, askable_masks, pixel_z, question_lead
from it2p_lite.fast.robot import FastRobot
from it2p_lite.interaction.robot import Robot
from it2p_lite.uncertainty import dropout_masks, mc_dropout_heatmaps, mean_and_std
from it2p_lite.weights import load_t2p

from helpers import run_cli

COMMAND = "pick up the left yellow block"


@pytest.fixture(scope="module")
def t2p():
    return load_t2p()


@pytest.fixture(scope="module")
def image():
    g = torch.Generator().manual_seed(0)
    return (torch.rand(120, 160, 3, generator=g) * 255).to(torch.uint8).numpy()


class Always:
    """An early-stop rule that always (or never) accepts the first samples."""

    def __init__(self, accept: bool, first: int = 5):
        self.accept, self.first, self.calls = accept, first, 0

    def __call__(self, robot, command, m_p, m_u, heat):
        self.calls += 1
        assert heat.shape[0] == self.first
        return self.accept


def test_dropout_masks_are_the_draws_of_mc_dropout(t2p):
    x = torch.rand(1, 3, 64, 64)
    r = Robot(t2p)
    w, n = r.words(COMMAND)
    state = torch.get_rng_state()
    want = mc_dropout_heatmaps(t2p, x, w, n, 20, seed=3)
    masks = dropout_masks(t2p, 20, 3)
    assert torch.equal(torch.get_rng_state(), state)  # the global generator is left alone
    assert len(masks) == t2p.config.depth and masks[0].shape == (20, t2p.config.channels, 1, 1)
    with torch.no_grad():
        heat = t2p.decode(t2p.encode_image(x), t2p.encoder(w, n).expand(20, -1), masks=masks)
    for a, b in zip(mean_and_std(heat), want):
        assert torch.allclose(a, b, atol=1e-6)
    with pytest.raises(ValueError, match="samples"):
        dropout_masks(t2p, 0)


def test_sample_heat_gives_the_lessons_maps(t2p, image):
    exact, never = Robot(t2p, samples=30), FastRobot(t2p, samples=30, early_stop=Always(False))
    for r in (exact, never):
        r.look(image)
    a, b = exact.heatmaps(COMMAND), never.heatmaps(COMMAND)
    assert never.samples_used == 30 and never.early_stop.calls == 1
    # the same maps to float rounding: M_p to 1e-6; M_u, a square root of E[M^2] - M_p^2 (its
    # batch holds other rows here, so other kernels round differently), to 1e-5
    for x, y, tol in zip(a, b, (1e-6, 1e-5)):
        assert torch.allclose(x, y, atol=tol)
    # the augmented and canonical maps ran in the same batch, and match their own pass
    assert torch.allclose(never.augmented_maps(COMMAND), exact.augmented_maps(COMMAND), atol=1e-5)
    assert torch.allclose(never.canonical_maps(), exact.canonical_maps(), atol=1e-5)
    with pytest.raises(ValueError, match="within the robot's T"):
        never.sample_heat(COMMAND, 10, 31)


def test_early_stop_keeps_the_first_samples(t2p, image):
    r = FastRobot(t2p, samples=30, early_stop=Always(True, first=5))
    r.look(image)
    m_p, m_u = r.heatmaps(COMMAND)
    assert r.samples_used == 5
    first = mean_and_std(r.sample_heat(COMMAND, 0, 5))
    assert torch.allclose(m_p, first[0], atol=1e-6) and torch.allclose(m_u, first[1], atol=1e-4)
    full = mean_and_std(r.sample_heat(COMMAND))
    assert not torch.allclose(m_p, full[0])


def test_the_fast_turn_leaves_out_only_maps_no_decision_reads(t2p, image):
    """``FastRobot(augmented_rows=grounded.rows_read)``: the command's own row and the rows of
    the questions that repeat it are not computed (NaN), the others are the full robot's;
    the grounded logits agree on every allowed question (-inf on the rest), so act-or-ask
    and the ranking are the same; asking for every row fills the rest in."""
    from it2p_lite.interaction.ask_or_act import act_score
    from it2p_lite.interaction.choosers import CombinedChooser, GroundedChooser
    from it2p_lite.interaction.grounded import allowed, rows_read
    full = FastRobot(t2p, samples=30, early_stop=Always(False))
    part = FastRobot(t2p, samples=30, early_stop=Always(False), augmented_rows=rows_read)
    for r in (full, part):
        r.look(image)
        r.heatmaps(COMMAND)
    want = rows_read(COMMAND)
    assert not want[0] and int(want.sum()) == 10  # left, yellow, upper left, lower left out
    kept = part._augmented[(part.image_id, COMMAND)]
    assert torch.equal(torch.isnan(kept[:, 0, 0]), ~want)
    a, b = full.augmented_maps(COMMAND), part.augmented_maps(COMMAND, rows=want)
    assert b is kept and torch.allclose(a[want], b[want], atol=1e-5)
    ok = allowed(COMMAND)
    combined = CombinedChooser()
    g_full, g_part = (combined.grounded.scores(r, COMMAND, *r.heatmaps(COMMAND)) for r in (full, part))
    assert torch.allclose(g_full[ok], g_part[ok], atol=1e-4)
    assert torch.isfinite(g_full).all() and torch.isinf(g_part[~ok]).all()
    assert abs(act_score(g_full, COMMAND) - act_score(g_part, COMMAND)) < 1e-5
    c_full, c_part = (combined.scores(r, COMMAND, *r.heatmaps(COMMAND)) for r in (full, part))
    assert torch.allclose(c_full, c_part, atol=1e-4)
    assert combined.rank(full, COMMAND, *full.heatmaps(COMMAND)) == \
        combined.rank(part, COMMAND, *part.heatmaps(COMMAND))
    # the look-ahead asks for every row: computed then, and kept
    every = part.augmented_maps(COMMAND)
    assert not torch.isnan(every).any() and torch.allclose(every, a, atol=1e-5)
    assert part.augmented_maps(COMMAND) is every
    assert GroundedChooser().scores(part, COMMAND, *part.heatmaps(COMMAND)).isfinite().all()
    with pytest.raises(TypeError, match="augmented_rows must be None or a function"):
        FastRobot(t2p, augmented_rows=[True] * 15)
    short = FastRobot(t2p, samples=30, early_stop=Always(False), augmented_rows=lambda c, v: [True] * 3)
    short.look(image)
    with pytest.raises(ValueError, match=r"augmented_rows gave \(3,\) rows for .*expected \(15,\)"):
        short.heatmaps(COMMAND)


def test_pixel_z_reads_the_lead_of_the_peak():
    g = torch.Generator().manual_seed(1)
    heat = torch.zeros(20, 8, 8)
    heat[:, 2, 3] = 1.0
    clear = heat + 0.01 * torch.randn(20, 8, 8, generator=g)
    assert pixel_z(clear, 100) > 10
    tie = clear.clone()
    tie[:, 6, 6] = clear[:, 2, 3].flip(0)  # another block, the same mean: no lead
    assert pixel_z(tie, 100) < 0.01
    assert pixel_z(clear, 20) == math.inf and pixel_z(clear[:1], 100) == 0.0


def test_question_lead_skips_questions_that_repeat_the_command():
    from it2p_lite.vocabulary import PAPER
    s = torch.zeros(len(PAPER))
    s[PAPER.index("yellow")], s[PAPER.index("red")], s[PAPER.index("this")] = 9.0, 2.0, 1.5
    assert question_lead(s, COMMAND, PAPER) == pytest.approx(0.5)  # "yellow" repeats it
    assert question_lead(s, "pick up the block", PAPER) == pytest.approx(7.0)


def test_the_question_lead_is_over_the_questions_the_policy_may_ask():
    """The shipped policy never asks "This one?" nor a colour once the command names one:
    the lead is read among the others (a lead over "This one?" settles nothing)."""
    from it2p_lite.interaction.policy import shipped_policy, one_question
    from it2p_lite.vocabulary import PAPER
    shipped = shipped_policy()
    s = torch.zeros(len(PAPER))
    s[PAPER.index("this")], s[PAPER.index("upper")], s[PAPER.index("lower")] = 9.0, 3.0, 2.5
    s[PAPER.index("green")] = 2.8
    (mask,) = askable_masks(shipped, "pick up the red block", PAPER)
    assert not mask[PAPER.index("this")] and not mask[PAPER.index("green")] and mask[PAPER.index("upper")]
    assert question_lead(s, "pick up the red block", PAPER, mask) == pytest.approx(0.5)
    assert question_lead(s, "pick up the red block", PAPER) == pytest.approx(6.0)  # "this" first
    (paper,) = askable_masks(one_question(shipped.chooser), "pick up the red block", PAPER)
    assert paper[PAPER.index("this")] and paper[PAPER.index("green")]
    # a command naming a place may hold a position answer: a second mask without positions
    masks = askable_masks(shipped, "pick up the upper block", PAPER)
    assert len(masks) == 2 and masks[1][PAPER.index("green")] and not masks[1][PAPER.index("lower")]
    assert min(question_lead(s, "pick up the upper block", PAPER, m) for m in masks) == pytest.approx(0.3)


def test_the_early_stop_refuses_a_policy_it_cannot_read(t2p, image):
    from it2p_lite.interaction.choosers import LookaheadChooser
    from it2p_lite.interaction.policy import one_question
    rule = EarlyStop(one_question(LookaheadChooser()), first=5)
    r = FastRobot(t2p, samples=30, early_stop=rule)
    r.look(image)
    r.heatmaps(COMMAND)
    assert r.samples_used == 30
    with pytest.raises(ValueError, match="first"):
        EarlyStop(rule.policy, first=0)


def test_near_peak_is_the_distance_rule():
    def reference(heat):
        peak = M._CELLS[heat.flatten(1).argmax(1)]
        dist = torch.cdist(peak[:, None].double(), M._CELLS[None].double())[:, 0]
        return dist * 256 / D.IMAGE_SIZE < heatmaps.SUCCESS_PX_256
    eye = torch.eye(4096).view(-1, 64, 64)
    for k in range(0, 4096, 512):
        assert torch.equal(M.near_peak(eye[k:k + 512]), reference(eye[k:k + 512]))


def test_agreement_on_a_few_cases(dataset):
    from it2p_lite.app.agreement import agreement, format_agreement
    from it2p_lite.interaction.evaluation import ask_or_act_cases
    every = ask_or_act_cases(dataset)
    cases = [c for c in every if not c[2]][:2] + [c for c in every if c[2]][:2]
    r = agreement(dataset, cases, first=100)  # no early stop: the same decisions
    assert r["cases"] == 4 and r["early_stopped"] == 0 and r["mean_samples"] == 100
    for k in ("pixel_within_1px", "same_success", "action", "question", "all_three"):
        assert r[k] == 100.0
    assert r["max_row_change_points"] == 0 and set(r["rows"]) >= {"t2p unambiguous", "ask-or-act all"}
    assert "pick within 1 px 100.0%" in format_agreement(r)


def test_bench_agreement_and_predict_cli(dataset):
    r = run_cli("bench", "--agreement", "1", "--json")
    assert r.returncode == 0, r.stderr
    got = json.loads(r.stdout.strip().splitlines()[-1])
    assert got["cases"] == 2 and 0 <= got["question"] <= 100
    r = run_cli("bench", "--predict", "4", "--json")  # T = 100, as predict runs
    assert r.returncode == 0, r.stderr
    got = json.loads(r.stdout.strip().splitlines()[-1])
    assert got["lines"] == 4 and got["cases_per_s"] > 0 and got["same_pick_and_question"] == 4


def test_the_state_cache_never_loses_what_a_call_needs(monkeypatch):
    """More distinct commands in one call than the cache keeps, and hits that must refresh
    (issue 30: a long cases file ended in KeyError in ``Robot.states``)."""
    from it2p_lite.interaction import robot as robot_module
    robot = Robot(samples=2)
    monkeypatch.setattr(robot_module, "STATES_KEPT", 3)
    commands = [f"pick up the {c} block" for c in ("red", "yellow", "green", "blue", "purple")]
    many = robot.states(commands + commands[:2])
    assert many.shape[0] == 7 and len(robot._states) == 3
    one = torch.cat([robot.states([c]) for c in commands])
    assert torch.allclose(many[:5], one, atol=1e-6)
    robot.states(commands[:3])
    robot.states(commands[:1])          # a hit: now the most recently used
    robot.states(commands[3:4])         # evicts the least recently used, not the hit
    assert commands[0] in robot._states and commands[1] not in robot._states
