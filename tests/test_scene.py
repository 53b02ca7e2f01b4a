"""The meshcat server's life and the scene in a real (headless) browser (``it2p_lite.pick``)."""
import os
import signal
import socket
import subprocess
import sys
import time

import numpy as np
import pytest

from it2p_lite.pick import kinematics as R
from it2p_lite.pick import scene as S
from helpers import colour_pixels


@pytest.fixture
def srv():
    s = S.MeshcatServer()
    yield s
    s.stop()
    assert not s.alive


def _listening(pid):
    """(address, port) of every TCP socket process ``pid`` listens on (from /proc)."""
    inodes = set()
    for fd in os.listdir(f"/proc/{pid}/fd"):
        try:
            link = os.readlink(f"/proc/{pid}/fd/{fd}")
        except OSError:
            continue
        if link.startswith("socket:["):
            inodes.add(link[8:-1])
    out = []
    for table, v6 in (("/proc/net/tcp", False), ("/proc/net/tcp6", True)):
        if not os.path.exists(table):
            continue
        for line in open(table).read().splitlines()[1:]:
            f = line.split()
            if f[3] != "0A" or f[9] not in inodes:  # 0A = LISTEN
                continue
            addr, port = f[1].split(":")
            raw = bytes.fromhex(addr)
            if v6:
                ip = socket.inet_ntop(socket.AF_INET6, b"".join(raw[i:i + 4][::-1] for i in range(0, 16, 4)))
            else:
                ip = socket.inet_ntop(socket.AF_INET, raw[::-1])
            out.append((ip, int(port, 16)))
    return out


def _outside_address():
    """One of this machine's non-loopback IPv4 addresses, or None."""
    try:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.connect(("10.255.255.255", 1))
            ip = s.getsockname()[0]
    except OSError:
        return None
    return None if ip.startswith("127.") else ip


def test_server_listens_on_127_0_0_1_only(srv):
    socks = _listening(srv.pid)
    assert {p for _, p in socks} == {srv.web_port, srv.zmq_port}, socks
    assert all(ip == "127.0.0.1" for ip, _ in socks), socks
    with socket.create_connection(("127.0.0.1", srv.web_port), timeout=2):
        pass
    ip = _outside_address()
    if ip is not None:
        with pytest.raises(OSError):
            socket.create_connection((ip, srv.web_port), timeout=2).close()


def test_stop_is_idempotent_and_the_package_server_is_reused():
    a = S.server()
    assert S.server() is a and a.alive
    assert S.stop_all() == 1
    assert not a.alive and S.stop_all() == 0
    a.stop()  # again: no error
    b = S.server()
    assert b is not a and b.alive
    b.stop()


def test_a_dead_or_frozen_server_raises_within_the_timeout(srv):
    import meshcat.geometry as g
    vis = S.connect(srv, timeout=1.0)
    vis["box"].set_object(g.Box([0.1, 0.1, 0.1]))
    os.kill(srv.pid, signal.SIGSTOP)            # frozen
    try:
        t0 = time.monotonic()
        with pytest.raises(S.SceneError, match="did not answer"):
            vis["box"].set_object(g.Box([0.2, 0.2, 0.2]))
        assert time.monotonic() - t0 < 3
    finally:
        os.kill(srv.pid, signal.SIGCONT)
    vis["box"].set_transform(np.eye(4))          # answers again after the reconnect
    srv.stop()                                   # dead
    t0 = time.monotonic()
    with pytest.raises(S.SceneError, match="did not answer"):
        vis["box"].set_transform(np.eye(4))
    assert time.monotonic() - t0 < 3


def test_browser_disconnects_do_not_freeze_the_server(srv):
    import meshcat.geometry as g
    from tornado.ioloop import IOLoop
    from tornado.websocket import websocket_connect

    async def churn():
        for _ in range(30):
            ws = await websocket_connect(f"ws://127.0.0.1:{srv.web_port}/")
            ws.close()

    IOLoop.current().run_sync(churn, timeout=30)
    vis = S.connect(srv, timeout=2.0)
    for k in range(20):
        vis[f"box{k}"].set_object(g.Box([0.1, 0.1, 0.1]))
    assert srv.alive


def test_server_stops_itself_when_its_parent_is_killed(tmp_path):
    code = ("import sys, time; from it2p_lite.pick import server; s = server.MeshcatServer(); "
            "print(s.pid, flush=True); time.sleep(60)")
    parent = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    pid = int(parent.stdout.readline())
    os.kill(parent.pid, signal.SIGKILL)            # like nbval killing a kernel
    parent.wait()
    deadline = time.monotonic() + 5
    while time.monotonic() < deadline and _alive(pid):
        time.sleep(0.1)
    assert not _alive(pid), f"meshcat server {pid} survived its parent"


def _alive(pid):
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(")")[-1].split()[0] != "Z"
    except OSError:
        return False


def test_scene_html_is_light_and_holds_the_drawing(srv):
    sc = S.Scene(S.connect(srv))
    sc.draw([("red", (40, 60)), ("blue", (200, 200))])
    page = sc.html()
    assert len(page) < 2_000_000 and "MeshCat" in page
    assert len(sc.blocks) == 2
    np.testing.assert_allclose(sc.blocks[0][1][:2], R.Camera().pixel_to_table(40, 60)[:2])


@pytest.fixture
def browser():
    if S.chromium() is None:
        if os.environ.get("CI"):
            pytest.fail("Chromium is required in CI (.ci/run installs it)")
        pytest.skip("Chromium is not installed (apt-get install chromium)")


@pytest.mark.slow
def test_browser_screenshot_shows_the_robot_and_the_blocks(srv, browser, tmp_path):
    sc = S.Scene(S.connect(srv))
    blocks = [("red", (40, 60)), ("yellow", (200, 80)), ("green", (125, 125)), ("blue", (60, 200))]
    tr = R.pick_trajectory(sc.camera.pixel_to_table(125, 125), steps=6)
    sc.draw(blocks, tr.q[0])
    full = colour_pixels(sc.snapshot(tmp_path / "scene.png", size=(800, 600)))
    for colour, _ in blocks:
        assert full[colour] > 40, (colour, full)
    assert full["purple"] < 5, full                  # no purple block on this table
    assert full["dark"] > 5000, full                 # the robot
    sc.vis["robot"].delete()
    sc.vis["blocks/1"].delete()
    rest = colour_pixels(sc.snapshot(tmp_path / "no_robot.png", size=(800, 600)))
    assert rest["dark"] < full["dark"] / 20, rest    # the dark pixels were the robot's
    assert rest["yellow"] < 5 and rest["red"] > 40, rest


def test_the_robot_is_drawn_with_its_meshes_for_a_live_viewer(srv):
    parts = S.robot_meshes()
    assert {"universe", "left_s0", "right_w2", "l_gripper_l_finger_joint"} <= set(parts)
    assert all(p.is_file() and p.suffix == ".DAE" for group in parts.values() for p, _, _ in group)
    sc = S.Scene(S.connect(srv))
    sc.draw_robot(meshes=True)
    assert len(sc.html()) > 20e6          # the meshes went to the server (rods: under 1.1 MB)
    q = R.full_configuration("left", R.SEED["left"])
    T = R.joint_poses(q)["left_s0"] @ parts["left_s0"][0][1]
    assert np.allclose(T[:3, 3], R.frame_pose(q, "left_upper_shoulder")[:3, 3])
