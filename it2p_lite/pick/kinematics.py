"""From the pixel the network chose to Baxter's pick: a pinhole camera that maps the 250 px
image onto a table in front of the robot, damped-least-squares inverse kinematics on the
arm's 7 joints (pinocchio), and the pick as a joint trajectory. Knows nothing of networks.

Introduced in lesson 08 (``notebooks/08_pixel_to_pick.ipynb``).
"""
from __future__ import annotations

import os
import time
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from ..data import IMAGE_SIZE

# ---------------------------------------------------------------- facts about Baxter
FLOOR_Z = -0.924        #: the floor in the base frame (at the torso, identity rotation), m
TABLE_Z = -0.15         #: the table top, m
TABLE_X = (0.45, 0.80)  #: what the image covers on the table: x (forward), m
TABLE_Y = (-0.40, 0.40)  #: ... and y (to the robot's left), m
BLOCK = 0.04            #: side of a block (a cube), m
PREGRASP = 0.10         #: height of the pre-grasp above the grasp point, m
LIFT = 0.15             #: how far the block is lifted, m
ARMS = ("left", "right")
ARM_JOINTS = ("s0", "s1", "e0", "e1", "w0", "w1", "w2")
FINGER_OPEN = 0.020833  #: each finger's travel (prismatic joints), m
#: A seed posture per arm with the gripper pointing down in front of the robot
#: (Baxter's usual "ready" pose: shoulder lifted, elbow and wrist bent).
SEED = {"left": np.array([0.0, -0.55, 0.0, 0.75, 0.0, 1.26, 0.0]),
        "right": np.array([0.0, -0.55, 0.0, 0.75, 0.0, 1.26, 0.0])}
DOWN = np.array([0.0, 0.0, -1.0])


class UnreachableError(RuntimeError):
    """No arm reaches a point with the gripper pointing down (within joint limits)."""

    def __init__(self, point, detail: str):
        self.point = np.asarray(point, dtype=float)
        x, y, z = self.point
        super().__init__(f"point ({x:.3f}, {y:.3f}, {z:.3f}) m is unreachable with the gripper "
                         f"pointing down: {detail}")


# ---------------------------------------------------------------- loading the robot
def baxter_dir() -> str:
    """Baxter's description folder in example-robot-data's installed share folder (found
    by the package's own search, never a hard-coded site-packages path)."""
    from example_robot_data.robots_loader import getModelPath
    return os.path.join(getModelPath("baxter_description"), "baxter_description")


def urdf_path() -> str:
    return os.path.join(baxter_dir(), "urdf", "baxter.urdf")


@lru_cache(maxsize=1)
def full_model():
    """Baxter's kinematic model, all 19 joints (head, 2 x 7 arm joints, 2 x 2 fingers), no
    geometry (3 ms; the meshes take ~2 s and are only needed to draw the real robot)."""
    import pinocchio as pin
    return pin.buildModelFromUrdf(urdf_path())


@lru_cache(maxsize=2)
def arm_model(arm: str):
    """The 7-joint model of one arm (every other joint locked at 0), for IK."""
    import pinocchio as pin
    _check_arm(arm)
    full = full_model()
    keep = {f"{arm}_{j}" for j in ARM_JOINTS}
    lock = [full.getJointId(n) for n in full.names[1:] if n not in keep]
    return pin.buildReducedModel(full, lock, pin.neutral(full))


def _check_arm(arm):
    if arm not in ARMS:
        raise ValueError(f"arm must be 'left' or 'right', got {arm!r}")


def arm_indices(arm: str) -> np.ndarray:
    """Where one arm's 7 joints sit in the full model's configuration vector."""
    full = full_model()
    return np.array([full.idx_qs[full.getJointId(f"{arm}_{j}")] for j in ARM_JOINTS])


def finger_indices(arm: str) -> np.ndarray:
    full = full_model()
    s = arm[0]
    return np.array([full.idx_qs[full.getJointId(f"{s}_gripper_{f}_finger_joint")] for f in "lr"])


def full_configuration(arm: str, q_arm, fingers: float = 1.0, q=None) -> np.ndarray:
    """A full 19-joint configuration: ``q_arm`` on ``arm``, its fingers open by the fraction
    ``fingers`` (1 open, 0 closed); the rest from ``q`` (default: the seed postures)."""
    full = full_model()
    if q is None:
        q = np.zeros(full.nq)
        for a in ARMS:
            q[arm_indices(a)] = SEED[a]
            q[finger_indices(a)] = [FINGER_OPEN, -FINGER_OPEN]
    q = np.array(q, dtype=float)
    q[arm_indices(arm)] = q_arm
    q[finger_indices(arm)] = [fingers * FINGER_OPEN, -fingers * FINGER_OPEN]
    return q


def finger_gap(fingers: float = 1.0, arm: str = "left") -> float:
    """Distance between the two finger tips (m) with the fingers open by ``fingers``."""
    q = full_configuration(arm, SEED[arm], fingers)
    s = arm[0]
    return float(np.linalg.norm(frame_pose(q, f"{s}_gripper_l_finger_tip")[:3, 3]
                                - frame_pose(q, f"{s}_gripper_r_finger_tip")[:3, 3]))


def finger_fraction(width: float, arm: str = "left") -> float:
    """How far open (0..1) the fingers are when their tips are ``width`` apart."""
    closed, opened = finger_gap(0.0, arm), finger_gap(1.0, arm)
    return float(np.clip((width - closed) / (opened - closed), 0.0, 1.0))


@lru_cache(maxsize=1)
def _full_data():
    return full_model().createData()


def frame_pose(q, frame: str) -> np.ndarray:
    """4x4 pose of a frame (e.g. ``left_gripper``) in the base frame for a full configuration."""
    import pinocchio as pin
    m, d = full_model(), _full_data()
    pin.framesForwardKinematics(m, d, np.asarray(q, dtype=float))
    return d.oMf[m.getFrameId(frame)].homogeneous


def joint_poses(q) -> dict[str, np.ndarray]:
    """4x4 pose of every joint of the full model (``universe`` included) in the base frame,
    by joint name, for a full configuration."""
    import pinocchio as pin
    m, d = full_model(), _full_data()
    pin.forwardKinematics(m, d, np.asarray(q, dtype=float))
    return {m.names[j]: d.oMi[j].homogeneous for j in range(m.njoints)}


# ---------------------------------------------------------------- the camera
@dataclass(frozen=True)
class Camera:
    """A pinhole camera looking straight down at the table, placed so that the dataset's
    250 x 250 image covers x in TABLE_X and y in TABLE_Y.

    Camera axes (OpenCV convention): z_c along the optical axis = down (-z of the base),
    x_c along the image columns = -y of the base (image left is the robot's left), y_c along
    the rows = -x of the base (the image's top is the far edge). A pixel (u column, v row),
    with pixel centres at integers and the image's edges at -0.5 and 249.5, projects as
    u = c_x + f_x X_c / Z_c, v = c_y + f_y Y_c / Z_c. The table is 0.8 m wide but only
    0.35 m deep, so the pixels are not square: f_x != f_y."""
    height: float = 0.60            #: camera height above the table, m
    x_range: tuple = TABLE_X
    y_range: tuple = TABLE_Y
    table_z: float = TABLE_Z
    size: int = IMAGE_SIZE

    @property
    def position(self) -> np.ndarray:
        """The optical centre in the base frame."""
        return np.array([np.mean(self.x_range), np.mean(self.y_range), self.table_z + self.height])

    @property
    def rotation(self) -> np.ndarray:
        """Columns: the camera's x_c, y_c, z_c axes in the base frame."""
        return np.array([[0.0, -1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])

    @property
    def pose(self) -> np.ndarray:
        """4x4 camera-to-base transform."""
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = self.rotation, self.position
        return T

    @property
    def K(self) -> np.ndarray:
        """The 3x3 intrinsic matrix [[f_x, 0, c_x], [0, f_y, c_y], [0, 0, 1]] (px)."""
        half = self.size / 2
        fx = half * self.height / (0.5 * (self.y_range[1] - self.y_range[0]))
        fy = half * self.height / (0.5 * (self.x_range[1] - self.x_range[0]))
        c = (self.size - 1) / 2
        return np.array([[fx, 0.0, c], [0.0, fy, c], [0.0, 0.0, 1.0]])

    def pixel_to_table(self, u, v) -> np.ndarray:
        """Pixel(s) (u column, v row) -> point(s) (x, y, table_z) on the table: the ray through
        the pixel, K^-1 [u, v, 1], rotated into the base frame and cut with the table plane."""
        u, v = np.asarray(u, dtype=float), np.asarray(v, dtype=float)
        rays = np.linalg.solve(self.K, np.stack([u, v, np.ones_like(u)]).reshape(3, -1))
        d = self.rotation @ rays                                   # directions in the base frame
        s = (self.table_z - self.position[2]) / d[2]
        p = self.position[:, None] + s * d
        return p.T.reshape(*np.shape(u), 3)

    def table_to_pixel(self, p) -> np.ndarray:
        """Point(s) (..., 3) in the base frame -> pixel(s) (..., 2) as (u column, v row)."""
        p = np.asarray(p, dtype=float)
        pc = (p.reshape(-1, 3) - self.position) @ self.rotation   # into camera coordinates
        uv = (self.K @ (pc / pc[:, 2:3]).T)[:2].T
        return uv.reshape(*p.shape[:-1], 2)


def hand_camera_posture(camera: Camera | None = None, arm: str = "left"):
    """Where the real hand camera (``left_hand_camera_link``, optical axis z) would have to
    be to take our pinhole's picture: IK puts that frame at the camera's centre, looking down.
    Returns (q_arm, ik result)."""
    camera = camera or Camera()
    return solve_ik(camera.position, arm, frame=f"{arm}_hand_camera_link")


# ---------------------------------------------------------------- inverse kinematics
@dataclass
class IKResult:
    """One solve: the arm's 7 joint angles and how close the frame got."""
    arm: str
    q: np.ndarray
    position_error: float    #: |target - reached|, m
    angle_error: float       #: angle between the gripper's z axis and straight down, rad
    iterations: int
    success: bool
    seconds: float = 0.0


def pose_error(M: np.ndarray, target) -> np.ndarray:
    """The 5-vector the IK drives to zero: the position error (3) and the x, y components of
    the rotation turning the frame's z axis onto straight down (the yaw is left free)."""
    z = M[:3, 2]
    c = np.cross(z, DOWN)                         # its z component is 0 since DOWN = -e_z
    s, cos = np.linalg.norm(c), float(z @ DOWN)
    angle = np.arctan2(s, cos)
    w = c * (angle / s) if s > 1e-12 else (np.zeros(3) if cos > 0 else np.array([np.pi, 0, 0]))
    return np.r_[np.asarray(target) - M[:3, 3], w[:2]]


def dls_step(J: np.ndarray, e: np.ndarray, damping: float = 1e-4) -> np.ndarray:
    """One damped-least-squares step: dq = J^T (J J^T + lambda I)^-1 e."""
    return J.T @ np.linalg.solve(J @ J.T + damping * np.eye(len(e)), e)


def solve_ik(target, arm: str, q0=None, frame: str | None = None, tol: float = 1e-4,
             angle_tol: float = 1e-3, max_iter: int = 100, damping: float = 1e-4) -> IKResult:
    """Damped least squares on one arm's 7 joints: the frame (default ``<arm>_gripper``) to
    ``target`` with its z axis pointing down, each step clamped to the joint limits.
    Success: position error < ``tol`` (0.1 mm) and angle error < ``angle_tol`` rad."""
    import pinocchio as pin
    _check_arm(arm)
    t0 = time.perf_counter()
    m = arm_model(arm)
    d = _arm_data(arm)
    fid = m.getFrameId(frame or f"{arm}_gripper")
    lo, hi = m.lowerPositionLimit, m.upperPositionLimit
    q = np.clip(np.array(SEED[arm] if q0 is None else q0, dtype=float), lo, hi)
    target = np.asarray(target, dtype=float)
    ok = False
    for k in range(max_iter + 1):
        pin.forwardKinematics(m, d, q)
        M = pin.updateFramePlacement(m, d, fid).homogeneous
        e = pose_error(M, target)
        if np.linalg.norm(e[:3]) < tol and np.linalg.norm(e[3:]) < angle_tol:
            ok = True
            break
        if k == max_iter:
            break
        J = pin.computeFrameJacobian(m, d, q, fid, pin.LOCAL_WORLD_ALIGNED)[:5]
        q = np.clip(q + dls_step(J, e, damping), lo, hi)
    return IKResult(arm, q, float(np.linalg.norm(e[:3])), float(np.linalg.norm(e[3:])), k, ok,
                    time.perf_counter() - t0)


@lru_cache(maxsize=2)
def _arm_data(arm):
    return arm_model(arm).createData()


def nearer_arm(point) -> str:
    """The arm on the point's side of the robot (y >= 0 is the robot's left)."""
    return "left" if float(np.asarray(point)[1]) >= 0 else "right"


def reach(point, arm: str | None = None, q0=None, **kw) -> IKResult:
    """IK for ``point``: the nearer arm first (from ``q0``, then from its seed posture), then
    the other arm; raises :class:`UnreachableError` naming the point if none converges."""
    first = arm or nearer_arm(point)
    arms = [first] if arm else [first, *[a for a in ARMS if a != first]]
    tried = []
    for a in arms:
        for seed in ([q0, None] if (a == first and q0 is not None) else [None]):
            r = solve_ik(point, a, q0=seed, **kw)
            if r.success:
                return r
        tried.append(f"{a} arm stopped {1000 * r.position_error:.1f} mm and "
                     f"{np.degrees(r.angle_error):.1f} deg away after {r.iterations} iterations")
    raise UnreachableError(point, "; ".join(tried))


def ik_grid(n: int = 10, heights=(0.0, PREGRASP), camera: Camera | None = None):
    """IK over an n x n grid of the table region, at each height above the table; returns the
    list of (point, IKResult or None for unreachable)."""
    camera = camera or Camera()
    out = []
    for x in np.linspace(*camera.x_range, n):
        for y in np.linspace(*camera.y_range, n):
            for h in heights:
                p = np.array([x, y, camera.table_z + h])
                try:
                    out.append((p, reach(p)))
                except UnreachableError:
                    out.append((p, None))
    return out


def ik_benchmark(n: int = 10) -> dict:
    """Convergence, error and time per solve over the n x n grid at the table and 10 cm
    above (the first solve, which builds the model, is not timed)."""
    reach(Camera().position * [1, 1, 0] + [0, 0.1, TABLE_Z])   # warm-up
    t0 = time.perf_counter()
    rows = ik_grid(n)
    wall = time.perf_counter() - t0
    ok = [r for _, r in rows if r is not None]
    err = np.array([r.position_error for r in ok]) * 1000
    secs = np.array([r.seconds for r in ok]) * 1000
    return {"points": len(rows), "converged": len(ok), "percent": 100 * len(ok) / len(rows),
            "max_error_mm": float(err.max()) if len(ok) else np.nan,
            "median_error_mm": float(np.median(err)) if len(ok) else np.nan,
            "max_angle_deg": float(np.degrees(max(r.angle_error for r in ok))) if ok else np.nan,
            "ms_per_solve": 1000 * wall / len(rows), "median_ms": float(np.median(secs)),
            "max_ms": float(secs.max()), "median_iterations": float(np.median([r.iterations for r in ok])),
            "left": sum(r.arm == "left" for r in ok), "right": sum(r.arm == "right" for r in ok),
            "unreachable": [tuple(np.round(p, 3)) for p, r in rows if r is None]}


# ---------------------------------------------------------------- the pick
@dataclass
class PickTrajectory:
    """The pick as a joint trajectory of the full robot, and the block's pose at each step."""
    arm: str
    times: np.ndarray                  #: (N,) s
    q: np.ndarray                      #: (N, 19) full configurations
    block: np.ndarray                  #: (N, 4, 4) the block's pose in the base frame
    phases: list = field(default_factory=list)  #: (N,) phase name of each step
    grasped: np.ndarray = None         #: (N,) True while the block is in the fingers


PHASES = ("approach", "descend", "close", "lift")


def pick_trajectory(point, block_size: float = BLOCK, steps: int = 20, dt: float = 0.05,
                    arm: str | None = None, block=None, catch: float | None = None) -> PickTrajectory:
    """Pre-grasp 10 cm above ``point`` (on the table), descend to the grasp, close the
    fingers, lift. Joint-space interpolation from the seed posture to the pre-grasp; while
    descending and lifting every step is solved by IK, so the gripper moves straight down
    and up. ``block``: the table point under the block's centre (default ``point``). If the
    grasp point lies within ``catch`` (default half a block) of it along x and y, the closing
    fingers push the block to the gripper's centre and it follows the gripper from then on;
    else the fingers close on air and the block stays."""
    point = np.asarray(point, dtype=float)
    block_at = point if block is None else np.asarray(block, dtype=float)
    grasp = point + [0, 0, block_size / 2]
    pre = reach(grasp + [0, 0, PREGRASP], arm)
    arm = pre.arm
    q_start = SEED[arm]
    qs, phases, fingers = [], [], []

    def add(q_arm, phase, f):
        qs.append(np.asarray(q_arm, dtype=float)), phases.append(phase), fingers.append(f)

    for s in np.linspace(0, 1, steps):                      # approach: joint space
        add((1 - s) * q_start + s * pre.q, "approach", 1.0)
    q = pre.q
    for h in np.linspace(PREGRASP, 0, steps)[1:]:            # descend: straight down
        q = reach(grasp + [0, 0, h], arm, q0=q).q
        add(q, "descend", 1.0)
    closed = finger_fraction(block_size, arm)
    for s in np.linspace(1, closed, steps // 2)[1:]:         # close the fingers on the block
        add(q, "close", s)
    for h in np.linspace(0, LIFT, steps)[1:]:                 # lift: straight up
        q = reach(grasp + [0, 0, h], arm, q0=q).q
        add(q, "lift", closed)
    n = len(qs)
    Q = np.stack([full_configuration(arm, qa, f) for qa, f in zip(qs, fingers)])
    closing = [k for k, p in enumerate(phases) if p == "close"]
    catch = block_size / 2 if catch is None else catch
    caught = bool(np.all(np.abs(block_at[:2] - point[:2]) <= catch))
    grasped = (np.arange(n) >= closing[-1]) & caught
    block = np.repeat(np.eye(4)[None], n, 0)
    block[:, :3, 3] = block_at + [0, 0, block_size / 2]
    if caught:
        for s, k in zip(np.linspace(0, 1, len(closing) + 1)[1:], closing):   # pushed to the centre
            block[k:, :3, 3] = (1 - s) * (block_at + [0, 0, block_size / 2]) + s * grasp
        g_frame = f"{arm}_gripper"
        grip_T_block = np.linalg.solve(frame_pose(Q[closing[-1]], g_frame), block[closing[-1]])
        for k in np.flatnonzero(grasped):
            block[k] = frame_pose(Q[k], g_frame) @ grip_T_block
    return PickTrajectory(arm, np.arange(n) * dt, Q, block, phases, grasped)
