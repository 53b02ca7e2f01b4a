"""``python -m it2p_lite calibrate``: ask-or-act's threshold for the shipped grounded chooser
(``training.calibration``), written beside it in the weights' manifest, where the default
policy (``interaction.policy.shipped_policy``) reads it."""
from __future__ import annotations

from pathlib import Path

from .. import data as D
from ..interaction.ask_or_act import LEVEL
from ..interaction.choosers import load_grounded
from ..training.calibration import calibration_set
from ..training.loop import write_manifest
from ..weights import WEIGHTS_DIR, load_t2p, manifest


def calibrate(ds: D.Dataset, directory=WEIGHTS_DIR, level: float = LEVEL,
              progress: bool = True) -> dict:
    """Calibrate the chooser of the weights folder ``directory`` on the shipped F_T's maps
    and record ``{"level", "tau", "calibration_commands"}`` in that folder's manifest."""
    directory = Path(directory)
    net = load_grounded(directory=directory)
    cal = calibration_set(ds, load_t2p(), net, progress=progress)
    entry = {"level": level, "tau": float(cal.threshold(level)),
             "calibration_commands": int(len(cal.scores))}
    entries = manifest(directory)
    entries["chooser"]["act_threshold"] = entry
    write_manifest(entries, directory)
    return entry
