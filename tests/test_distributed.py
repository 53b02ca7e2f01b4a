"""Data-parallel training: 2 gloo processes on the CPU, started by torchrun, end with
identical weights (gradients averaged by DistributedDataParallel) and a falling loss."""
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import torch

from it2p_lite import distributed as DP

WORKER = Path(__file__).with_name("ddp_worker.py")


def test_two_gloo_ranks_end_with_identical_weights_and_the_loss_falls(dataset, tmp_path):
    env = {k: v for k, v in os.environ.items() if k not in ("RANK", "WORLD_SIZE", "LOCAL_RANK")}
    r = subprocess.run([sys.executable, "-m", "torch.distributed.run", "--standalone",
                        "--nproc_per_node", "2", str(WORKER), str(tmp_path)],
                       capture_output=True, text=True, env=env, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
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


def test_each_rank_gets_an_equal_disjoint_share_of_the_epoch():
    order = np.random.default_rng(0).permutation(11)
    shares = [DP.shard(order, DP.Group(rank=r, world=3)) for r in range(3)]
    assert [len(s) for s in shares] == [4, 4, 4]
    flat = np.concatenate(shares).tolist()  # every item once, plus order[0] as padding
    assert sorted(flat) == sorted(order.tolist() + [int(order[0])])
    assert DP.steps_per_rank(10, DP.Group(world=3)) == 4
    assert DP.shard(order, DP.Group()) is order  # one process: the whole epoch
