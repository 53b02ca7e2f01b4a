import pytest
import torch

from it2p_lite.train import TrainConfig, train


class Interrupt(Exception):
    pass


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


def test_resume_refuses_another_configuration(dataset, tmp_path):
    cfg = TrainConfig(epochs=1, max_train_images=4, commands_per_image=2, eval_every=99)
    train(cfg, tmp_path, dataset, progress=False, log=lambda s: None)
    with pytest.raises(RuntimeError, match="another configuration"):
        train(TrainConfig(epochs=1, max_train_images=4, commands_per_image=2, eval_every=99,
                          seed=1), tmp_path, dataset, progress=False, log=lambda s: None)


class _RunsCommand:
    def __reduce__(self):
        import os
        return (os.system, ("touch /tmp/it2p_checkpoint_pwned",))


@pytest.mark.parametrize("damage", ["truncated", "runs-a-command"])
def test_a_damaged_checkpoint_is_refused_in_one_line_and_runs_nothing(dataset, tmp_path, capsys, damage):
    from it2p_lite.cli import main
    args = ["train", "t2p", "--epochs", "1", "--max-train-images", "4", "--commands-per-image", "2",
            "--eval-every", "0", "--no-ship", "--no-progress", "--run-dir", str(tmp_path)]
    assert main(args) == 0
    ck = tmp_path / "checkpoint.pt"
    assert torch.load(ck, weights_only=True)["state"]["epoch"] == 1  # tensors and numbers only
    if damage == "truncated":
        ck.write_bytes(ck.read_bytes()[: ck.stat().st_size // 2])
    else:
        torch.save({"config": _RunsCommand()}, ck)
    capsys.readouterr()
    assert main(args) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"error: {ck}: not a readable checkpoint") and "\n" not in err
    assert "delete it" in err
    import os
    assert not os.path.exists("/tmp/it2p_checkpoint_pwned")
