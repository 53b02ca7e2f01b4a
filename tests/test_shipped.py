"""The shipped weights: verified on load, and as good as the manifest says."""
import json
import shutil

import pytest
import torch

from it2p_lite import table, weights


def test_manifest_records_how_weights_were_made():
    m = weights.manifest()
    for name in ("t2p", "baseline", "qgn", "chooser"):
        e = m[name]
        assert e["command"].startswith("python -m it2p_lite train " + name)
        assert {"seed", "wall_minutes", "test_accuracy", "sha256"} <= set(e)
    # F_T trains on a laptop: its typical epoch (the median; an epoch that shared the cores
    # with other work runs long) times the epochs is at most 15 minutes
    ends = [0.0] + [h["wall_s"] for h in m["t2p"]["history"]]
    epochs = sorted(b - a for a, b in zip(ends, ends[1:]))
    assert len(epochs) == m["t2p"]["epochs"]
    assert epochs[len(epochs) // 2] * len(epochs) / 60 <= 15


def test_shipped_t2p_beats_the_paper_on_the_994_commands(dataset):
    cases = table.case_set(dataset, "unambiguous")
    assert len(cases) == 994
    row = table.score("t2p", "unambiguous",
                         table.t2p_predictions(weights.load_t2p(), dataset, cases, samples=0), cases)
    assert row.accuracy >= 98.49


def test_shipped_baseline_is_near_the_paper(dataset):
    cases = table.case_set(dataset, "unambiguous")
    row = table.score("baseline", "unambiguous",
                         table.baseline_predictions(weights.load_baseline(), dataset, cases), cases)
    assert 50 <= row.accuracy <= 90


def test_altered_or_truncated_weights_are_refused(tmp_path, monkeypatch):
    for f in ("manifest.json", "t2p.pt"):
        shutil.copy(weights.WEIGHTS_DIR / f, tmp_path / f)
    data = (tmp_path / "t2p.pt").read_bytes()
    (tmp_path / "t2p.pt").write_bytes(data[: len(data) // 2])
    with pytest.raises(weights.WeightsError, match="does not match"):
        weights.load_state("t2p", tmp_path)
    # a file that matches its digest but is not a weights-only checkpoint is refused too
    torch.save({"f": print}, tmp_path / "t2p.pt")
    m = json.loads((tmp_path / "manifest.json").read_text())
    from it2p_lite.weights import sha256
    m["t2p"]["sha256"] = sha256(tmp_path / "t2p.pt")
    (tmp_path / "manifest.json").write_text(json.dumps(m))
    with pytest.raises(weights.WeightsError, match="cannot be read"):
        weights.load_state("t2p", tmp_path)


def test_each_caller_gets_its_own_copy_of_a_shipped_network():
    a, b = weights.load_t2p(), weights.load_t2p()
    assert a is not b
    with torch.no_grad():
        next(a.parameters()).add_(1.0)
    a.decode = None  # a caller patching its copy changes no one else's
    c = weights.load_t2p()
    assert torch.equal(next(b.parameters()), next(c.parameters()))
    assert not torch.equal(next(a.parameters()), next(c.parameters())) and callable(c.decode)


def test_ship_records_the_model_config_digest_the_loader_checks(tmp_path):
    from it2p_lite.hourglass import LITE, Text2Pickup
    from it2p_lite.training.loop import ship
    torch.manual_seed(0)
    summary = {"model": Text2Pickup(LITE), "config": {"size": "lite", "seed": 0}, "epoch": 1,
               "wall_s": 1.0, "test_accuracy": None, "history": []}
    ship(summary, "t2p", "python -m it2p_lite train t2p", tmp_path)
    entry = weights.manifest(tmp_path)["t2p"]
    assert entry["model_config_sha256"] == weights.model_config_digest(LITE.to_dict())
    assert weights.load_t2p(directory=tmp_path).config == LITE
