"""The one disk cache: tensors computed from the shipped networks (M_p and M_u of many
commands, the grounded chooser's features), kept between runs because they take minutes.

- Its folder is chosen here only: ``IT2P_CACHE``, else ``~/.cache/it2p-lite``.
- A file's name holds what its entries depend on: a kind, the format version and the
  digests of the networks (``model_digest``) and settings that made them, so a retrained
  network never meets stale entries.
- An entry's key is (image digest, command): the same command on another image file,
  another dataset's image 15 say, is another entry.
- Writes go to a temporary file that is renamed over the old one, under a lock that
  also merges what another process wrote meanwhile: two processes filling one cache keep
  both's entries. A file that cannot be read counts as empty and is rewritten.
"""
from __future__ import annotations

import fcntl
import hashlib
import os
import tempfile
from contextlib import contextmanager
from pathlib import Path

import torch

FORMAT = 2  #: bump when what an entry holds changes


def cache_dir() -> Path:
    """The cache's folder: ``IT2P_CACHE`` if set, else ``~/.cache/it2p-lite``."""
    return Path(os.environ.get("IT2P_CACHE") or Path.home() / ".cache" / "it2p-lite")


def model_digest(model: torch.nn.Module) -> str:
    """sha256 of a network's state (names, shapes, dtypes and values of every tensor)."""
    h = hashlib.sha256()
    for name, t in model.state_dict().items():
        t = t.detach().cpu().contiguous()
        h.update(f"{name}:{tuple(t.shape)}:{t.dtype};".encode())
        h.update(t.reshape(-1).view(torch.uint8).numpy().tobytes() if t.numel() else b"")
    return h.hexdigest()


def image_digest(image) -> str:
    """sha1 of an image array's bytes and shape: what a cache entry's image is."""
    import numpy as np
    a = np.ascontiguousarray(image)
    return hashlib.sha1(f"{a.shape}{a.dtype}".encode() + a.tobytes()).hexdigest()


def cache_path(kind: str, *depends_on: str) -> Path:
    """The file of ``kind`` whose entries were made by ``depends_on`` (digests, settings)."""
    key = hashlib.sha256("|".join([str(FORMAT), kind, *map(str, depends_on)]).encode()).hexdigest()
    return cache_dir() / f"{kind}-v{FORMAT}-{key[:16]}.pt"


def read(path: Path, names: tuple[str, str]) -> dict:
    """{(image digest, command): (tensor, tensor)} of a cache file; {} when there is none
    or it cannot be read (cut short, another format): its entries are then recomputed."""
    path = Path(path)
    if not path.exists():
        return {}
    try:
        saved = torch.load(path, weights_only=True)
        return {(d, c): (a, b) for d, c, a, b in
                zip(saved["images"], saved["commands"], saved[names[0]], saved[names[1]], strict=True)}
    except Exception:  # noqa: BLE001 - any damage means: recompute
        return {}


@contextmanager
def _locked(path: Path):
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path.with_name(path.name + ".lock"), "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)


def write(path: Path, entries: dict, names: tuple[str, str]) -> None:
    """Add ``entries`` to the cache file: under its lock, merged with what the file holds
    now (another process may have added some), written to a temporary name and renamed."""
    path = Path(path)
    with _locked(path):
        merged = {**read(path, names), **entries}
        items = sorted(merged.items())
        data = {"images": [k[0] for k, _ in items], "commands": [k[1] for k, _ in items],
                names[0]: [v[0] for _, v in items], names[1]: [v[1] for _, v in items]}
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name + ".", suffix=".tmp")
        try:
            with os.fdopen(fd, "wb") as f:
                torch.save(data, f)
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
