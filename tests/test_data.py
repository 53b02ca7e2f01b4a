import io
import pickle
import zipfile
from pathlib import Path

import cv2
import numpy as np
import pytest

from it2p_lite import data as D
from it2p_lite import heatmaps

from helpers import RunsCommand, run_cli


def test_counts_and_split(dataset):
    assert len(dataset.commands) == 478
    assert sum(len(v) for v in dataset.commands.values()) == 20349
    assert len(dataset.test_commands()) == 994
    assert len(dataset.simulator_cases()) == 265
    assert len(dataset.train_ids) == 455 and set(dataset.train_ids).isdisjoint(dataset.test_ids)


def test_questions_read_safely(dataset):
    q = dataset.questions("ambiguous", 0)
    assert q["pick up the left block"] == ["yellow", "blue"]
    fixed = dataset.questions("ambiguous", 382)
    assert all(l in D.QUESTIONS for v in fixed.values() for l in v)  # 'yelow' is mended


def test_gaussian_heatmap_matches_resized_full_map():
    yy, xx = np.mgrid[0:250, 0:250]
    full = np.exp(-((xx - 100.3) ** 2 + (yy - 57) ** 2) / (2 * heatmaps.GT_VARIANCE)).astype(np.float32)
    ref = cv2.resize(full, (64, 64), interpolation=cv2.INTER_LINEAR)
    ours = heatmaps.gaussian_heatmap(100.3, 57)
    assert ours.shape == (64, 64) and ours.max() <= 1
    assert np.abs(ours - ref).max() < 1e-3


def test_argmax_maps_back_and_success_radius():
    px, py = heatmaps.heatmap_argmax(heatmaps.gaussian_heatmap(200, 30))
    assert heatmaps.is_success(px, py, 200, 30)
    assert heatmaps.is_success(0, 0, 19.0, 0) and not heatmaps.is_success(0, 0, 19.6, 0)


def _npz_with(payload: bytes, path: Path):
    header = io.BytesIO()
    np.lib.format.write_array_header_1_0(header, {"descr": "|O", "fortran_order": False, "shape": ()})
    with zipfile.ZipFile(path, "w") as zf:
        zf.writestr("arr_0.npy", header.getvalue() + payload)


def test_tampered_pickle_is_refused_and_runs_nothing(tmp_path):
    p = tmp_path / "0000.npz"
    _npz_with(pickle.dumps(RunsCommand("/tmp/it2p_pwned"), protocol=2), p)
    with pytest.raises(D.DataError, match=f"{p}.*forbidden global (posix|os).system"):
        D.load_question_file(p)
    assert not Path("/tmp/it2p_pwned").exists()


def test_unexpected_class_is_refused(tmp_path):
    p = tmp_path / "0001.npz"
    import collections
    _npz_with(pickle.dumps(collections.OrderedDict(a=["red"]), protocol=2), p)
    with pytest.raises(D.DataError, match="forbidden global collections.OrderedDict"):
        D.load_question_file(p)


def test_plain_question_file_round_trips(tmp_path):
    p = tmp_path / "0002.npz"
    np.savez(p, {"pick up the block\n": ["red", "upper"]})
    assert D.load_question_file(p) == {"pick up the block": ["red", "upper"]}


def test_check_data_cli_ok_and_names_bad_file(dataset, tmp_path):
    ok = run_cli("check-data", str(dataset.root))
    assert ok.returncode == 0, ok.stderr
    bad = tmp_path / "it2p-baxter"
    for folder in D.LAYOUT:
        (bad / folder).mkdir(parents=True)
        for f in (dataset.root / folder).iterdir():
            (bad / folder / f.name).symlink_to(f)
    (bad / "train_img" / "0007.jpg").unlink()
    (bad / "train_img" / "0007.jpg").write_bytes(b"not a jpeg")
    r = run_cli("check-data", str(bad))
    assert r.returncode != 0
    assert "0007.jpg" in r.stderr and "Traceback" not in r.stderr


def test_images_of_any_layout_convert():
    for im in (np.zeros((5, 7), np.uint8), np.zeros((5, 7, 4), np.uint8),
               np.zeros((5, 7, 3), np.uint16), np.ones((5, 7, 3), np.float32)):
        out = D.to_rgb_uint8(im)
        assert out.shape == (5, 7, 3) and out.dtype == np.uint8
    with pytest.raises(D.DataError, match="NaN"):
        D.to_rgb_uint8(np.full((4, 4, 3), np.nan, np.float32))


def test_blocks_of_an_image_with_their_colours(dataset):
    blocks = dataset.blocks(15)
    assert [(b.x, b.y, b.colour) for b in blocks] == [(38.0, 102.0, "purple"), (144.0, 195.0, "blue"),
                                                      (217.0, 82.0, "yellow")]
    for i in dataset.test_ids:
        centres = {(c.x, c.y) for c in dataset.commands[i]}
        assert {(b.x, b.y) for b in dataset.blocks(i)} == centres
        assert all(b.colour in D.COLOURS for b in dataset.blocks(i))
    assert D.command_colour("pick up the bottom block which color is blue") == "blue"
    assert D.command_colour("pick up the blue block between the purple block and the red block") == "blue"
    assert D.command_colour("pick up the block between the purple block and the red block") is None


def _zeros_npz(path, n_bytes, declared=None):
    """An .npz whose one entry inflates to ``n_bytes`` zero bytes (a few kB compressed);
    with ``declared``, its headers lie that the entry is that many bytes."""
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("arr_0.npy", bytes(n_bytes))
    if declared is not None:
        raw = bytearray(path.read_bytes())
        local, central = raw.find(b"PK\x03\x04"), raw.find(b"PK\x01\x02")
        raw[local + 22: local + 26] = declared.to_bytes(4, "little")
        raw[central + 24: central + 28] = declared.to_bytes(4, "little")
        path.write_bytes(bytes(raw))


@pytest.mark.parametrize("declared", [None, 1000, D.MAX_NPZ_ENTRY],
                         ids=["honest-64MB", "claims-1kB", "claims-the-limit"])
def test_zip_bomb_entry_is_refused_without_inflating_it(tmp_path, declared):
    import tracemalloc
    p = tmp_path / "0003.npz"
    _zeros_npz(p, 64 * 1024 * 1024, declared)
    assert p.stat().st_size < 200_000
    tracemalloc.start()
    with pytest.raises(D.DataError, match=f"{p}: .*(too large|inflates past|refused)"):
        D.load_question_file(p)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert peak < D.MAX_NPZ_ENTRY + 4 * 1024 * 1024  # at most the cap is ever inflated


def test_many_entries_are_refused(tmp_path):
    p = tmp_path / "0004.npz"
    with zipfile.ZipFile(p, "w") as zf:
        for k in range(1000):
            zf.writestr(f"arr_{k}.npy", b"")
    with pytest.raises(D.DataError, match="expected one entry arr_0.npy"):
        D.load_question_file(p)
