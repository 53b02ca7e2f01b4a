"""``python -m it2p_lite check-data``: a dataset folder checked against DATASET.md. Every file
is read as the course reads it (``data``'s parsers and readers) and, with digests, compared
with the sha256 list committed beside the package (``data.dataset_digests``)."""
from __future__ import annotations

import os
import sys
from pathlib import Path

from ..data import (IMAGE_SIZE, LAYOUT, LINE_COUNTS, PAIR_COUNTS, DataError, dataset_digests,
                    find_data_root, load_question_file, parse_script_line, parse_simulator_line,
                    read_image, read_lines)
from ..infra.files import NotAFileError, file_sha256
from ..infra.printable import printable


def check_data(root: str | os.PathLike | None = None, digests: bool = True) -> list[str]:
    """Validate a dataset folder against DATASET.md; returns a list of problems (empty = ok).

    Every file is read as the course reads it (points inside the image, known colours and
    positions, safe question files, decodable images); with ``digests`` (the default) each
    file's sha256 must also be the committed one, so a swapped or edited file is named (an
    image whose digest matches is not decoded again: the upstream images decode)."""
    try:
        root = find_data_root(root)
    except DataError as e:
        return [str(e)]
    expected = dataset_digests() if digests else {}
    problems = []
    for folder, (suffix, count) in LAYOUT.items():
        d = root / folder
        if not d.is_dir():
            problems.append(f"{d}: folder missing")
            continue
        files = sorted(d.glob("*" + suffix))
        if len(files) != count:
            problems.append(f"{d}: {len(files)} {suffix} files, expected {count}")
        if digests:
            missing = sorted({r for r in expected if r.startswith(folder + "/")}
                             - {f"{folder}/{p.name}" for p in files})
            if missing:
                problems.append(f"{d}: missing {', '.join(Path(r).name for r in missing[:5])}"
                                + (f" and {len(missing) - 5} more" if len(missing) > 5 else ""))
        lines = pairs = 0
        for p in files:
            wrong = _digest_problems(p, expected.get(f"{folder}/{p.name}")) if digests else []
            problems += wrong
            try:
                if suffix == ".jpg":
                    if wrong or not digests:  # an upstream image is known to decode
                        im = read_image(p)
                        if im.shape != (IMAGE_SIZE, IMAGE_SIZE, 3):
                            problems.append(f"{p}: shape {im.shape}, expected 250x250x3")
                elif suffix == ".npz":
                    pairs += sum(len(v) for v in load_question_file(p).values())
                elif folder == "train_script":
                    ls = read_lines(p)
                    for n, ln in enumerate(ls, 1):
                        parse_script_line(ln, f"{p}:{n}")
                    lines += len(ls)
                elif folder == "test_simulator":
                    ls = read_lines(p)
                    for n, ln in enumerate(ls, 1):
                        parse_simulator_line(ln, f"{p}:{n}")
                    lines += len(ls)
                else:
                    read_lines(p)
            except DataError as e:
                problems.append(str(e))
        if folder in LINE_COUNTS and lines != LINE_COUNTS[folder] and len(files) == count:
            problems.append(f"{d}: {lines} lines, expected {LINE_COUNTS[folder]}")
        if folder in PAIR_COUNTS and pairs != PAIR_COUNTS[folder] and len(files) == count:
            problems.append(f"{d}: {pairs} (command, question) pairs, expected {PAIR_COUNTS[folder]}")
    return problems


def _digest_problems(path: Path, expected: str | None) -> list[str]:
    if expected is None:
        return [f"{path}: not a file of the dataset (not in the committed sha256 list)"]
    try:
        got = file_sha256(path)
    except NotAFileError as e:
        return [f"{path}: {e.strerror}"]
    except OSError as e:
        return [f"{path}: cannot be read ({e.strerror})"]
    if got != expected:
        return [f"{path}: sha256 {got[:12]}... differs from the committed {expected[:12]}... "
                "(not the dataset's file; check-data --no-digests checks the content only)"]
    return []


def add_arguments(p) -> None:
    p.add_argument("root", nargs="?", default=None)
    p.add_argument("--no-digests", dest="digests", action="store_false",
                   help="skip the sha256 check against the committed list (a dataset you "
                        "changed on purpose): the content is still checked")


def main(args) -> int:
    problems = check_data(args.root, digests=args.digests)
    if problems:
        for p in problems[:20]:
            print(f"error: {printable(p)}", file=sys.stderr)
        if len(problems) > 20:
            print(f"error: ... and {len(problems) - 20} more", file=sys.stderr)
        return 1
    root = find_data_root(args.root)
    digests = ", every sha256 as committed" if args.digests else ", sha256 not checked"
    print(f"{printable(root)}: ok ({', '.join(f'{n} {k}' for k, (_s, n) in LAYOUT.items())}{digests})")
    return 0
