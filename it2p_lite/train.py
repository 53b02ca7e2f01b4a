"""Training loops for Text2Pickup (eq. 2's MSE to a Gaussian heatmap) and the baseline,
with seeds, a config dataclass, per-epoch test accuracy, atomic checkpoints that resume
after an interruption, and shipped weights with a manifest. On a GPU with mixed precision,
and over several processes with ``torchrun`` (``distributed.py``).

Introduced in lesson 03 (``notebooks/03_text2pickup.ipynb``).
"""
from __future__ import annotations

import json
import math
import os
import random
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from . import data as D
from . import distributed as DP
from . import language as L
from .baseline import Baseline, summed_word_vectors
from .evaluate import unambiguous_accuracy
from .hourglass import CONFIGS, Text2Pickup, images_to_tensor
from .language import CommandBank
from .weights import MANIFEST, WEIGHTS_DIR, sha256



class TrainingError(RuntimeError):
    """A run directory's checkpoint cannot be resumed (damaged, or another configuration)."""


def fast_mode() -> bool:
    """True when ``IT2P_FAST`` is set (CI and quick runs): loops shrink."""
    return os.environ.get("IT2P_FAST", "") not in ("", "0")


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
    threads: int = 2
    device: str = "cpu"
    max_train_images: int | None = None  #: a subset, for quick runs and tests
    eval_every: int = 1              #: test accuracy every N epochs and after the last (0: never)
    question_loss: str = "pairs"     #: F_Q: "pairs" (the paper's) or "any-valid"
    amp: str = "auto"                #: mixed precision: "auto" (bf16 or fp16 on CUDA, off on CPU), "off", "bf16", "fp16"

    @property
    def model_config(self):
        return CONFIGS[self.size]


#: Sec. IV-A's training of F_T, for ``--config paper``: Adam, learning rate 1e-5, batches of
#: eight (image, command) pairs, 300 epochs (here an epoch shows every training image once).
PAPER_TRAINING = {"epochs": 300, "images_per_batch": 8, "commands_per_image": 1, "lr": 1e-5,
                  "weight_decay": 0.0, "warmup_steps": 0}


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


# ---------------------------------------------------------------- tensors of the data
def load_images(ds: D.Dataset, ids, size: int) -> torch.Tensor:
    return images_to_tensor([ds.image(i) for i in ids], size)


def heatmap_targets(x, y, size=D.HEATMAP_SIZE) -> torch.Tensor:
    return torch.from_numpy(D.gaussian_heatmap(np.asarray(x), np.asarray(y), size))


# ---------------------------------------------------------------- checkpoints
def atomic_save(obj, path: Path):
    """torch.save to a temporary file, fsync, then rename: never a half-written file."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + f".tmp{os.getpid()}")
    with open(tmp, "wb") as f:
        torch.save(obj, f)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def random_states() -> dict:
    """Python's, NumPy's and torch's generator states, as tensors and plain numbers only (so
    a checkpoint loads with ``torch.load(weights_only=True)``)."""
    name, keys, pos, has_gauss, gauss = np.random.get_state()
    return {"python": random.getstate(), "torch": torch.get_rng_state(),
            "numpy": [name, torch.from_numpy(keys.astype(np.int64)), pos, has_gauss, gauss]}


def restore_random_states(rng: dict):
    random.setstate(rng["python"])
    name, keys, pos, has_gauss, gauss = rng["numpy"]
    np.random.set_state((name, keys.numpy().astype(np.uint32), pos, has_gauss, gauss))
    torch.set_rng_state(rng["torch"])


def load_checkpoint(path: Path) -> dict:
    """A training checkpoint, read with ``weights_only=True``; a damaged one is refused."""
    try:
        return torch.load(path, weights_only=True, map_location="cpu")
    except Exception as e:  # noqa: BLE001 - any unpickling failure means a bad file
        first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise TrainingError(f"{path}: not a readable checkpoint ({first[:200]}); delete it to "
                           "start the run again") from None


def build_model(cfg: TrainConfig):
    if cfg.model == "t2p":
        return Text2Pickup(cfg.model_config)
    if cfg.model == "baseline":
        return Baseline(cfg.model_config.input_size)
    if cfg.model == "qgn":
        from .questions import QuestionNet
        return QuestionNet(cfg.model_config.heatmap_size)
    if cfg.model == "chooser":
        from .grounded import GroundedChooser
        return GroundedChooser()
    raise ValueError(f"unknown model {cfg.model!r} (choose t2p, baseline, qgn or chooser)")


# ---------------------------------------------------------------- the loop
class PickupTask:
    """Batches and loss for Text2Pickup (eq. 2) and the baseline: a batch holds a few
    images, each with several of its commands, so the image half runs once per image."""

    def __init__(self, cfg: TrainConfig, ds: D.Dataset, model, device: str = "cpu"):
        self.cfg, self.ds, self.model, self.device = cfg, ds, model, device
        ids = ds.train_ids[: cfg.max_train_images] if cfg.max_train_images else ds.train_ids
        self.ids = [i for i in ids if ds.commands.get(i)]
        self.images = load_images(ds, self.ids, cfg.model_config.input_size).to(device)
        self.bank = CommandBank()
        self.steps_per_epoch = math.ceil(len(self.ids) / cfg.images_per_batch)

    def start_epoch(self, rng):
        self.order = rng.permutation(len(self.ids))

    def loss(self, step: int, rng) -> torch.Tensor:
        cfg = self.cfg
        sel = self.order[step * cfg.images_per_batch:(step + 1) * cfg.images_per_batch]
        ims, texts, xs, ys, index = [], [], [], [], []
        for k, j in enumerate(sel):
            hflip = cfg.flip and rng.random() < 0.5
            vflip = cfg.flip and rng.random() < 0.5
            im = self.images[j]
            if hflip:
                im = im.flip(-1)
            if vflip:
                im = im.flip(-2)
            ims.append(im)
            cmds = self.ds.commands[self.ids[j]]
            pick = rng.choice(len(cmds), cfg.commands_per_image,
                              replace=len(cmds) < cfg.commands_per_image)
            for p in pick:
                c = cmds[p]
                texts.append(L.mirror_command(c.text, hflip, vflip) if (hflip or vflip) else c.text)
                xs.append(D.IMAGE_SIZE - 1 - c.x if hflip else c.x)
                ys.append(D.IMAGE_SIZE - 1 - c.y if vflip else c.y)
                index.append(k)
        ims = torch.stack(ims)
        w, n = self.bank.batch(texts)
        w, index = w.to(self.device), torch.tensor(index, device=self.device)
        if cfg.model == "t2p":
            heat = self.model(ims, w, n, index)
            return F.mse_loss(heat.float(), heatmap_targets(xs, ys).to(self.device))
        pred = self.model(ims, summed_word_vectors(w, n), index)
        target = torch.tensor(np.stack([xs, ys], 1) / D.IMAGE_SIZE, dtype=torch.float32)
        return F.mse_loss(pred.float(), target.to(self.device))

    def evaluate(self) -> float:
        return unambiguous_accuracy(self.model, self.cfg.model, self.ds)


def build_task(cfg: TrainConfig, ds: D.Dataset, model, progress: bool = True,
               device: str = "cpu"):
    if cfg.model == "qgn":
        from .questions import QuestionTask
        return QuestionTask(cfg, ds, model, progress=progress)
    if cfg.model == "chooser":
        from .grounded import GroundedTask
        return GroundedTask(cfg, ds, model, progress=progress)
    return PickupTask(cfg, ds, model, device)


def train(cfg: TrainConfig, run_dir: str | os.PathLike, ds: D.Dataset | None = None,
          progress: bool = True, log=print) -> dict:
    """Train (or resume) a run in ``run_dir``; returns its summary with per-epoch history.

    After every epoch the model, optimiser, schedule, history and random states are saved
    atomically to ``run_dir/checkpoint.pt``; the same call resumes from there. Started by
    ``torchrun``, each process trains on its share of every epoch (``distributed.py``)."""
    check_config(cfg)
    group = DP.setup(cfg.device)
    try:
        return _train(cfg, Path(run_dir), ds, progress, log, group)
    finally:
        DP.teardown(group)


def _train(cfg: TrainConfig, run_dir: Path, ds, progress, log, group) -> dict:
    from tqdm import tqdm

    if not group.is_main:
        progress, log = False, (lambda _msg: None)
    ckpt_path = run_dir / "checkpoint.pt"
    threads = cfg.threads
    if group.active and group.device == "cpu":  # the processes of a node share its cores
        threads = max(1, threads // group.local_world)
    set_seed(cfg.seed, threads)
    ds = ds or D.load_dataset()
    model = build_model(cfg).to(group.device)
    task = build_task(cfg, ds, model, progress=progress, device=group.device)
    net = DP.wrap(model, group)  # what the loss calls: the model, or its DDP wrapper
    steps = DP.steps_per_rank(task.steps_per_epoch, group)
    opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    total = steps * cfg.epochs
    device_type = "cuda" if group.device.startswith("cuda") else "cpu"
    amp_dtype = autocast_dtype(cfg.amp, group.device)
    scaler = torch.amp.GradScaler(device_type, enabled=amp_dtype == torch.float16)

    def lr_at(step):  # linear warm-up, then cosine to zero
        if step < cfg.warmup_steps:
            return (step + 1) / cfg.warmup_steps
        return 0.5 * (1 + math.cos(math.pi * (step - cfg.warmup_steps) / max(1, total - cfg.warmup_steps)))

    sched = torch.optim.lr_scheduler.LambdaLR(opt, lr_at)
    state = {"epoch": 0, "history": [], "wall_s": 0.0}
    if ckpt_path.exists():
        ck = load_checkpoint(ckpt_path)
        if ck["config"] != asdict(cfg):
            raise TrainingError(f"{ckpt_path} was written by another configuration; "
                               "use another --run-dir or delete it")
        if ck["world"] != group.world:
            raise TrainingError(f"{ckpt_path} was written by {ck['world']} processes, "
                               f"this run has {group.world}; resume with as many")
        model.load_state_dict(ck["model"])
        opt.load_state_dict(ck["optimizer"])
        sched.load_state_dict(ck["scheduler"])
        scaler.load_state_dict(ck["scaler"])
        state = ck["state"]
        restore_random_states(ck["rng"])
        log(f"resumed from {ckpt_path} after epoch {state['epoch']}")

    for epoch in range(state["epoch"], cfg.epochs):
        t0 = time.time()
        rng = np.random.default_rng([cfg.seed, epoch])
        task.start_epoch(rng)
        if group.active:
            # the same order on every rank, each takes its share; each rank draws its own
            # flips and dropout masks, seeded anew every epoch so that a resumed run repeats them
            task.order = DP.shard(task.order, group)
            rng = np.random.default_rng([cfg.seed, epoch, group.rank])
            torch.manual_seed(int(rng.integers(2**62)))
        model.train()
        task.model = net
        losses = []
        bar = tqdm(range(steps), desc=f"epoch {epoch + 1}/{cfg.epochs}",
                   disable=not progress, file=sys.stderr, leave=False)
        for s in bar:
            with torch.autocast(device_type, dtype=amp_dtype, enabled=amp_dtype is not None):
                loss = task.loss(s, rng)
            opt.zero_grad(set_to_none=True)
            scaler.scale(loss).backward()
            scaler.step(opt)
            scaler.update()
            sched.step()
            losses.append(loss.detach())  # no wait for the GPU at every step
            if progress and s % 10 == 0:
                bar.set_postfix(loss=f"{torch.stack(losses[-50:]).mean().item():.5f}")
        bar.close()
        task.model = model
        losses = torch.stack(losses).tolist()
        epoch_loss = DP.mean_over_ranks(float(np.mean(losses)), group)
        DP.sync_buffers(model, group)
        acc = None
        if group.is_main and cfg.eval_every and ((epoch + 1) % cfg.eval_every == 0
                                                 or epoch + 1 == cfg.epochs):
            acc = task.evaluate()
        state["wall_s"] += time.time() - t0
        state["epoch"] = epoch + 1
        state["history"].append({"epoch": epoch + 1, "loss": epoch_loss,
                                 "test_accuracy": acc, "wall_s": round(state["wall_s"], 1)})
        if group.is_main:
            atomic_save({"config": asdict(cfg), "model": model.state_dict(),
                         "optimizer": opt.state_dict(), "scheduler": sched.state_dict(),
                         "scaler": scaler.state_dict(), "state": state, "world": group.world,
                         "rng": random_states()}, ckpt_path)
        DP.barrier(group)
        log(f"epoch {epoch + 1}/{cfg.epochs}  loss {epoch_loss:.6f}  "
            + (f"test accuracy {100 * acc:.2f}%  " if acc is not None else "")
            + f"({state['wall_s'] / 60:.1f} min)")
    return {"config": asdict(cfg), "model": model, **state, "rank": group.rank,
            "world": group.world,
            "test_accuracy": state["history"][-1]["test_accuracy"] if state["history"] else None}


def ship(summary: dict, name: str, command: str):
    """Write the trained weights into the package (``weights/NAME.pt``) and record them in
    the manifest: command, seed, wall time, accuracy, sha256."""
    WEIGHTS_DIR.mkdir(exist_ok=True)
    path = WEIGHTS_DIR / f"{name}.pt"
    sd = {k: v.detach().cpu() for k, v in summary["model"].state_dict().items()}
    atomic_save({"config": summary["config"], "state_dict": sd}, path)
    manifest = json.loads(MANIFEST.read_text()) if MANIFEST.exists() else {}
    manifest[name] = {
        "file": path.name, "sha256": sha256(path), "bytes": path.stat().st_size,
        "command": command, "seed": summary["config"]["seed"],
        "config": summary["config"],
        "model_config": CONFIGS[summary["config"]["size"]].to_dict(),
        "epochs": summary["epoch"], "wall_minutes": round(summary["wall_s"] / 60, 2),
        "machine": f"{os.cpu_count()} CPU cores, torch {torch.__version__}",
        "test_accuracy": summary["test_accuracy"],
        "history": summary["history"],
    }
    tmp = MANIFEST.with_suffix(".tmp")
    tmp.write_text(json.dumps(manifest, indent=1) + "\n")
    os.replace(tmp, MANIFEST)
    return path
