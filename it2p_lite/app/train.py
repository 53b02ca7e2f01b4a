"""``python -m it2p_lite train MODEL``: train one network (``training.loop.train``) and ship
its weights with their manifest; a new chooser is calibrated at once (``calibrate``). Each
network's defaults are its config's (``training.configs.training_defaults``); the flags
given replace them."""
from __future__ import annotations

import sys
from pathlib import Path

from .arguments import add_threads, command_threads, positive_int, share, whole_number_or_zero

MODELS = ("t2p", "baseline", "qgn", "chooser")
#: The flags that replace a default of the model's config when given.
OVERRIDES = ("epochs", "images_per_batch", "commands_per_image", "lr", "max_train_images",
             "eval_every", "clear_every")


def add_arguments(p) -> None:
    p.add_argument("model", choices=MODELS)
    p.add_argument("--epochs", type=positive_int, default=None)
    p.add_argument("--config", default="lite", choices=["lite", "paper"],
                   help="network size: lite (CPU) or paper (Sec. III-C; with t2p also the "
                        "paper's training: Adam 1e-5, batch 8, 300 epochs)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--device", default="cpu", help="cpu, cuda or cuda:N (under torchrun "
                                                   "each process takes its own GPU)")
    p.add_argument("--amp", default="auto", choices=["auto", "off", "bf16", "fp16"],
                   help="mixed precision (auto: bf16, or fp16 with loss scaling, on CUDA; "
                        "off on the CPU)")
    p.add_argument("--images-per-batch", type=positive_int, default=None)
    p.add_argument("--commands-per-image", type=positive_int, default=None)
    p.add_argument("--lr", type=float, default=None)
    p.add_argument("--max-train-images", type=positive_int, default=None,
                   help="train on the first N training images only (quick runs)")
    p.add_argument("--eval-every", type=int, default=None,
                   help="test accuracy every N epochs (default 1; always after the last; "
                        "0: never)")
    add_threads(p)
    p.add_argument("--run-dir", default=None, help="checkpoints (default runs/MODEL); resumes")
    p.add_argument("--no-ship", dest="ship", action="store_false",
                   help="do not ship the weights at all")
    p.add_argument("--ship-to", default=None, metavar="DIR",
                   help="the folder the weights and their manifest go to (default RUN_DIR/weights; "
                        "'package': into the installed package, what the course uses)")
    p.add_argument("--no-progress", action="store_true")
    p.add_argument("--question-loss", default="pairs", choices=["pairs", "any-valid"],
                   help="F_Q's loss: one cross-entropy per valid question (the paper's), or "
                        "the log of the total probability of the valid questions")
    p.add_argument("--answered", type=share, default=0.0, metavar="P",
                   help="t2p: train this share of the commands as a shorter command with the "
                        "answer's words at its end, as the robot runs them after a question "
                        "(the shipped F_T: 0.3)")
    p.add_argument("--held-out", action="store_true",
                   help="qgn: train on the chooser's training images only, keeping its "
                        "calibration images (every 5th) out, where `calibrate --compare-qgn` "
                        "compares runs")
    p.add_argument("--clear-every", type=whole_number_or_zero, default=None, metavar="N",
                   help="chooser: every Nth clear (not ambiguous) command of each training "
                        "image also teaches \"This one?\" (0: only the question lists; the "
                        "shipped chooser: 1, all)")


def train_config(args):
    """The ``TrainConfig`` of a ``train`` command line: the model's defaults
    (``training.configs.training_defaults``), then the flags given, then fast mode's."""
    from ..settings import fast_mode
    from ..training.configs import FAST_TRAINING, TrainConfig, training_defaults
    cfg = TrainConfig(model=args.model, size=args.config, seed=args.seed, device=args.device,
                      threads=command_threads(args), question_loss=args.question_loss,
                      amp=args.amp, answered=args.answered, held_out=args.held_out,
                      **training_defaults(args.model, args.config))
    for key in OVERRIDES:
        if getattr(args, key) is not None:
            setattr(cfg, key, getattr(args, key))
    if fast_mode():
        for key, value in FAST_TRAINING.items():
            setattr(cfg, key, value)
    return cfg


def main(args) -> int:
    from .. import data as D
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
                  f"from {entry['calibration_commands']} calibration commands")
    return 0
