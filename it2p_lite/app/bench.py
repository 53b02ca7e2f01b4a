"""``python -m it2p_lite bench --json``: one interaction turn on this machine against the
paper's way, in one run (``time_turn``: p50 and p90 after warm-up; ``ratio_vs_paper`` =
paper_way_ms / turn_with_question_ms). ``bench --predict N``: ``predict``'s cases a second
on N test commands, fast and today's one-at-a-time. ``bench --agreement``: the fast turn's
decisions against T = 100 on the 1,259 test cases (``agreement``). ``bench --ik``: Baxter's inverse kinematics over the table. ``bench --stream N``: the memory
of ``predict`` over an N-line cases file (resident set size as the lines go by)."""
from __future__ import annotations

import json
import os
import statistics
import time

from .. import data as D
from .. import heatmaps
from ..settings import on_threads, torch_threads
from .arguments import add_threads, command_threads, mc_samples, positive_int, whole_number

PRECISIONS = ("float32", "bfloat16")  #: fast.folded.PRECISIONS (not imported: bench --ik loads no torch)

T_SAMPLES = 100  #: uncertainty.T_SAMPLES (not imported here: `bench --ik` needs no torch)


def _cpu_model() -> str:
    """The CPU's model name and whether it has bfloat16 / AMX units (from /proc/cpuinfo)."""
    try:
        with open("/proc/cpuinfo") as f:
            info = f.read()
    except OSError:
        import platform
        return platform.processor() or "unknown"
    name = next((line.split(":", 1)[1].strip() for line in info.splitlines()
                 if line.startswith("model name")), "unknown")
    flags = next((line.split(":", 1)[1].split() for line in info.splitlines()
                  if line.startswith("flags")), [])
    extra = [f for f in ("avx512f", "avx512_bf16", "amx_bf16", "amx_int8") if f in flags]
    return f"{name} ({', '.join(extra) or 'no avx512'})"


def _torch_build(torch) -> str:
    """torch's version, its CPU capability and its oneDNN / OpenMP."""
    cap = getattr(torch.backends.cpu, "get_cpu_capability", lambda: "?")()
    par = torch.__config__.parallel_info().splitlines()
    omp = next((line.strip() for line in par if "OpenMP" in line and "version" in line.lower()), "")
    return (f"torch {torch.__version__}, CPU capability {cap}, "
            f"oneDNN {'on' if torch.backends.mkldnn.is_available() else 'off'}"
            + (f", {omp}" if omp else ""))


def _timed(fns: dict, repeats: int, warmup: int) -> dict[str, list[float]]:
    """Milliseconds of each of ``fns`` over ``repeats`` rounds after ``warmup``; each round
    runs every one of them once, so that a busy spell of the machine falls on all alike."""
    times = {name: [] for name in fns}
    for k in range(warmup + repeats):
        for name, fn in fns.items():
            t0 = time.perf_counter()
            fn()
            if k >= warmup:
                times[name].append(1000 * (time.perf_counter() - t0))
    return times


def _p(times, q: int) -> float:
    """The median (q = 50) or the 90th percentile (q = 90) of the times."""
    if q == 50 or len(times) < 2:
        return round(statistics.median(times) if q == 50 else max(times), 1)
    return round(float(statistics.quantiles(times, n=10, method="inclusive")[8]), 1)


@on_threads()
def time_turn(samples: int = T_SAMPLES, repeats: int = 20, warmup: int = 3,
              threads: int = 2, image: int = 15, command: str = "pick up the left yellow block",
              precision: str = "float32"):
    """p50 and p90 (ms) over ``repeats`` timed rounds after ``warmup`` untimed ones, all in one
    run, each round timing each of: the paper's way (T full forward passes of F_T one after
    another, dropout on, then M_p's argmax), our turn (M_p and M_u of eqs. 3-5 and the argmax;
    ``fast.early_stop``'s early stop, F_T's top-down rows batched and folded,
    ``fast.folded`` in ``precision``) and our turn with the policy's question (act or
    ask, and the question ranking of F_Q x grounded), and both of ours on the lessons' path
    (all T samples, ``mc_dropout_heatmaps``). Our turns are on a scene already seen (its
    bottom-up features and canonical maps kept, as in a dialogue); ``first_turn_*`` on a new one."""
    import torch

    from ..interaction.maps import canonical_commands
    from .predict import Predictor
    im = D.read_image(D.find_data_root() / "train_img" / f"{image:04d}.jpg")
    fast, exact = Predictor(samples=samples, precision=precision), Predictor(samples=samples, fast=False)
    model = fast.model
    fast.robot.look(im)
    x, (w, n) = fast.robot.image_tensor(model.config.input_size), fast.robot.words(command)

    @torch.no_grad()
    def paper_way():
        model.eval()
        heat = torch.stack([model(x, w, n, mc=True)[0] for _ in range(samples)])
        heatmaps.heatmap_argmax(heat.mean(0).numpy())

    def fresh(pred, new_image=False):
        r = pred.robot
        r._maps.clear()
        r._augmented.clear()
        if new_image:
            r.image_id = None
        for ch in (pred.policy.chooser.fq, pred.policy.chooser.grounded):
            ch.kept.clear()

    def turn(pred, question: bool, new_image: bool = False):
        def run():
            fresh(pred, new_image)
            m_p, m_u, _ = pred.heatmaps(im, command)
            heatmaps.heatmap_argmax(m_p)
            if question:
                pred.acts(m_p, m_u)
                pred.rank_questions(m_p, m_u)
        return run

    for pred in (fast, exact):  # the scene seen: features, canonical maps, LSTM states kept
        pred.heatmaps(im, command)
        pred.robot.canonical_maps()
        pred.robot.states(canonical_commands(pred.robot.vocabulary))
    t = _timed({"paper_way": paper_way, "turn": turn(fast, False),
                "turn_with_question": turn(fast, True),
                "first_turn_with_question": turn(fast, True, new_image=True),
                "t100_turn": turn(exact, False), "t100_turn_with_question": turn(exact, True)},
               repeats, warmup)
    out = {}
    for k, v in t.items():
        out[f"{k}_ms"], out[f"{k}_p90_ms"] = _p(v, 50), _p(v, 90)
    out["ratio_vs_paper"] = round(out["paper_way_ms"] / out["turn_with_question_ms"], 1)
    out["ratio_turn_vs_paper"] = round(out["paper_way_ms"] / out["turn_ms"], 1)
    out["ratio_t100_vs_paper"] = round(out["paper_way_ms"] / out["t100_turn_with_question_ms"], 1)
    out.update({"samples_used": fast.robot.samples_used, "samples": samples, "repeats": repeats,
                "warmup": warmup, "threads": threads, "cpu": _cpu_model(),
                "torch": _torch_build(torch), "input_size": model.config.input_size,
                "policy": fast.policy.name if fast.policy is not None else None, "precision": precision,
                "image": image, "command": command,
                "load_average": [round(v, 2) for v in os.getloadavg()]})
    return out


@on_threads()
def predict_rate(lines: int = 200, samples: int = T_SAMPLES, threads: int = 2,
                 precision: str = "float32") -> dict:
    """Cases a second of ``predict_cases`` on the first ``lines`` unambiguous test commands
    (a temporary cases file, in the dataset's order: lines of an image together), the fast
    way (``Predictor()``: early stop, the image decoded and encoded once) and today's one at
    a time (every line's image decoded, all T samples), in the same run."""
    import tempfile
    from pathlib import Path

    from ..table import case_set
    from .predict import Predictor, predict_cases
    ds = D.load_dataset()
    cases = case_set(ds, "unambiguous")[:lines]
    with tempfile.TemporaryDirectory() as tmp:
        src, out = Path(tmp) / "cases.jsonl", Path(tmp) / "out.jsonl"
        with open(src, "w") as f:
            for image, text, _x, _y in cases:
                f.write(json.dumps({"image": str(ds.image_path(image)), "command": text}) + "\n")
        fast = Predictor(samples=samples, precision=precision)
        fast.predict(str(ds.image_path(cases[0][0])), cases[0][1])  # warm up
        t0 = time.perf_counter()
        n = predict_cases(src, out, predictor=fast)
        wall = time.perf_counter() - t0
        with open(out) as f:
            new = [json.loads(line) for line in f]
    old_pred = Predictor(samples=samples, fast=False)
    t0 = time.perf_counter()
    old = []
    for image, text, _x, _y in cases:  # today's: each line on its own
        old_pred._decoded = None
        old.append(old_pred.predict(str(ds.image_path(image)), text))
    old_wall = time.perf_counter() - t0
    same = sum(a["x"] == b["x"] and a["y"] == b["y"] and a["questions"][:1] == b["questions"][:1]
               for a, b in zip(old, new))
    rate, old_rate = n / wall, len(old) / old_wall
    return {"lines": n, "cases_per_s": round(rate, 1), "old_cases_per_s": round(old_rate, 1),
            "speedup": round(rate / old_rate, 2), "same_pick_and_question": same,
            "samples": samples, "threads": threads, "precision": precision, "cpu": _cpu_model(),
            "load_average": [round(v, 2) for v in os.getloadavg()]}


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


@on_threads()
def stream_memory(lines: int, samples: int = 1, threads: int = 2) -> dict:
    """Run ``predict_cases`` over a ``lines``-line cases file (the 994 test commands, round
    and round) and record the resident memory after 1%, 10%, 50% and 100% of the lines."""
    import tempfile
    from pathlib import Path

    from ..table import case_set
    from .predict import Predictor, predict_cases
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


def add_arguments(p) -> None:
    p.add_argument("--json", action="store_true", help="print only the JSON line")
    p.add_argument("--samples", type=mc_samples, default=100)
    p.add_argument("--repeats", type=positive_int, default=20)
    add_threads(p)
    p.add_argument("--precision", choices=PRECISIONS, default="float32",
                   help="the fast turn's top-down path (fast.folded; default float32: the same "
                        "maps; bfloat16: faster where the CPU has it)")
    p.add_argument("--stream", type=positive_int, default=None, metavar="N",
                   help="instead: predict's memory over an N-line cases file (use --samples 1)")
    p.add_argument("--predict", type=positive_int, default=None, metavar="N",
                   help="instead: predict's cases/s on N test commands, fast and one at a time")
    p.add_argument("--agreement", type=whole_number, nargs="?", const=0, default=None, metavar="N",
                   help="instead: the fast turn's decisions against T = 100 on all 1,259 test "
                        "cases (N: only the first N of each kind)")
    p.add_argument("--ik", action="store_true",
                   help="instead: Baxter's IK over a 10 x 10 grid of the table, at it and 10 cm above")


def main(args) -> int:
    if args.ik:  # loads no torch
        return ik_main(args)
    command_threads(args)
    if args.stream:
        r = stream_memory(args.stream, args.samples, args.threads)
        if not args.json:
            print(f"predict over {r['lines']} lines (T={r['samples']}): resident memory "
                  + ", ".join(f"{mb} MB after {k}" for k, mb in r["rss_mb"].items())
                  + f" (grew {r['growth_mb']} MB; the files are {r['files_mb']} MB); "
                  f"{r['lines_per_s']} lines/s")
        print(json.dumps(r))
        return 0 if r["written"] == r["lines"] else 1
    if args.agreement is not None:
        from .agreement import agreement, format_agreement
        ds = D.load_dataset()
        cases = None
        if args.agreement:  # a few cases of each kind
            from ..interaction.evaluation import ask_or_act_cases
            every = ask_or_act_cases(ds)
            cases = ([c for c in every if not c[2]][:args.agreement]
                     + [c for c in every if c[2]][:args.agreement])
        with torch_threads(args.threads):
            r = agreement(ds, cases, precision=args.precision)
        if not args.json:
            print(format_agreement(r))
        print(json.dumps(r))
        return 0
    if args.predict:
        r = predict_rate(args.predict, args.samples, args.threads, args.precision)
        if not args.json:
            print(f"predict on {r['lines']} test commands (T={r['samples']}, {r['threads']} threads): "
                  f"{r['cases_per_s']} cases/s, today's one at a time {r['old_cases_per_s']} "
                  f"({r['speedup']}x); same pick and first question on {r['same_pick_and_question']}")
        print(json.dumps(r))
        return 0
    r = time_turn(args.samples, args.repeats, threads=args.threads, precision=args.precision)
    if not args.json:
        print(f"the paper's way (T={r['samples']} forward passes, {r['threads']} threads): "
              f"p50 {r['paper_way_ms']} ms, p90 {r['paper_way_p90_ms']}\n"
              f"our turn: p50 {r['turn_ms']} ms (p90 {r['turn_p90_ms']}); with the policy's "
              f"question {r['turn_with_question_ms']} ms (p90 {r['turn_with_question_p90_ms']}; "
              f"{r['samples_used']} samples): {r['ratio_vs_paper']}x the paper's way\n"
              f"the lessons' path (all T): {r['t100_turn_ms']} ms, with the question "
              f"{r['t100_turn_with_question_ms']} ms ({r['ratio_t100_vs_paper']}x)")
    print(json.dumps(r))
    return 0
