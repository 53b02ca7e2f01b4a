"""Graders for lesson 08 (from pixel to pick): used by the notebook as
``from it2p_lite.graders import lesson08 as checks``.
"""
from __future__ import annotations

import numpy as np
import pinocchio as pin

from ..pick import kinematics
from .common import _as_float_array, passed, refuse_shortcuts


def _cameras():
    return [kinematics.Camera(), kinematics.Camera(height=0.9),
            kinematics.Camera(x_range=(0.5, 0.7), y_range=(-0.1, 0.3)),
            kinematics.Camera(height=0.4, table_z=-0.2)]


def check_pixel_to_table(fn) -> None:
    """``fn(camera, u, v)`` -> the table point (x, y, z) (a 3-vector, base frame) that pixel
    (u column, v row) sees: the ray K^-1 [u, v, 1], turned into the base frame by
    ``camera.rotation``, from ``camera.position`` to the plane z = ``camera.table_z``
    (compared with ``pick.kinematics.Camera.pixel_to_table``)."""
    fn = refuse_shortcuts(fn, kinematics.Camera.pixel_to_table)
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
    passed("pixel_to_table matches kinematics.Camera on 4 cameras x 5 pixels, incl. the image's corners")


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
    fn = refuse_shortcuts(fn, kinematics.dls_step)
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
    fn = refuse_shortcuts(fn, kinematics.pick_trajectory)
    tr = kinematics.pick_trajectory(kinematics.Camera().pixel_to_table(70, 180), steps=6)
    G = np.array([kinematics.frame_pose(q, f"{tr.arm}_gripper") for q in tr.q])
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


# ---------------------------------------------------------------- the IK loop
def _ik_variant(target, arm, q0, damping=1e-4, tol=1e-4, angle_tol=1e-3, max_iter=100,
                clamp="each", stop="both", recompute=True):
    """The IK loop of ``kinematics.solve_ik`` and its usual mistakes: ``clamp`` "each" (the right one),
    "end" or "none"; ``stop`` "both" (right), "position" (the angle ignored) or "whole" (|e| <
    tol); ``recompute`` False takes the Jacobian once, at q0. Returns (q, reached, steps)."""
    m = kinematics.arm_model(arm)
    d = m.createData()
    fid = m.getFrameId(f"{arm}_gripper")
    lo, hi = m.lowerPositionLimit, m.upperPositionLimit
    q, target, J = np.array(q0, dtype=float), np.asarray(target, dtype=float), None
    reached = False
    for k in range(max_iter + 1):
        pin.forwardKinematics(m, d, q)
        e = kinematics.pose_error(pin.updateFramePlacement(m, d, fid).homogeneous, target)
        small_p, small_a = np.linalg.norm(e[:3]) < tol, np.linalg.norm(e[3:]) < angle_tol
        if {"both": small_p and small_a, "position": small_p, "whole": np.linalg.norm(e) < tol}[stop]:
            reached = True
            break
        if k == max_iter:
            break
        if J is None or recompute:
            J = pin.computeFrameJacobian(m, d, q, fid, pin.LOCAL_WORLD_ALIGNED)[:5]
        q = q + J.T @ np.linalg.solve(J @ J.T + damping * np.eye(5), e)
        if clamp == "each":
            q = np.clip(q, lo, hi)
    if clamp == "end":
        q = np.clip(q, lo, hi)
    return q, reached, k


#: (target, arm, keyword arguments): reachable points, one by the torso where the joint limits
#: bind on almost every step, an unreachable one, a large damping, a loop cut short, and
#: tolerances under which the position converges long before the angle.
IK_CASES = [([0.679, 0.274, -0.13], "left", {}),
            ([0.55, -0.2, -0.15], "right", {}),
            ([0.2, 0.0, -0.15], "left", {}),
            ([1.4, 0.0, -0.15], "left", {"max_iter": 30}),
            ([0.6, 0.1, -0.05], "left", {"damping": 0.1}),
            ([0.6, 0.3, -0.13], "left", {"max_iter": 3}),
            ([0.65, 0.2, -0.1], "left", {"tol": 1e-2, "angle_tol": 1e-5})]
IK_MISTAKES = (
    ({"clamp": "none"}, " (clamp q to the joint limits, m.lowerPositionLimit and "
                        "m.upperPositionLimit, after every step)"),
    ({"clamp": "end"}, " (clamping once at the end is not enough: clamp after every step, so that "
                       "the next error and Jacobian are taken where the arm can really be)"),
    ({"stop": "position"}, " (stop only when both errors are small: position < tol and angle < "
                           "angle_tol)"),
    ({"stop": "whole"}, " (test the position part e[:3] against tol and the angle part e[3:] "
                        "against angle_tol, separately)"),
    ({"recompute": False}, " (the Jacobian changes with q: compute it again at every iteration)"))


def _ik_hint(outs) -> str:
    """The hint of the mistake that reproduces every one of ``outs``, else ""."""
    for change, hint in IK_MISTAKES:
        if all(o is not None and o[1] == w[1] and o[2] == w[2] and np.allclose(o[0], w[0], atol=1e-6)
               for o, w in zip(outs, (_ik_variant(t, a, kinematics.SEED[a], **kw, **change)
                                      for t, a, kw in IK_CASES))):
            return hint
    return ""


def check_ik_loop(fn) -> None:
    """``fn(target, arm, q0, damping, tol, angle_tol, max_iter)`` -> (q, reached, steps): the
    damped-least-squares IK loop of ``kinematics.solve_ik`` (the error and the Jacobian at q, a DLS step,
    q clamped to the joint limits after each step; stop when both errors are below tolerance,
    or after ``max_iter`` steps), compared with it on 7 targets."""
    fn = refuse_shortcuts(fn, kinematics.solve_ik)
    outs, first_bad = [], None
    for c, (target, arm, kw) in enumerate(IK_CASES):
        args = {"damping": 1e-4, "tol": 1e-4, "angle_tol": 1e-3, "max_iter": 100, **kw}
        ref = kinematics.solve_ik(target, arm, q0=kinematics.SEED[arm], **args)
        out = fn(np.array(target, float), arm, kinematics.SEED[arm].copy(), **args)
        where = f"target {target} ({arm} arm, {', '.join(f'{k} {v}' for k, v in kw.items()) or 'defaults'})"
        assert isinstance(out, tuple) and len(out) == 3, \
            f"{where}: fn should return a triple (q, reached, steps), got {type(out).__name__}"
        q = _as_float_array(out[0], f"{where}: q").reshape(-1)
        assert q.shape == (7,), f"{where}: q should hold the arm's 7 joint angles, got shape {q.shape}"
        got = (q, bool(out[1]), int(out[2]))
        outs.append(got)
        lo, hi = kinematics.arm_model(arm).lowerPositionLimit, kinematics.arm_model(arm).upperPositionLimit
        if first_bad is None:
            if np.any(q < lo - 1e-9) or np.any(q > hi + 1e-9):
                first_bad = (f"{where}: q leaves the joint limits", IK_MISTAKES[0][1])
            elif (got[1], got[2]) != (ref.success, ref.iterations) or not np.allclose(q, ref.q, atol=1e-6):
                first_bad = (f"{where}: got reached {got[1]} after {got[2]} steps, expected "
                             f"{ref.success} after {ref.iterations} (q differs by up to "
                             f"{float(np.abs(q - ref.q).max()):.3g} rad)", "")
    if first_bad is not None:
        message, fallback = first_bad
        raise AssertionError(message + (_ik_hint(outs) or fallback))
    passed("ik_loop matches kinematics.solve_ik on 7 targets, incl. one by the torso, an unreachable one "
           "and a loop cut short")
