"""Baxter, the table and the image's blocks in Meshcat: the drawing, the pick played as an
animation, the scene as a self-contained page (a notebook output, a file) and a PNG of it from
headless Chromium. A scene is drawn into ``page``'s recorder (no server) unless it is given a
live viewer (``connect()``: the meshcat server lives in ``server``; its names are re-exported).

Introduced in lesson 08 (``notebooks/08_pixel_to_pick.ipynb``).
"""
from __future__ import annotations

import os
import shutil
import signal
import subprocess
import tempfile
from pathlib import Path

import numpy as np

from . import kinematics as R
from . import page as P
from .server import (START_TIMEOUT_S, TIMEOUT_S, MeshcatServer, SceneError,  # noqa: F401
                     connect, server, stop_all)

#: Block colours as the dataset's commands name them (RGB hex).
COLOURS = {"red": 0xD62020, "yellow": 0xF2D21B, "green": 0x1FA83A, "blue": 0x1F5FD6,
           "purple": 0x8A2BC9}
ROBOT_COLOUR = 0x303030   #: the robot is drawn dark grey
TABLE_COLOUR = 0xD9CFBF
CHROMIUM_FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
                  "--no-first-run", "--disable-background-networking",
                  "--disable-component-update", "--disable-sync", "--hide-scrollbars")


# ---------------------------------------------------------------- drawing
def _segment_transform(a, b) -> np.ndarray:
    """The transform that turns meshcat's cylinder (along y, centred) into a rod from a to b."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    d = b - a
    n = np.linalg.norm(d)
    T = np.eye(4)
    T[:3, 3] = (a + b) / 2
    y = d / n
    x = np.cross(y, [0, 0, 1.0]) if abs(y[2]) < 0.99 else np.cross(y, [1.0, 0, 0])
    x /= np.linalg.norm(x)
    T[:3, :3] = np.column_stack([x, y, np.cross(x, y)])
    return T


def robot_links():
    """Baxter as rods, one group per joint of the full model: {joint name: [(a, b, radius)]}
    with a, b in that joint's frame (from the joint to each child joint, and to the gripper
    and finger-tip frames). A light stand-in for the 42 MB of meshes."""
    m = R.full_model()
    links = {m.names[j]: [] for j in range(m.njoints)}
    radius = {"s0": 0.07, "s1": 0.065, "e0": 0.06, "e1": 0.055, "w0": 0.045, "w1": 0.04, "w2": 0.035}
    for j in range(1, m.njoints):
        parent = m.parents[j]
        if parent == 0:
            continue
        r = radius.get(m.names[parent].split("_")[-1], 0.01)
        links[m.names[parent]].append((np.zeros(3), m.jointPlacements[j].translation.copy(), r))
    for f in m.frames:
        name = f.name
        if name in ("left_gripper", "right_gripper") or name.endswith("finger_tip"):
            j = f.parentJoint
            r = 0.03 if name.endswith("gripper") else 0.008
            links[m.names[j]].append((np.zeros(3), f.placement.translation.copy(), r))
    return links


def _rpy(r, p, y) -> np.ndarray:
    """URDF's roll-pitch-yaw angles as a rotation matrix, R = Rz(y) Ry(p) Rx(r)."""
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


def robot_meshes():
    """Baxter's visual meshes, one group per joint of the full model: {joint name: [(DAE file,
    4x4 pose in that joint's frame, RGB colour)]}, read from the URDF's text (no mesh is parsed
    here; the files hold about 20 MB, for a live viewer, not for a snapshot)."""
    import xml.etree.ElementTree as ET
    m = R.full_model()
    share = Path(R.baxter_dir()).parents[2]     # share/example-robot-data/robots/baxter_description
    out = {}
    for link in ET.parse(R.urdf_path()).getroot().iter("link"):
        name = link.get("name")
        if not m.existFrame(name):
            continue
        frame = m.frames[m.getFrameId(name)]
        for visual in link.findall("visual"):
            mesh = visual.find("geometry/mesh")
            if mesh is None:
                continue
            origin = visual.find("origin")
            T = np.eye(4)
            if origin is not None:
                T[:3, :3] = _rpy(*map(float, origin.get("rpy", "0 0 0").split()))
                T[:3, 3] = [float(v) for v in origin.get("xyz", "0 0 0").split()]
            rgba = visual.find("material/color")
            rgb = [float(v) for v in rgba.get("rgba").split()[:3]] if rgba is not None else [0.2] * 3
            colour = int(sum(round(255 * c) << s for c, s in zip(rgb, (16, 8, 0))))
            path = share / mesh.get("filename").removeprefix("package://")
            out.setdefault(m.names[frame.parentJoint], []).append(
                (path, frame.placement.homogeneous @ T, colour))
    return out


class Scene:
    """The table, the blocks and Baxter in meshcat (a light, mesh-free robot, or its meshes for
    a live viewer): recorded in this process (no server), or drawn in ``vis`` (e.g.
    ``connect()``, a live viewer)."""

    def __init__(self, vis=None, camera=None):
        self.vis = vis if vis is not None else P.recorder()
        self.camera = camera or R.Camera()
        self.blocks: list[tuple[str, np.ndarray]] = []
        self._links = robot_links()
        self.reset()

    @property
    def url(self) -> str | None:
        """The live viewer's address (None for a recorded scene)."""
        return self.vis.url()

    def reset(self) -> None:
        """Delete everything (incl. an animation) and set up the view: white background, no
        grid or axes, the camera looking at the table from the front left, above."""
        from meshcat.commands import Delete
        from meshcat.path import Path as MPath
        self.vis.delete()                       # what a live browser shows
        self.vis.window.send(Delete(MPath(())))  # the server's whole tree, animation included
        self.vis["/Background"].set_property("top_color", [1.0, 1.0, 1.0])
        self.vis["/Background"].set_property("bottom_color", [1.0, 1.0, 1.0])
        self.vis["/Grid"].set_property("visible", False)
        self.vis["/Axes"].set_property("visible", False)
        self.set_view()

    def set_view(self, eye=(1.95, 0.7, 0.75), target=(0.45, 0.0, -0.2), zoom: float = 1.0) -> None:
        """Look from ``eye`` at ``target`` (base frame), magnified ``zoom`` times. meshcat's
        camera starts out looking at the origin from the direction (3, 0, 1) and a page that
        nobody touches keeps that direction, so the drawing (everything under /meshcat) is
        turned, shifted and scaled about ``target`` instead."""
        eye, target = np.asarray(eye, float), np.asarray(target, float)
        dist = float(np.linalg.norm(eye - target))

        def frame(forward):
            f = forward / np.linalg.norm(forward)
            right = np.cross([0.0, 0.0, 1.0], f)
            right /= np.linalg.norm(right)
            return np.column_stack([f, right, np.cross(f, right)])

        v = np.array([3.0, 0.0, 1.0]) / np.sqrt(10.0)
        W = np.eye(4)
        W[:3, :3] = zoom * frame(v) @ frame(eye - target).T
        W[:3, 3] = -W[:3, :3] @ target
        self.vis.set_transform(W)
        p = dist * v   # the camera object lives in a y-up frame: (x, y, z) -> (x, z, -y)
        self.vis["/Cameras/default/rotated/<object>"].set_property(
            "position", [float(p[0]), float(p[2]), float(-p[1])])

    def look_at_pick(self, point, arm: str, zoom: float = 1.0) -> None:
        """A close view of a pick at table ``point``, from the front and the arm's side;
        ``zoom`` 2.5 frames the gripper and the block (pre-grasp, closed, lifted differ visibly)."""
        side = 1.0 if arm == "left" else -1.0
        p = np.asarray(point, float)
        self.set_view(eye=p + [0.7, 0.6 * side, 0.6], target=p + [-0.1, 0.0, 0.1] if zoom == 1.0
                      else p + [0.0, 0.0, 0.1], zoom=zoom)

    def draw_table(self) -> None:
        import meshcat.geometry as g
        c = self.camera
        size = [c.x_range[1] - c.x_range[0] + 0.2, c.y_range[1] - c.y_range[0] + 0.2, 0.04]
        T = np.eye(4)
        T[:3, 3] = [np.mean(c.x_range), np.mean(c.y_range), c.table_z - 0.02]
        self.vis["table/top"].set_object(g.Box(size), g.MeshLambertMaterial(color=TABLE_COLOUR))
        self.vis["table/top"].set_transform(T)
        for k, (dx, dy) in enumerate([(-1, -1), (-1, 1), (1, -1), (1, 1)]):
            L = T.copy()
            h = c.table_z - 0.04 - R.FLOOR_Z
            L[:3, 3] = [T[0, 3] + dx * (size[0] / 2 - 0.04), T[1, 3] + dy * (size[1] / 2 - 0.04),
                        R.FLOOR_Z + h / 2]
            self.vis[f"table/leg{k}"].set_object(g.Box([0.04, 0.04, h]),
                                                 g.MeshLambertMaterial(color=0x9A8A70))
            self.vis[f"table/leg{k}"].set_transform(L)

    def draw_blocks(self, blocks, size: float | None = None) -> None:
        """``blocks``: [(colour word, (u, v) pixel)] from the image; each becomes a cube on the
        table where the camera model puts that pixel."""
        import meshcat.geometry as g
        size = size or R.BLOCK
        self.vis["blocks"].delete()
        self.blocks = []
        for k, (colour, (u, v)) in enumerate(blocks):
            p = self.camera.pixel_to_table(u, v) + [0, 0, size / 2]
            self.vis[f"blocks/{k}"].set_object(g.Box([size] * 3),
                                               g.MeshLambertMaterial(color=COLOURS[colour]))
            T = np.eye(4)
            T[:3, 3] = p
            self.vis[f"blocks/{k}"].set_transform(T)
            self.blocks.append((colour, p))

    def draw_robot(self, q=None, meshes: bool = False) -> None:
        """Baxter as dark rods, a torso, a pedestal and a head, at configuration ``q``; with
        ``meshes``, as the real robot (its URDF's meshes: seconds to send, and a page of ~40 MB)."""
        import meshcat.geometry as g
        if meshes:
            for joint, parts in robot_meshes().items():
                for k, (path, T, colour) in enumerate(parts):
                    node = self.vis[f"robot/{joint}/mesh{k}"]
                    node.set_object(g.DaeMeshGeometry.from_file(str(path)),
                                    g.MeshLambertMaterial(color=colour))
                    node.set_transform(T)
            self.set_configuration(R.full_configuration("left", R.SEED["left"]) if q is None else q)
            return
        mat = g.MeshLambertMaterial(color=ROBOT_COLOUR)
        for joint, rods in self._links.items():
            for k, (a, b, r) in enumerate(rods):
                node = self.vis[f"robot/{joint}/rod{k}"]
                node.set_object(g.Cylinder(float(np.linalg.norm(b - a)), r), mat)
                node.set_transform(_segment_transform(a, b))
        body = self.vis["robot/universe"]
        for name, size, centre in (("torso", [0.32, 0.36, 0.62], [-0.06, 0, -0.03]),
                                   ("pedestal", [0.30, 0.30, 0.60], [-0.06, 0, R.FLOOR_Z + 0.30])):
            T = np.eye(4)
            T[:3, 3] = centre
            body[name].set_object(g.Box(size), mat)
            body[name].set_transform(T)
        T = np.eye(4)
        T[:3, 3] = [0.08, 0, 0.0]
        self.vis["robot/head_pan/screen"].set_object(g.Box([0.03, 0.28, 0.18]), mat)
        self.vis["robot/head_pan/screen"].set_transform(T)
        self.set_configuration(R.full_configuration("left", R.SEED["left"]) if q is None else q)

    def set_configuration(self, q, block_poses=None) -> None:
        """Move the robot to ``q`` (19 joints) and blocks to ``{index: 4x4 pose}``."""
        for joint, T in R.joint_poses(q).items():
            self.vis[f"robot/{joint}"].set_transform(T)
        for k, T in (block_poses or {}).items():
            self.vis[f"blocks/{k}"].set_transform(T)

    def draw(self, blocks, q=None, meshes: bool = False) -> None:
        """Table, blocks and robot (drawn with its meshes if ``meshes``)."""
        self.draw_table()
        self.draw_blocks(blocks)
        self.draw_robot(q, meshes)

    def play(self, traj, block: int | None = None, fps: int | None = None) -> None:
        """Play a :class:`kinematics.PickTrajectory` as a meshcat animation; blocks[``block``] is
        the one picked (it follows the gripper once grasped; None: no block moves)."""
        from meshcat.animation import Animation
        fps = fps or max(1, round(1 / float(np.diff(traj.times).mean())))
        anim = Animation(default_framerate=fps)
        for k, q in enumerate(traj.q):
            with anim.at_frame(self.vis, k) as frame:
                for joint, T in R.joint_poses(q).items():
                    frame[f"robot/{joint}"].set_transform(T)
                if block is not None:
                    frame[f"blocks/{block}"].set_transform(traj.block[k])
        self.vis.set_animation(anim, play=True, repetitions=1)

    def html(self, controls: bool = False) -> str:
        """The scene as one self-contained HTML page (meshcat's viewer, ~0.9 MB, + the scene);
        without meshcat's control panel unless ``controls``."""
        page = self.vis.static_html()
        if not controls:
            page = page.replace("</head>", "<style>.dg { display: none !important; }</style></head>", 1)
        return page

    def viewer(self, height: int = 420) -> P.Viewer:
        """The scene as it is now, animation included, as a notebook output that plays with no
        server (``page.Viewer``; meshcat's control panel replays the animation)."""
        return P.Viewer(self.html(controls=True), height=height)

    def snapshot(self, png, size=(800, 600), timeout: float = 60.0) -> Path:
        """Render the scene's current state in headless Chromium and save a PNG. Raises
        :class:`SceneError` if Chromium is missing."""
        page = self.html()
        png = Path(png)
        png.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory(prefix="it2p-chromium-") as tmp:
            src = Path(tmp) / "scene.html"
            src.write_text(page, encoding="utf-8")
            _chromium_screenshot(src, png, size, timeout, profile=Path(tmp) / "profile")
        return png


# ---------------------------------------------------------------- the browser
def chromium() -> str | None:
    """Path of a Chromium (or Chrome) executable, or None."""
    for name in ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable"):
        p = shutil.which(name)
        if p:
            return p
    return None


def screenshot(html, png, size=(800, 600), timeout: float = 60.0) -> Path:
    """Open a local HTML file in headless Chromium and save what it shows as a PNG."""
    with tempfile.TemporaryDirectory(prefix="it2p-chromium-") as profile:
        return _chromium_screenshot(html, png, size, timeout, profile)


def _chromium_screenshot(html, png, size, timeout: float, profile) -> Path:
    """The screenshot itself, with Chromium's profile in the folder ``profile``."""
    exe = chromium()
    if exe is None:
        raise SceneError("Chromium is not installed (apt-get install chromium); "
                         "no PNG of the scene was written")
    png = Path(png).resolve()
    cmd = [exe, *CHROMIUM_FLAGS, f"--user-data-dir={profile}",
           f"--screenshot={png}", f"--window-size={size[0]},{size[1]}",
           "--virtual-time-budget=3000", Path(html).resolve().as_uri()]
    if png.exists():
        png.unlink()
    # its own process group, ended whole however this ends (a time-out, Ctrl-C, SIGTERM):
    # no helper process of Chromium outlives it, writing into ``profile`` as it is removed
    proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        _out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        raise SceneError(f"Chromium did not finish the screenshot within {timeout:.0f} s") from None
    finally:
        _end_group(proc)
    if not png.exists():
        raise SceneError(f"Chromium wrote no screenshot (exit {proc.returncode}): {err[-1000:]}")
    return png


def _end_group(proc: subprocess.Popen) -> None:
    """Kill the process group that ``proc`` leads (started with ``start_new_session``) and
    reap ``proc``."""
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):
        pass  # the group is gone already
    proc.wait()
    for stream in (proc.stdout, proc.stderr):
        stream.close()
