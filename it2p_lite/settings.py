"""Every setting the package reads from the environment, in one place (past the paper; no
module but this one reads an ``IT2P_*`` variable, ``tests/test_settings.py`` checks it).
It imports nothing of the package and no torch, so any module may ask it.

The variables, each also in ``docs/design.md``'s table (``VARIABLES``):
"""
from __future__ import annotations

import functools
import inspect
import os
from contextlib import contextmanager
from pathlib import Path

#: name -> what it sets (and its default). docs/design.md has the same table.
VARIABLES = {
    "IT2P_DATA": "the dataset folder (default: `data/it2p-baxter/`, then those beside a checkout)",
    "IT2P_CACHE": "the disk cache's folder (default: `~/.cache/it2p-lite`)",
    "IT2P_FAST": "fast mode, the lessons' training loops shrunk (CI sets it; empty or 0: off)",
    "IT2P_THREADS": "torch threads of the lessons, the tests and the commands (default: 2)",
    "IT2P_OFFLINE": "`fetch-data` refuses every non-local address (the tests set it; empty or 0: off)",
}
__doc__ += "".join(f"\n- ``{k}``: {v.replace('`', '``')}" for k, v in VARIABLES.items()) + "\n"

THREADS = 2  #: torch threads of the lessons and the tests (the 2 cores of the course's laptop)


def _on(name: str) -> bool:
    return os.environ.get(name, "") not in ("", "0")


def data_folder() -> Path | None:
    """``IT2P_DATA`` as a path, or None when it is not set (``data.find_data_root`` then
    looks in the default places)."""
    value = os.environ.get("IT2P_DATA")
    return Path(value) if value else None


def cache_folder() -> Path:
    """The disk cache's folder: ``IT2P_CACHE`` if set, else ``~/.cache/it2p-lite``."""
    return Path(os.environ.get("IT2P_CACHE") or Path.home() / ".cache" / "it2p-lite")


def fast_mode() -> bool:
    """True when ``IT2P_FAST`` is set (CI and quick runs): loops shrink."""
    return _on("IT2P_FAST")


def offline() -> bool:
    """True when ``IT2P_OFFLINE`` is set: no download from the internet."""
    return _on("IT2P_OFFLINE")


def lesson_threads() -> int:
    """The torch threads a lesson, the test suite or a command uses: ``IT2P_THREADS`` when
    set (``grade --jobs N`` sets it to cores / N for the kernels it starts), else ``THREADS``."""
    value = os.environ.get("IT2P_THREADS", "").strip()
    if not value:
        return THREADS
    if not value.isdigit() or int(value) < 1:
        raise ValueError(f"IT2P_THREADS must be a whole number of at least 1, got {value!r}")
    return int(value)


def threads_set() -> str | None:
    """``IT2P_THREADS`` as the user set it, or None: whether a program may choose its own."""
    return os.environ.get("IT2P_THREADS") or None


def passed_on(*names: str) -> dict[str, str]:
    """{name: value} of those of ``names`` that are set: what a child process inherits."""
    unknown = [n for n in names if n not in VARIABLES]
    if unknown:
        raise ValueError(f"not a setting of the package: {', '.join(unknown)}")
    return {n: os.environ[n] for n in names if n in os.environ}


@contextmanager
def torch_threads(n: int | None = None):
    """torch's threads set to ``n`` (default :func:`lesson_threads`) while the block runs,
    and the caller's number given back after it: the one way the package sets them."""
    import torch  # here, not at the top: this module loads no torch until asked to

    before = torch.get_num_threads()
    torch.set_num_threads(n or lesson_threads())
    try:
        yield
    finally:
        torch.set_num_threads(before)


def on_threads(parameter: str = "threads"):
    """A function decorated so that it runs under :func:`torch_threads` of its argument
    ``parameter`` (``bench``'s measurements: ``threads=2``), the caller's threads kept."""
    def decorate(fn):
        signature = inspect.signature(fn)

        @functools.wraps(fn)
        def run(*args, **kwargs):
            bound = signature.bind(*args, **kwargs)
            bound.apply_defaults()
            with torch_threads(bound.arguments[parameter]):
                return fn(*args, **kwargs)
        return run
    return decorate
