"""``python -m it2p_lite bench --agreement``: do the fast turn's decisions (``fast.early_stop``:
fewer MC samples when they settle the turn, F_T's top-down rows in shared batches, folded
``fast.folded``, in float32 or bfloat16) agree
with the lessons' path (all T = 100 samples, float32, ``uncertainty.mc_dropout_heatmaps``)?

On the 1,259 test cases (994 unambiguous commands, 265 ambiguous simulator cases) it compares
the pick (M_p's argmax: within 1 px, and the same success), the action of the shipped
policy (act or ask, its ``CalibratedStop``), and its question; then the rows the fast path
feeds: T = 100 accuracy on the unambiguous commands, ask-or-act on all 1,259 (``play``).
"""
from __future__ import annotations

import time

import numpy as np

from .. import data as D
from .. import heatmaps
from ..interaction.evaluation import ask_or_act_cases, ask_or_act_row
from ..interaction.grounded import rows_read
from ..interaction.policy import shipped_policy
from ..fast.folded import folded_decoder
from ..fast.early_stop import FIRST_SAMPLES, EarlyStop
from ..fast.robot import FastRobot
from ..interaction.robot import Robot


def decisions(robot, policy, ds: D.Dataset, cases) -> list[dict]:
    """Per case ``(case, valid, ambiguous)``: the pick, its success, act (True) or ask, the
    question the policy asks first (``next_question``), and the MC samples the maps took."""
    out = []
    for case, _valid, ambiguous in cases:
        robot.look(ds.image(case.image))
        m_p, m_u = robot.heatmaps(case.text)
        x, y = robot.point(m_p)
        out.append({"x": x, "y": y, "success": heatmaps.is_success(x, y, case.x, case.y),
                    "act": policy.wants_to_stop(robot, case.text, m_p, m_u),
                    "question": policy.next_question(robot, case.text, m_p, m_u),
                    "samples": robot.samples_used, "ambiguous": ambiguous})
    return out


def _percent(k: int, n: int) -> float:
    return round(100 * k / max(n, 1), 2)


def agreement(ds: D.Dataset | None = None, cases=None, first: int = FIRST_SAMPLES,
              rows: bool = True, t2p=None, precision: str | None = "float32") -> dict:
    """Agreement (%) of the fast turn with the T = 100 float32 path on ``cases`` (default
    all 1,259), the rows both ways (points) and their change; ``first``: the rule's K;
    ``precision``: the fast turn's top-down path (``FastRobot``'s, as ``predict`` runs it)."""
    ds = ds or D.load_dataset()
    cases = ask_or_act_cases(ds) if cases is None else cases
    ref_policy, fast_policy = shipped_policy(), shipped_policy()
    reference = Robot(t2p)
    fast = FastRobot(reference.t2p, early_stop=EarlyStop(fast_policy, first=first),
                     decoder=None if precision is None else folded_decoder(reference.t2p, precision),
                     augmented_rows=rows_read)
    t0 = time.perf_counter()
    ref = decisions(reference, ref_policy, ds, cases)
    t_ref = time.perf_counter() - t0
    got = decisions(fast, fast_policy, ds, cases)
    t_fast = time.perf_counter() - t0 - t_ref
    n = len(cases)
    same_px = sum(np.hypot(a["x"] - b["x"], a["y"] - b["y"]) <= 1 for a, b in zip(ref, got))
    out = {"cases": n, "first": first, "precision": precision,
           "pixel_within_1px": _percent(same_px, n),
           "same_success": _percent(sum(a["success"] == b["success"] for a, b in zip(ref, got)), n),
           "action": _percent(sum(a["act"] == b["act"] for a, b in zip(ref, got)), n),
           "question": _percent(sum(a["question"] == b["question"] for a, b in zip(ref, got)), n),
           "all_three": _percent(sum(np.hypot(a["x"] - b["x"], a["y"] - b["y"]) <= 1
                                     and a["act"] == b["act"] and a["question"] == b["question"]
                                     for a, b in zip(ref, got)), n),
           "early_stopped": _percent(sum(b["samples"] < fast.samples for b in got), n),
           "mean_samples": round(float(np.mean([b["samples"] for b in got])), 1),
           "reference_s": round(t_ref, 1), "fast_s": round(t_fast, 1)}
    table = {}
    unamb = [(a, b) for a, b in zip(ref, got) if not a["ambiguous"]]
    if unamb:
        table["t2p unambiguous"] = (_percent(sum(a["success"] for a, _ in unamb), len(unamb)),
                                    _percent(sum(b["success"] for _, b in unamb), len(unamb)))
    if rows:
        r_ref, _ = ask_or_act_row(ds, reference, ref_policy, cases)
        r_fast, _ = ask_or_act_row(ds, fast, fast_policy, cases)
        table["ask-or-act all"] = (round(r_ref.accuracy, 2), round(r_fast.accuracy, 2))
        table["ask-or-act questions/case"] = (round(r_ref.questions, 4), round(r_fast.questions, 4))
    out["rows"] = {k: {"t100": a, "fast": b, "change": round(b - a, 4)} for k, (a, b) in table.items()}
    out["max_row_change_points"] = max([abs(v["change"]) for k, v in out["rows"].items()
                                        if "questions" not in k] or [0.0])
    return out


def format_agreement(r: dict) -> str:
    """The agreement as lines a person reads."""
    lines = [f"fast turn vs T = 100 float32 on {r['cases']} cases (K = {r['first']} first; "
             f"{r['early_stopped']}% stopped early, {r['mean_samples']} samples on average):",
             f"  pick within 1 px {r['pixel_within_1px']}%, same success {r['same_success']}%, "
             f"action {r['action']}%, question {r['question']}%, all three {r['all_three']}%"]
    for k, v in r["rows"].items():
        lines.append(f"  {k}: {v['t100']} (T = 100) -> {v['fast']} (fast), change {v['change']:+}")
    return "\n".join(lines)
