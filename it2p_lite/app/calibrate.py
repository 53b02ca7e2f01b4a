"""``python -m it2p_lite calibrate``: ask-or-act's threshold for the shipped grounded chooser
(``training.calibration``), written beside it in the weights' manifest, where the default
policy (``interaction.policy.shipped_policy``) reads it; ``--refusal``: the
impossible-command threshold of the shipped F_T, written to ``weights/refusal.json``;
``--compare-qgn RUN ...``: F_Q runs trained ``--held-out``, compared on the calibration images."""
from __future__ import annotations

import json
import os
from pathlib import Path

from .. import data as D
from ..interaction.ask_or_act import LEVEL
from ..interaction.choosers import load_grounded
from ..training.calibration import calibration_set, held_out_choices, refusal_calibration
from ..training.loop import write_manifest
from ..weights import (REFUSAL, WEIGHTS_DIR, WeightsError, load_qgn, load_t2p, manifest,
                       with_digest)
from .arguments import DATA_HELP, level


def calibrate(ds: D.Dataset, directory=WEIGHTS_DIR, level: float = LEVEL,
              progress: bool = True) -> dict:
    """Calibrate the chooser of the weights folder ``directory`` on the shipped F_T's maps
    and record ``{"level", "tau", "calibration_commands", "t2p_sha256", "chooser_sha256",
    "sha256"}`` in that folder's manifest (``weights.with_digest``)."""
    directory = Path(directory)
    net = load_grounded(directory=directory)
    cal = calibration_set(ds, load_t2p(), net, progress=progress)
    entries = manifest(directory)
    entry = with_digest({"level": level, "tau": float(cal.threshold(level)),
                         "calibration_commands": int(len(cal.scores)),
                         "t2p_sha256": entries["t2p"]["sha256"],
                         "chooser_sha256": entries["chooser"]["sha256"]})
    entries["chooser"]["act_threshold"] = entry
    write_manifest(entries, directory)
    return entry


def calibrate_refusal(ds: D.Dataset, directory=WEIGHTS_DIR, progress: bool = True) -> dict:
    """Calibrate the refusal of impossible commands (``interaction.impossible``) on the
    training images with the F_T of ``directory`` and write ``refusal.json`` there (with
    that F_T's sha256, so a retrained F_T needs a new one)."""
    directory = Path(directory)
    entry = {"tau": None, **refusal_calibration(ds, load_t2p(directory=directory), progress=progress)}
    entry.update(score="highest value of F_T's map of 'pick up the <colour> block' (dropout off)",
                 t2p_sha256=manifest(directory)["t2p"]["sha256"],
                 command="python -m it2p_lite calibrate --refusal")
    entry = with_digest(entry)
    path = directory / REFUSAL
    tmp = path.with_suffix(f".tmp{os.getpid()}")
    try:
        tmp.write_text(json.dumps(entry, indent=1) + "\n")
        os.replace(tmp, path)
    except BaseException:  # a full disk: refusal.json stays as it was, and no .tmp file
        tmp.unlink(missing_ok=True)
        raise
    return entry


def compare_qgn(ds: D.Dataset, runs, progress: bool = True) -> dict:
    """``held_out_choices`` of the F_Q of each run folder (its ``weights`` folder, or the
    folder itself), with the shipped F_T and grounded chooser. Each F_Q must have been
    trained ``--held-out``: one fitted on the calibration images would be judged on them."""
    qgns = {}
    for run in runs:
        run = Path(run)
        folder = run / "weights" if (run / "weights" / "manifest.json").exists() else run
        if not (folder / "manifest.json").exists():
            raise WeightsError(f"{run}: no weights/manifest.json (train qgn --run-dir {run})")
        entry = manifest(folder).get("qgn")
        if entry is None:
            raise WeightsError(f"{folder / 'manifest.json'}: holds no qgn")
        if not entry.get("config", {}).get("held_out"):
            raise WeightsError(f"{run}: its F_Q was trained on the calibration images too "
                               "(train qgn --held-out): it cannot be compared on them")
        qgns[str(run)] = load_qgn(directory=folder)
    return held_out_choices(ds, load_t2p(), load_grounded(), qgns, progress=progress)


def add_arguments(p) -> None:
    p.add_argument("--level", type=level, default=LEVEL)
    p.add_argument("--weights", default="package",
                   help="weights folder whose chooser to calibrate (default: the package's)")
    p.add_argument("--data", default=None, help=DATA_HELP)
    p.add_argument("--no-progress", action="store_true")
    p.add_argument("--refusal", action="store_true",
                   help="instead: the threshold for refusing impossible commands (refusal.json)")
    p.add_argument("--compare-qgn", nargs="+", default=None, metavar="RUN_DIR",
                   help="instead: compare F_Q runs trained with --held-out on the calibration "
                        "images (how often their best question is a valid one)")


def main(args) -> int:
    folder = WEIGHTS_DIR if args.weights == "package" else Path(args.weights)
    if args.compare_qgn:
        result = compare_qgn(D.load_dataset(args.data), args.compare_qgn,
                             progress=not args.no_progress)
        print(f"valid best question on the {result.pop('commands')} ambiguous commands of the "
              "calibration images (F_Q alone / F_Q x grounded):")
        for run, r in result.items():
            print(f"  {run}: {100 * r['fq']:.2f}% / {100 * r['combined']:.2f}%")
        return 0
    if args.refusal:
        e = calibrate_refusal(D.load_dataset(args.data), folder, progress=not args.no_progress)
        print(f"{folder / 'refusal.json'}: refusal threshold {e['tau']:.4f} from {e['images']} "
              f"training images ({e['possible_commands']} possible commands naming a colour, "
              f"{e['possible_refused']} refused; {e['impossible_commands']} impossible, "
              f"{e['impossible_not_refused']} not refused)")
        return 0
    entry = calibrate(D.load_dataset(args.data), folder, args.level, progress=not args.no_progress)
    print(f"{folder / 'manifest.json'}: ask-or-act threshold {entry['tau']:.4f} at level "
          f"{entry['level']} from {entry['calibration_commands']} calibration commands")
    return 0
