"""``python -m it2p_lite fetch-data``: download the dataset from the authors' public
repository (``hiddenmaze/InteractivePickup``, folder ``data/``), checking every file
against the sha256 digests committed in ``dataset_sha256.txt``.

A file is written to ``NAME.part`` (resumed if a partial one exists; started over if the
server cannot resume it), verified, then renamed: the final name never holds a half-written
or altered file. It touches the network only when allowed: ``offline=True`` (or
``IT2P_OFFLINE`` set, which the tests do) refuses any address but a local one.
"""
from __future__ import annotations

import argparse
import os
import urllib.error
import urllib.request
from pathlib import Path

from tqdm import tqdm

from .. import data as D
from .. import settings
from ..infra.files import file_sha256
from ..infra.printable import printable

UPSTREAM = "https://raw.githubusercontent.com/hiddenmaze/InteractivePickup/master/data/"
DIGESTS = D.DIGESTS


class FetchError(RuntimeError):
    """A download failed or a file's digest differs from the committed list."""


def expected_files() -> dict[str, str]:
    """{relative path: sha256} of every upstream data file the course uses."""
    return D.dataset_digests()


def offline_by_default() -> bool:
    """True when ``IT2P_OFFLINE`` is set (not empty, not 0): no download from the internet."""
    return settings.offline()


def _is_local(base: str) -> bool:
    return base.startswith("file:") or "://127.0.0.1" in base or "://localhost" in base


def _download(url: str, part: Path, timeout: float) -> None:
    """Append the rest of ``url`` to ``part`` (a Range request; all of it when there is no
    part, or the server sends the whole file). A part the server cannot resume (HTTP 416:
    it is as long as the file or longer, so not a prefix of it) is dropped and the whole
    file fetched again."""
    have = part.stat().st_size if part.exists() else 0
    req = urllib.request.Request(url)
    if have and not url.startswith("file:"):
        req.add_header("Range", f"bytes={have}-")
    try:
        resp = urllib.request.urlopen(req, timeout=timeout)
    except urllib.error.HTTPError as e:
        if e.code != 416 or not have:
            raise
        e.close()
        part.unlink()
        return _download(url, part, timeout)
    with resp:
        status = getattr(resp, "status", None) or 200
        with open(part, "ab" if have and status == 206 else "wb") as f:
            for chunk in iter(lambda: resp.read(1 << 16), b""):
                f.write(chunk)


def fetch_file(url: str, dest: Path, digest: str, timeout: float = 30.0) -> bool:
    """Download ``url`` to ``dest`` unless it is already there with the right digest.
    Returns True if something was downloaded."""
    if dest.exists() and file_sha256(dest) == digest:
        return False
    dest.parent.mkdir(parents=True, exist_ok=True)
    part = dest.with_name(dest.name + ".part")
    if not (part.exists() and file_sha256(part) == digest):  # else: complete, not yet renamed
        try:
            _download(url, part, timeout)
        except OSError as e:
            raise FetchError(f"{url}: download failed ({e}); run fetch-data again to resume") from None
    got = file_sha256(part)
    if got != digest:
        part.unlink()
        raise FetchError(f"{url}: sha256 {got[:12]}... differs from the expected "
                         f"{digest[:12]}...; the file was not kept")
    os.replace(part, dest)
    return True


def fetch_data(root: str | os.PathLike, base: str = UPSTREAM, progress: bool = True,
               only: list[str] | None = None, offline: bool | None = None) -> int:
    """Download every expected file into ``root``; returns how many were fetched.
    ``offline`` (default: ``offline_by_default()``) allows local sources only."""
    offline = offline_by_default() if offline is None else offline
    if offline and not _is_local(base):
        raise FetchError("fetch-data does not touch the network when offline (IT2P_OFFLINE is "
                         "set or --offline given)")
    root = Path(root)
    files = expected_files()
    names = only if only is not None else sorted(files)
    n = 0
    for rel in tqdm(names, desc="fetch-data", disable=not progress, unit="file"):
        if rel not in files:
            raise FetchError(f"{rel} is not a file of the dataset")
        n += fetch_file(base.rstrip("/") + "/" + rel, root / rel, files[rel])
    return n


def add_arguments(p) -> None:
    p.add_argument("--root", default=str(Path("data") / "it2p-baxter"))
    p.add_argument("--offline", action="store_true",
                   help="refuse every non-local address (also when IT2P_OFFLINE is set)")
    p.add_argument("--base", default=None, help=argparse.SUPPRESS)
    p.add_argument("--no-progress", action="store_true")


def main(args) -> int:
    n = fetch_data(args.root, base=args.base or UPSTREAM, progress=not args.no_progress,
                   offline=True if args.offline else None)
    print(f"{printable(args.root)}: {n} files downloaded, all digests match")
    return 0
