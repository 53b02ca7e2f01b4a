"""Training survives SIGKILL: a subprocess is killed during its second epoch, the same
command resumes from the last checkpoint, and ends with the weights of an uninterrupted run."""
import os
import signal
import subprocess
import sys
import time

import torch

CHILD = r"""
import sys, torch
from it2p_lite.training.loop import TrainConfig, train
cfg = TrainConfig(epochs=3, max_train_images=8, commands_per_image=8, warmup_steps=2,
                  images_per_batch=2, eval_every=0, threads=1)
out = train(cfg, sys.argv[1], progress=False, log=lambda s: print(s, flush=True))
torch.save(out["model"].state_dict(), sys.argv[2])
"""


def run_child(run_dir, out, kill_after_epoch=None):
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    p = subprocess.Popen([sys.executable, "-c", CHILD, str(run_dir), str(out)], env=env,
                         stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines = []
    for line in p.stdout:
        lines.append(line.strip())
        if kill_after_epoch and line.startswith(f"epoch {kill_after_epoch}/"):
            time.sleep(0.2)  # into the next epoch
            p.send_signal(signal.SIGKILL)
            break
    p.wait(timeout=300)
    return p.returncode, lines


def test_sigkill_mid_training_then_resume_equals_an_uninterrupted_run(dataset, tmp_path):
    rc, _ = run_child(tmp_path / "full", tmp_path / "full.pt")
    assert rc == 0
    rc, lines = run_child(tmp_path / "cut", tmp_path / "cut.pt", kill_after_epoch=1)
    assert rc == -signal.SIGKILL and not (tmp_path / "cut.pt").exists()
    ck = torch.load(tmp_path / "cut" / "checkpoint.pt", weights_only=True)
    assert ck["state"]["epoch"] >= 1  # at most the epoch in progress is lost
    rc, lines = run_child(tmp_path / "cut", tmp_path / "cut.pt")
    assert rc == 0 and lines[0].startswith("resumed from") and "after epoch" in lines[0]
    a, b = torch.load(tmp_path / "full.pt"), torch.load(tmp_path / "cut.pt")
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
