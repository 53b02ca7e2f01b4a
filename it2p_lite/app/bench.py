"""``python -m it2p_lite bench --json``: the time of one interaction turn on this machine:
image and command in, T MC-dropout samples, M_p and M_u and their argmax out (median after
warm-up); ``turn_with_chooser_ms`` adds the question ranking of the robot's policy, F_Q x the
grounded chooser (F_T's maps of the command with each question's words, one batch).
``bench --ik``: Baxter's inverse kinematics over the table. ``bench --stream N``: the memory
of ``predict`` over an N-line cases file (resident set size as the lines go by)."""
from __future__ import annotations

import json
import statistics
import time

from .. import data as D

T_SAMPLES = 100  #: uncertainty.T_SAMPLES (not imported here: `bench --ik` needs no torch)


def time_turn(samples: int = T_SAMPLES, repeats: int = 20, warmup: int = 3,
              threads: int = 2, image: int = 15, command: str = "pick up the left yellow block"):
    """Median and spread (ms) of ``repeats`` timed turns, after ``warmup`` untimed ones: M_p
    and M_u with their argmax, and with the policy's question ranking too."""
    import torch

    from .predict import Predictor
    torch.set_num_threads(threads)
    im = D.read_image(D.find_data_root() / "train_img" / f"{image:04d}.jpg")
    pred = Predictor(samples=samples)

    def timed(turn):
        times = []
        for k in range(warmup + repeats):
            t0 = time.perf_counter()
            turn()
            if k >= warmup:
                times.append(1000 * (time.perf_counter() - t0))
        return times

    def turn():
        m_p, _m_u, _ = pred.heatmaps(im, command)
        D.heatmap_argmax(m_p)

    def turn_and_choose():
        m_p, m_u, _ = pred.heatmaps(im, command)
        D.heatmap_argmax(m_p)
        pred.rank_questions(m_p, m_u)

    pred.robot.maps_kept = 0  # time the MC sampling every turn, not a kept result
    times = timed(turn)
    chooser = timed(turn_and_choose) if pred.policy is not None else times
    return {"turn_ms": round(statistics.median(times), 1), "min_ms": round(min(times), 1),
            "turn_with_chooser_ms": round(statistics.median(chooser), 1),
            "max_ms": round(max(times), 1), "samples": samples, "repeats": repeats,
            "threads": threads, "input_size": pred.model.config.input_size,
            "policy": pred.policy.name if pred.policy is not None else None,
            "torch": torch.__version__}


def ik_main(args) -> int:
    from ..pick.kinematics import ik_benchmark
    r = ik_benchmark(10)
    if not args.json:
        print(f"IK on a 10 x 10 grid of the table (x 0.45-0.80, y -0.40-0.40 m), at z = -0.15 "
              f"and 10 cm above, gripper pointing down: {r['converged']}/{r['points']} converged "
              f"({r['percent']:.0f}%; left arm {r['left']}, right arm {r['right']}); position error "
              f"max {r['max_error_mm']:.4f} mm, median {r['median_error_mm']:.4f} mm; "
              f"{r['ms_per_solve']:.2f} ms per solve (median {r['median_ms']:.2f}, max "
              f"{r['max_ms']:.2f}; median {r['median_iterations']:.0f} iterations)")
        for p in r["unreachable"]:
            print(f"unreachable: {p}")
    print(json.dumps(r))
    return 0 if r["converged"] == r["points"] else 1


def _rss_mb() -> float:
    """This process's resident set size now (MB), from /proc (Linux)."""
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    return float("nan")


def stream_memory(lines: int, samples: int = 1, threads: int = 2) -> dict:
    """Run ``predict_cases`` over a ``lines``-line cases file (the 994 test commands, round
    and round) and record the resident memory after 1%, 10%, 50% and 100% of the lines."""
    import tempfile
    from pathlib import Path

    import torch

    from ..evaluate import case_set
    from .predict import Predictor, predict_cases
    torch.set_num_threads(threads)
    ds = D.load_dataset()
    cases = case_set(ds, "unambiguous")
    with tempfile.TemporaryDirectory() as tmp:
        src, out = Path(tmp) / "cases.jsonl", Path(tmp) / "out.jsonl"
        with open(src, "w") as f:
            for k in range(lines):
                image, text, _x, _y = cases[k % len(cases)]
                f.write(json.dumps({"image": str(ds.image_path(image)), "command": text}) + "\n")
        marks = {max(1, lines * p // 100): p for p in (1, 10, 50, 100)}
        predictor, rss, seen = Predictor(samples=samples), {}, 0
        inner = predictor.predict

        def predict_and_measure(image, command):
            nonlocal seen
            result = inner(image, command)
            seen += 1
            if seen in marks:
                rss[f"{marks[seen]}%"] = round(_rss_mb(), 1)
            return result

        predictor.predict = predict_and_measure
        t0 = time.perf_counter()
        n = predict_cases(src, out, predictor=predictor)
        wall = time.perf_counter() - t0
        with open(out) as f:
            written = sum(1 for _ in f)
        size_mb = (src.stat().st_size + out.stat().st_size) / 2**20
    return {"lines": lines, "written": written, "predicted": n, "samples": samples,
            "rss_mb": rss, "growth_mb": round(rss["100%"] - rss["1%"], 1),
            "files_mb": round(size_mb, 1), "lines_per_s": round(n / wall, 1),
            "wall_s": round(wall, 1), "threads": threads}


def main(args) -> int:
    if args.ik:
        return ik_main(args)
    if args.stream:
        r = stream_memory(args.stream, args.samples, args.threads)
        if not args.json:
            print(f"predict over {r['lines']} lines (T={r['samples']}): resident memory "
                  + ", ".join(f"{mb} MB after {k}" for k, mb in r["rss_mb"].items())
                  + f" (grew {r['growth_mb']} MB; the files are {r['files_mb']} MB); "
                  f"{r['lines_per_s']} lines/s")
        print(json.dumps(r))
        return 0 if r["written"] == r["lines"] else 1
    result = time_turn(args.samples, args.repeats, threads=args.threads)
    if not args.json:
        print(f"one turn (T={result['samples']}, {result['threads']} threads): "
              f"median {result['turn_ms']} ms, min {result['min_ms']}, max {result['max_ms']}; "
              f"with the robot's own question (F_Q x grounded) {result['turn_with_chooser_ms']} ms")
    print(json.dumps(result))
    return 0
