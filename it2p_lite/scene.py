"""Baxter, the table and the image's blocks in Meshcat: the server's life (started by us,
bound to 127.0.0.1, stopped at exit and when its parent dies), the drawing, the pick played
as an animation, and snapshots (a light self-contained HTML, and a PNG from headless Chromium).

Introduced in lesson 07 (``notebooks/07_pixel_to_pick.ipynb``).
"""
from __future__ import annotations

import atexit
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from . import robot as R

TIMEOUT_S = 5.0   #: a call to the server that gets no answer in this time raises SceneError
START_TIMEOUT_S = 20.0
#: Block colours as the dataset's commands name them (RGB hex).
COLOURS = {"red": 0xD62020, "yellow": 0xF2D21B, "green": 0x1FA83A, "blue": 0x1F5FD6,
           "purple": 0x8A2BC9}
ROBOT_COLOUR = 0x303030   #: the robot is drawn dark grey
TABLE_COLOUR = 0xD9CFBF
CHROMIUM_FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
                  "--no-first-run", "--disable-background-networking",
                  "--disable-component-update", "--disable-sync", "--hide-scrollbars")


class SceneError(RuntimeError):
    """The meshcat server is missing, dead, or did not answer in time."""


# ---------------------------------------------------------------- the server
def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class MeshcatServer:
    """A meshcat server in a subprocess we own: web and ZMQ ports on 127.0.0.1 only, output
    to a log file (no pipe that could fill up), stopped by ``stop()`` (idempotent), at exit,
    and by itself when the process that started it is gone (e.g. a killed Jupyter kernel)."""

    def __init__(self, start_timeout: float = START_TIMEOUT_S):
        self.zmq_port, self.web_port = _free_port(), _free_port()
        self.zmq_url = f"tcp://127.0.0.1:{self.zmq_port}"
        self.web_url = f"http://127.0.0.1:{self.web_port}/static/"
        self._log = tempfile.NamedTemporaryFile(prefix="it2p-meshcat-", suffix=".log", delete=False)
        env = dict(os.environ)
        env["PYTHONPATH"] = os.pathsep.join([str(Path(__file__).resolve().parents[1]),
                                             env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
        self.proc = subprocess.Popen(
            [sys.executable, "-u", "-m", "it2p_lite.scene", "--serve", str(self.zmq_port),
             str(self.web_port), str(os.getpid()), self._log.name],
            stdin=subprocess.DEVNULL, stdout=self._log, stderr=subprocess.STDOUT, env=env,
            start_new_session=True)  # an interrupted notebook cell does not kill it
        _SERVERS.append(self)
        deadline = time.monotonic() + start_timeout
        while not self._listening():
            if self.proc.poll() is not None or time.monotonic() > deadline:
                why = (f"exited with code {self.proc.returncode}" if self.proc.poll() is not None
                       else f"did not listen within {start_timeout:.0f} s")
                log = self.log()
                self.stop()
                raise SceneError(f"the meshcat server {why}; its log:\n{log[-2000:]}")
            time.sleep(0.05)

    def _listening(self) -> bool:
        try:
            with socket.create_connection(("127.0.0.1", self.web_port), timeout=0.2):
                return True
        except OSError:
            return False

    @property
    def alive(self) -> bool:
        return self.proc.poll() is None

    @property
    def pid(self) -> int:
        return self.proc.pid

    def log(self) -> str:
        try:
            return Path(self._log.name).read_text(errors="replace")
        except OSError:
            return ""

    def stop(self, timeout: float = 3.0) -> None:
        """Terminate the server (kill it if it lingers); safe to call twice."""
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout)
        self._log.close()
        try:
            os.unlink(self._log.name)
        except OSError:
            pass
        if self in _SERVERS:
            _SERVERS.remove(self)

    def __repr__(self):
        return f"<MeshcatServer {self.web_url} pid {self.pid} {'alive' if self.alive else 'stopped'}>"


_SERVERS: list[MeshcatServer] = []
_LOCK = threading.Lock()


def server() -> MeshcatServer:
    """The package's meshcat server: the running one, or a new one."""
    with _LOCK:
        for s in list(_SERVERS):
            if s.alive:
                return s
            s.stop()
        return MeshcatServer()


def stop_all() -> int:
    """Stop every server this process started; returns how many were running."""
    n = 0
    for s in list(_SERVERS):
        n += s.alive
        s.stop()
    return n


atexit.register(stop_all)


def _serve(zmq_port: int, web_port: int, parent: int, log: str | None = None) -> None:
    """The server process: meshcat's ZMQ-websocket bridge, listening on 127.0.0.1 only
    (meshcat 0.3.2 itself calls ``app.listen(port)``, i.e. every interface). Orphaned, it
    stops and deletes its ``log``."""
    import tornado.ioloop
    import tornado.web
    from meshcat.servers import zmqserver as zs

    class LoopbackApp(tornado.web.Application):
        def listen(self, port, address="127.0.0.1", **kw):
            return super().listen(port, address="127.0.0.1", **kw)

    class Bridge(zs.ZMQWebSocketBridge):
        def make_app(self):
            return LoopbackApp([
                (r"/static/(.*)", zs.StaticFileHandlerNoCache,
                 {"path": zs.VIEWER_ROOT, "default_filename": zs.VIEWER_HTML}),
                (r"/", zs.WebSocketHandler, {"bridge": self})])

    bridge = Bridge(zmq_url=f"tcp://127.0.0.1:{zmq_port}", host="127.0.0.1", port=web_port)

    def orphaned():
        try:
            os.kill(parent, 0)
            gone = os.getppid() != parent
        except OSError:
            gone = True
        if gone:
            if log:
                try:
                    os.unlink(log)
                except OSError:
                    pass
            bridge.ioloop.stop()

    tornado.ioloop.PeriodicCallback(orphaned, 500).start()
    print(f"zmq_url={bridge.zmq_url}\nweb_url={bridge.web_url}", flush=True)
    bridge.run()


# ---------------------------------------------------------------- talking to it
def _window_class():
    import zmq
    from meshcat.visualizer import ViewerWindow

    class Window(ViewerWindow):
        """meshcat's window with send/receive time-outs: a dead server raises SceneError."""

        def __init__(self, zmq_url, web_url, timeout=TIMEOUT_S):
            self.server_proc, self.zmq_url, self.web_url = None, zmq_url, web_url
            self.timeout = timeout
            self.connect_zmq()

        def connect_zmq(self):
            self.zmq_socket = self.context.socket(zmq.REQ)
            ms = int(1000 * self.timeout)
            for opt, val in ((zmq.RCVTIMEO, ms), (zmq.SNDTIMEO, ms), (zmq.LINGER, 0)):
                self.zmq_socket.setsockopt(opt, val)
            self.zmq_socket.connect(self.zmq_url)

        def _call(self, fn, what):
            try:
                return fn()
            except zmq.Again:
                self.zmq_socket.close()
                self.connect_zmq()   # a REQ socket that missed its reply cannot be reused
                raise SceneError(f"the meshcat server at {self.zmq_url} did not answer "
                                 f"{what} within {self.timeout:.0f} s (is it still running?)") from None

        def send(self, command):
            return self._call(lambda: ViewerWindow.send(self, command), command.lower()["type"])

        def get_scene(self):
            return self._call(lambda: ViewerWindow.get_scene(self), "get_scene")

        def close(self):
            self.zmq_socket.close()

    return Window


def connect(srv: MeshcatServer | None = None, timeout: float = TIMEOUT_S):
    """A meshcat ``Visualizer`` talking to ``srv`` (default: the package's server), with
    time-outs on every call."""
    from meshcat import Visualizer
    srv = srv or server()
    return Visualizer(window=_window_class()(srv.zmq_url, srv.web_url, timeout))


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


class Scene:
    """The table, the blocks and Baxter in a meshcat viewer (a light, mesh-free robot)."""

    def __init__(self, vis=None, camera=None):
        self.vis = vis if vis is not None else connect()
        self.camera = camera or R.Camera()
        self.blocks: list[tuple[str, np.ndarray]] = []
        self._links = robot_links()
        self.reset()

    @property
    def url(self) -> str:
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

    def set_view(self, eye=(1.95, 0.7, 0.75), target=(0.45, 0.0, -0.2)) -> None:
        """Look from ``eye`` at ``target`` (base frame). meshcat's camera starts out looking at
        the origin from the direction (3, 0, 1) and a page that nobody touches keeps that
        direction, so the drawing (everything under /meshcat) is turned and shifted instead."""
        eye, target = np.asarray(eye, float), np.asarray(target, float)
        dist = float(np.linalg.norm(eye - target))

        def frame(forward):
            f = forward / np.linalg.norm(forward)
            right = np.cross([0.0, 0.0, 1.0], f)
            right /= np.linalg.norm(right)
            return np.column_stack([f, right, np.cross(f, right)])

        v = np.array([3.0, 0.0, 1.0]) / np.sqrt(10.0)
        W = np.eye(4)
        W[:3, :3] = frame(v) @ frame(eye - target).T
        W[:3, 3] = -W[:3, :3] @ target
        self.vis.set_transform(W)
        p = dist * v   # the camera object lives in a y-up frame: (x, y, z) -> (x, z, -y)
        self.vis["/Cameras/default/rotated/<object>"].set_property(
            "position", [float(p[0]), float(p[2]), float(-p[1])])

    def look_at_pick(self, point, arm: str) -> None:
        """A close view of a pick at table ``point``, from the front and the arm's side."""
        side = 1.0 if arm == "left" else -1.0
        p = np.asarray(point, float)
        self.set_view(eye=p + [0.7, 0.6 * side, 0.6], target=p + [-0.1, 0.0, 0.1])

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

    def draw_robot(self, q=None) -> None:
        """Baxter as dark rods, a torso, a pedestal and a head, at configuration ``q``."""
        import meshcat.geometry as g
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

    def draw(self, blocks, q=None) -> None:
        """Table, blocks and robot."""
        self.draw_table()
        self.draw_blocks(blocks)
        self.draw_robot(q)

    def play(self, traj, block: int | None = None, fps: int | None = None) -> None:
        """Play a :class:`robot.PickTrajectory` as a meshcat animation; blocks[``block``] is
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
    try:
        r = subprocess.run(cmd, stdin=subprocess.DEVNULL, capture_output=True, text=True,
                           timeout=timeout)
    except subprocess.TimeoutExpired:
        raise SceneError(f"Chromium did not finish the screenshot within {timeout:.0f} s") from None
    if not png.exists():
        raise SceneError(f"Chromium wrote no screenshot (exit {r.returncode}): {r.stderr[-1000:]}")
    return png


if __name__ == "__main__" and sys.argv[1:2] == ["--serve"]:
    _serve(int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4]), *sys.argv[5:6])
