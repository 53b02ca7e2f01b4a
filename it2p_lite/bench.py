"""``python -m it2p_lite bench --json``: the time of one interaction turn on this machine:
image and command in, T MC-dropout samples, M_p and M_u, and F_Q's question ranking out
(median after warm-up)."""
from __future__ import annotations

import json
import statistics
import time

import torch

from . import data as D
from .uncertainty import T_SAMPLES


def time_turn(samples: int = T_SAMPLES, repeats: int = 20, warmup: int = 3,
              threads: int = 2, image: int = 15, command: str = "pick up the left yellow block"):
    """Median and spread (ms) of ``repeats`` timed turns, after ``warmup`` untimed ones."""
    from .predict import Predictor
    torch.set_num_threads(threads)
    ds_root = D.find_data_root()
    im = D.read_image(ds_root / "train_img" / f"{image:04d}.jpg")
    pred = Predictor(samples=samples)
    times = []
    for k in range(warmup + repeats):
        t0 = time.perf_counter()
        m_p, m_u, _ = pred.heatmaps(im, command)
        D.heatmap_argmax(m_p)
        pred.rank_questions(m_p, m_u)
        if k >= warmup:
            times.append(1000 * (time.perf_counter() - t0))
    return {"turn_ms": round(statistics.median(times), 1), "min_ms": round(min(times), 1),
            "max_ms": round(max(times), 1), "samples": samples, "repeats": repeats,
            "threads": threads, "input_size": pred.model.config.input_size,
            "questions": pred.qgn is not None, "torch": torch.__version__}


def main(args) -> int:
    result = time_turn(args.samples, args.repeats, threads=args.threads)
    if not args.json:
        print(f"one turn (T={result['samples']}, {result['threads']} threads): "
              f"median {result['turn_ms']} ms, min {result['min_ms']}, max {result['max_ms']}")
    print(json.dumps(result))
    return 0
