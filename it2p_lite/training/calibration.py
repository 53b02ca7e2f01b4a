"""Ask-or-act's calibration (``interaction.ask_or_act``): the act scores of commands from
training images that the grounded chooser was not fitted on, and whether acting on each
would be wrong; ``python -m it2p_lite calibrate`` writes the threshold beside the chooser.
The same held-out images compare F_Q's training settings (``held_out_choices``) and give
the refusal threshold's counterpart data (``refusal_calibration``, on all training images).

Introduced in lesson 07 (``notebooks/07_beyond_the_paper.ipynb``).
"""
from __future__ import annotations

import numpy as np
import torch

from .. import data as D
from .. import heatmaps
from ..hourglass import images_to_tensor
from ..interaction.ask_or_act import AMBIGUOUS_SHARE, Calibration, act_score
from ..interaction import impossible as I
from ..interaction.grounded import combined_scores
from ..language import CommandBank
from ..questions import question_values
from ..vocabulary import PAPER
from .map_cache import feature_cache, heatmap_cache

#: Every CALIBRATION_EVERY-th training image is kept out of the chooser's training: ask-or-act
#: calibrates its threshold on those, on scores of a model that never saw them.
CALIBRATION_EVERY = 5


def split_train_images(ds: D.Dataset) -> tuple[list[int], list[int]]:
    """(images the chooser is fitted on, images ask-or-act is calibrated on): all training
    images, split one in CALIBRATION_EVERY."""
    ids = list(ds.train_ids)
    return ([i for k, i in enumerate(ids) if k % CALIBRATION_EVERY],
            ids[::CALIBRATION_EVERY])


@torch.no_grad()
def calibration_set(ds: D.Dataset, t2p, grounded_net, images=None, seed: int = 0,
                    progress: bool = True) -> Calibration:
    """Scores of commands of the calibration images (default: the chooser's held-out
    training images) in the test set's mixture: every ``script_ambiguous`` command, and
    ``train_script`` commands (each naming one block) drawn so that the ambiguous ones are
    AMBIGUOUS_SHARE of the set. An unambiguous command is wrong when M_p's argmax misses
    its block, an ambiguous one whenever the robot acts. M_p, M_u (T = 100) and the
    chooser's features come from the disk cache (computed when missing)."""
    ids = split_train_images(ds)[1] if images is None else list(images)
    if set(ids) & set(ds.test_ids):
        raise ValueError("calibration must use training images only")
    rng = np.random.default_rng(seed)
    ambiguous = [(i, c) for i in ids for c in dict.fromkeys(ds.ambiguous.get(i, []))]
    certain = [(i, c) for i in ids for c in ds.clear_commands(i)]
    n_certain = min(len(certain), round(len(ambiguous) * (1 - AMBIGUOUS_SHARE) / AMBIGUOUS_SHARE))
    n_amb = min(len(ambiguous), round(n_certain * AMBIGUOUS_SHARE / (1 - AMBIGUOUS_SHARE)))
    certain = [certain[k] for k in sorted(rng.choice(len(certain), n_certain, replace=False))]
    ambiguous = [ambiguous[k] for k in sorted(rng.choice(len(ambiguous), n_amb, replace=False))]
    grounded_net.eval()
    keys = [(i, c.text) for i, c in certain] + ambiguous
    maps = heatmap_cache(t2p, ds, keys, progress=progress)
    feats = feature_cache(t2p, ds, keys, maps, progress=progress)
    targets = [(c.x, c.y) for _, c in certain] + [None] * len(ambiguous)
    scores, wrong = [], []
    for key, target in zip(keys, targets):
        f, g = feats[key]
        scores.append(act_score(grounded_net(f[None], g[None])[0], key[1]))
        hit = target is not None and heatmaps.is_success(
            *heatmaps.heatmap_argmax(maps[key][0].float().numpy()), *target)
        wrong.append(not hit)
    amb = np.r_[np.zeros(len(certain), bool), np.ones(len(ambiguous), bool)]
    return Calibration(np.array(scores), np.array(wrong), amb)


@torch.no_grad()
def refusal_calibration(ds: D.Dataset, t2p, images=None, progress: bool = True) -> dict:
    """The impossible-command threshold (``interaction.impossible``) from training images
    (default all 455): the colour scores of each image, the ``command_score`` of its
    ``train_script`` commands (possible) and of the commands made from them with a colour
    swapped for one the image lacks (impossible, ``image_impossible_commands``; F_T never
    saw these), and tau = ``refusal_threshold``. Returns tau and the counts."""
    from ..interaction.robot import Robot
    ids = list(ds.train_ids) if images is None else list(images)
    if set(ids) & set(ds.test_ids):
        raise ValueError("calibration must use training images only")
    robot = Robot(t2p, samples=1)
    possible, impossible = [], []
    for k, i in enumerate(ids):
        robot.look(ds.image(i))
        scores = I.colour_scores(robot)
        possible += [I.command_score(c.text, scores) for c in ds.commands.get(i, [])]
        impossible += [I.command_score(t, scores) for t, _ in I.image_impossible_commands(ds, i)]
        if progress and (k + 1) % 50 == 0:
            print(f"  refusal calibration: {k + 1} of {len(ids)} images", flush=True)
    possible, impossible = np.array(possible), np.array(impossible)
    tau = I.refusal_threshold(possible, impossible)
    named = np.isfinite(possible)
    return {"tau": tau, "images": len(ids), "possible_commands": int(named.sum()),
            "impossible_commands": len(impossible),
            "possible_refused": int((possible[named] < tau).sum()),
            "impossible_not_refused": int((impossible >= tau).sum())}


@torch.no_grad()
def held_out_choices(ds: D.Dataset, t2p, grounded_net, qgns: dict, images=None,
                     progress: bool = True) -> dict:
    """How often each F_Q of ``qgns`` ({name: network}), alone and with the grounded chooser
    (``combined_scores``), puts a valid question first on the ``question_ambiguous``
    commands of training images that neither was fitted on (default: the calibration
    images of ``split_train_images``; F_Q must be trained ``--held-out``). "This one?" does
    not count as valid here: on an ambiguous command it may point at the other block.
    Returns {name: {"fq": share, "combined": share}} and "commands": how many."""
    ids = split_train_images(ds)[1] if images is None else list(images)
    if set(ids) & set(ds.test_ids):
        raise ValueError("held-out choices must use training images only")
    rows = [(i, c, [q for q in labels if q != "this"]) for i in ids
            for c, labels in ds.questions("ambiguous", i).items()]
    keys = [(i, c) for i, c, _ in rows]
    maps = heatmap_cache(t2p, ds, keys, progress=progress)
    feats = feature_cache(t2p, ds, keys, maps, progress=progress)
    grounded_net.eval()
    grounded = {k: grounded_net(f[None], g[None])[0] for k, (f, g) in feats.items()}
    bank = CommandBank()
    words = {c: bank.batch([c]) for _, c, _ in rows}      # the same for every F_Q
    floats = {k: tuple(m.float() for m in maps[k]) for k in keys}
    pictures: dict = {}                                    # {(image, F_Q's size): tensor}
    out = {"commands": len(rows)}
    for name, qgn in qgns.items():
        qgn.eval()
        fq = combined = 0
        size = qgn.heatmap_size
        for i, c, valid in rows:
            if (i, size) not in pictures:
                pictures[(i, size)] = images_to_tensor([ds.image(i)], size)
            v_q = question_values(qgn, pictures[(i, size)], *floats[(i, c)], *words[c])
            fq += PAPER.labels[int(v_q.argmax())] in valid
            both = combined_scores(v_q, grounded[(i, c)], c)
            combined += PAPER.labels[int(both.argmax())] in valid
        out[name] = {"fq": fq / max(1, len(rows)), "combined": combined / max(1, len(rows))}
    return out
