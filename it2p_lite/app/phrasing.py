"""``python -m it2p_lite phrasing``: the robot on people's phrasing
(``interaction.phrasing_cases``), played through ``predict``'s ``Predictor``: one row a
family (right / wrong / asked / refused, and picks of a block the person excluded or only
mentioned). An answer case is two ``predict`` calls: the command, then the command with the
robot's question and the person's answer. ``--write FILE`` also writes the first calls as
a cases file for ``python -m it2p_lite predict``.
"""
from __future__ import annotations

import json
from collections import Counter, defaultdict

from .. import data as D
from ..settings import torch_threads
from ..interaction.negation_cases import training_cases
from ..interaction.phrasing_cases import OUTCOMES, build_cases, outcome
from ..interaction.policy import POLICY_NAMES, named_policy
from .arguments import DATA_HELP, add_threads, command_threads
from .predict import Predictor


def play_case(predictor: Predictor, ds: D.Dataset, case) -> tuple[dict, bool]:
    """``predict``'s result on ``case``, and whether the person answered: after the
    person's answer for an answer case the robot asked, else the first call's;
    ``{"action": "error", "say": why}`` where ``predict`` stops with an error (a ``predict``
    run would stop the whole file there)."""
    image = str(ds.image_path(case.image))
    try:
        first = predictor.predict(image, case.command)
        if case.answer is None or first["action"] != "ask":
            return first, False
        q = first["question"]
        return predictor.predict(image, case.command, [q], [case.answer(q)]), True
    except ValueError as e:
        return {"action": "error", "say": str(e)}, False


def family_table(ds: D.Dataset, predictor: Predictor, cases, errors=None) -> list[str]:
    """One row a family and the total: the cases' outcomes (``phrasing_cases.outcome``)."""
    counts: dict[str, Counter] = defaultdict(Counter)
    for case in cases:
        result, answered = play_case(predictor, ds, case)
        how, bad = outcome(ds, case, result, answered)
        for key in (case.family, "all"):
            counts[key][how] += 1
            counts[key]["forbidden"] += bad
            counts[key]["n"] += 1
        if errors is not None and how == "wrong":
            errors.append((case.family, case.image, case.command, result["action"],
                           result.get("say", "")))
    pct = lambda c, k: f"{100 * c[k] / max(c['n'], 1):6.1f}%"
    lines = [f"{'family':38s} {'cases':>5s} {'right':>7s} {'wrong':>7s} {'asked':>7s} "
             f"{'refused':>7s}  forbidden picks"]
    for fam in [*sorted(k for k in counts if k != "all"), "all"]:
        c = counts[fam]
        lines.append(f"{fam:38s} {c['n']:5d} " + " ".join(pct(c, k) for k in OUTCOMES)
                     + f"  {c['forbidden']}")
    return lines


def add_arguments(p) -> None:
    p.add_argument("--images", choices=("test", "train"), default="test",
                   help="the test images (default) or every 15th training image, to tune on")
    p.add_argument("--policy", choices=POLICY_NAMES, default="shipped")
    p.add_argument("--samples", type=int, default=100)
    p.add_argument("--every", type=int, default=1, help="keep every Nth answer case")
    p.add_argument("--write", default=None, help="also write the first calls as a cases file")
    p.add_argument("--errors", type=int, default=0, help="print up to N wrong cases")
    p.add_argument("--data", default=None, help=DATA_HELP)
    add_threads(p)


def main(args) -> int:
    ds = D.load_dataset(args.data)
    images = ds.test_ids if args.images == "test" else ds.train_ids[::15]
    sims = ds.simulator_cases() if args.images == "test" else training_cases(ds, images)[::4]
    cases = build_cases(ds, images, sims, every=args.every)
    if args.write:
        with open(args.write, "w", encoding="utf-8") as f:
            for c in cases:
                f.write(json.dumps(c.line(str(ds.image_path(c.image))), ensure_ascii=False) + "\n")
    with torch_threads(command_threads(args)):
        predictor = Predictor(samples=args.samples, policy=named_policy(args.policy))
        errors = [] if args.errors else None
        for line in family_table(ds, predictor, cases, errors):
            print(line)
        for e in (errors or [])[:args.errors]:
            print("wrong:", e)
    return 0
