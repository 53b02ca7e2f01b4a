"""``python -m it2p_lite time-lessons``: run every lesson top to bottom as CI does (fast mode,
``IT2P_FAST=1``), from an empty disk cache by default, and print how long each took: the wall
time and the CPU time of its kernel. The README's lesson budget table comes from here."""
from __future__ import annotations

import argparse
import os
import resource
import tempfile
import time
from pathlib import Path


def time_lesson(path: Path, cache: Path, fast: bool = True) -> dict:
    """Wall and kernel CPU seconds of one notebook, executed in a kernel of its own."""
    import nbformat
    from nbclient import NotebookClient
    nb = nbformat.read(path, as_version=4)
    env = {"IT2P_FAST": "1" if fast else "0", "IT2P_CACHE": str(cache)}
    saved = {k: os.environ.get(k) for k in env}
    os.environ.update(env)
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    try:
        NotebookClient(nb, timeout=1800, kernel_name="python3",
                       resources={"metadata": {"path": str(path.parent)}}).execute()
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime + after.ru_stime) - (before.ru_utime + before.ru_stime)
    return {"lesson": path.stem, "wall_s": round(time.perf_counter() - t0, 1), "cpu_s": round(cpu, 1)}


def add_arguments(p) -> None:
    p.add_argument("--source", default="notebooks")
    p.add_argument("--lessons", nargs="*", default=None, metavar="NN")
    p.add_argument("--full", action="store_true", help="full mode instead of fast mode")
    p.add_argument("--shared-cache", dest="empty_cache", action="store_false",
                   help="one cache for all lessons (default: each from an empty cache)")
    p.add_argument("--cache", default=None, help=argparse.SUPPRESS)


def main(args) -> int:
    from .assignments import lessons
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for path in lessons(args.source):
            if args.lessons and not any(path.stem.startswith(f"{k}_") for k in args.lessons):
                continue
            cache = Path(tmp) / path.stem if args.empty_cache else Path(args.cache or tmp)
            rows.append(time_lesson(path, cache, fast=not args.full))
            r = rows[-1]
            print(f"{r['lesson']:22s} {r['wall_s']:7.1f} s wall {r['cpu_s']:7.1f} s CPU", flush=True)
    mode = "full" if args.full else "fast"
    print(f"| lesson | wall (s) | kernel CPU (s) |  ({mode} mode, "
          f"{'an empty cache each' if args.empty_cache else 'one shared cache'}, {os.cpu_count()} cores)")
    print("|---|---|---|")
    for r in rows:
        print(f"| {r['lesson']} | {r['wall_s']:.0f} | {r['cpu_s']:.0f} |")
    return 0
