"""``python -m it2p_lite COMMAND``: demo, reproduce, train, calibrate, predict, bench,
release, grade, time-lessons, site, check-data, fetch-data. Paths default to the working
directory (``figures/``, ``runs/``, ``data/``, ``build/``), never to where the package is
installed."""
from __future__ import annotations

import argparse
import errno
import math
import os
import signal
import sys
import threading
import warnings
from pathlib import Path

from .. import data as D
from ..infra.printable import printable
from .fetch import UPSTREAM, fetch_data

#: ``interaction.policy.POLICY_NAMES``, written out so that parsing imports no torch
PREDICT_POLICIES = ("shipped", "multi-turn", "one-question", "fq", "act")
FUSED = ("float32", "bfloat16")  #: fast.fused.FUSED (not imported: the CLI starts without torch)

# The commands' modules are imported when a command runs: check-data, fetch-data and
# bench --ik load no torch.

THREADS_HELP = "torch threads (default: IT2P_THREADS, else 2)"
MAX_SAMPLES = 1000  #: uncertainty.MAX_SAMPLES (not imported here: the parser loads no torch)


def whole_number(text: str, low: int = 1, high: int | None = None) -> int:
    """argparse type: a whole number in [low, high]."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if value < low:
        raise argparse.ArgumentTypeError(f"expected at least {low}, got {value}")
    if high is not None and value > high:
        raise argparse.ArgumentTypeError(f"expected at most {high}, got {value}")
    return value


def positive_int(text: str) -> int:
    """argparse type: a whole number of at least 1."""
    return whole_number(text)


def mc_samples(text: str) -> int:
    """argparse type: a number of MC-dropout samples T, 1 to MAX_SAMPLES."""
    return whole_number(text, 1, MAX_SAMPLES)


def mc_samples_or_zero(text: str) -> int:
    """argparse type: MC-dropout samples T, 0 (one pass, dropout off) to MAX_SAMPLES."""
    return whole_number(text, 0, MAX_SAMPLES)


def _number(text: str) -> float:
    """A command-line number, or argparse's one-line error."""
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None


def level(text: str) -> float:
    """argparse type: a success level strictly between 0 and 1."""
    value = _number(text)
    if not (math.isfinite(value) and 0 < value < 1):
        raise argparse.ArgumentTypeError(f"expected a level strictly between 0 and 1 "
                                         f"(0.98: 98%), got {text}")
    return value


def share(text: str) -> float:
    """argparse type: a share from 0 to 1."""
    value = _number(text)
    if not (math.isfinite(value) and 0 <= value <= 1):
        raise argparse.ArgumentTypeError(f"expected a share from 0 to 1 (0.3: 30%), got {text}")
    return value


def writable_folder(text: str) -> str:
    """argparse type: a folder that is or can be made and written (checked, not made)."""
    path = Path(text)
    probe = path
    while not probe.exists() and probe != probe.parent:
        probe = probe.parent
    if not probe.is_dir():
        raise argparse.ArgumentTypeError(f"cannot write in {text!r}: {str(probe)!r} is not a folder")
    if not os.access(probe, os.W_OK | os.X_OK):
        raise argparse.ArgumentTypeError(f"cannot write in {text!r}: {str(probe)!r} is not writable")
    return text


class Parser(argparse.ArgumentParser):
    """argparse, with its errors as the one line "error: ..." (exit 2) of every command."""

    def error(self, message):
        self.exit(2, f"error: {printable(message)} (see {self.prog} --help)\n")


def command_threads(args) -> int:
    """The torch threads of a command: ``--threads`` as given, else ``IT2P_THREADS`` (the
    lessons' and the test suite's setting), else 2; kept in ``args.threads``. A command sets
    them (torch's threads are the process's); ``main`` gives the caller's back."""
    if args.threads is None:
        from ..settings import lesson_threads
        args.threads = lesson_threads()
    return args.threads


def _reproduce(args) -> int:
    from .reproduce import main as reproduce_main
    command_threads(args)
    return reproduce_main(args)


def train_config(args):
    """The ``TrainConfig`` of a ``train`` command line: the model's defaults
    (``training.configs.training_defaults``), then the flags given, then fast mode's."""
    from ..settings import fast_mode
    from ..training.configs import FAST_TRAINING, TrainConfig, training_defaults
    cfg = TrainConfig(model=args.model, size=args.config, seed=args.seed, device=args.device,
                      threads=command_threads(args), question_loss=args.question_loss,
                      amp=args.amp, answered=args.answered, held_out=args.held_out,
                      **training_defaults(args.model, args.config))
    for key in ("epochs", "images_per_batch", "commands_per_image", "lr", "max_train_images",
                "eval_every"):
        if getattr(args, key) is not None:
            setattr(cfg, key, getattr(args, key))
    if fast_mode():
        for key, value in FAST_TRAINING.items():
            setattr(cfg, key, value)
    return cfg


def _train(args) -> int:
    from ..training.loop import ship, train
    from ..weights import WEIGHTS_DIR
    cfg = train_config(args)
    run_dir = Path(args.run_dir or Path("runs") / args.model)
    summary = train(cfg, run_dir, progress=not args.no_progress)
    if summary["rank"] != 0:  # under torchrun, rank 0 reports and ships
        return 0
    acc = summary["test_accuracy"]
    what = ("test commands whose best question is a valid one" if args.model in ("qgn", "chooser")
            else "the 994 test commands")
    result = f"test accuracy {100 * acc:.2f}% on {what}" if acc is not None else "not evaluated"
    print(f"{args.model}: {result} after {summary['epoch']} epochs, "
          f"{summary['wall_s'] / 60:.1f} min ({summary['world']} process(es))")
    if args.ship:
        command = "python -m it2p_lite train " + " ".join(sys.argv[2:])
        folder = WEIGHTS_DIR if args.ship_to == "package" else Path(args.ship_to or run_dir / "weights")
        path = ship(summary, args.model, command.strip(), folder)
        print(f"shipped {path}")
        if args.model == "chooser":  # a new chooser needs its own ask-or-act threshold
            from .calibrate import calibrate
            entry = calibrate(D.load_dataset(), folder, progress=not args.no_progress)
            print(f"ask-or-act threshold {entry['tau']:.3f} at level {entry['level']} "
                  f"from {entry['calibration_commands']} commands")
    return 0


def _calibrate(args) -> int:
    from ..weights import WEIGHTS_DIR
    from .calibrate import calibrate, calibrate_refusal
    folder = WEIGHTS_DIR if args.weights == "package" else Path(args.weights)
    if args.compare_qgn:
        from .calibrate import compare_qgn
        result = compare_qgn(D.load_dataset(args.data), args.compare_qgn,
                             progress=not args.no_progress)
        print(f"valid best question on the {result.pop('commands')} ambiguous commands of the "
              "calibration images (F_Q alone / F_Q x grounded):")
        for run, r in result.items():
            print(f"  {run}: {100 * r['fq']:.2f}% / {100 * r['combined']:.2f}%")
        return 0
    if args.refusal:
        e = calibrate_refusal(D.load_dataset(args.data), folder, progress=not args.no_progress)
        print(f"{folder / 'refusal.json'}: refusal threshold {e['tau']:.4f} from {e['images']} "
              f"training images ({e['possible_commands']} possible commands naming a colour, "
              f"{e['possible_refused']} refused; {e['impossible_commands']} impossible, "
              f"{e['impossible_not_refused']} not refused)")
        return 0
    entry = calibrate(D.load_dataset(args.data), folder, args.level, progress=not args.no_progress)
    print(f"{folder / 'manifest.json'}: ask-or-act threshold {entry['tau']:.4f} at level "
          f"{entry['level']} from {entry['calibration_commands']} calibration commands")
    return 0


def _predict(args) -> int:
    import torch

    from ..interaction.policy import named_policy
    from .predict import Predictor, predict_cases
    torch.set_num_threads(command_threads(args))
    n = predict_cases(args.cases, args.out,
                      predictor=Predictor(samples=args.samples, policy=named_policy(args.policy)))
    print(f"wrote {n} predictions to {printable(args.out)}")
    return 0


def _check_data(args) -> int:
    from .check_data import check_data
    problems = check_data(args.root, digests=args.digests)
    if problems:
        for p in problems[:20]:
            print(f"error: {printable(p)}", file=sys.stderr)
        if len(problems) > 20:
            print(f"error: ... and {len(problems) - 20} more", file=sys.stderr)
        return 1
    root = D.find_data_root(args.root)
    digests = ", every sha256 as committed" if args.digests else ", sha256 not checked"
    print(f"{printable(root)}: ok ({', '.join(f'{n} {k}' for k, (_s, n) in D.LAYOUT.items())}{digests})")
    return 0


def _fetch(args) -> int:
    n = fetch_data(args.root, base=args.base or UPSTREAM, progress=not args.no_progress,
                   offline=True if args.offline else None)
    print(f"{printable(args.root)}: {n} files downloaded, all digests match")
    return 0


def _release(args) -> int:
    from .assignments import release
    written = release(args.source, args.out, args.lessons, args.site)
    for path in [*written, Path(args.out) / "README.md"]:
        print(f"wrote {printable(path)}")
    return 0


def _grade(args) -> int:
    from .assignments import Limits, grade
    limits = Limits(cell_s=args.cell_timeout, notebook_s=args.notebook_timeout,
                    memory_bytes=args.memory_gib << 30)
    grades = grade(args.submitted, args.source, args.csv, args.feedback, args.lessons, jobs=args.jobs,
                   autograded=args.autograded, sandboxed=not args.unsandboxed, limits=limits)
    totals: dict = {}
    for g in grades:
        got, most, by_hand, held = totals.get((g.student, g.lesson), (0.0, 0.0, 0.0, 0))
        if g.by_hand:  # a written answer: the teacher's to grade
            by_hand += g.max_points
        else:
            got, most, held = got + g.points, most + g.max_points, held + (g.graded == "held")
        totals[(g.student, g.lesson)] = (got, most, by_hand, held)
    for (student, lesson), (got, most, by_hand, held) in sorted(totals.items()):
        left = f", {by_hand:g} more to grade by hand" if by_hand else ""
        flag = ", held for the teacher (see the note in the CSV)" if held else ""
        print(f"{printable(student)} {lesson}: {got:g} of {most:g} points{left}{flag}")
    exercises: dict = {}
    for g in grades:
        if not g.by_hand and g.graded != "by hand":
            n, ok = exercises.get((g.lesson, g.exercise), (0, 0))
            exercises[(g.lesson, g.exercise)] = (n + 1, ok + (g.points == g.max_points))
    for (lesson, exercise), (n, ok) in sorted(exercises.items()):
        print(f"  {lesson} {exercise}: {ok} of {n} passed")
    print(f"wrote {args.csv} and the feedback in {args.feedback}/")
    return 0


def _time_lessons(args) -> int:
    from .lesson_times import main as time_main
    return time_main(args)


def _site(args) -> int:
    from .site import main as site_main
    return site_main(args)


def _bench(args) -> int:
    from .bench import main as bench_main
    if not args.ik:  # bench --ik loads no torch
        command_threads(args)
    return bench_main(args)


def _demo(args) -> int:
    from .demo import main as demo_main
    command_threads(args)
    return demo_main(args)


def parser() -> argparse.ArgumentParser:
    p = Parser(prog="python -m it2p_lite", description=__doc__)
    sub = p.add_subparsers(dest="command", required=True)

    d = sub.add_parser("demo", help="the whole loop on a test image: heatmaps, question, "
                                    "answer, new heatmaps, Baxter's pick in Meshcat")
    d.add_argument("--image", type=int, default=None, help="dataset image (default 76)")
    d.add_argument("--command", default=None,
                   help='the command (default: "pick up the left block" on image 76, else '
                        "the image's first ambiguous simulator case)")
    d.add_argument("--ask", action="store_true", help="type the answer yourself (stdin)")
    d.add_argument("--samples", type=mc_samples, default=100,
                   help=f"MC-dropout samples T (default 100, at most {MAX_SAMPLES})")
    d.add_argument("--figures", type=writable_folder, default="figures")
    d.add_argument("--no-scene", action="store_true", help="skip Meshcat and Chromium")
    d.add_argument("--threads", type=positive_int, default=None, help=THREADS_HELP)
    d.set_defaults(fn=_demo)

    r = sub.add_parser("reproduce", help="print the paper's table and write Fig. 7b")
    r.add_argument("--samples", type=mc_samples_or_zero, default=100,
                   help=f"MC-dropout samples T (default 100, at most {MAX_SAMPLES}; 0: one pass "
                        "with dropout off)")
    r.add_argument("--data", default=None, help="dataset folder (default: IT2P_DATA, data/, ../shared)")
    r.add_argument("--figures", type=writable_folder, default="figures")
    r.add_argument("--threads", type=positive_int, default=None, help=THREADS_HELP)
    r.add_argument("--level", type=level, default=0.98,
                   help="success level of ask-or-act's acts without a question (default 0.98)")
    r.add_argument("--through-predict", action="store_true",
                   help="instead: the one-question row played through predict's interface")
    r.set_defaults(fn=_reproduce)

    t = sub.add_parser("train", help="train a network and ship its weights")
    t.add_argument("model", choices=["t2p", "baseline", "qgn", "chooser"])
    t.add_argument("--epochs", type=positive_int, default=None)
    t.add_argument("--config", default="lite", choices=["lite", "paper"],
                   help="network size: lite (CPU) or paper (Sec. III-C; with t2p also the "
                        "paper's training: Adam 1e-5, batch 8, 300 epochs)")
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--device", default="cpu", help="cpu, cuda or cuda:N (under torchrun "
                                                   "each process takes its own GPU)")
    t.add_argument("--amp", default="auto", choices=["auto", "off", "bf16", "fp16"],
                   help="mixed precision (auto: bf16, or fp16 with loss scaling, on CUDA; "
                        "off on the CPU)")
    t.add_argument("--images-per-batch", type=positive_int, default=None)
    t.add_argument("--commands-per-image", type=positive_int, default=None)
    t.add_argument("--lr", type=float, default=None)
    t.add_argument("--max-train-images", type=positive_int, default=None,
                   help="train on the first N training images only (quick runs)")
    t.add_argument("--eval-every", type=int, default=None,
                   help="test accuracy every N epochs (default 1; always after the last; "
                        "0: never)")
    t.add_argument("--threads", type=positive_int, default=None, help=THREADS_HELP)
    t.add_argument("--run-dir", default=None, help="checkpoints (default runs/MODEL); resumes")
    t.add_argument("--no-ship", dest="ship", action="store_false",
                   help="do not ship the weights at all")
    t.add_argument("--ship-to", default=None, metavar="DIR",
                   help="the folder the weights and their manifest go to (default RUN_DIR/weights; "
                        "'package': into the installed package, what the course uses)")
    t.add_argument("--no-progress", action="store_true")
    t.add_argument("--question-loss", default="pairs", choices=["pairs", "any-valid"],
                   help="F_Q's loss: one cross-entropy per valid question (the paper's), or "
                        "the log of the total probability of the valid questions")
    t.add_argument("--answered", type=share, default=0.0, metavar="P",
                   help="t2p: train this share of the commands as a shorter command with the "
                        "answer's words at its end, as the robot runs them after a question "
                        "(the shipped F_T: 0.3)")
    t.add_argument("--held-out", action="store_true",
                   help="qgn: train on the chooser's training images only, keeping its "
                        "calibration images (every 5th) out, where `calibrate --compare-qgn` "
                        "compares runs")
    t.set_defaults(fn=_train)

    ca = sub.add_parser("calibrate", help="ask-or-act's threshold for the shipped chooser, "
                                          "written to the weights' manifest")
    ca.add_argument("--level", type=level, default=0.98)
    ca.add_argument("--weights", default="package",
                    help="weights folder whose chooser to calibrate (default: the package's)")
    ca.add_argument("--data", default=None, help="dataset folder (default: IT2P_DATA, data/, ../shared)")
    ca.add_argument("--no-progress", action="store_true")
    ca.add_argument("--refusal", action="store_true",
                    help="instead: the threshold for refusing impossible commands (refusal.json)")
    ca.add_argument("--compare-qgn", nargs="+", default=None, metavar="RUN_DIR",
                    help="instead: compare F_Q runs trained with --held-out on the calibration "
                         "images (how often their best question is a valid one)")
    ca.set_defaults(fn=_calibrate)

    pr = sub.add_parser("predict", help="predict a JSONL file of {image, command} cases")
    pr.add_argument("--cases", required=True)
    pr.add_argument("--out", required=True)
    pr.add_argument("--samples", type=int, default=100)
    pr.add_argument("--threads", type=positive_int, default=None, help=THREADS_HELP)
    pr.add_argument("--policy", choices=PREDICT_POLICIES, default="shipped",
                    help="the robot's policy (default: shipped, calibrated ask-or-act that "
                         "refuses impossible commands; see README)")
    pr.set_defaults(fn=_predict)

    b = sub.add_parser("bench", help="time one interaction turn")
    b.add_argument("--json", action="store_true", help="print only the JSON line")
    b.add_argument("--samples", type=mc_samples, default=100)
    b.add_argument("--repeats", type=positive_int, default=20)
    b.add_argument("--threads", type=positive_int, default=None, help=THREADS_HELP)
    b.add_argument("--fused", choices=FUSED, default="float32",
                   help="the fast turn's top-down path (fast.fused; default float32: the same "
                        "maps; bfloat16: faster where the CPU has it)")
    b.add_argument("--stream", type=positive_int, default=None, metavar="N",
                   help="instead: predict's memory over an N-line cases file (use --samples 1)")
    b.add_argument("--predict", type=positive_int, default=None, metavar="N",
                   help="instead: predict's cases/s on N test commands, fast and one at a time")
    b.add_argument("--agreement", type=whole_number, nargs="?", const=0, default=None, metavar="N",
                   help="instead: the fast turn's decisions against T = 100 on all 1,259 test "
                        "cases (N: only the first N of each kind)")
    b.add_argument("--ik", action="store_true",
                   help="instead: Baxter's IK over a 10 x 10 grid of the table, at it and 10 cm above")
    b.set_defaults(fn=_bench)

    rl = sub.add_parser("release", help="the student version of the lessons (nbgrader): "
                                        "solutions replaced by stubs, graders locked, no outputs")
    rl.add_argument("--source", default="notebooks", help="the lessons (default notebooks/)")
    rl.add_argument("--out", default="release", help="where they go (default release/)")
    rl.add_argument("--lessons", nargs="*", default=None, metavar="NN", help="only these lessons")
    rl.add_argument("--site", default=None, metavar="URL",
                    help="the course's website, named in the release's README.md (see site)")
    rl.set_defaults(fn=_release)

    gr = sub.add_parser("grade", help="autograde a folder of submissions (nbgrader): points per "
                                      "student and exercise in a CSV, feedback per student")
    gr.add_argument("submitted", help="a folder holding STUDENT/NN_name.ipynb")
    gr.add_argument("--source", default="notebooks", help="the lessons (default notebooks/)")
    gr.add_argument("--csv", default="grades.csv")
    gr.add_argument("--feedback", default="feedback")
    gr.add_argument("--autograded", default=None, metavar="DIR",
                    help="also keep each submission as executed (DIR/STUDENT/NN_name.ipynb)")
    gr.add_argument("--lessons", nargs="*", default=None, metavar="NN", help="only these lessons")
    gr.add_argument("--jobs", type=positive_int, default=1,
                    help="notebooks graded at once (default 1; each in a sandbox of its own, its "
                         "kernel on the cores / N torch threads)")
    gr.add_argument("--cell-timeout", type=positive_int, default=600, metavar="S",
                    help="seconds a cell may run before its notebook is stopped (default 600)")
    gr.add_argument("--notebook-timeout", type=positive_int, default=1800, metavar="S",
                    help="seconds a notebook may run in all (default 1800)")
    gr.add_argument("--memory-gib", type=positive_int, default=12, metavar="G",
                    help="memory (data) a submission's process may allocate, GiB (default 12)")
    gr.add_argument("--unsandboxed", action="store_true",
                    help="run the submissions without a sandbox (where bubblewrap cannot run): "
                         "each can then read and change the teacher's files")
    gr.set_defaults(fn=_grade)

    tl = sub.add_parser("time-lessons", help="run every lesson as CI does and print how long each takes")
    tl.add_argument("--source", default="notebooks")
    tl.add_argument("--lessons", nargs="*", default=None, metavar="NN")
    tl.add_argument("--full", action="store_true", help="full mode instead of fast mode")
    tl.add_argument("--shared-cache", dest="empty_cache", action="store_false",
                    help="one cache for all lessons (default: each from an empty cache)")
    tl.add_argument("--cache", default=None, help=argparse.SUPPRESS)
    tl.set_defaults(fn=_time_lessons)

    si = sub.add_parser("site", help="the course as a static website: the README and the lessons "
                                     "with their committed outputs (Sphinx; nothing is run)")
    si.add_argument("--out", type=writable_folder, default=str(Path("build") / "site"),
                    help="where it goes (default build/site/, replaced whole)")
    si.add_argument("--answers", action="store_true",
                    help="keep the exercises' reference answers (a teacher's copy; by default "
                         "they are cleared as in the student release)")
    si.set_defaults(fn=_site)

    c = sub.add_parser("check-data", help="validate a dataset folder")
    c.add_argument("root", nargs="?", default=None)
    c.add_argument("--no-digests", dest="digests", action="store_false",
                   help="skip the sha256 check against the committed list (a dataset you "
                        "changed on purpose): the content is still checked")
    c.set_defaults(fn=_check_data)

    f = sub.add_parser("fetch-data", help="download the dataset from the authors' repository")
    f.add_argument("--root", default=str(Path("data") / "it2p-baxter"))
    f.add_argument("--offline", action="store_true",
                   help="refuse every non-local address (also when IT2P_OFFLINE is set)")
    f.add_argument("--base", default=None, help=argparse.SUPPRESS)
    f.add_argument("--no-progress", action="store_true")
    f.set_defaults(fn=_fetch)
    return p


#: The errors that mean bad input or a bad file, printed as one line: (module, class). They
#: are looked up in the modules already loaded, so a command that needs no torch loads none.
USER_ERRORS = (("data", "DataError"), ("app.assignments", "AssignmentError"), ("app.fetch", "FetchError"), ("app.predict", "CasesError"),
               ("pick.kinematics", "UnreachableError"), ("training.configs", "TrainingError"),
               ("weights", "WeightsError"))


#: What the machine refuses: a full disk or quota, a read-only or unwritable folder, a file
#: too large. Told in one line (the file and why), as bad input is.
MACHINE_ERRNOS = (errno.ENOSPC, errno.EDQUOT, errno.EROFS, errno.EACCES, errno.EPERM, errno.EFBIG)


def is_user_error(e: Exception) -> bool:
    if isinstance(e, (ValueError, FileNotFoundError)):
        return True
    if isinstance(e, OSError) and e.errno in MACHINE_ERRNOS:
        return True
    root = __package__.rsplit(".", 1)[0]
    loaded = (sys.modules.get(f"{root}.{module}") for module, _ in USER_ERRORS)
    return any(m is not None and isinstance(e, getattr(m, name))
               for m, (_, name) in zip(loaded, USER_ERRORS))


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised where the command is (as Ctrl-C is) so that its clean-up runs."""


def _terminated(signum, frame):
    signal.signal(signal.SIGTERM, signal.SIG_DFL)  # a second SIGTERM ends it at once
    raise Terminated()


def _one_line_warning(message, category, filename, lineno, file=None, line=None):
    print(f"warning: {printable(message)}", file=file or sys.stderr)


def main(argv=None) -> int:
    args = parser().parse_args(argv)
    in_main_thread = threading.current_thread() is threading.main_thread()
    before = signal.signal(signal.SIGTERM, _terminated) if in_main_thread else None
    torch = sys.modules.get("torch")  # not imported here: some commands load no torch
    threads = torch.get_num_threads() if torch is not None else None
    try:
        with warnings.catch_warnings():  # the package's warnings as one line each, as errors are
            warnings.showwarning = _one_line_warning
            return args.fn(args)
    except KeyboardInterrupt as e:
        terminated = isinstance(e, Terminated)
        notes = getattr(e, "__notes__", ())  # predict's: where the lines done are
        print("; ".join(["terminated" if terminated else "interrupted", *notes]), file=sys.stderr)
        return 128 + (signal.SIGTERM if terminated else signal.SIGINT)
    except Exception as e:  # noqa: BLE001 - re-raised unless it is bad input
        if not is_user_error(e):
            raise
        if isinstance(e, OSError) and e.filename is not None and e.strerror:
            what = f"{e.filename}: {e.strerror}"  # "[Errno 28] ..." said plainly
        else:
            what = str(e)
        print(f"error: {printable(what)}", file=sys.stderr)
        return 2
    finally:
        if in_main_thread:
            signal.signal(signal.SIGTERM, signal.SIG_DFL if before is None else before)
        if threads is not None:  # a command sets its own torch threads: the caller's come back
            torch.set_num_threads(threads)
