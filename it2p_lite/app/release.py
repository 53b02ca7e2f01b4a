"""``python -m it2p_lite release``: the student version of the lessons
(``assignments.release``: nbgrader's solutions replaced by stubs, graders locked, no
outputs), with a README.md naming the course's site."""
from __future__ import annotations

from pathlib import Path

from ..infra.printable import printable


def add_arguments(p) -> None:
    p.add_argument("--source", default="notebooks", help="the lessons (default notebooks/)")
    p.add_argument("--out", default="release", help="where they go (default release/)")
    p.add_argument("--lessons", nargs="*", default=None, metavar="NN", help="only these lessons")
    p.add_argument("--site", default=None, metavar="URL",
                   help="the course's website, named in the release's README.md (see site)")


def main(args) -> int:
    from .assignments import release
    written = release(args.source, args.out, args.lessons, args.site)
    for path in [*written, Path(args.out) / "README.md"]:
        print(f"wrote {printable(path)}")
    return 0
