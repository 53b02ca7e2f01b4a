"""The Baxter tabletop dataset of the IT2P paper: folder discovery, the paper's split, its
records and a safe reader for the question files (the targets as heatmaps are
``heatmaps``; the folder check of ``check-data`` is ``app.check_data``).

Introduced in lesson 00 (``notebooks/00_task_and_data.ipynb``).
"""
from __future__ import annotations

import hashlib
import io
import os
import zipfile
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import settings
from .infra import image_files, safe_pickle
from .infra.files import NotAFileError, hash_folder, not_a_file, open_regular, read_regular
from .infra.safe_pickle import PickleRefused
from .vocabulary import PAPER

IMAGE_SIZE = 250  #: side of the dataset's square camera images (px)

#: The paper's 23 test images (upstream's fixed split, seed 1).
TEST_IMAGES = (15, 19, 26, 31, 66, 76, 111, 124, 127, 138, 189, 195, 235, 270, 277, 318,
               338, 367, 378, 390, 422, 445, 465)
N_IMAGES = 478

#: The 15 questions of the paper (n_q = 15), in DATASET.md's order (``vocabulary``).
QUESTIONS, COLOURS, POSITIONS = PAPER.labels, PAPER.colours, PAPER.positions
LABEL_FIXES = {"yelow": "yellow"}  # one upstream typo (question_ambiguous/0382.npz)

#: What a folder must hold, as DATASET.md counts it: folder -> (suffix, number of files).
LAYOUT = {
    "train_img": (".jpg", 478),
    "train_script": (".txt", 478),
    "script_ambiguous": (".txt", 461),
    "question_ambiguous": (".npz", 461),
    "question_certain": (".npz", 478),
    "test_simulator": (".txt", 23),
}
LINE_COUNTS = {"train_script": 20349, "test_simulator": 265}
PAIR_COUNTS = {"question_ambiguous": 7119, "question_certain": 1394}

DIGESTS = Path(__file__).resolve().parent / "dataset_sha256.txt"  #: sha256 of each file
_SHARED_DEFAULT = Path(__file__).resolve().parents[1].parent / "shared" / "it2p-baxter"
_REPO_DEFAULT = Path(__file__).resolve().parents[1] / "data" / "it2p-baxter"


class DataError(RuntimeError):
    """A dataset folder or file is missing or not what DATASET.md describes."""


def find_data_root(root: str | os.PathLike | None = None) -> Path:
    """The dataset folder: ``root`` if given, else ``$IT2P_DATA``, else ``data/it2p-baxter/``
    in the working directory (where ``fetch-data`` puts it), else those beside a checkout of
    the repository: its ``data/it2p-baxter/`` and ``../shared/it2p-baxter``."""
    if root is not None:
        candidates = [Path(root)]
    elif (given := settings.data_folder()) is not None:
        candidates = [given]
    else:
        candidates = list(dict.fromkeys([Path("data") / "it2p-baxter", _REPO_DEFAULT, _SHARED_DEFAULT]))
    for c in candidates:
        if (c / "train_img").is_dir():
            return c
    tried = ", ".join(str(c) for c in candidates)
    raise DataError(f"no dataset found (tried {tried}); set IT2P_DATA to the folder that "
                    "holds train_img/, or run `python -m it2p_lite fetch-data`")


# ---------------------------------------------------------------- safe question files
class _ObjectDtype:
    """numpy's ``dtype('O')`` as a question file's pickle describes it."""

    def __setstate__(self, state):
        if not (isinstance(state, tuple) and state[:2] == (3, "|")):
            raise PickleRefused(f"not the state of an object dtype: {str(state)[:60]}")


class _ObjectArray:
    """A 0-d object array as a question file's pickle describes it: ``item`` is its one
    object. No numpy array is built from the file."""

    def __setstate__(self, state):
        if not (isinstance(state, tuple) and len(state) == 5 and state[1] == ()
                and isinstance(state[2], _ObjectDtype) and isinstance(state[4], list)
                and len(state[4]) == 1):
            raise PickleRefused("not the state of a 0-d object array")
        self.item = state[4][0]


def _new_array(subtype, shape, dtype):
    if subtype is not _ObjectArray or shape != (0,) or dtype not in ("b", b"b"):
        raise PickleRefused("an array other than numpy's pickled 0-d object array")
    return _ObjectArray()


def _new_dtype(name, align=False, copy=True):
    if name != "O8":
        raise PickleRefused(f"dtype {str(name)[:20]!r}, not an object dtype")
    return _ObjectDtype()


#: The only globals a question file's pickle may name, and what stands in for them.
_QUESTION_GLOBALS = {
    ("numpy.core.multiarray", "_reconstruct"): _new_array,
    ("numpy._core.multiarray", "_reconstruct"): _new_array,
    ("numpy", "ndarray"): _ObjectArray,
    ("numpy", "dtype"): _new_dtype,
}
MAX_NPZ_ENTRY = 16 * 1024 * 1024  # the largest upstream entry is a few kB
MAX_QUESTION_OBJECTS = 20_000  # the largest upstream pickle holds a few hundred
MAX_QUESTION_DEPTH = 8  # array, its state, its list, the dict, a list of labels, a label


def _question_entry(zf: zipfile.ZipFile, path: Path) -> bytes:
    """The bytes of the file's one entry ``arr_0.npy``, inflated at most to the cap."""
    names = zf.namelist()
    if names != ["arr_0.npy"]:
        raise DataError(f"{path}: expected one entry arr_0.npy, found {names[:5]}"
                        + (f" and {len(names) - 5} more" if len(names) > 5 else ""))
    info = zf.getinfo("arr_0.npy")
    if info.flag_bits & 0x1:
        raise DataError(f"{path}: entry arr_0.npy is encrypted")
    if info.compress_type not in (zipfile.ZIP_STORED, zipfile.ZIP_DEFLATED):
        raise DataError(f"{path}: entry arr_0.npy uses compression method "
                        f"{info.compress_type} (only stored or deflated entries are read)")
    if info.file_size > MAX_NPZ_ENTRY:
        raise DataError(f"{path}: entry of {info.file_size} bytes is too large")
    chunks, size = [], 0  # inflate a megabyte at a time, never past the cap
    with zf.open(info) as f:
        while chunk := f.read(1 << 20):
            size += len(chunk)
            if size > MAX_NPZ_ENTRY:
                raise DataError(f"{path}: entry inflates past {MAX_NPZ_ENTRY} bytes")
            chunks.append(chunk)
    return b"".join(chunks)


def load_question_file(path: str | os.PathLike) -> dict[str, list[str]]:
    """Read a ``question_*/NNNN.npz`` file safely: ``{command: [question labels]}``.

    The file is a zip with one ``.npy`` entry whose payload is a pickle; it is read by
    :mod:`safe_pickle`, which builds plain data only, within caps on its size and depth,
    so a tampered file raises :class:`DataError` naming it, runs nothing and never hangs."""
    path = Path(path)
    try:
        with open_regular(path) as f, zipfile.ZipFile(f) as zf:
            buf = io.BytesIO(_question_entry(zf, path))
        version = np.lib.format.read_magic(buf)
        if version == (1, 0):
            shape, _, dtype = np.lib.format.read_array_header_1_0(buf)
        elif version == (2, 0):
            shape, _, dtype = np.lib.format.read_array_header_2_0(buf)
        else:
            raise DataError(f"{path}: unsupported .npy version {version}")
        if dtype != np.dtype(object) or shape != ():
            raise DataError(f"{path}: expected a 0-d object array, got {dtype} {shape}")
        arr = safe_pickle.load(buf.read(), _QUESTION_GLOBALS, MAX_QUESTION_OBJECTS,
                               MAX_QUESTION_DEPTH)
    except DataError:
        raise
    except NotAFileError as e:
        raise DataError(f"{path}: {e.strerror}") from None
    except (PickleRefused, zipfile.BadZipFile, zlib.error, ValueError, EOFError, OSError,
            NotImplementedError, RuntimeError) as e:
        raise DataError(f"{path}: refused ({e})") from None
    if not isinstance(arr, _ObjectArray) or not hasattr(arr, "item"):
        raise DataError(f"{path}: payload is not a 0-d object array")
    d = arr.item
    if not isinstance(d, dict):
        raise DataError(f"{path}: payload is a {type(d).__name__}, not a dict")
    out = {}
    for cmd, labels in d.items():
        if not isinstance(cmd, str):
            raise DataError(f"{path}: key {str(cmd)[:40]!r} is not a string")
        if not isinstance(labels, list) or not all(isinstance(q, str) for q in labels):
            raise DataError(f"{path}: the labels of {cmd.strip()!r} are not a list of strings")
        fixed = [LABEL_FIXES.get(q, q) for q in labels]
        bad = [q for q in fixed if q not in QUESTIONS]
        if bad:
            raise DataError(f"{path}: unknown question label(s) {bad[:5]}")
        out[cmd.strip()] = fixed
    return out


# ---------------------------------------------------------------- records
@dataclass
class Command:
    """One unambiguous command with its target block's centre (column x, row y, 250 px)."""
    image: int
    text: str
    x: float
    y: float


@dataclass
class SimulatorCase:
    """One ambiguous test case: the intended block, its colour and its position word."""
    image: int
    text: str
    x: float
    y: float
    colour: str
    position: str


@dataclass
class Block:
    """One block of an image: its centre (column x, row y, 250 px) and its colour word."""
    x: float
    y: float
    colour: str


def command_colour(text: str) -> str | None:
    """The target's colour word in a command: the last colour before the first "block"
    ("pick up the left blue block ..."), or the one after "which color is"; None if the
    command names the target by position only ("the block between the red ...")."""
    words = text.split()
    k = words.index("block") if "block" in words else len(words)
    named = [w for w in words[:k] if w in COLOURS]
    if named:
        return named[-1]
    if "which color is" in text:
        w = text.split("which color is", 1)[1].split()
        if w and w[0] in COLOURS:
            return w[0]
    return None


IMAGES_KEPT = 32  #: decoded images a Dataset keeps (190 KB each): the 23 test images fit


@dataclass
class Dataset:
    """All of the dataset's text, with images loaded on demand."""
    root: Path
    commands: dict[int, list[Command]] = field(default_factory=dict)
    ambiguous: dict[int, list[str]] = field(default_factory=dict)
    simulator: dict[int, list[SimulatorCase]] = field(default_factory=dict)

    @property
    def train_ids(self) -> list[int]:
        return [i for i in range(N_IMAGES) if i not in TEST_IMAGES]

    @property
    def test_ids(self) -> list[int]:
        return list(TEST_IMAGES)

    def image_path(self, i: int) -> Path:
        return self.root / "train_img" / f"{i:04d}.jpg"

    def image(self, i: int) -> np.ndarray:
        """The RGB image ``i`` as uint8 (250, 250, 3), a fresh copy. The last
        ``IMAGES_KEPT`` decoded images are kept (keyed by the file's size and time), since
        the table's rows show the robot the same test images again and again."""
        path = self.image_path(i)
        try:
            st = path.stat()
        except OSError:
            return read_image(path)  # its own error names the file
        key = (i, st.st_size, st.st_mtime_ns)
        kept = self.__dict__.setdefault("_decoded", {})
        if key not in kept:
            if len(kept) >= IMAGES_KEPT:
                kept.pop(next(iter(kept)))
            kept[key] = read_image(path)
        return kept[key].copy()

    def blocks(self, i: int) -> list[Block]:
        """Every block of image ``i``: each distinct centre in its ``train_script`` file, with
        the colour word its commands use most (one upstream line names a red block yellow)."""
        from collections import Counter
        votes: dict[tuple[float, float], Counter] = {}
        for c in self.commands.get(i, []):
            votes.setdefault((c.x, c.y), Counter())
            colour = command_colour(c.text)
            if colour:
                votes[(c.x, c.y)][colour] += 1
        return [Block(x, y, v.most_common(1)[0][0]) for (x, y), v in sorted(votes.items()) if v]

    def clear_commands(self, i: int) -> list[Command]:
        """Image ``i``'s ``train_script`` commands that its ``script_ambiguous`` list does not
        hold: one block fits each."""
        ambiguous = set(self.ambiguous.get(i, []))
        return [c for c in self.commands.get(i, []) if c.text not in ambiguous]

    def test_commands(self) -> list[Command]:
        return [c for i in self.test_ids for c in self.commands.get(i, [])]

    def train_commands(self) -> list[Command]:
        return [c for i in self.train_ids for c in self.commands.get(i, [])]

    def simulator_cases(self) -> list[SimulatorCase]:
        return [c for i in sorted(self.simulator) for c in self.simulator[i]]

    def questions(self, kind: str, i: int) -> dict[str, list[str]]:
        """Question labels of image ``i``; ``kind`` is ``"ambiguous"`` or ``"certain"``."""
        p = self.root / f"question_{kind}" / f"{i:04d}.npz"
        return load_question_file(p) if p.exists() else {}

    def digest(self) -> str:
        """sha256 of the dataset as this object holds it: its text (commands, ambiguous
        commands, simulator cases) and every file of its folder (images, question lists)."""
        h = hashlib.sha256(repr((sorted(self.commands.items()), sorted(self.ambiguous.items()),
                                 sorted(self.simulator.items()))).encode())
        hash_folder(h, self.root)
        return h.hexdigest()


def read_image(path: str | os.PathLike) -> np.ndarray:
    """Read an image file of any size and channel layout as uint8 RGB (H, W, 3), the way up
    a viewer shows it (:mod:`image_files`: EXIF orientation applied).

    A missing, empty, truncated, corrupt or undecodable file, or one that declares more
    than ``image_files.MAX_PIXELS`` pixels, raises :class:`DataError` naming it."""
    path = Path(path)
    problem = not_a_file(path)
    if problem == "is missing":
        raise DataError(f"{path}: no such image file")
    if problem is not None:  # a folder, a FIFO (reading it would block), a device, a loop
        raise DataError(f"{path}: {problem}, not an image file" if problem == "is a folder"
                        else f"{path}: {problem}")
    try:
        data = read_regular(path)
    except NotAFileError as e:  # swapped in since the check above
        raise DataError(f"{path}: {e.strerror}") from None
    except OSError as e:
        raise DataError(f"{path}: cannot read the image ({e.strerror})") from None
    try:
        im = image_files.decode(data)
    except image_files.ImageFileError as e:
        raise DataError(f"{path}: {e}") from None
    return to_rgb_uint8(im, bgr=True, where=str(path))


def to_rgb_uint8(im, bgr: bool = False, where: str = "image") -> np.ndarray:
    """Convert a grayscale / RGB / RGBA array (uint8, uint16 or float in [0, 1]; a CPU torch
    tensor is taken as its array) to uint8 RGB; anything else raises :class:`DataError`."""
    import cv2
    if im is None or isinstance(im, (str, bytes, bytearray)):
        raise TypeError(f"{where}: expected an image array, got {type(im).__name__}")
    if hasattr(im, "detach") and hasattr(im, "cpu"):  # a torch tensor
        im = im.detach().cpu().numpy()
    im = np.asarray(im)
    if im.ndim == 3 and im.shape[2] == 1:
        im = im[:, :, 0]
    if im.ndim not in (2, 3) or (im.ndim == 3 and im.shape[2] not in (3, 4)) or im.size == 0:
        hint = (" (channels first? pass im.transpose(1, 2, 0))"
                if im.ndim == 3 and im.shape[0] in (1, 3, 4) and im.size else "")
        raise DataError(f"{where}: expected an H x W, H x W x 3 or H x W x 4 image, "
                        f"got shape {im.shape}{hint}")
    if im.dtype == np.uint16:
        im = (im // 257).astype(np.uint8)
    elif im.dtype.kind == "f":
        if not np.isfinite(im).all():
            raise DataError(f"{where}: holds NaN or infinite values")
        lo, hi = float(im.min()), float(im.max())
        if lo < -0.05 or hi > 1.05:
            raise DataError(f"{where}: a float image must lie in [0, 1], this one spans "
                            f"{lo:.3g} to {hi:.3g} (divide 0-255 values by 255)")
        im = (np.clip(im, 0, 1) * 255 + 0.5).astype(np.uint8)
    elif im.dtype != np.uint8:
        raise DataError(f"{where}: unsupported image dtype {im.dtype} "
                        "(expected uint8, uint16 or float in [0, 1])")
    if im.ndim == 2:
        return cv2.cvtColor(im, cv2.COLOR_GRAY2RGB)
    if im.shape[2] == 4:
        return cv2.cvtColor(im, cv2.COLOR_BGRA2RGB if bgr else cv2.COLOR_RGBA2RGB)
    return cv2.cvtColor(im, cv2.COLOR_BGR2RGB) if bgr else im.copy()


def read_lines(path: Path) -> list[str]:
    """A text file's non-empty lines, stripped; a file that is not one raises ``DataError``."""
    try:
        text = read_regular(path).decode("utf-8")
    except NotAFileError as e:
        raise DataError(f"{path}: {e.strerror}") from None
    except (OSError, UnicodeDecodeError) as e:
        raise DataError(f"{path}: unreadable ({e})") from None
    return [ln.strip() for ln in text.splitlines() if ln.strip()]


def _check_point(x: float, y: float, where: str) -> None:
    if not (np.isfinite(x) and np.isfinite(y)):
        raise DataError(f"{where}: coordinates ({x:g}, {y:g}) are not finite numbers")
    if not (0 <= x < IMAGE_SIZE and 0 <= y < IMAGE_SIZE):
        raise DataError(f"{where}: coordinates ({x:g}, {y:g}) lie outside the "
                        f"{IMAGE_SIZE} x {IMAGE_SIZE} image")


def parse_script_line(line: str, where: str) -> tuple[float, float, str]:
    """(x, y, command) of a ``train_script`` line "X Y command" (a point inside the image)."""
    parts = line.split(" ", 2)
    try:
        x, y, text = float(parts[0]), float(parts[1]), parts[2]
    except (ValueError, IndexError):
        raise DataError(f"{where}: expected 'X Y command', got {line!r}") from None
    _check_point(x, y, where)
    return x, y, text


def parse_simulator_line(line: str, where: str) -> tuple[float, float, str, str, str]:
    """(x, y, command, colour, position words) of a ``test_simulator`` line; the point lies
    inside the image, the colour is one of ``COLOURS``, each position word one of ``POSITIONS``."""
    parts = line.split(",")
    if len(parts) != 5:
        raise DataError(f"{where}: expected 'X,Y,command,colour,position', got {line!r}")
    try:
        x, y = float(parts[0]), float(parts[1])
    except ValueError:
        raise DataError(f"{where}: bad coordinates in {line!r}") from None
    _check_point(x, y, where)
    colour, position = parts[3].strip(), parts[4].strip()
    if colour not in COLOURS:
        raise DataError(f"{where}: unknown colour {colour!r} (expected one of {', '.join(COLOURS)})")
    unknown = [w for w in position.split() if w not in POSITIONS]
    if unknown or not position:
        raise DataError(f"{where}: unknown position {position!r} (expected words among "
                        f"{', '.join(POSITIONS)})")
    return x, y, parts[2].strip(), colour, position


def load_dataset(root: str | os.PathLike | None = None) -> Dataset:
    """Read every command file of the dataset (images stay on disk)."""
    root = find_data_root(root)
    ds = Dataset(root=root)
    for p in sorted((root / "train_script").glob("*.txt")):
        i = int(p.stem)
        ds.commands[i] = [Command(i, t, x, y) for n, ln in enumerate(read_lines(p), 1)
                          for x, y, t in [parse_script_line(ln, f"{p}:{n}")]]
    for p in sorted((root / "script_ambiguous").glob("*.txt")):
        ds.ambiguous[int(p.stem)] = read_lines(p)
    for p in sorted((root / "test_simulator").glob("*.txt")):
        i = int(p.stem)
        ds.simulator[i] = [SimulatorCase(i, t, x, y, c, w) for n, ln in enumerate(read_lines(p), 1)
                           for x, y, t, c, w in [parse_simulator_line(ln, f"{p}:{n}")]]
    return ds


# ---------------------------------------------------------------- folder check
def dataset_digests() -> dict[str, str]:
    """{path in the dataset folder: sha256} of every upstream file the course uses (the list
    committed in ``dataset_sha256.txt``)."""
    out = {}
    for line in DIGESTS.read_text().splitlines():
        if line.strip():
            digest, rel = line.split(maxsplit=1)
            out[rel] = digest
    return out
