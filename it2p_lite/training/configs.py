"""What decides a training run: ``TrainConfig`` (recorded in checkpoints and the manifest),
the paper's training of Sec. IV-A, the settings check made before any work, fast mode.

Introduced in lesson 03 (``notebooks/03_text2pickup.ipynb``).
"""
from __future__ import annotations

import math
import random
from dataclasses import dataclass, field

import numpy as np
import torch

from ..hourglass import CONFIGS
from ..settings import lesson_threads


class TrainingError(RuntimeError):
    """A run directory's checkpoint cannot be resumed (damaged, or another configuration)."""


@dataclass
class TrainConfig:
    """Everything that decides a training run (recorded in checkpoints and the manifest)."""
    model: str = "t2p"               #: "t2p", "baseline", "qgn" or "chooser"
    size: str = "lite"               #: a key of hourglass.CONFIGS
    epochs: int = 20
    images_per_batch: int = 4
    commands_per_image: int = 16
    lr: float = 2e-3
    weight_decay: float = 1e-4
    warmup_steps: int = 100
    flip: bool = True                #: mirror augmentation with the position words swapped
    seed: int = 0
    threads: int = field(default_factory=lesson_threads)  #: torch threads while training
    device: str = "cpu"
    max_train_images: int | None = None  #: a subset, for quick runs and tests
    eval_every: int = 1              #: test accuracy every N epochs and after the last (0: never)
    question_loss: str = "pairs"     #: F_Q: "pairs" (the paper's) or "any-valid"
    amp: str = "auto"                #: mixed precision: "auto" (bf16 or fp16 on CUDA, off on CPU), "off", "bf16", "fp16"
    answered: float = 0.0            #: F_T: share of commands trained as a shorter command + its answer
    held_out: bool = False           #: F_Q: keep the calibration images out, as the chooser does
    clear_every: int = 0             #: chooser: every Nth clear command also teaches "This one?" (0: none)

    @property
    def model_config(self):
        return CONFIGS[self.size]


#: Sec. IV-A's training of F_T, for ``--config paper``: Adam, learning rate 1e-5, batches of
#: eight (image, command) pairs, 300 epochs (here an epoch shows every training image once).
PAPER_TRAINING = {"epochs": 300, "images_per_batch": 8, "commands_per_image": 1, "lr": 1e-5,
                  "weight_decay": 0.0, "warmup_steps": 0}

#: Each network's training where it differs from ``TrainConfig``'s (F_T's lite run): the
#: shipped weights were trained so (their manifest records each run's whole config).
MODEL_TRAINING = {"t2p": {}, "baseline": {"epochs": 150}, "qgn": {"epochs": 30},
                  "chooser": {"epochs": 40, "lr": 5e-3, "clear_every": 1}}
#: What fast mode (``IT2P_FAST``) shrinks a ``train`` command to.
FAST_TRAINING = {"epochs": 1, "max_train_images": 16}


def training_defaults(model: str, size: str = "lite") -> dict:
    """The settings a ``train`` of ``model`` starts from before its flags: the paper's
    training for F_T at ``size="paper"``, else ``MODEL_TRAINING``'s."""
    if model == "t2p" and size == "paper":
        return dict(PAPER_TRAINING)
    return dict(MODEL_TRAINING.get(model, {}))


def check_config(cfg: TrainConfig):
    """A one-line error for settings no run can use, or a device this machine or this
    model cannot train on (before any data is read)."""
    if cfg.model not in ("t2p", "baseline", "qgn", "chooser"):
        raise ValueError(f"unknown model {cfg.model!r} (choose t2p, baseline, qgn or chooser)")
    if cfg.size not in CONFIGS:
        raise ValueError(f"unknown size {cfg.size!r} (choose {', '.join(CONFIGS)})")
    for key in ("epochs", "images_per_batch", "commands_per_image", "threads"):
        if not isinstance(getattr(cfg, key), int) or getattr(cfg, key) < 1:
            raise ValueError(f"{key} must be a whole number of at least 1, got {getattr(cfg, key)!r}")
    if not isinstance(cfg.eval_every, int) or cfg.eval_every < 0:
        raise ValueError(f"eval_every must be 0 (never) or more, got {cfg.eval_every!r}")
    if not (isinstance(cfg.lr, (int, float)) and math.isfinite(cfg.lr) and cfg.lr > 0):
        raise ValueError(f"lr must be a positive number, got {cfg.lr!r}")
    if not (isinstance(cfg.answered, (int, float)) and 0 <= cfg.answered <= 1):
        raise ValueError(f"answered must be a share between 0 and 1, got {cfg.answered!r}")
    if cfg.answered and cfg.model != "t2p":
        raise ValueError("answered: only t2p trains on commands extended by an answer")
    if not isinstance(cfg.clear_every, int) or cfg.clear_every < 0:
        raise ValueError(f"clear_every must be 0 (none) or more, got {cfg.clear_every!r}")
    if cfg.clear_every and cfg.model != "chooser":
        raise ValueError("clear_every: only the chooser learns from the clear commands")
    if cfg.held_out and cfg.model != "qgn":
        raise ValueError("held_out: only qgn has the choice (the chooser always keeps the "
                         "calibration images out; t2p and baseline train on all)")
    dev = cfg.device
    if dev != "cpu" and not (dev == "cuda" or (dev.startswith("cuda:") and dev[5:].isdigit())):
        raise ValueError(f"--device {dev}: expected cpu, cuda or cuda:N")
    if dev != "cpu" and cfg.model not in ("t2p", "baseline"):
        raise ValueError(f"--device {dev}: {cfg.model} trains on the CPU (a few minutes); "
                         "only t2p and baseline train on a GPU")
    if dev.startswith("cuda") and not torch.cuda.is_available():
        raise ValueError(f"--device {dev}: no CUDA device is available on this machine "
                         "(torch.cuda.is_available() is False); use --device cpu")
    if ":" in dev and int(dev[5:]) >= torch.cuda.device_count():
        raise ValueError(f"--device {dev}: this machine has {torch.cuda.device_count()} "
                         "CUDA device(s)")
    if cfg.amp not in ("auto", "off", "bf16", "fp16"):
        raise ValueError(f"--amp {cfg.amp}: expected auto, off, bf16 or fp16")
    if cfg.amp == "fp16" and dev == "cpu":
        raise ValueError("--amp fp16 needs --device cuda (the CPU's LSTM has no float16 "
                         "kernel); use --amp bf16 on the CPU")


def autocast_dtype(amp: str, device: str):
    """The dtype mixed precision ``amp`` computes in on ``device`` (None: full float32)."""
    if amp == "auto":
        if not device.startswith("cuda"):
            return None
        amp = "bf16" if torch.cuda.is_bf16_supported() else "fp16"
    return {"off": None, "bf16": torch.bfloat16, "fp16": torch.float16}[amp]


def set_seed(seed: int, threads: int | None = None):
    """Fix Python, NumPy and torch seeds (and torch's thread count)."""
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)
    if threads:
        torch.set_num_threads(threads)
