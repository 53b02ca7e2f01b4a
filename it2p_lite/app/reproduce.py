"""``python -m it2p_lite reproduce``: the paper's table from the shipped networks, and ours
beyond it: the baseline and Text2Pickup (Fig. 7b), each question chooser with the paper's
answering simulator, dialogues, and calibrated ask-or-act on all 1,259 test cases (Fig. 8),
also as a curve of success against help rate over levels 0.80-0.99; past the paper, commands
as people type them, the refusal of impossible commands and the policies with the truthful
answerer and the people who say no (``beyond_the_paper``).
"""
from __future__ import annotations

import time
from pathlib import Path

from .. import data as D
from .. import heatmaps
from ..settings import torch_threads
from ..table import Row, format_table, lighting_rows, paper_table, plot_fig7b, typed_rows
from ..interaction.choosers import CombinedChooser, FQChooser, GroundedChooser, load_grounded
from ..interaction.evaluation import (ask_or_act_curve, ask_or_act_row, curve_table,
                                      evaluate_refusal, format_refusal, format_truthful,
                                      interactive_rows, plot_curve, table_policies,
                                      truthful_policies, truthful_rows)
from ..interaction.ask_or_act import LEVEL
from ..interaction.impossible import RefuseAbsentColour
from ..interaction.policy import ask_or_act, one_question, shipped_policy
from ..interaction.robot import Robot
from ..interaction.negation_cases import people_who_say_no
from ..interaction.simulator import answer, extend_command
from ..training.calibration import calibration_set
from ..weights import load_baseline, load_qgn, load_t2p, manifest, refusal_threshold
from .arguments import (DATA_HELP, MAX_SAMPLES, add_threads, command_threads, level,
                        mc_samples_or_zero, writable_folder)
from .predict import Predictor


def table(ds: D.Dataset, samples: int = 100, level: float = LEVEL, figures: Path | None = None,
          progress: bool = True):
    """(rows, notes, figures written): every row of the README's table."""
    t2p = load_t2p()
    rows: list[Row] = paper_table(ds, t2p, load_baseline(), samples=samples)
    written = [plot_fig7b(rows, figures / "fig7b_t2p_vs_baseline.png")] if figures else []
    rows += typed_rows(ds, t2p) + typed_rows(ds, t2p, read=True)  # commands as people type them
    rows += lighting_rows(ds, t2p)  # a darker and a brighter room
    notes = []
    if "qgn" in manifest() and "chooser" in manifest():
        robot = Robot(t2p, samples=samples or 100)
        fq, grounded = FQChooser(load_qgn()), GroundedChooser(load_grounded())
        calibration = calibration_set(ds, t2p, grounded.net, progress=progress)
        tau = calibration.threshold(level)
        rows += interactive_rows(ds, robot, table_policies(fq, grounded, tau))
        policy = ask_or_act(CombinedChooser(fq, grounded), grounded, tau)
        aoa, res = ask_or_act_row(ds, robot, policy, level=level, n_calibration=len(calibration.scores))
        rows.append(aoa)
        if figures:
            written.append(plot_fig7b([r for r in rows if r.cases not in ("unambiguous", "all")],
                                      figures / "fig8_interactive.png",
                                      title="Asking questions (cf. Fig. 8)"))
        notes.append(
            f"Ask or act: threshold {res.tau:.3f} on 1 - P(\"This one?\") of the grounded chooser, "
            f"from {res.n_calibration} commands of held-out training images "
            f"for a {100 * res.level:g}% level; asked on {res.asked_ambiguous} of "
            f"{res.n_ambiguous} ambiguous cases and {res.asked_unambiguous} of "
            f"{res.n_unambiguous} unambiguous commands ({res.needless_rate:.1f}% needless); "
            f"{res.acted_wrong} of the {res.n} cases picked without asking missed "
            f"({100 * res.acted_wrong / res.n:.2f}%, the level allows {100 * (1 - res.level):.3g}%).")
        points = ask_or_act_curve(robot, ds, policy.chooser, grounded, calibration)
        notes.append("Ask or act as a curve (thresholds from the same calibration commands; success on all "
                     f"{points[0].n} test cases):\n" + curve_table(points))
        if figures:
            written.append(plot_curve(points, figures / "ask_or_act_curve.png"))
        notes += beyond_the_paper(ds, robot, fq, grounded, tau)
    return rows, notes, written


def beyond_the_paper(ds: D.Dataset, robot, fq, grounded, tau: float, cases=None,
                     images=None) -> list[str]:
    """The tables past the paper's protocol, as text: the refusal of impossible commands
    (shipped threshold) on the test images (or ``images``), and the truthful answerer's
    rows on all 1,259 test cases (or ``cases``, see ``truthful_cases``)."""
    refusal_tau = refusal_threshold()["tau"]
    ref = evaluate_refusal(ds, robot, RefuseAbsentColour(refusal_tau), images)
    policies = truthful_policies(fq, grounded, tau, refusal_tau)
    rows = truthful_rows(ds, robot, policies, cases)
    shipped = policies[-1][2]
    ambiguous = None if cases is None else [c for c, amb in cases if amb]
    return ["", format_refusal(ref), "", format_truthful(rows), "",
            *people_who_say_no(ds, robot, shipped, images, ambiguous)]


def add_arguments(p) -> None:
    p.add_argument("--samples", type=mc_samples_or_zero, default=100,
                   help=f"MC-dropout samples T (default 100, at most {MAX_SAMPLES}; 0: one pass "
                        "with dropout off)")
    p.add_argument("--data", default=None, help=DATA_HELP)
    p.add_argument("--figures", type=writable_folder, default="figures")
    add_threads(p)
    p.add_argument("--level", type=level, default=LEVEL,
                   help=f"success level of ask-or-act's acts without a question (default {LEVEL})")
    p.add_argument("--through-predict", action="store_true",
                   help="instead: the one-question row played through predict's interface")


def main(args) -> int:
    with torch_threads(command_threads(args)):
        return _main(args)


def _main(args) -> int:
    ds = D.load_dataset(args.data)
    t0 = time.time()
    if args.through_predict:
        for name, policy in (("the shipped policy (F_Q x grounded)", None),
                             ("F_Q alone", one_question(FQChooser()))):
            r = through_predict(ds, args.samples, policy)
            print(f"through predict, {name}: {r['success']} of {r['cases']} ambiguous cases after "
                  f"one question ({r['percent']:.2f}%); its first question is the demo's on "
                  f"{r['first_question_is_the_demos']} of {r['cases']}")
        print(f"({time.time() - t0:.0f} s)")
        return 0
    print(f"The paper's table on {len(ds.test_ids)} test images (T={args.samples} MC-dropout "
          "samples for Text2Pickup; success = argmax within 20 px at 256 px):\n")
    rows, notes, written = table(ds, args.samples, args.level, Path(args.figures))
    print(format_table(rows))
    for note in notes:
        print(note)
    for out in written:
        print(f"wrote {out}")
    print(f"({time.time() - t0:.0f} s)")
    return 0


def through_predict(ds: D.Dataset, samples: int = 100, policy=None) -> dict:
    """The paper's one-question protocol played from outside, through ``predict``'s interface
    only: ask the first of ``Predictor.predict``'s questions (F_Q's alone with
    ``policy=FQ``), let the answering simulator reply, and predict again on the extended
    command. Also counts the cases where that question is the one the demo would ask (the
    shipped policy's ``next_question``)."""
    shipped = shipped_policy()
    pred = Predictor(samples=samples, policy=policy if policy is not None else shipped)
    hits = same_as_demo = 0
    cases = ds.simulator_cases()
    for case in cases:
        path = str(ds.image_path(case.image))
        first = pred.predict(path, case.text)
        q = first["questions"][0]
        m_p, m_u = pred.robot.heatmaps(case.text)  # kept from predict: the same robot, image, maps
        same_as_demo += q == one_question(shipped.chooser).next_question(pred.robot, case.text, m_p, m_u)
        valid = ds.questions("ambiguous", case.image).get(case.text, [])
        ans = answer(case, q, case.text, valid, pointed=(first["x"], first["y"]))
        if not ans.ok:
            continue
        if ans.done:  # "This one?" answered yes
            hits += 1
            continue
        after = pred.predict(path, extend_command(case.text, ans))
        hits += heatmaps.is_success(after["x"], after["y"], case.x, case.y)
    return {"cases": len(cases), "success": hits, "percent": round(100 * hits / len(cases), 2),
            "first_question_is_the_demos": same_as_demo}
