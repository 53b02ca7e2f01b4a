"""The shipped, trained networks: ``load_t2p()``, ``load_baseline()``, ``load_qgn()`` (and
``load_network(name, build)`` for any other, e.g. the grounded chooser of lesson 07) read
``it2p_lite/weights/*.pt`` after checking each file's sha256 against the manifest, with
``torch.load(weights_only=True)`` so a file can hold tensors only, never code.

Every call returns a new network: a caller that changes its copy (trains it, swaps a layer)
changes no one else's. The verified tensors are read from disk once per file version."""
from __future__ import annotations

import json
from pathlib import Path

import torch

from .baseline import Baseline
from .data import file_sha256 as sha256
from .hourglass import ModelConfig, Text2Pickup
from .questions import QuestionNet

WEIGHTS_DIR = Path(__file__).resolve().parent / "weights"
MANIFEST = WEIGHTS_DIR / "manifest.json"


class WeightsError(RuntimeError):
    """A shipped weight file is missing, altered or truncated."""


def manifest(directory: Path | None = None) -> dict:
    """The manifest of shipped weights: name -> file, sha256, command, seed, accuracy, ..."""
    path = Path(directory or WEIGHTS_DIR) / "manifest.json"
    if not path.exists():
        raise WeightsError(f"{path} is missing: train with `python -m it2p_lite train t2p`")
    return json.loads(path.read_text())


_VERIFIED: dict = {}  # (path, size, mtime) -> checkpoint, read and checked once


def load_state(name: str, directory: Path | None = None) -> tuple[dict, dict]:
    """(entry of the manifest, checkpoint dict) for shipped weights ``name``, verified."""
    directory = Path(directory or WEIGHTS_DIR)
    entries = manifest(directory)
    if name not in entries:
        raise WeightsError(f"no weights named {name!r} in the manifest (have: {', '.join(entries)})")
    entry = entries[name]
    path = directory / entry["file"]
    if not path.exists():
        raise WeightsError(f"{path} is missing")
    st = path.stat()
    key = (str(path.resolve()), st.st_size, st.st_mtime_ns, entry["sha256"])
    if key in _VERIFIED:
        return entry, _VERIFIED[key]
    digest = sha256(path)
    if digest != entry["sha256"]:
        raise WeightsError(f"{path}: sha256 {digest[:12]}... does not match the manifest's "
                           f"{entry['sha256'][:12]}... (altered or truncated file)")
    try:
        ck = torch.load(path, weights_only=True, map_location="cpu")
    except Exception as e:  # noqa: BLE001 - any unpickling failure means a bad file
        raise WeightsError(f"{path}: cannot be read as weights ({type(e).__name__}: {e})") from None
    _VERIFIED[key] = ck
    return entry, ck


def load_network(name: str, build, directory: Path | None = None):
    """A shipped network: ``build(manifest entry)`` makes it, the verified weights fill it
    (copied: the returned network shares no tensor with any other), in eval mode."""
    entry, ck = load_state(name, directory)
    model = build(entry)
    model.load_state_dict(ck["state_dict"])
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


def load_qgn(name: str = "qgn", directory: Path | None = None) -> QuestionNet:
    """The shipped question network F_Q, in eval mode."""
    return load_network(name, lambda _entry: QuestionNet(), directory)


def act_threshold(name: str = "chooser", directory: Path | None = None) -> dict:
    """The ask-or-act threshold calibrated for the shipped chooser ``name``:
    ``{"level", "tau", "calibration_commands"}`` (written by ``python -m it2p_lite calibrate``)."""
    entries = manifest(directory)
    if name not in entries or "act_threshold" not in entries[name]:
        raise WeightsError(f"the shipped {name!r} has no calibrated ask-or-act threshold: run "
                           "`python -m it2p_lite calibrate`")
    return dict(entries[name]["act_threshold"])
