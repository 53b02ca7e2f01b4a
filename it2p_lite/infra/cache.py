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
- ``remember`` keeps one small result (a training run's history, say) under everything it
  depends on (``package_digest``: the package's own files), computed once even when several
  processes ask for it at the same time (a lesson graded for a class).
"""
from __future__ import annotations

import hashlib
import io
import json
import os
import tempfile
import warnings
from contextlib import ExitStack, contextmanager
from pathlib import Path

import torch

from .. import settings
from .files import hash_folder, held_lock, open_regular, read_regular

FORMAT = 3  #: bump when what an entry holds changes (3: each entry's digest)


def cache_dir() -> Path:
    """The cache's folder: ``IT2P_CACHE`` if set, else ``~/.cache/it2p-lite``."""
    return settings.cache_folder()


def model_digest(model: torch.nn.Module) -> str:
    """sha256 of a network's state (names, shapes, dtypes and values of every tensor)."""
    h = hashlib.sha256()
    for name, t in model.state_dict().items():
        h.update(f"{name}:".encode())
        _hash_tensor(h, t)
    return h.hexdigest()


def _hash_tensor(h, t: torch.Tensor) -> None:
    """Feed a tensor's shape, dtype and bytes to the hash ``h``."""
    t = t.detach().cpu().contiguous()
    h.update(f"{tuple(t.shape)}:{t.dtype};".encode())
    h.update(t.reshape(-1).view(torch.uint8).numpy().tobytes() if t.numel() else b"")


def package_digest() -> str:
    """sha256 of this package's own files (code and shipped weights; not ``__pycache__``):
    what a result of its code depends on, so that any change to it is a new entry."""
    h = hashlib.sha256()
    hash_folder(h, Path(__file__).resolve().parents[1], skip=("__pycache__",))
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


class CacheWarning(UserWarning):
    """The cache could not be written (a full disk, a read-only folder) or held entries that
    failed their digest: the work goes on without them."""


def entry_digest(image: str, command: str, a: torch.Tensor, b: torch.Tensor) -> str:
    """sha256 of an entry: its key and both tensors' shapes, dtypes and bytes. Kept beside
    the entry and checked on read, so a value replaced in the file is recomputed, not used."""
    h = hashlib.sha256(f"{image}|{command}|".encode())
    for t in (a, b):
        _hash_tensor(h, t)
    return h.hexdigest()


def read(path: Path, names: tuple[str, str]) -> dict:
    """{(image digest, command): (tensor, tensor)} of a cache file; {} when there is none
    or it cannot be read (cut short, another format): its entries are then recomputed. An
    entry whose digest (:func:`entry_digest`) does not match is left out, with a warning."""
    return {k: (a, b) for k, (a, b, _) in _checked_entries(Path(path), names).items()}


def _checked_entries(path: Path, names: tuple[str, str]) -> dict:
    """{(image digest, command): (tensor, tensor, its digest)} of the entries whose digest
    matches (``read``'s, with the digests, so that ``write`` need not hash them again)."""
    if not path.exists():
        return {}
    try:
        with open_regular(path) as f:
            saved = torch.load(f, weights_only=True)
        rows = zip(saved["images"], saved["commands"], saved[names[0]], saved[names[1]],
                   saved["digests"], strict=True)
        out, bad = {}, 0
        for d, c, a, b, digest in rows:
            if digest == entry_digest(d, c, a, b):
                out[(d, c)] = (a, b, digest)
            else:
                bad += 1
    except Exception:  # noqa: BLE001 - any damage means: recompute
        return {}
    if bad:
        warnings.warn(f"{path}: {bad} cache entr{'y' if bad == 1 else 'ies'} did not match "
                      "their digest; recomputed", CacheWarning, stacklevel=3)
    return out


@contextmanager
def _locked(path: Path, required: bool = True):
    """Hold ``path``'s lock file (exclusive; removed when let go, ``files.held_lock``) and
    yield True; with ``required=False``, where the folder cannot be written, yield False and
    hold nothing."""
    with ExitStack() as stack:
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            stack.enter_context(held_lock(path.with_name(path.name + ".lock")))
        except OSError:
            if required:
                raise
            yield False
            return
        yield True


def _replace(path: Path, mode: str, dump) -> None:
    """``dump(f)`` into a temporary file beside ``path``, synced, then renamed over it."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name + ".", suffix=".tmp")
    try:
        with os.fdopen(fd, mode) as f:
            dump(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write(path: Path, entries: dict, names: tuple[str, str]) -> bool:
    """Add ``entries`` to the cache file: under its lock, merged with what the file holds
    now (another process may have added some), written to a temporary name and renamed.
    Where it cannot be written (a full disk, a read-only folder) a :class:`CacheWarning`
    says so and nothing is left behind; returns whether the entries were kept."""
    path = Path(path)
    try:
        with _locked(path):
            new = {k: (a, b, entry_digest(*k, a, b)) for k, (a, b) in entries.items()}
            items = sorted({**_checked_entries(path, names), **new}.items())
            data = {"images": [k[0] for k, _ in items], "commands": [k[1] for k, _ in items],
                    names[0]: [v[0] for _, v in items], names[1]: [v[1] for _, v in items],
                    "digests": [v[2] for _, v in items]}
            buf = io.BytesIO()  # torch.save on a full disk raises RuntimeError, a write OSError
            torch.save(data, buf)
            _replace(path, "wb", lambda f: f.write(buf.getbuffer()))
        return True
    except OSError as e:
        warnings.warn(f"{path}: cannot write the cache ({e.strerror}); going on without it "
                      "(set IT2P_CACHE to a writable folder to keep it)", CacheWarning, stacklevel=2)
        return False


def remember(kind: str, depends_on: dict, compute):
    """``compute()``'s value, kept as JSON in the cache folder under ``kind`` and what it
    ``depends_on`` (JSON too: settings, digests, versions), and read from there when asked
    again. It is computed once, also when several processes ask at the same time: the first
    computes under the entry's lock, the others wait and then read its file. The value comes
    back as JSON gives it (a tuple as a list), the first time as well. A file that cannot be
    read is computed again; where the folder cannot be written the value is computed and
    returned, not kept."""
    key = hashlib.sha256(json.dumps([FORMAT, kind, depends_on], sort_keys=True).encode()).hexdigest()
    path = cache_dir() / f"{kind}-v{FORMAT}-{key[:16]}.json"
    found = _read_json(path)
    if found is not None:
        return found[0]
    with _locked(path, required=False) as locked:
        found = _read_json(path) if locked else None  # computed by another while we waited?
        if found is not None:
            return found[0]
        value = json.loads(json.dumps(compute()))  # as a later read will give it
        if locked:
            _write_json(path, {"kind": kind, "depends_on": depends_on, "value": value})
        return value


def _read_json(path: Path):
    """(value,) of a ``remember`` file, or None when there is none or it is damaged."""
    try:
        return (json.loads(read_regular(path).decode("utf-8"))["value"],)
    except (OSError, ValueError, KeyError, TypeError):
        return None


def _write_json(path: Path, data: dict) -> None:
    """``data`` as the file ``path`` (atomically); a full or read-only disk leaves no file
    (``remember`` still returns the value)."""
    try:
        _replace(path, "w", lambda f: f.write(json.dumps(data)))
    except OSError as e:
        warnings.warn(f"{path}: cannot write the cache ({e.strerror}); the result is not kept",
                      CacheWarning, stacklevel=3)
