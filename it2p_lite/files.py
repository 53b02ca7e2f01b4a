"""What a path names, in words (past the paper): a program refuses a path that is not a
regular file, a folder, a named pipe, a device, a socket or a loop of links, in one line,
instead of blocking on it or reporting it as missing.
"""
from __future__ import annotations

import errno
import os
import stat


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
    mode = st.st_mode
    if stat.S_ISREG(mode):
        return None
    if stat.S_ISDIR(mode):
        return "is a folder"
    if stat.S_ISFIFO(mode):
        return "is a named pipe (FIFO), not a file"
    if stat.S_ISCHR(mode) or stat.S_ISBLK(mode):
        return "is a device, not a file"
    if stat.S_ISSOCK(mode):
        return "is a socket, not a file"
    return "is not a regular file"
