"""The paper-size network and its training settings, mixed precision, and the errors a
training command line gets before any data is read (devices: ``test_bad_input.py``)."""
import math

import pytest
import torch

from it2p_lite.training import loop as T
from it2p_lite.app.cli import main, parse_args
from it2p_lite.app.train import train_config
from it2p_lite.hourglass import PAPER

from helpers import assert_cli_error


def test_config_paper_is_the_papers_network_and_training(monkeypatch):
    monkeypatch.delenv("IT2P_FAST", raising=False)
    cfg = train_config(parse_args(["train", "t2p", "--config", "paper", "--device", "cuda"]))
    assert cfg.model_config == PAPER
    assert (PAPER.input_size, PAPER.channels, PAPER.depth, PAPER.heatmap_size) == (256, 256, 4, 64)
    assert (cfg.images_per_batch * cfg.commands_per_image, cfg.lr, cfg.epochs) == (8, 1e-5, 300)
    assert cfg.device == "cuda" and cfg.amp == "auto"
    cfg = train_config(parse_args(["train", "t2p", "--config", "paper", "--epochs", "2",
                                            "--lr", "3e-4", "--amp", "off"]))
    assert (cfg.epochs, cfg.lr, cfg.amp, cfg.images_per_batch) == (2, 3e-4, "off", 8)
    lite = train_config(parse_args(["train", "t2p"]))
    assert (lite.size, lite.images_per_batch, lite.commands_per_image) == ("lite", 4, 16)
    assert lite.answered == 0.0
    shipped = train_config(parse_args(["train", "t2p", "--answered", "0.3"]))
    assert shipped.answered == 0.3


@pytest.mark.parametrize("bad", ["1.5", "-0.1", "nan", "some"])
def test_answered_takes_a_share(bad, capsys, tmp_path):
    with pytest.raises(SystemExit) as e:
        main(["train", "t2p", "--run-dir", str(tmp_path), "--answered", bad])
    assert e.value.code == 2
    assert_cli_error(capsys.readouterr().err, "--answered")
    assert not any(tmp_path.iterdir())


def _one_step(size, amp, dataset, tmp_path, monkeypatch):
    """One epoch on 2 images; returns the summary, the stem's output dtype and the first weights."""
    seen = {}
    build = T.build_model

    def record_dtype(_module, _inputs, out):
        seen.setdefault("dtype", out.dtype)

    def spy(cfg, *args):
        model = build(cfg, *args)
        model.stem.register_forward_hook(record_dtype)
        seen["init"] = {k: v.clone() for k, v in model.state_dict().items()}
        return model

    monkeypatch.setattr(T, "build_model", spy)
    extra = {**T.PAPER_TRAINING, "epochs": 1} if size == "paper" else {"epochs": 1}
    cfg = T.TrainConfig(size=size, **extra, max_train_images=2, amp=amp, eval_every=0, flip=False)
    summary = T.train(cfg, tmp_path, dataset, progress=False, log=lambda s: None)
    loss = summary["history"][0]["loss"]
    assert math.isfinite(loss) and 0 < loss < 1
    after = summary["model"].state_dict()
    changed = [k for k in after if after[k].dtype.is_floating_point and not torch.equal(after[k], seen["init"][k])]
    assert changed and all(after[k].dtype == torch.float32 for k in changed)  # float32 weights
    assert summary["test_accuracy"] is None  # --eval-every 0
    return summary, seen["dtype"]


def test_paper_size_network_takes_a_training_step_on_the_cpu(dataset, tmp_path, monkeypatch):
    summary, dtype = _one_step("paper", "off", dataset, tmp_path, monkeypatch)
    assert dtype == torch.float32
    assert sum(p.numel() for p in summary["model"].parameters()) > 18_000_000


def test_a_bf16_training_step_keeps_float32_master_weights(dataset, tmp_path, monkeypatch):
    """bfloat16 autocast on the CPU (the paper-size network in bf16 takes over 3 minutes a
    step on a CPU without bf16 instructions; the layers are the same as the lite one's)."""
    _, dtype = _one_step("lite", "bf16", dataset, tmp_path, monkeypatch)
    assert dtype == torch.bfloat16


@pytest.mark.parametrize("argv, message", [
    (["--amp", "fp16"], "needs --device cuda"),
    (["--eval-every", "-1"], "eval_every must be 0"),
    (["--lr", "nan"], "lr must be a positive number"),
    (["--epochs", "0"], None),  # argparse: "expected at least 1"
    (["--held-out"], "held_out: only qgn has the choice"),
    (["--clear-every", "2"], "clear_every: only the chooser"),
], ids=["fp16-on-cpu", "negative-eval-every", "nan-lr", "zero-epochs", "held-out-t2p",
        "clear-every-t2p"])
def test_bad_training_settings_get_a_one_line_error_before_any_work(argv, message, capsys, tmp_path):
    if message is None:
        with pytest.raises(SystemExit) as e:
            main(["train", "t2p", "--run-dir", str(tmp_path), *argv])
        assert e.value.code == 2 and "expected at least 1" in capsys.readouterr().err
        return
    assert main(["train", "t2p", "--run-dir", str(tmp_path), "--no-ship", *argv]) == 2
    assert_cli_error(capsys.readouterr().err, message)
    assert not any(tmp_path.iterdir())  # nothing written


def test_question_networks_train_on_the_cpu_only(capsys, tmp_path):
    assert main(["train", "qgn", "--device", "cuda", "--run-dir", str(tmp_path), "--no-ship"]) == 2
    assert "qgn trains on the CPU" in capsys.readouterr().err


@pytest.mark.parametrize("value, expected", [("", 2), ("1", 1), (" 3 ", 3), ("0", None),
                                             ("two", None), ("-1", None)])
def test_lesson_threads_read_it2p_threads(monkeypatch, value, expected):
    from it2p_lite.settings import lesson_threads
    from it2p_lite.training.configs import TrainConfig
    monkeypatch.setenv("IT2P_THREADS", value)
    if expected is None:
        with pytest.raises(ValueError, match="IT2P_THREADS must be a whole number of at least 1"):
            lesson_threads()
        return
    assert lesson_threads() == expected == TrainConfig().threads


def test_the_suites_workers_do_not_ask_for_more_threads_than_the_cores(suite_workers):
    """Under pytest-xdist (pyproject's addopts) the workers together use no more torch threads
    than there are cores, unless IT2P_THREADS says otherwise (conftest.py; on 2 cores, 2
    workers of 2 threads ran the suite in 22 min, of 1 thread in 10-12), and at most 2
    a worker, the counts the notebooks' outputs are checked at."""
    import os
    from it2p_lite.settings import lesson_threads
    workers, users_threads = suite_workers
    assert torch.get_num_threads() == lesson_threads()
    if workers > 1 and users_threads is None:
        assert torch.get_num_threads() <= 2
        assert workers * torch.get_num_threads() <= max(len(os.sched_getaffinity(0)), workers)


def test_training_gives_the_callers_torch_threads_back(dataset, tmp_path):
    before = torch.get_num_threads()
    try:
        torch.set_num_threads(1)
        cfg = T.TrainConfig(epochs=1, max_train_images=2, eval_every=0, threads=2)
        seen = []
        T.train(cfg, tmp_path, dataset, progress=False, log=lambda s: seen.append(torch.get_num_threads()))
        assert 2 in seen  # it trained with its own
        assert torch.get_num_threads() == 1
    finally:
        torch.set_num_threads(before)
