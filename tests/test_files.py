"""Paths that are not regular files are refused in one line, never blocked on (issue 30)."""
import os
import threading

from it2p_lite import data as D
from it2p_lite import weights as W
from it2p_lite.infra.files import not_a_file


def _odd_paths(tmp_path):
    fifo = tmp_path / "pipe.jpg"
    os.mkfifo(fifo)
    loop = tmp_path / "loop.jpg"
    os.symlink(loop, loop)
    broken = tmp_path / "broken.jpg"
    os.symlink(tmp_path / "nowhere", broken)
    folder = tmp_path / "folder.jpg"
    folder.mkdir()
    return {fifo: "named pipe", loop: "loop of symbolic links", broken: "broken symbolic link",
            folder: "folder", "/dev/zero": "device", tmp_path / "none.jpg": "missing"}


def test_not_a_file_says_what_a_path_is(tmp_path):
    for path, words in _odd_paths(tmp_path).items():
        assert words in not_a_file(path), path
    (tmp_path / "a.jpg").write_bytes(b"x")
    assert not_a_file(tmp_path / "a.jpg") is None


def _within(seconds, fn, *args):
    """fn(*args)'s exception, raised within ``seconds`` (a blocking open fails the test)."""
    out = {}
    def run():
        try:
            fn(*args)
        except Exception as e:  # noqa: BLE001
            out["error"] = e
    t = threading.Thread(target=run, daemon=True)
    t.start()
    t.join(seconds)
    assert not t.is_alive(), f"{fn.__name__}{args} blocked"
    return out.get("error")


def test_images_and_weights_that_are_not_files_get_one_line(tmp_path):
    for path, words in _odd_paths(tmp_path).items():
        e = _within(10, D.read_image, path)
        assert isinstance(e, D.DataError) and "\n" not in str(e)
        assert ("no such image file" if words == "missing" else words) in str(e), (path, e)
    import shutil
    weights = tmp_path / "weights"
    shutil.copytree(W.WEIGHTS_DIR, weights, ignore=shutil.ignore_patterns("*.pt"))
    for make, words in ((os.mkfifo, "named pipe"), (os.mkdir, "folder")):
        target = weights / "t2p.pt"
        if target.exists() or target.is_symlink():
            target.rmdir() if target.is_dir() else target.unlink()
        make(target)
        e = _within(10, W.load_state, "t2p", weights)
        assert isinstance(e, W.WeightsError) and words in str(e) and "\n" not in str(e), e
