"""Data-parallel training with ``torch.distributed`` (for ``training.loop.train``).

Started by ``torchrun``, every process trains the same network on its own share of each
epoch's batches; ``DistributedDataParallel`` averages the gradients after each backward
pass, so all ranks take the same optimiser step and keep identical weights. NCCL on GPUs,
gloo on CPUs. Rank 0 evaluates and writes the checkpoints; the others wait for it.

    torchrun --nproc_per_node 2 -m it2p_lite train t2p --config paper --device cuda

Without torchrun (no ``WORLD_SIZE`` in the environment) everything here is a no-op.
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass

import numpy as np
import torch
import torch.distributed as dist


@dataclass
class Group:
    """This process's place in the run: ``rank`` of ``world`` processes (``local_world`` of
    them on this machine), and its device."""
    rank: int = 0
    world: int = 1
    local_rank: int = 0
    device: str = "cpu"
    local_world: int = 1

    @property
    def active(self) -> bool:
        return self.world > 1

    @property
    def is_main(self) -> bool:
        return self.rank == 0


def setup(device: str) -> Group:
    """Join the process group torchrun describes (``RANK``, ``WORLD_SIZE``, ``LOCAL_RANK``,
    ``LOCAL_WORLD_SIZE``),
    or return a one-process group. Each rank on a GPU machine gets its own GPU."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world <= 1:
        return Group(device=device)
    rank, local = int(os.environ["RANK"]), int(os.environ.get("LOCAL_RANK", "0"))
    if device.startswith("cuda"):
        if local >= torch.cuda.device_count():
            raise ValueError(f"rank {rank} needs GPU {local}, but this machine has "
                             f"{torch.cuda.device_count()}; start fewer processes per node")
        torch.cuda.set_device(local)
        device, backend = f"cuda:{local}", "nccl"
    else:
        backend = "gloo"
    if not dist.is_initialized():
        dist.init_process_group(backend)
    return Group(rank, world, local, device, int(os.environ.get("LOCAL_WORLD_SIZE", world)))


def wrap(model: torch.nn.Module, group: Group) -> torch.nn.Module:
    """The module the training loop calls: ``model`` itself, or its DDP wrapper (batch norm
    synchronised across GPUs; on CPUs, where SyncBatchNorm does not run, DDP sends rank 0's
    running statistics to the others before every forward pass)."""
    if not group.active:
        return model
    if group.device.startswith("cuda"):
        model = torch.nn.SyncBatchNorm.convert_sync_batchnorm(model)
        return torch.nn.parallel.DistributedDataParallel(model, device_ids=[group.local_rank])
    return torch.nn.parallel.DistributedDataParallel(model)


def steps_per_rank(steps_per_epoch: int, group: Group) -> int:
    """Optimiser steps each rank takes in an epoch of ``steps_per_epoch`` one-process steps."""
    return max(1, math.ceil(steps_per_epoch / group.world))


def shard(order: np.ndarray, group: Group) -> np.ndarray:
    """This rank's part of an epoch's order: every ``world``-th item from ``rank``, padded by
    wrapping round so that every rank gets the same number (as DistributedSampler does)."""
    if not group.active:
        return order
    total = math.ceil(len(order) / group.world) * group.world
    padded = np.concatenate([order, order[: total - len(order)]]) if total > len(order) else order
    return padded[group.rank::group.world]


def mean_over_ranks(value: float, group: Group) -> float:
    """The average of a number over all ranks (each rank gets it)."""
    if not group.active:
        return value
    t = torch.tensor([value], dtype=torch.float64, device=group.device)
    dist.all_reduce(t)
    return float(t.item()) / group.world


def sync_buffers(model: torch.nn.Module, group: Group):
    """Copy rank 0's buffers (batch-norm running statistics) to every rank."""
    if group.active:
        for b in model.buffers():
            dist.broadcast(b.data, 0)


def barrier(group: Group):
    if group.active:
        dist.barrier()


def teardown(group: Group):
    if group.active and dist.is_initialized():
        dist.destroy_process_group()
