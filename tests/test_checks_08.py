"""The graders of lesson 08 pass on the reference answers and fail on planted errors."""
import numpy as np
import pytest

from it2p_lite.graders import lesson08
from it2p_lite.pick import kinematics as R

from helpers import notebook_answer


# ---- pixel -> table point
def _pixel_to_table(cam, u, v):
    ray = cam.rotation @ np.linalg.solve(cam.K, [u, v, 1.0])
    return cam.position + (cam.table_z - cam.position[2]) / ray[2] * ray


def test_pixel_to_table_passes_on_reference(passes):
    passes(lesson08.check_pixel_to_table, _pixel_to_table)


def test_pixel_to_table_refuses_the_cameras_own_method():
    with pytest.raises(AssertionError, match="package's pick.kinematics.Camera.pixel_to_table"):
        lesson08.check_pixel_to_table(lambda cam, u, v: cam.pixel_to_table(u, v))


def test_pixel_to_table_fails_with_swapped_axes():
    with pytest.raises(AssertionError, match="u is the column"):
        lesson08.check_pixel_to_table(lambda cam, u, v: _pixel_to_table(cam, v, u))


def test_pixel_to_table_fails_without_the_rotation():
    def unturned(cam, u, v):
        ray = np.linalg.solve(cam.K, [u, v, 1.0])
        return cam.position + (cam.table_z - cam.position[2]) / ray[2] * ray
    with pytest.raises(AssertionError, match="camera.rotation"):
        lesson08.check_pixel_to_table(unturned)


def test_pixel_to_table_fails_off_the_table():
    with pytest.raises(AssertionError, match="lie on the table"):
        lesson08.check_pixel_to_table(lambda cam, u, v: cam.position + cam.rotation @ np.linalg.solve(cam.K, [u, v, 1.0]))


# ---- one DLS step
def test_dls_step_passes_on_reference(passes):
    passes(lesson08.check_dls_step, notebook_answer("08", "dls_step"))


def test_dls_step_refuses_the_packages_own():
    with pytest.raises(AssertionError, match="package's pick.kinematics.dls_step"):
        lesson08.check_dls_step(R.dls_step)


def test_dls_step_fails_as_a_gradient_step():
    with pytest.raises(AssertionError, match="gradient step"):
        lesson08.check_dls_step(lambda J, e, lam: J.T @ e)


def test_dls_step_fails_with_squared_damping():
    with pytest.raises(AssertionError, match="not squared"):
        lesson08.check_dls_step(lambda J, e, lam: J.T @ np.linalg.solve(J @ J.T + lam ** 2 * np.eye(len(e)), e))


def test_dls_step_fails_without_damping():
    with pytest.raises(AssertionError, match="damping"):
        lesson08.check_dls_step(lambda J, e, lam: J.T @ np.linalg.solve(J @ J.T, e))


# ---- the block follows the gripper
def _follows(G, k0, block):
    return np.array([block if k < k0 else G[k] @ np.linalg.solve(G[k0], block) for k in range(len(G))])


def test_block_follows_passes_on_reference(passes):
    passes(lesson08.check_block_follows, _follows)


def test_block_follows_fails_with_the_wrong_order():
    with pytest.raises(AssertionError, match="order matters"):
        lesson08.check_block_follows(lambda G, k0, b: np.array(
            [b if k < k0 else np.linalg.solve(G[k0], b) @ G[k] for k in range(len(G))]))


def test_block_follows_fails_when_the_block_only_translates():
    def shift(G, k0, b):
        out = np.repeat(b[None], len(G), 0)
        for k in range(k0, len(G)):
            out[k, :3, 3] = b[:3, 3] + G[k, :3, 3] - G[k0, :3, 3]
        return out
    with pytest.raises(AssertionError, match="turn"):
        lesson08.check_block_follows(shift)


def test_block_follows_fails_when_the_block_moves_before_the_grasp():
    with pytest.raises(AssertionError, match="before the grasp"):
        lesson08.check_block_follows(lambda G, k0, b: np.array(
            [G[k] @ np.linalg.solve(G[k0], b) for k in range(len(G))]))


def test_dls_step_without_damping_gets_the_pseudo_inverse_hint():
    with pytest.raises(AssertionError, match="plain pseudo-inverse"):
        lesson08.check_dls_step(lambda J, e, lam: np.linalg.pinv(J) @ e)


# ---- the whole IK loop
def _variant(**change):
    return lambda target, arm, q0, damping=1e-4, tol=1e-4, angle_tol=1e-3, max_iter=100: \
        lesson08._ik_variant(target, arm, q0, damping, tol, angle_tol, max_iter, **change)


def test_ik_loop_passes_on_reference(passes):
    passes(lesson08.check_ik_loop, notebook_answer("08", "ik_loop"))


def test_ik_loop_refuses_the_packages_solver():
    def through_the_package(target, arm, q0, damping=1e-4, tol=1e-4, angle_tol=1e-3, max_iter=100):
        r = R.solve_ik(target, arm, q0=q0, damping=damping, tol=tol, angle_tol=angle_tol, max_iter=max_iter)
        return r.q, r.success, r.iterations
    with pytest.raises(AssertionError, match="package's pick.kinematics.solve_ik"):
        lesson08.check_ik_loop(through_the_package)


@pytest.mark.parametrize("change, hint", [
    ({"clamp": "none"}, "clamp q to the joint limits"),
    ({"clamp": "end"}, "clamping once at the end is not enough"),
    ({"stop": "position"}, "stop only when both errors are small"),
    ({"stop": "whole"}, "separately"),
    ({"recompute": False}, "compute it again at every iteration")])
def test_ik_loop_fails_on_a_planted_error_with_its_hint(change, hint):
    with pytest.raises(AssertionError, match=hint):
        lesson08.check_ik_loop(_variant(**change))


def test_ik_loop_reaching_too_soon_fails_without_a_false_hint():
    def one_step_less(target, arm, q0, damping=1e-4, tol=1e-4, angle_tol=1e-3, max_iter=100):
        q, reached, k = _variant()(target, arm, q0, damping, tol, angle_tol, max(max_iter - 1, 0))
        return q, reached, k
    with pytest.raises(AssertionError, match=r"expected False after 30 \(q differs"):
        lesson08.check_ik_loop(one_step_less)
