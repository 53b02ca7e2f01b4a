"""A sandbox for one student's notebook: the grading runs each submission in a process tree
of its own that sees a read-only copy of the course's code, a private writable folder and
nothing of the teacher's, has no network, and ends whole when the submission's grading ends.

The mechanism is Linux namespaces through bubblewrap (``bwrap``, Debian's ``bubblewrap``): it
needs no daemon and no root (unprivileged user namespaces), starts in milliseconds, and gives
a mount namespace that shows only the folders named here (the system's programs and
libraries, Python and its packages, the package ``it2p_lite``, the dataset, the disk cache as
a throw-away overlay), a network namespace with loopback only, a PID namespace whose
processes all die with it, and no capabilities. Limits are resource limits (``setrlimit``)
set before the sandbox starts: data memory, file size, processes (for root, whom that limit
does not bind, a pids cgroup of the submission's own where one can be made); the wall time is
kept from outside.

Without bubblewrap, ``run`` refuses (``SandboxUnavailable``) unless told to run unsandboxed:
then the same command runs in a session of its own with the same limits, and nothing hides
the teacher's files from it.
"""
from __future__ import annotations

import functools
import itertools
import os
import shutil
import signal
import site
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

#: What the sandbox shows of the system, read-only, where it exists.
SYSTEM_PATHS = ("/usr", "/bin", "/sbin", "/lib", "/lib32", "/lib64", "/etc/alternatives",
                "/etc/ld.so.cache", "/etc/ld.so.conf", "/etc/ld.so.conf.d", "/etc/fonts",
                "/etc/localtime", "/etc/passwd", "/etc/group", "/etc/nsswitch.conf", "/etc/hosts",
                "/etc/ssl", "/etc/mime.types", "/etc/chromium", "/etc/chromium.d")
HOME = "/home/student"     #: the private writable folder, as the sandbox sees it
EXCHANGE = "/grading"      #: where the notebook to run comes in and the executed one goes out


class SandboxUnavailable(RuntimeError):
    """No sandbox can be had here (the message says why and which flag runs without one)."""


@dataclass(frozen=True)
class Limits:
    """Per submission: wall seconds a cell and a notebook may run, bytes of data (heap and
    private writable mappings: what a process really allocates) a process may hold, bytes a
    file may hold, bytes of private disk, processes and threads (beyond those the user runs
    already; for root, in a cgroup of the submission's own)."""
    cell_s: float = 600
    notebook_s: float = 1800
    memory_bytes: int = 12 << 30
    file_bytes: int = 256 << 20
    disk_bytes: int = 1 << 30
    processes: int = 512


@dataclass
class Outcome:
    returncode: int | None   #: None: killed at the notebook's time limit
    seconds: float
    stderr_tail: str

    @property
    def timed_out(self) -> bool:
        return self.returncode is None


@functools.cache
def _features(program: str) -> frozenset[str]:
    """Which of bubblewrap's newer options this one has (older releases lack ``--size`` and
    ``--tmp-overlay``)."""
    said = subprocess.run([program, "--help"], capture_output=True, text=True).stdout
    return frozenset(o for o in ("--size", "--tmp-overlay") if o in said)


@functools.cache
def bwrap() -> str | None:
    """The bubblewrap program, if it is installed and can make a sandbox here, else None
    (probed once a process)."""
    found = shutil.which("bwrap")
    if not found:
        return None
    probe = subprocess.run([found, "--unshare-all", "--unshare-user", "--die-with-parent",
                            "--ro-bind", "/", "/", "true"], capture_output=True)
    return found if probe.returncode == 0 else None


def package_dir() -> str:
    """The folder of the package ``it2p_lite`` this process runs: what a sandbox shows of it."""
    import it2p_lite
    return str(Path(it2p_lite.__file__).parent)


def readable_paths(extra=()) -> list[str]:
    """The paths a sandbox shows read-only: the system's, Python's and its packages', the
    package itself (also when installed in editable mode from a checkout: only its own folder,
    not the checkout's notebooks) and ``extra``; none inside another."""
    python = {sys.prefix, sys.base_prefix, sys.exec_prefix, *site.getsitepackages()}
    user_site = site.getusersitepackages()
    if os.path.isdir(user_site):
        python.add(user_site)
    paths = [*SYSTEM_PATHS, *sorted(python), package_dir(), *extra]
    out: list[str] = []
    for p in paths:
        if os.path.exists(p) and not any(p == q or p.startswith(q.rstrip("/") + "/") for q in out):
            out.append(os.path.abspath(p))
    return out


def _binds(paths: list[str]) -> list[str]:
    """bubblewrap's options for ``paths``: a symbolic link stays a link (``/bin`` -> ``usr/bin``
    on a merged-/usr system), the rest are bound read-only where they are."""
    opts = []
    for p in paths:
        if os.path.islink(p):
            opts += ["--symlink", os.readlink(p), p]
            target = os.path.realpath(p)
            if not any(target == q or target.startswith(q.rstrip("/") + "/") for q in paths):
                opts += ["--ro-bind", target, target]
        else:
            opts += ["--ro-bind", p, p]
    return opts


def _process_count() -> int:
    """How many processes this user runs now (the process limit counts them too)."""
    uid, n = os.getuid(), 0
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                if os.stat(f"/proc/{d}").st_uid == uid:
                    n += 1
            except OSError:
                pass
    return n


#: Joins the submission's process cgroup (where there is one), sets the limits, then becomes
#: the command (a preexec_fn is not safe beside threads).
_LIMITED = ("import os, resource as r, sys; a = [int(x) for x in sys.argv[1:6]]; "
            "sys.argv[6] == '-' or open(sys.argv[6], 'w').write(str(os.getpid())); "
            "[r.setrlimit(k, (v, v)) for k, v in zip((r.RLIMIT_DATA, r.RLIMIT_FSIZE, r.RLIMIT_NPROC, "
            "r.RLIMIT_CORE, r.RLIMIT_NOFILE), a)]; os.execvp(sys.argv[7], sys.argv[7:])")
_CGROUPS = Path("/sys/fs/cgroup/pids")  #: cgroup v1's process controller, where root can use it
_runs = itertools.count()


def _limited(argv: list[str], limits: Limits, cgroup: Path | None) -> list[str]:
    procs = _process_count() + limits.processes
    return [sys.executable, "-S", "-c", _LIMITED, str(limits.memory_bytes), str(limits.file_bytes),
            str(procs), "0", "4096", str(cgroup / "cgroup.procs") if cgroup else "-", *argv]


def _process_cgroup(limit: int) -> Path | None:
    """A cgroup of its own for one submission's processes, at most ``limit`` of them, where
    this process may make one (root, cgroup v1's pids controller); else None. The process
    limit of ``setrlimit`` does not hold for root, and the cgroup also finds every process
    of the submission at the end, in a sandbox or not."""
    if os.geteuid() != 0 or not (_CGROUPS / "cgroup.procs").exists():
        return None
    group = _CGROUPS / f"it2p-grading-{os.getpid()}-{next(_runs)}"
    try:
        group.mkdir()
        (group / "pids.max").write_text(str(limit))
        return group
    except OSError:
        _remove(group)
        return None


def _remove(group: Path | None) -> None:
    """Kill what is left in ``group`` and remove it."""
    if group is None:
        return
    for _ in range(100):
        try:
            left = [int(p) for p in (group / "cgroup.procs").read_text().split()]
        except OSError:
            return
        for pid in left:
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        try:
            group.rmdir()
            return
        except OSError:
            time.sleep(0.05)


def command(argv: list[str], exchange: Path, readable=(), overlays=(), program: str = "bwrap",
            disk_bytes: int = Limits.disk_bytes, env: dict[str, str] | None = None) -> list[str]:
    """The bubblewrap command that runs ``argv`` in a sandbox: ``readable`` shown read-only,
    each of ``overlays`` shown as itself with writes kept in memory and thrown away, ``exchange``
    at ``EXCHANGE`` (writable), a private ``HOME`` and ``/tmp`` in memory (``disk_bytes`` each,
    where this bubblewrap can cap them). Where it has no throw-away overlay, ``overlays`` are
    shown read-only."""
    has = _features(program) if shutil.which(program) else frozenset()
    size = ["--size", str(disk_bytes)] if "--size" in has else []
    cmd = [program, "--unshare-all", "--unshare-user", "--uid", "65534", "--gid", "65534",
           "--die-with-parent", "--new-session", "--cap-drop", "ALL", "--hostname", "sandbox",
           "--clearenv", *(x for k, v in (env or {}).items() for x in ("--setenv", k, v)),
           "--proc", "/proc", "--dev", "/dev",
           *size, "--tmpfs", "/tmp", *size, "--tmpfs", HOME]  # first: a checkout in /tmp stays seen
    cmd += _binds(readable_paths(readable))
    for p in overlays:
        p = os.path.realpath(p)
        if os.path.isdir(p):
            cmd += (["--overlay-src", p, "--tmp-overlay", p] if "--tmp-overlay" in has
                    else ["--ro-bind", p, p])
    cmd += ["--bind", str(exchange), EXCHANGE, "--chdir", HOME]
    return [*cmd, *argv]


def run(argv: list[str], exchange: Path, env: dict[str, str], limits: Limits = Limits(),
        readable=(), overlays=(), sandboxed: bool = True) -> Outcome:
    """Run ``argv`` (a Python command) for one submission and wait for it, at most
    ``limits.notebook_s`` seconds; every process it started is gone when this returns.
    Sandboxed: in bubblewrap (``SandboxUnavailable`` when there is none). Not: in a session
    of its own, with ``exchange`` as its folder and the same limits."""
    env = {"PATH": os.path.dirname(sys.executable) + ":/usr/local/bin:/usr/bin:/bin",
           "LANG": "C.UTF-8", "PYTHONDONTWRITEBYTECODE": "1", **env}
    if sandboxed:
        program = bwrap()
        if program is None:
            raise SandboxUnavailable("no sandbox here: grading runs each submission in bubblewrap "
                                     "(apt-get install bubblewrap, with user namespaces enabled); "
                                     "--unsandboxed grades without one, where every submission "
                                     "can read and change the teacher's files")
        argv = command(argv, exchange, readable, overlays, program, limits.disk_bytes,
                       {**env, "HOME": HOME})
        cwd, run_env = None, {"PATH": env["PATH"]}
    else:
        home = str(exchange / "home")
        os.makedirs(home, exist_ok=True)
        cwd, run_env = home, {**env, "HOME": home}
    t0 = time.monotonic()
    with tempfile.TemporaryFile() as err:  # the submission's own stderr, capped by its file limit
        group = _process_cgroup(limits.processes)
        p = subprocess.Popen(_limited(argv, limits, group), cwd=cwd, env=run_env,
                             stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=err,
                             start_new_session=True)
        try:
            code = p.wait(timeout=limits.notebook_s)
        except subprocess.TimeoutExpired:
            code = None
        finally:
            try:
                os.killpg(p.pid, signal.SIGKILL)  # bubblewrap's namespace goes with it
            except ProcessLookupError:
                pass
            p.kill()
            p.wait()
            _remove(group)  # and any process that left the session
        err.seek(max(0, err.seek(0, os.SEEK_END) - 4096))
        text = err.read().decode(errors="replace")
    return Outcome(code, time.monotonic() - t0, "\n".join(text.strip().splitlines()[-6:]))
