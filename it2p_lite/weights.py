"""The shipped, trained networks: ``load_t2p()``, ``load_baseline()``, ``load_qgn()`` and
``load_chooser()`` read ``it2p_lite/weights/*.pt`` after checking each file's sha256 against
the manifest, with ``torch.load(weights_only=True)`` so a file can hold tensors only, never code."""
from __future__ import annotations

import json
from functools import lru_cache
from pathlib import Path

import torch

from .baseline import Baseline
from .data import file_sha256 as sha256
from .hourglass import ModelConfig, Text2Pickup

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
    digest = sha256(path)
    if digest != entry["sha256"]:
        raise WeightsError(f"{path}: sha256 {digest[:12]}... does not match the manifest's "
                           f"{entry['sha256'][:12]}... (altered or truncated file)")
    try:
        ck = torch.load(path, weights_only=True, map_location="cpu")
    except Exception as e:  # noqa: BLE001 - any unpickling failure means a bad file
        raise WeightsError(f"{path}: cannot be read as weights ({type(e).__name__}: {e})") from None
    return entry, ck


@lru_cache(maxsize=4)
def load_t2p(name: str = "t2p") -> Text2Pickup:
    """The shipped Text2Pickup network, in eval mode."""
    model = _load(name, lambda entry: Text2Pickup(ModelConfig(**entry["model_config"])))
    # channels-last convolutions are ~20% faster on CPU for the MC batch
    return model.to(memory_format=torch.channels_last)


def _load(name: str, build):
    """A shipped network: ``build(manifest entry)`` makes it, the verified weights fill it."""
    entry, ck = load_state(name)
    model = build(entry)
    model.load_state_dict(ck["state_dict"])
    return model.eval()


@lru_cache(maxsize=2)
def load_baseline(name: str = "baseline") -> Baseline:
    """The shipped baseline network, in eval mode."""
    return _load(name, lambda entry: Baseline(entry["model_config"]["input_size"]))


@lru_cache(maxsize=2)
def load_qgn(name: str = "qgn"):
    """The shipped question network F_Q, in eval mode."""
    from .questions import QuestionNet
    return _load(name, lambda _entry: QuestionNet())


@lru_cache(maxsize=2)
def load_chooser(name: str = "chooser"):
    """The shipped grounded question chooser (``grounded.GroundedChooser``), in eval mode."""
    from .grounded import GroundedChooser
    return _load(name, lambda _entry: GroundedChooser())
