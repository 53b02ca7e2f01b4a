"""The camera model, IK and the pick trajectory (``it2p_lite.pick.kinematics``)."""
import numpy as np
import pytest

from it2p_lite.pick import kinematics as R


@pytest.fixture(scope="module")
def cam():
    return R.Camera()


def test_baxter_loads_from_the_installed_share_folder():
    m = R.full_model()
    assert m.nq == 19 and m.existFrame("left_gripper") and m.existFrame("left_hand_camera_link")
    assert "site-packages" in R.urdf_path() or "share" in R.urdf_path()
    assert R.arm_model("left").nq == 7 and R.arm_model("right").nq == 7
    with pytest.raises(ValueError, match="left' or 'right"):
        R.arm_model("middle")


def test_image_corners_land_on_the_table_corners(cam):
    p = cam.pixel_to_table([-0.5, 249.5, 124.5, -0.5], [-0.5, 249.5, 124.5, 249.5])
    np.testing.assert_allclose(p, [[0.80, 0.40, -0.15], [0.45, -0.40, -0.15],
                                   [0.625, 0.0, -0.15], [0.45, 0.40, -0.15]], atol=1e-12)
    # image left = the robot's left (+y); image top = far from the robot (+x)
    K = cam.K
    assert K[0, 0] != K[1, 1] and K[0, 2] == K[1, 2] == 124.5
    np.testing.assert_allclose(cam.rotation.T @ cam.rotation, np.eye(3))
    assert np.linalg.det(cam.rotation) == pytest.approx(1.0)


def test_pixel_table_round_trip_both_ways(cam):
    rng = np.random.default_rng(0)
    uv = rng.uniform(-0.5, 249.5, size=(200, 2))
    p = cam.pixel_to_table(uv[:, 0], uv[:, 1])
    assert p.shape == (200, 3) and np.allclose(p[:, 2], R.TABLE_Z)
    np.testing.assert_allclose(cam.table_to_pixel(p), uv, atol=1e-9)
    xyz = np.column_stack([rng.uniform(*R.TABLE_X, 50), rng.uniform(*R.TABLE_Y, 50),
                           np.full(50, R.TABLE_Z)])
    back = cam.table_to_pixel(xyz)
    np.testing.assert_allclose(cam.pixel_to_table(back[:, 0], back[:, 1]), xyz, atol=1e-12)
    assert np.shape(cam.pixel_to_table(10.0, 20.0)) == (3,)


def _check(result, target):
    M = R.frame_pose(R.full_configuration(result.arm, result.q), f"{result.arm}_gripper")
    assert np.linalg.norm(M[:3, 3] - target) < 1e-3
    assert M[:3, 2] @ R.DOWN > np.cos(np.radians(0.1))
    m = R.arm_model(result.arm)
    assert np.all(result.q >= m.lowerPositionLimit) and np.all(result.q <= m.upperPositionLimit)


def test_ik_reaches_a_subsample_of_the_grid_within_1_mm_pointing_down(cam):
    for x in np.linspace(*R.TABLE_X, 4):
        for y in np.linspace(*R.TABLE_Y, 4):
            for h in (0.0, R.PREGRASP):
                p = np.array([x, y, R.TABLE_Z + h])
                r = R.reach(p)
                assert r.success and r.arm == R.nearer_arm(p)
                _check(r, p)


def test_ik_whole_10x10_grid_converges():
    rows = R.ik_grid(10)
    assert len(rows) == 200
    failed = [p for p, r in rows if r is None]
    assert not failed, f"unreachable: {failed}"
    assert max(r.position_error for _, r in rows) < 1e-3


def test_ik_respects_joint_limits_from_a_seed_outside_them():
    m = R.arm_model("left")
    target = np.array([0.6, 0.2, -0.1])
    stuck = R.solve_ik(target, "left", q0=m.upperPositionLimit + 1.0)  # clamped into a corner
    assert np.all(stuck.q >= m.lowerPositionLimit) and np.all(stuck.q <= m.upperPositionLimit)
    if not stuck.success:
        assert stuck.position_error > 1e-4   # a failure is reported as one
    r = R.reach(target, q0=m.upperPositionLimit + 1.0)   # restarts from the seed posture
    assert r.success
    _check(r, target)
    lo_hit = [R.reach([x, y, R.TABLE_Z]).q for x in R.TABLE_X for y in R.TABLE_Y]
    for q in lo_hit:
        assert np.all(q >= m.lowerPositionLimit) and np.all(q <= m.upperPositionLimit)


def test_unreachable_point_raises_and_names_it():
    with pytest.raises(R.UnreachableError, match=r"\(1\.500, 0\.000, 0\.000\)") as e:
        R.reach([1.5, 0.0, 0.0])
    assert "left arm" in str(e.value) and "right arm" in str(e.value)
    r = R.solve_ik([1.5, 0.0, 0.0], "left")
    assert not r.success and r.position_error > 0.1


def test_dls_step_solves_a_square_system():
    J = np.array([[2.0, 0.0], [0.0, 1.0]])
    np.testing.assert_allclose(R.dls_step(J, np.array([1.0, 1.0]), damping=0.0), [0.5, 1.0])
    assert np.linalg.norm(R.dls_step(J, np.array([1.0, 1.0]), damping=10.0)) < 0.5


def test_hand_camera_can_take_the_picture():
    r = R.hand_camera_posture()
    assert r.success
    M = R.frame_pose(R.full_configuration("left", r.q), "left_hand_camera_link")
    np.testing.assert_allclose(M[:3, 3], R.Camera().position, atol=1e-3)


def test_pick_trajectory_phases_and_block_follows_gripper(cam):
    point = cam.pixel_to_table(200, 60)            # right half of the image: the right arm
    tr = R.pick_trajectory(point, steps=10)
    n = len(tr.times)
    assert tr.arm == "right" and tr.q.shape == (n, 19) and tr.block.shape == (n, 4, 4)
    assert [p for k, p in enumerate(tr.phases) if k == 0 or tr.phases[k - 1] != p] == list(R.PHASES)
    grip = np.array([R.frame_pose(q, "right_gripper") for q in tr.q])
    pre = tr.phases.index("descend") - 1
    np.testing.assert_allclose(grip[pre, :3, 3], point + [0, 0, R.BLOCK / 2 + R.PREGRASP], atol=1e-3)
    grasp = tr.phases.index("close")
    np.testing.assert_allclose(grip[grasp, :3, 3], point + [0, 0, R.BLOCK / 2], atol=1e-3)
    # the block waits on the table, then moves with the gripper
    assert not tr.grasped[: grasp].any() and tr.grasped[-1]
    np.testing.assert_allclose(tr.block[0, :3, 3], point + [0, 0, R.BLOCK / 2])
    for k in np.flatnonzero(tr.grasped):
        np.testing.assert_allclose(tr.block[k, :3, 3], grip[k, :3, 3], atol=1e-6)
    assert tr.block[-1, 2, 3] == pytest.approx(R.TABLE_Z + R.LIFT + R.BLOCK / 2, abs=1e-3)
    # the fingers close to the block's width, and only in the closing phase
    fi = R.finger_indices("right")
    assert tr.q[0, fi[0]] == pytest.approx(R.FINGER_OPEN)
    assert R.finger_fraction(R.BLOCK, "right") == pytest.approx(tr.q[-1, fi[0]] / R.FINGER_OPEN)
    q_end = R.full_configuration("right", tr.q[-1, R.arm_indices("right")],
                                 R.finger_fraction(R.BLOCK))
    gap = np.linalg.norm(R.frame_pose(q_end, "r_gripper_l_finger_tip")[:3, 3]
                         - R.frame_pose(q_end, "r_gripper_r_finger_tip")[:3, 3])
    assert gap == pytest.approx(R.BLOCK, abs=1e-6)


def test_robot_module_does_not_import_torch():
    import subprocess
    import sys
    code = "import sys, it2p_lite.pick.kinematics as r; r.reach([0.6, 0.1, -0.15]); print('torch' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_fingers_closing_beside_the_block_leave_it_on_the_table(cam):
    point = cam.pixel_to_table(60, 60)
    tr = R.pick_trajectory(point, steps=6, block=point + [0.05, 0, 0])
    assert not tr.grasped.any()
    np.testing.assert_allclose(tr.block[-1, :3, 3], point + [0.05, 0, R.BLOCK / 2])
    # a grasp 1.4 cm off the centre: the fingers push the block to the gripper's centre
    near = R.pick_trajectory(point, steps=6, block=point + [0.01, -0.01, 0])
    assert near.grasped[-1]
    for k in np.flatnonzero(near.grasped):
        grip = R.frame_pose(near.q[k], f"{near.arm}_gripper")
        np.testing.assert_allclose(near.block[k, :3, 3], grip[:3, 3], atol=1e-4)
    far = R.pick_trajectory(point, steps=6, block=point + [0.05, 0, 0], catch=0.06)
    assert far.grasped[-1]
