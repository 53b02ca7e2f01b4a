"""The shipped, trained networks: ``load_t2p()``, ``load_baseline()``, ``load_qgn()`` (and
``load_network(name, build)`` for any other, e.g. the grounded chooser of lesson 07) read
``it2p_lite/weights/*.pt`` after checking each file's sha256 against the manifest, with
``torch.load(weights_only=True)`` so a file can hold tensors only, never code.

The manifest is checked too: each entry's ``model_config`` (the network's sizes and
dropout) must have exactly ``ModelConfig``'s keys and values of their kinds, and its
``model_config_sha256``, so a hand-edited size or dropout is refused, not used.

Every call returns a new network: a caller that changes its copy (trains it, swaps a layer)
changes no one else's. The verified tensors are read from disk once per file version."""
from __future__ import annotations

import hashlib
import io
import json
import math
from dataclasses import fields
from pathlib import Path

import torch

from .baseline import Baseline
from .infra.files import file_sha256 as sha256  # noqa: F401 - the package's one file digest
from .infra.files import not_a_file, read_regular
from .hourglass import ModelConfig, Text2Pickup
from .questions import QuestionGenerationNet

WEIGHTS_DIR = Path(__file__).resolve().parent / "weights"
MANIFEST = WEIGHTS_DIR / "manifest.json"


class WeightsError(RuntimeError):
    """A shipped weight file is missing, altered or truncated."""


def manifest(directory: Path | None = None) -> dict:
    """The manifest of shipped weights: name -> file, sha256, command, seed, accuracy, ...,
    each entry checked (:func:`check_entry`)."""
    path = Path(directory or WEIGHTS_DIR) / "manifest.json"
    if not path.exists():
        raise WeightsError(f"{path} is missing: train with `python -m it2p_lite train t2p`")
    try:
        entries = json.loads(read_regular(path).decode("utf-8"))
    except (OSError, UnicodeDecodeError) as e:
        raise WeightsError(f"{path}: cannot be read ({e})") from None
    except json.JSONDecodeError as e:
        raise WeightsError(f"{path}: not valid JSON ({e.msg}: line {e.lineno} column "
                           f"{e.colno}); truncated or edited by hand?") from None
    if not isinstance(entries, dict):
        raise WeightsError(f"{path}: expected an object of named weights, got a "
                           f"{type(entries).__name__}")
    for name, entry in entries.items():
        check_entry(entry, f"{path}: {name}")
    return entries


MODEL_CONFIG_KEYS = tuple(f.name for f in fields(ModelConfig))


def _json_digest(value) -> str:
    """sha256 of ``value``'s canonical JSON (sorted keys, no spaces)."""
    text = json.dumps(value, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()


def model_config_digest(model_config: dict) -> str:
    """The sha256 a manifest records for a ``model_config`` (its canonical JSON)."""
    return _json_digest(model_config)


def record_digest(record: dict) -> str:
    """The sha256 a calibrated record (a threshold) carries of itself: that of its canonical
    JSON without its own ``sha256`` key. A hand-edited value no longer matches it."""
    return _json_digest({k: v for k, v in record.items() if k != "sha256"})


def with_digest(record: dict) -> dict:
    """``record`` with its ``sha256`` (:func:`record_digest`), as ``calibrate`` writes it."""
    return {**record, "sha256": record_digest(record)}


def _check_digest(record: dict, where: str, how: str) -> None:
    if record.get("sha256") != record_digest(record):
        missing = "sha256" not in record
        raise WeightsError(f"{where} {'has no sha256' if missing else 'is not the one calibrate wrote (its sha256 differs)'}"
                           f"{': written before thresholds carried one' if missing else ': edited by hand?'} "
                           f"Run `{how}`")


def _is_int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_number(v) -> bool:
    return (_is_int(v) or isinstance(v, float)) and math.isfinite(v)


def check_entry(entry, where: str) -> None:
    """Raise :class:`WeightsError` (``where``: "MANIFEST: NAME") unless a manifest entry
    names its file and sha256, and its model_config holds ModelConfig's keys with values
    of their kinds and matches its model_config_sha256."""
    if not isinstance(entry, dict):
        raise WeightsError(f"{where}: expected an object, got a {type(entry).__name__}")
    file, digest = entry.get("file"), entry.get("sha256")
    if not isinstance(file, str) or not file or Path(file).name != file:
        raise WeightsError(f"{where}.file must be a file name in the manifest's folder, got {file!r}")
    if not isinstance(digest, str) or len(digest) != 64 or digest.strip("0123456789abcdef"):
        raise WeightsError(f"{where}.sha256 must be 64 hex digits, got {str(digest)[:70]!r}")
    if "act_threshold" in entry:
        _check_act_threshold(entry["act_threshold"], f"{where}.act_threshold")
    if "model_config" not in entry:
        return
    config = entry["model_config"]
    if not isinstance(config, dict):
        raise WeightsError(f"{where}.model_config must be an object, got {type(config).__name__}")
    unknown = [k for k in config if k not in MODEL_CONFIG_KEYS]
    if unknown:
        raise WeightsError(f"{where}.model_config: unknown key {unknown[0]!r} (known: "
                           f"{', '.join(MODEL_CONFIG_KEYS)})")
    missing = [k for k in MODEL_CONFIG_KEYS if k not in config]
    if missing:
        raise WeightsError(f"{where}.model_config lacks {', '.join(missing)}")
    for key, value in config.items():
        if key == "dropout":
            if not (_is_number(value) and 0 <= value < 1):
                raise WeightsError(f"{where}.model_config.dropout must be a number in [0, 1), "
                                   f"got {value!r}")
        elif key == "film":
            if not isinstance(value, bool):
                raise WeightsError(f"{where}.model_config.film must be true or false, got {value!r}")
        elif not (_is_int(value) and value >= 1):
            raise WeightsError(f"{where}.model_config.{key} must be a whole number of at least "
                               f"1, got {value!r}")
    recorded = entry.get("model_config_sha256")
    if recorded is None:
        raise WeightsError(f"{where}: no model_config_sha256 beside its model_config (a "
                           "manifest from before it was recorded: ship the weights again)")
    if recorded != model_config_digest(config):
        raise WeightsError(f"{where}.model_config is not the one its weights were shipped "
                           "with (its sha256 differs from model_config_sha256): edited by hand?")


def _check_act_threshold(t, where: str) -> None:
    if not isinstance(t, dict):
        raise WeightsError(f"{where} must be an object, got {type(t).__name__}")
    if not (_is_number(t.get("level")) and 0 < t["level"] < 1):
        raise WeightsError(f"{where}.level must be a number in (0, 1), got {t.get('level')!r}")
    if not _is_number(t.get("tau")):
        raise WeightsError(f"{where}.tau must be a finite number, got {t.get('tau')!r}")
    _check_digest(t, where, "python -m it2p_lite calibrate")


_VERIFIED: dict = {}  # (path, size, mtime) -> checkpoint, read and checked once


def load_state(name: str, directory: Path | None = None) -> tuple[dict, dict]:
    """(entry of the manifest, checkpoint dict) for shipped weights ``name``, verified."""
    directory = Path(directory or WEIGHTS_DIR)
    entries = manifest(directory)
    if name not in entries:
        raise WeightsError(f"no weights named {name!r} in the manifest (have: {', '.join(entries)})")
    entry = entries[name]
    path = directory / entry["file"]
    problem = not_a_file(path)
    if problem == "is missing":
        raise WeightsError(f"{path} is missing")
    if problem is not None:  # a folder, a FIFO (reading it would block), a device, a loop
        raise WeightsError(f"{path}: {problem}, not a weights file" if problem == "is a folder"
                           else f"{path}: {problem}")
    st = path.stat()
    key = (str(path.resolve()), st.st_size, st.st_mtime_ns, entry["sha256"])
    if key in _VERIFIED:
        return entry, _VERIFIED[key]
    try:
        data = read_regular(path)  # read once: the bytes checked are the bytes loaded
    except OSError as e:
        raise WeightsError(f"{path}: {e.strerror}") from None
    digest = hashlib.sha256(data).hexdigest()
    if digest != entry["sha256"]:
        raise WeightsError(f"{path}: sha256 {digest[:12]}... does not match the manifest's "
                           f"{entry['sha256'][:12]}... (altered or truncated file)")
    try:
        ck = torch.load(io.BytesIO(data), weights_only=True, map_location="cpu")
    except Exception as e:  # noqa: BLE001 - any unpickling failure means a bad file
        raise WeightsError(f"{path}: cannot be read as weights ({type(e).__name__}: {e})") from None
    _VERIFIED[key] = ck
    return entry, ck


def load_network(name: str, build, directory: Path | None = None):
    """A shipped network: ``build(manifest entry)`` makes it, the verified weights fill it
    (copied: the returned network shares no tensor with any other), in eval mode."""
    entry, ck = load_state(name, directory)
    model = build(entry)
    try:
        model.load_state_dict(ck["state_dict"])
    except (KeyError, TypeError, RuntimeError) as e:
        where = Path(directory or WEIGHTS_DIR) / entry["file"]
        raise WeightsError(f"{where}: does not fit the network {name!r} of the manifest "
                           f"({str(e).splitlines()[0][:160]})") from None
    return model.eval()


def load_t2p(name: str = "t2p", directory: Path | None = None) -> Text2Pickup:
    """The shipped Text2Pickup network, in eval mode."""
    model = load_network(name, lambda entry: Text2Pickup(ModelConfig(**entry["model_config"])),
                         directory)
    # channels-last convolutions are ~20% faster on CPU for the MC batch
    return model.to(memory_format=torch.channels_last)


def load_baseline(name: str = "baseline", directory: Path | None = None) -> Baseline:
    """The shipped baseline network, in eval mode."""
    return load_network(name, lambda entry: Baseline(entry["model_config"]["input_size"]), directory)


def load_qgn(name: str = "qgn", directory: Path | None = None) -> QuestionGenerationNet:
    """The shipped question network F_Q, in eval mode."""
    return load_network(name, lambda _entry: QuestionGenerationNet(), directory)


def act_threshold(name: str = "chooser", directory: Path | None = None) -> dict:
    """The ask-or-act threshold calibrated for the shipped chooser ``name``:
    ``{"level", "tau", "calibration_commands"}`` (written by ``python -m it2p_lite calibrate``)."""
    entries = manifest(directory)
    if name not in entries or "act_threshold" not in entries[name]:
        raise WeightsError(f"the shipped {name!r} has no calibrated ask-or-act threshold: run "
                           "`python -m it2p_lite calibrate`")
    t = entries[name]["act_threshold"]
    made_by = {"t2p_sha256": entries.get("t2p", {}).get("sha256"), f"{name}_sha256": entries[name]["sha256"]}
    for key, digest in made_by.items():
        if t.get(key) != digest:
            raise WeightsError(f"{Path(directory or WEIGHTS_DIR) / 'manifest.json'}: {name}."
                               f"act_threshold was calibrated with another {key[:-7]} ({key} "
                               "differs from the manifest's): run `python -m it2p_lite calibrate`")
    return dict(t)


REFUSAL = "refusal.json"  #: the impossible-command threshold, beside the manifest


def refusal_threshold(directory: Path | None = None) -> dict:
    """The calibrated threshold of ``interaction.impossible`` for the shipped F_T:
    ``{"tau", "t2p_sha256", "command", ...}`` from ``weights/refusal.json`` (written by
    ``python -m it2p_lite calibrate --refusal``), refused when it was calibrated on
    another F_T than the manifest's."""
    directory = Path(directory or WEIGHTS_DIR)
    path = directory / REFUSAL
    if not path.exists():
        raise WeightsError(f"{path} is missing: run `python -m it2p_lite calibrate --refusal`")
    try:
        t = json.loads(read_regular(path).decode("utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise WeightsError(f"{path}: cannot be read as JSON ({type(e).__name__})") from None
    if not isinstance(t, dict) or not _is_number(t.get("tau")):
        raise WeightsError(f"{path}: tau must be a finite number, got "
                           f"{t.get('tau') if isinstance(t, dict) else t!r}")
    _check_digest(t, str(path), "python -m it2p_lite calibrate --refusal")
    t2p = manifest(directory).get("t2p", {}).get("sha256")
    if t.get("t2p_sha256") != t2p:
        raise WeightsError(f"{path}: calibrated for another F_T (t2p_sha256 differs from the "
                           "manifest's): run `python -m it2p_lite calibrate --refusal`")
    return t
