"""Data-parallel training: 2 gloo processes on the CPU, started by torchrun, end with
identical weights (gradients averaged by DistributedDataParallel) and a falling loss, and
a run killed after an epoch resumes to the weights of an uninterrupted one."""
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from it2p_lite.training import distributed as DP

WORKER = Path(__file__).with_name("ddp_worker.py")


def torchrun_two_ranks(folder, **env):
    env = {**{k: v for k, v in os.environ.items() if k not in ("RANK", "WORLD_SIZE", "LOCAL_RANK")},
           **env}
    return subprocess.run([sys.executable, "-m", "torch.distributed.run", "--standalone",
                           "--nproc_per_node", "2", str(WORKER), str(folder)],
                          capture_output=True, text=True, env=env, timeout=300)


@pytest.fixture(scope="module")
def uninterrupted(dataset, tmp_path_factory):
    """The folder of a 2-rank, 3-epoch run."""
    folder = tmp_path_factory.mktemp("ddp_full")
    r = torchrun_two_ranks(folder)
    assert r.returncode == 0, r.stderr[-3000:]
    return folder


def test_two_gloo_ranks_end_with_identical_weights_and_the_loss_falls(uninterrupted):
    tmp_path = uninterrupted
    w0, w1 = (torch.load(tmp_path / f"rank{k}.pt") for k in (0, 1))
    assert w0.keys() == w1.keys() and len(w0) > 100
    assert all(torch.equal(w0[k], w1[k]) for k in w0), "the ranks' weights differ"
    h0, h1 = (json.loads((tmp_path / f"rank{k}.json").read_text()) for k in (0, 1))
    assert h0["world"] == h1["world"] == 2
    losses = [e["loss"] for e in h0["history"]]
    assert losses == [e["loss"] for e in h1["history"]]  # averaged over the ranks
    assert losses[-1] < 0.5 * losses[0], losses
    ck = torch.load(tmp_path / "run" / "checkpoint.pt", weights_only=True)  # written by rank 0
    assert ck["world"] == 2 and all(torch.equal(ck["model"][k], w0[k]) for k in w0)


def test_two_ranks_killed_after_an_epoch_resume_to_the_uninterrupted_weights(uninterrupted, tmp_path):
    full, cut = uninterrupted, tmp_path / "cut"
    assert torchrun_two_ranks(cut, STOP_AFTER_EPOCH="2").returncode != 0  # rank 0 died
    assert torch.load(cut / "run" / "checkpoint.pt", weights_only=True)["state"]["epoch"] == 2
    assert not (cut / "rank0.pt").exists()
    r = torchrun_two_ranks(cut)  # the same command again
    assert r.returncode == 0, r.stderr[-3000:]
    a = torch.load(full / "rank0.pt")
    for rank in (0, 1):
        b = torch.load(cut / f"rank{rank}.pt")
        assert all(torch.equal(a[k], b[k]) for k in a), f"rank {rank} differs"


def test_each_rank_gets_an_equal_disjoint_share_of_the_epoch():
    order = np.random.default_rng(0).permutation(11)
    shares = [DP.shard(order, DP.Group(rank=r, world=3)) for r in range(3)]
    assert [len(s) for s in shares] == [4, 4, 4]
    flat = np.concatenate(shares).tolist()  # every item once, plus order[0] as padding
    assert sorted(flat) == sorted(order.tolist() + [int(order[0])])
    assert DP.steps_per_rank(10, DP.Group(world=3)) == 4
    assert DP.shard(order, DP.Group()) is order  # one process: the whole epoch
