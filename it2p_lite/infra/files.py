"""What a path names, in words (past the paper): a program refuses a path that is not a
regular file, a folder, a named pipe, a device, a socket or a loop of links, in one line,
instead of blocking on it or reporting it as missing.
"""
from __future__ import annotations

import errno
import hashlib
import fcntl
import os
import stat
from contextlib import contextmanager
from pathlib import Path


def not_a_file(path) -> str | None:
    """None when ``path`` is a regular file (links followed); else what it is, as the end
    of a sentence: "is missing", "is a folder", "is a named pipe (FIFO)", ..."""
    try:
        st = os.stat(path)
    except FileNotFoundError:
        return "is a broken symbolic link" if os.path.islink(path) else "is missing"
    except OSError as e:
        if e.errno == errno.ELOOP:
            return "is a loop of symbolic links"
        return f"cannot be looked at ({e.strerror})"
    return None if stat.S_ISREG(st.st_mode) else _kind(st.st_mode)


class NotAFileError(OSError):
    """A path opened for reading that is not a regular file; ``strerror`` says what it is."""


def _kind(mode: int) -> str:
    if stat.S_ISDIR(mode):
        return "is a folder"
    if stat.S_ISFIFO(mode):
        return "is a named pipe (FIFO), not a file"
    if stat.S_ISCHR(mode) or stat.S_ISBLK(mode):
        return "is a device, not a file"
    if stat.S_ISSOCK(mode):
        return "is a socket, not a file"
    return "is not a regular file"


def open_regular(path):
    """``path`` opened for reading in binary, if it is a regular file (links followed); else
    :class:`NotAFileError` saying what it is. The check is made on the open file, and a named
    pipe is opened without waiting for a writer, so nothing blocks and nothing can be swapped
    in between; other errors are the ``OSError`` of ``open``."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC)
    except OSError as e:
        if e.errno in (errno.ELOOP, errno.ENXIO):  # a loop of links; a socket
            raise NotAFileError(e.errno, not_a_file(path) or "is not a regular file",
                                os.fspath(path)) from None
        raise
    try:
        mode = os.fstat(fd).st_mode
        if not stat.S_ISREG(mode):
            raise NotAFileError(errno.EINVAL, _kind(mode), os.fspath(path))
        os.set_blocking(fd, True)
        return os.fdopen(fd, "rb")
    except BaseException:
        os.close(fd)
        raise


def read_regular(path) -> bytes:
    """The bytes of a regular file (:func:`open_regular`)."""
    with open_regular(path) as f:
        return f.read()


def open_locked(path, flags: int, wait: bool = True) -> int:
    """``os.open(path, flags)`` locked (exclusive ``flock``): the descriptor, once the file
    locked is still the one of that name (a holder that lets go may remove or rename it; then
    the new one is opened). With ``wait=False`` a lock another process holds raises
    ``BlockingIOError`` at once."""
    while True:
        fd = os.open(path, flags | os.O_CLOEXEC, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX if wait else fcntl.LOCK_EX | fcntl.LOCK_NB)
            st, now = os.fstat(fd), os.stat(path)
            if (st.st_dev, st.st_ino) == (now.st_dev, now.st_ino):
                return fd
        except FileNotFoundError:
            pass  # removed as its holder let go: take a new one
        except BaseException:
            os.close(fd)
            raise
        os.close(fd)


@contextmanager
def held_lock(lock_path, wait: bool = True):
    """Hold the lock file ``lock_path`` (:func:`open_locked`) while the block runs, then
    remove it: no lock file is left behind, and two processes never both hold it."""
    fd = open_locked(lock_path, os.O_WRONLY | os.O_CREAT | os.O_APPEND, wait)
    try:
        yield
    finally:
        try:
            os.unlink(lock_path)
        except OSError:
            pass
        os.close(fd)  # lets the lock go


def file_sha256(path: str | os.PathLike) -> str:
    """Hex sha256 digest of a file (used for the dataset and the shipped weights)."""
    h = hashlib.sha256()
    with open_regular(path) as f:  # a named pipe or a device raises NotAFileError, not a hang
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def hash_folder(h, root: str | os.PathLike, skip: tuple[str, ...] = ()) -> None:
    """Feed every file under ``root`` to the hash ``h`` in path order: its path relative to
    ``root``, its size and its bytes (files inside a folder named in ``skip`` left out)."""
    root = Path(root)
    for f in sorted(root.rglob("*")):
        rel = f.relative_to(root)
        if f.is_file() and not any(part in skip for part in rel.parts):
            h.update(f"{rel.as_posix()}:{f.stat().st_size};".encode())
            h.update(f.read_bytes())
