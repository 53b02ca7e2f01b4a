"""The one disk cache (``it2p_lite.cache``): keyed by what made its entries, atomic, merged
under a lock when two processes fill it at once, recomputed when damaged."""
import subprocess
import sys
import textwrap

import torch

from it2p_lite import cache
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
    from it2p_lite import cache
    path, who = sys.argv[1], sys.argv[2]
    for k in range(25):
        cache.write(path, {(who, str(k)): (torch.full((64,), float(k)), torch.zeros(1))}, ("a", "b"))
""")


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
