import os

import pytest
import torch

from it2p_lite.training.loop import TrainConfig, train

from helpers import RunsCommand, assert_cli_error


class Interrupt(Exception):
    pass


@pytest.mark.slow
def test_resume_after_interruption_equals_uninterrupted_run(dataset, tmp_path):
    cfg = TrainConfig(epochs=2, max_train_images=8, commands_per_image=4, warmup_steps=2,
                      eval_every=99)
    full = train(cfg, tmp_path / "full", dataset, progress=False, log=lambda s: None)

    def stop_after_first_epoch(msg):
        if msg.startswith("epoch 1/"):
            raise Interrupt

    with pytest.raises(Interrupt):
        train(cfg, tmp_path / "cut", dataset, progress=False, log=stop_after_first_epoch)
    logs = []
    resumed = train(cfg, tmp_path / "cut", dataset, progress=False, log=logs.append)
    assert logs[0].startswith("resumed from") and "after epoch 1" in logs[0]
    assert [h["epoch"] for h in resumed["history"]] == [1, 2]
    a, b = full["model"].state_dict(), resumed["model"].state_dict()
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert resumed["history"][-1]["loss"] < resumed["history"][0]["loss"] * 1.5
    # F_T trains channels-last (the layout oneDNN convolves fastest), a resumed run too
    convs = [m.weight for m in resumed["model"].modules()
             if isinstance(m, torch.nn.Conv2d) and m.kernel_size == (3, 3)]
    assert convs and all(w.is_contiguous(memory_format=torch.channels_last) for w in convs)


def test_resume_refuses_another_configuration(dataset, tmp_path):
    cfg = TrainConfig(epochs=1, max_train_images=4, commands_per_image=2, eval_every=99)
    train(cfg, tmp_path, dataset, progress=False, log=lambda s: None)
    with pytest.raises(RuntimeError, match="another configuration"):
        train(TrainConfig(epochs=1, max_train_images=4, commands_per_image=2, eval_every=99,
                          seed=1), tmp_path, dataset, progress=False, log=lambda s: None)


CHECKPOINT_PWNED = "/tmp/it2p_checkpoint_pwned"


def _train_args(run_dir):
    return ["train", "t2p", "--epochs", "1", "--max-train-images", "4", "--commands-per-image", "2",
            "--eval-every", "0", "--no-ship", "--no-progress", "--run-dir", str(run_dir)]


@pytest.fixture(scope="module")
def checkpoint_bytes(dataset, tmp_path_factory):
    """The checkpoint of one tiny run trained through the CLI (trained once per module)."""
    from it2p_lite.app.cli import main
    run_dir = tmp_path_factory.mktemp("tiny_run")
    assert main(_train_args(run_dir)) == 0
    ck = run_dir / "checkpoint.pt"
    assert torch.load(ck, weights_only=True)["state"]["epoch"] == 1  # tensors and numbers only
    return ck.read_bytes()


@pytest.mark.parametrize("damage", ["truncated", "runs-a-command"])
def test_a_damaged_checkpoint_is_refused_in_one_line_and_runs_nothing(checkpoint_bytes, tmp_path, capsys, damage):
    from it2p_lite.app.cli import main
    ck = tmp_path / "checkpoint.pt"
    if damage == "truncated":
        ck.write_bytes(checkpoint_bytes[: len(checkpoint_bytes) // 2])
    else:
        torch.save({"config": RunsCommand(CHECKPOINT_PWNED)}, ck)
    capsys.readouterr()
    assert main(_train_args(tmp_path)) == 2
    err = capsys.readouterr().err
    assert_cli_error(err, "delete it")
    assert err.startswith(f"error: {ck}: not a readable checkpoint")
    assert not os.path.exists(CHECKPOINT_PWNED)
