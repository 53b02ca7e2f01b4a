"""Graders for lesson 08 (from pixel to pick): used by the notebook as
``from it2p_lite.graders import lesson08 as checks``.
"""
from __future__ import annotations

import numpy as np

from ..pick import kinematics as R
from .common import _as_float_array, passed, refuse_shortcuts


def _cameras():
    return [R.Camera(), R.Camera(height=0.9), R.Camera(x_range=(0.5, 0.7), y_range=(-0.1, 0.3)),
            R.Camera(height=0.4, table_z=-0.2)]


def check_pixel_to_table(fn) -> None:
    """``fn(camera, u, v)`` -> the table point (x, y, z) (a 3-vector, base frame) that pixel
    (u column, v row) sees: the ray K^-1 [u, v, 1], turned into the base frame by
    ``camera.rotation``, from ``camera.position`` to the plane z = ``camera.table_z``
    (compared with ``robot.Camera.pixel_to_table``)."""
    fn = refuse_shortcuts(fn, R.Camera.pixel_to_table)
    pixels = [(124.5, 124.5), (-0.5, -0.5), (249.5, -0.5), (30.0, 200.0), (200.0, 41.0)]
    for c, cam in enumerate(_cameras()):
        for u, v in pixels:
            ref = cam.pixel_to_table(u, v)
            got = _as_float_array(fn(cam, u, v), f"fn(camera {c}, {u}, {v})").reshape(-1)
            assert got.shape == (3,), f"fn(camera {c}, {u}, {v}) should give 3 numbers, got {got.shape}"
            err = float(np.abs(got - ref).max())
            if err < 1e-6:
                continue
            swapped = cam.pixel_to_table(v, u)
            hint = ""
            if np.allclose(got, swapped, atol=1e-6):
                hint = " (u is the column, v the row: [u, v, 1])"
            elif abs(got[2] - cam.table_z) > 1e-6:
                hint = (f" (the point should lie on the table, z = {cam.table_z}; scale the ray "
                        "so that it ends there)")
            else:
                ray = np.linalg.solve(cam.K, [u, v, 1.0])      # still in camera coordinates
                unturned = cam.position + (cam.table_z - cam.position[2]) / ray[2] * ray
                if np.allclose(got, unturned, atol=1e-6):
                    hint = " (turn the ray into the base frame with camera.rotation first)"
            raise AssertionError(f"camera {c}, pixel ({u}, {v}): got {np.round(got, 4)}, "
                                 f"expected {np.round(ref, 4)}{hint}")
    passed("pixel_to_table matches robot.Camera on 4 cameras x 5 pixels, incl. the image's corners")


def _dls_hint(fn, cases) -> str:
    """The hint of the wrong formula that ``fn`` follows in every case, else ""."""
    formulas = (
        (lambda J, e, lam: J.T @ e, " (that is the gradient step J^T e: the inverse of J J^T + "
                                    "damping I is missing)"),
        (lambda J, e, lam: np.linalg.pinv(J) @ e, " (that is the plain pseudo-inverse: add the damping)"),
        (lambda J, e, lam: J.T @ np.linalg.solve(J @ J.T + lam ** 2 * np.eye(len(e)), e),
         " (here damping is added as it is, not squared)"))
    try:
        outs = [np.asarray(fn(J.copy(), e.copy(), lam), float).reshape(-1) for J, e, lam in cases]
    except Exception:  # noqa: BLE001 - no hint for an answer that fails elsewhere
        return ""
    for formula, hint in formulas:
        if all(np.isfinite(o).all() and o.shape == (J.shape[1],)
               and np.allclose(o, formula(J, e, lam), atol=1e-6) for o, (J, e, lam) in zip(outs, cases)):
            return hint
    return ""


def check_dls_step(fn) -> None:
    """``fn(J, e, damping)`` -> the damped-least-squares step dq = J^T (J J^T + damping I)^-1 e
    (equivalently (J^T J + damping I)^-1 J^T e) for a task Jacobian J (m x n) and error e (m)."""
    fn = refuse_shortcuts(fn, R.dls_step)
    rng = np.random.default_rng(7)
    J_sing = rng.normal(size=(5, 7))
    J_sing[4] = J_sing[3]                          # two equal rows: J J^T is singular
    cases = [(rng.normal(size=(5, 7)), rng.normal(size=5), 1e-4),
             (rng.normal(size=(6, 7)), rng.normal(size=6), 0.1),
             (rng.normal(size=(3, 3)), rng.normal(size=3), 0.0),
             (J_sing, rng.normal(size=5), 1e-2),
             (rng.normal(size=(2, 4)), rng.normal(size=2), 5.0)]
    for k, (J, e, lam) in enumerate(cases):
        ref = J.T @ np.linalg.solve(J @ J.T + lam * np.eye(len(e)), e)
        try:
            got = _as_float_array(fn(J.copy(), e.copy(), lam), f"case {k}").reshape(-1)
        except np.linalg.LinAlgError:
            raise AssertionError(f"case {k}: fn raised LinAlgError (singular matrix) with damping "
                                 f"{lam}: that is what the damping is for - add it before inverting") from None
        assert got.shape == (J.shape[1],), \
            f"case {k}: dq should have one entry per joint ({J.shape[1]}), got shape {got.shape}"
        if np.allclose(got, ref, atol=1e-8, rtol=1e-6):
            continue
        hint = _dls_hint(fn, cases)
        raise AssertionError(f"case {k} (J {J.shape[0]}x{J.shape[1]}, damping {lam}): dq differs "
                             f"from the reference by up to {float(np.abs(got - ref).max()):.3g}{hint}")
    passed("dls_step matches J^T (J J^T + damping I)^-1 e in 5 cases, incl. a singular J")


def check_block_follows(fn) -> None:
    """``fn(grippers, k0, block)`` -> (N, 4, 4): the block's pose at each step once it is held.
    ``grippers`` (N, 4, 4) are the gripper's poses, ``k0`` the step the fingers close, and
    ``block`` the block's pose then; the block keeps its pose in the gripper's frame:
    B_k = G_k G_k0^-1 block for k >= k0, and ``block`` before."""
    fn = refuse_shortcuts(fn, R.pick_trajectory)
    tr = R.pick_trajectory(R.Camera().pixel_to_table(70, 180), steps=6)
    G = np.array([R.frame_pose(q, f"{tr.arm}_gripper") for q in tr.q])
    k0 = int(tr.grasped.argmax())
    blocks = [tr.block[k0]]
    B = np.eye(4)
    B[:3, 3] = G[k0, :3, 3] + [0.01, -0.005, 0.002]
    a = 0.3
    B[:3, :3] = [[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]]
    blocks.append(B)
    for b, block in enumerate(blocks):
        for start in (k0, 0, len(G) - 3):
            ref = np.array([block if k < start else G[k] @ np.linalg.solve(G[start], block)
                            for k in range(len(G))])
            got = _as_float_array(fn(G.copy(), start, block.copy()), f"block {b}, k0 = {start}")
            where = f"block {b}, fingers closing at step {start}"
            assert got.shape == ref.shape, f"{where}: expected shape {ref.shape}, got {got.shape}"
            if np.allclose(got, ref, atol=1e-9):
                continue
            bad = [k for k in range(len(G)) if not np.allclose(got[k], ref[k], atol=1e-9)]
            hint = ""
            if all(k < start for k in bad):
                hint = " (before the grasp the block stays where it is)"
            elif np.allclose(got[-1], np.linalg.solve(G[start], block) @ G[-1], atol=1e-9):
                hint = " (order matters: G_k (G_k0^-1 B), the gripper's pose on the left)"
            elif np.allclose(got[-1][:3, 3], block[:3, 3] + G[-1, :3, 3] - G[start, :3, 3], atol=1e-9):
                hint = (" (the positions move with the gripper but the block must also turn "
                        "with it: use the whole 4x4 poses)")
            raise AssertionError(f"{where}: steps {bad[:5]} differ from the reference{hint}")
    passed("block_follows keeps the block rigidly in the gripper for 2 blocks x 3 grasp steps")
