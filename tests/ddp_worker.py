"""One rank of the 2-process gloo test (``test_distributed.py``), started by torchrun:
trains a tiny Text2Pickup on a few images and saves this rank's weights and history.
With ``STOP_AFTER_EPOCH=k`` rank 0 dies once epoch k is checkpointed (torchrun then ends
the other rank), as a killed job would."""
import json
import os
import sys
from pathlib import Path

import torch

from it2p_lite.training.loop import TrainConfig, train

out = Path(sys.argv[1])
stop_after = os.environ.get("STOP_AFTER_EPOCH")


def log(msg):
    if stop_after and msg.startswith(f"epoch {stop_after}/"):
        os._exit(3)


cfg = TrainConfig(epochs=3, max_train_images=8, images_per_batch=2, commands_per_image=4,
                  warmup_steps=2, lr=3e-3, eval_every=99, threads=2)
summary = train(cfg, out / "run", progress=False, log=log)
rank = summary["rank"]
torch.save(summary["model"].state_dict(), out / f"rank{rank}.pt")
(out / f"rank{rank}.json").write_text(json.dumps(
    {"world": summary["world"], "history": summary["history"]}))
