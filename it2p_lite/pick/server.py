"""The meshcat server's life: started by us in a subprocess, bound to 127.0.0.1, stopped at
exit and when its parent dies; and a ``Visualizer`` that talks to it with time-outs.

Introduced in lesson 08 (``notebooks/08_pixel_to_pick.ipynb``); the drawing is in ``scene``.
"""
from __future__ import annotations

import atexit
import os
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

TIMEOUT_S = 5.0   #: a call to the server that gets no answer in this time raises SceneError
START_TIMEOUT_S = 20.0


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
        env["PYTHONPATH"] = os.pathsep.join([str(Path(__file__).resolve().parents[2]),
                                             env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
        self.proc = subprocess.Popen(
            [sys.executable, "-u", "-m", "it2p_lite.pick.server", "--serve", str(self.zmq_port),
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
    (meshcat 0.3.2 itself has tornado ``listen(port)`` on every interface). Orphaned, it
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


if __name__ == "__main__" and sys.argv[1:2] == ["--serve"]:
    _serve(int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4]), *sys.argv[5:6])
