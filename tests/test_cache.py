"""The one disk cache (``it2p_lite.infra.cache``): keyed by what made its entries, atomic, merged
under a lock when two processes fill it at once, recomputed when damaged."""
import copy
import dataclasses
import os
import subprocess
import sys
import textwrap

import pytest
import torch

from it2p_lite.infra import cache
from it2p_lite.training.map_cache import heatmap_cache
from it2p_lite.weights import load_t2p

NAMES = ("a", "b")


def test_the_folder_and_the_name_say_what_the_entries_depend_on(tmp_path, monkeypatch):
    monkeypatch.setenv("IT2P_CACHE", str(tmp_path))
    p = cache.cache_path("heatmaps", "digest1", 100)
    assert p.parent == tmp_path and p.name.startswith(f"heatmaps-v{cache.FORMAT}-")
    assert cache.cache_path("heatmaps", "digest2", 100) != p != cache.cache_path("heatmaps", "digest1", 10)
    net = torch.nn.Linear(2, 2)
    before = cache.model_digest(net)
    with torch.no_grad():
        net.weight[0, 0] += 1e-3
    assert cache.model_digest(net) != before


def test_entries_are_merged_and_a_damaged_file_reads_as_empty(tmp_path):
    path = tmp_path / "c.pt"
    one, two = torch.zeros(2), torch.ones(2)
    cache.write(path, {("img1", "cmd"): (one, two)}, NAMES)
    cache.write(path, {("img2", "cmd"): (two, one)}, NAMES)
    got = cache.read(path, NAMES)
    assert set(got) == {("img1", "cmd"), ("img2", "cmd")} and torch.equal(got[("img2", "cmd")][0], two)
    path.write_bytes(path.read_bytes()[:40])  # cut short
    assert cache.read(path, NAMES) == {}
    cache.write(path, {("img3", "cmd"): (one, one)}, NAMES)  # and is rewritten whole
    assert set(cache.read(path, NAMES)) == {("img3", "cmd")}
    assert not list(tmp_path.glob("*.tmp"))


WRITER = textwrap.dedent("""
    import sys, torch
    from it2p_lite.infra import cache
    path, who = sys.argv[1], sys.argv[2]
    for k in range(25):
        cache.write(path, {(who, str(k)): (torch.full((64,), float(k)), torch.zeros(1))}, ("a", "b"))
""")


@pytest.mark.slow
def test_two_processes_filling_one_cache_keep_both_entries(tmp_path):
    path = tmp_path / "shared.pt"
    procs = [subprocess.Popen([sys.executable, "-c", WRITER, str(path), who]) for who in ("p1", "p2")]
    assert [p.wait(timeout=120) for p in procs] == [0, 0]
    got = cache.read(path, NAMES)
    assert len(got) == 50 and {w for w, _ in got} == {"p1", "p2"}


def test_maps_are_keyed_by_the_image_file_not_its_number(dataset, tmp_path, monkeypatch):
    monkeypatch.setenv("IT2P_CACHE", str(tmp_path / "cache"))
    t2p = load_t2p()
    key = [(15, "pick up the left block")]
    first = heatmap_cache(t2p, dataset, key, samples=2, progress=False)
    other = tmp_path / "other"  # the same dataset but image 15 replaced by image 19
    (other / "train_img").mkdir(parents=True)
    (other / "train_img" / "0015.jpg").write_bytes(dataset.image_path(19).read_bytes())
    swapped = type(dataset)(root=other)
    second = heatmap_cache(t2p, swapped, key, samples=2, progress=False)
    assert not torch.equal(first[key[0]][0], second[key[0]][0])
    again = heatmap_cache(t2p, dataset, key, samples=2, progress=False)
    assert torch.equal(first[key[0]][0], again[key[0]][0])


def test_a_remembered_value_is_computed_once_and_read_back_as_json(tmp_path, monkeypatch):
    monkeypatch.setenv("IT2P_CACHE", str(tmp_path))
    calls = []

    def compute():
        calls.append(1)
        return {"history": [(1, 0.5)]}
    first = cache.remember("history", {"seed": 0}, compute)
    assert first == cache.remember("history", {"seed": 0}, compute) == {"history": [[1, 0.5]]}
    assert len(calls) == 1  # the second call read the file
    cache.remember("history", {"seed": 1}, compute)  # what it depends on is part of the key
    assert len(calls) == 2
    for f in tmp_path.glob("history-*.json"):
        f.write_text(f.read_text()[:10])  # damaged: computed again, and kept again
    assert cache.remember("history", {"seed": 0}, compute) == first and len(calls) == 3
    assert cache.remember("history", {"seed": 0}, compute) == first and len(calls) == 3
    assert not list(tmp_path.glob("*.tmp"))


def test_a_value_is_still_returned_where_the_cache_cannot_be_written(tmp_path, monkeypatch):
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    monkeypatch.setenv("IT2P_CACHE", str(blocker / "cache"))  # under a file: no folder possible
    assert cache.remember("history", {}, lambda: [1.5]) == [1.5]


REMEMBERER = textwrap.dedent("""
    import sys, time
    from it2p_lite.infra import cache
    def compute():
        with open(sys.argv[1], "a") as f:
            f.write("computed\\n")
        time.sleep(1.5)
        return [42]
    print(cache.remember("slow", {"x": 1}, compute))
""")


@pytest.mark.slow
def test_processes_asking_at_once_compute_a_remembered_value_once(tmp_path):
    log = tmp_path / "computed.txt"
    env = {**os.environ, "IT2P_CACHE": str(tmp_path / "cache")}
    procs = [subprocess.Popen([sys.executable, "-c", REMEMBERER, str(log)], env=env,
                              stdout=subprocess.PIPE, text=True) for _ in range(3)]
    outs = [p.communicate(timeout=120)[0] for p in procs]
    assert [p.returncode for p in procs] == [0, 0, 0] and outs == ["[42]\n"] * 3
    assert log.read_text() == "computed\n"  # one computed, the others waited and read its file


def test_a_remembered_training_history_depends_on_the_config_the_data_and_the_code(
        dataset, tmp_path, monkeypatch):
    from it2p_lite.training import loop as train
    monkeypatch.setenv("IT2P_CACHE", str(tmp_path))
    runs = []

    def fake_train(cfg, run_dir, ds=None, **kw):  # what train returns, without the minutes
        runs.append(cfg.seed)
        return {"history": [{"epoch": 1, "loss": 0.1 * (cfg.seed + 1), "test_accuracy": 0.5}]}
    monkeypatch.setattr(train, "train", fake_train)
    cfg = train.TrainConfig(epochs=1, max_train_images=2, seed=0)
    h = train.remembered_history(cfg, dataset)
    assert h == train.remembered_history(cfg, dataset) and runs == [0]
    assert train.remembered_history(train.TrainConfig(epochs=1, max_train_images=2, seed=1),
                                    dataset)[0]["loss"] == 0.2 and runs == [0, 1]
    monkeypatch.setattr(cache, "package_digest", lambda: "the code changed")
    train.remembered_history(cfg, dataset)
    assert runs == [0, 1, 0]
    edited = copy.deepcopy(dataset)  # the same folder, one command edited in memory
    first = next(iter(edited.commands))
    edited.commands[first][0] = dataclasses.replace(edited.commands[first][0], text="pick up it")
    assert edited.digest() != dataset.digest()
    train.remembered_history(cfg, edited)
    assert runs == [0, 1, 0, 0]
    with pytest.raises(ValueError, match="unknown model"):  # a bad config: one line, nothing run
        train.remembered_history(train.TrainConfig(model="nope"), dataset)
    assert runs == [0, 1, 0, 0]


def test_the_package_digest_changes_with_any_file_of_the_package(tmp_path, monkeypatch):
    fake = tmp_path / "pkg"
    (fake / "sub").mkdir(parents=True)
    (fake / "cache.py").write_text("x = 1\n")
    (fake / "sub" / "w.pt").write_bytes(b"\x00\x01")
    monkeypatch.setattr(cache, "__file__", str(fake / "cache.py"))
    before = cache.package_digest()
    (fake / "__pycache__").mkdir()
    (fake / "__pycache__" / "cache.cpython.pyc").write_bytes(b"compiled")
    assert cache.package_digest() == before  # compiled files are not the package's content
    (fake / "sub" / "w.pt").write_bytes(b"\x00\x02")
    assert cache.package_digest() != before
