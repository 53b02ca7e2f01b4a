"""``python -m it2p_lite site``: the course as a static website (Sphinx, myst-nb and the book
theme, pinned in ``environment.txt``): the README as its front page, the nine lessons with
their committed outputs (nothing is run) and ``docs/``. MathJax 2 is copied in from the
``jupyter-server-mathjax`` package, so the site needs no network, to build or to read.
The exercises' answers are cleared as in the student release (nbgrader's ``ClearSolutions``)
unless ``answers``: a site for students shows the outputs, not the code that made them."""
from __future__ import annotations

import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from .arguments import writable_folder

LESSONS = "notebooks/0[0-8]_*.ipynb"
MATHJAX = "mathjax/MathJax.js?config=TeX-AMS-MML_HTMLorMML-full"  #: under the site's _static/
#: A markdown link's target: ``[text](target)`` or ``![alt](target)``.
LINK = re.compile(r"\]\(([^)\s]+)\)")
#: Warnings that are noise, not a broken page: a heading that skips a level (``###`` right
#: under ``#``, as docs/predict.md has).
HARMLESS = ("myst.header",)

#: Sphinx's settings, written out as the staged folder's ``conf.py``.
CONF = {
    "project": "it2p-lite",
    "html_title": "it2p-lite",
    "extensions": ["myst_nb"],
    "html_theme": "sphinx_book_theme",
    "html_theme_options": {"home_page_in_toc": True, "show_toc_level": 2,
                           "use_download_button": True,
                           "navbar_persistent": []},  # no second search box in a header
    "html_static_path": ["_mathjax"],
    "exclude_patterns": ["_mathjax", "_build"],
    "nb_execution_mode": "off",                    # the committed outputs, as they are
    "nb_ipywidgets_js": {},                        # no widget scripts from a CDN ...
    "nb_mime_priority_overrides": [                # ... so a widget shows its text
        ("html", "application/vnd.jupyter.widget-view+json", None)],
    "myst_enable_extensions": ["dollarmath", "amsmath"],
    "myst_update_mathjax": False,                  # MathJax 2: tex2jax is set below
    "mathjax_path": MATHJAX,
    "mathjax2_config": {
        "tex2jax": {"inlineMath": [["\\(", "\\)"]], "displayMath": [["\\[", "\\]"]],
                    "processEscapes": False, "processEnvironments": True,
                    "processClass": "tex2jax_process|mathjax_process|math|output_area"},
        "HTML-CSS": {"availableFonts": [], "imageFont": None, "preferredFont": None,
                     "webFont": "STIX-Web"},
        # the hidden MathML for screen readers: the page's font (MathJax's TeX fonts for
        # it are not in the package, so the browser would ask for them in vain)
        "AssistiveMML": {"styles": {".MJX_Assistive_MathML *": {"font-family": "inherit !important"}}},
    },
    "suppress_warnings": list(HARMLESS),
}


class SiteError(ValueError):
    """The site cannot be built: sources missing, Sphinx failed or warned."""


def _mathjax() -> Path:
    """MathJax 2's files, as the ``jupyter-server-mathjax`` package ships them."""
    try:
        import jupyter_server_mathjax
    except ImportError:
        raise SiteError("jupyter-server-mathjax is not installed (pip install -r environment.txt)") from None
    return Path(jupyter_server_mathjax.__file__).parent / "static"


def _toctree(caption: str, pages: list[str]) -> str:
    if not pages:
        return ""
    return "\n".join(["", "```{toctree}", ":hidden:", f":caption: {caption}", "", *pages, "```", ""])


def _linked(page: Path, root: Path):
    """The files inside ``root`` that a markdown page links to (not web addresses)."""
    for target in LINK.findall(page.read_text(encoding="utf-8")):
        target = target.split("#", 1)[0]
        if target and "://" not in target and not target.startswith("mailto:"):
            path = (page.parent / target).resolve()
            if path.is_file() and path.is_relative_to(root):
                yield path


def _without_answers(path: Path) -> None:
    """The notebook at ``path`` with its solution regions and written answers replaced by the
    release's stubs ("YOUR CODE HERE", "YOUR ANSWER HERE"); outputs are kept."""
    import json

    import nbformat
    from nbgrader.preprocessors import ClearSolutions
    raw = json.loads(path.read_text(encoding="utf-8"))
    for k, cell in enumerate(raw.get("cells", [])):   # nbformat 4.5 wants ids: give any missing
        cell.setdefault("id", f"cell-{k}")
    nb, _ = ClearSolutions().preprocess(nbformat.reads(json.dumps(raw), as_version=4), {})
    nbformat.write(nb, path)


def stage(root: Path, src: Path, answers: bool = False) -> list[Path]:
    """Copy the course's pages into ``src``, the README as ``index.md`` with the lessons and
    ``docs/`` as its (hidden) table of contents; return the lessons. Their answers are
    cleared unless ``answers``."""
    root = root.resolve()
    lessons = sorted(root.glob(LESSONS))
    if not (root / "README.md").is_file() or not lessons:
        raise SiteError(f"no README.md and notebooks/ in {root}: run in the course's folder")
    docs = sorted((root / "docs").glob("*.md"))
    pages = [root / "README.md", *docs]
    linked = {f for p in pages for f in _linked(p, root)} - {root / "README.md"}
    for path in {*lessons, *docs, *linked}:
        (src / path.relative_to(root)).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(path, src / path.relative_to(root))
    if not answers:
        for lesson in lessons:
            _without_answers(src / lesson.relative_to(root))
    if (root / "figures").is_dir():
        shutil.copytree(root / "figures", src / "figures", dirs_exist_ok=True)
    index = (root / "README.md").read_text(encoding="utf-8")
    index += _toctree("Lessons", [p.relative_to(root).with_suffix("").as_posix() for p in lessons])
    index += _toctree("Docs", [p.relative_to(root).with_suffix("").as_posix() for p in docs])
    (src / "index.md").write_text(index, encoding="utf-8")
    # MathJax's own translations of its menus are left out: English is built in
    shutil.copytree(_mathjax(), src / "_mathjax" / "mathjax",
                    ignore=lambda d, names: names if Path(d).name == "localization" else ())
    (src / "conf.py").write_text("".join(f"{k} = {v!r}\n" for k, v in CONF.items()), encoding="utf-8")
    return lessons


def build(root: Path, out: Path, answers: bool = False) -> Path:
    """Build the site of the course in ``root`` into ``out`` (replaced whole; a folder that
    is not an earlier site is refused) and return ``out``. Any Sphinx warning but the
    ``HARMLESS`` ones (a broken link, a missing image) fails the build. ``answers``: keep
    the exercises' reference answers (a teacher's copy)."""
    out = Path(out)
    if out.exists() and any(out.iterdir()) and not (out / ".buildinfo").is_file():
        raise SiteError(f"{out} exists and is not a site built here: give another --out")
    out.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="it2p-site-") as tmp:
        src, html, warnings = Path(tmp) / "src", Path(tmp) / "html", Path(tmp) / "warnings.txt"
        src.mkdir()
        stage(root, src, answers)
        r = subprocess.run([sys.executable, "-m", "sphinx", "-b", "html", "-q",
                            "-d", str(Path(tmp) / "doctrees"), "-w", str(warnings), str(src), str(html)],
                           capture_output=True, text=True)
        told = [line for line in warnings.read_text().splitlines() if line.strip()] if warnings.exists() else []
        if r.returncode != 0 or told:
            first = (told or r.stderr.strip().splitlines()[-1:] or ["(no message)"])[0]
            first = first.replace(str(src / "index.md"), "README.md").replace(f"{src}/", "")
            raise SiteError(f"Sphinx: {len(told)} warning(s), exit {r.returncode}; the first: {first}")
        if out.exists():
            shutil.rmtree(out)
        shutil.move(html, out)
    return out


def add_arguments(p) -> None:
    p.add_argument("--out", type=writable_folder, default=str(Path("build") / "site"),
                   help="where it goes (default build/site/, replaced whole)")
    p.add_argument("--answers", action="store_true",
                   help="keep the exercises' reference answers (a teacher's copy; by default "
                        "they are cleared as in the student release)")


def main(args) -> int:
    t0 = time.perf_counter()
    out = build(Path.cwd(), Path(args.out), args.answers)
    kept = "with the reference answers" if args.answers else "the answers cleared, as released"
    print(f"wrote the site to {out}/ ({kept}; open {out / 'index.html'}) in "
          f"{time.perf_counter() - t0:.0f} s")
    return 0
