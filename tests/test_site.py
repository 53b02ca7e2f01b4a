"""The course as a static website (``python -m it2p_lite site``): built from the command line,
served on 127.0.0.1 and read in headless Chromium. Every page loads with its title, every image
and every link inside the site resolves, nothing is fetched from outside, the math is typeset
by the site's own MathJax, and lesson 08's 3-D viewer draws."""
import functools
import http.server
import json
import os
import re
import subprocess
import sys
import threading
import time
import urllib.error
import urllib.request
from pathlib import Path
from urllib.parse import urldefrag, urlsplit

import pytest

from helpers import colour_pixels

REPO = Path(__file__).resolve().parent.parent
LESSONS = sorted(REPO.glob("notebooks/0[0-8]_*.ipynb"))
DOCS = sorted(REPO.glob("docs/*.md"))
WAIT_MS = 60_000
#: TeX left as it was typed, outside code: math that MathJax did not typeset.
RAW_TEX = re.compile(r"\$\\[A-Za-z]|\\(mathbf|mathcal|frac|hat|mathrm|sum|lVert|cdot|begin)\b")


def _title(path: Path) -> str:
    """A page's first heading, as its HTML title shows it (no markdown marks)."""
    if path.suffix == ".ipynb":
        cells = json.loads(path.read_text(encoding="utf-8"))["cells"]
        text = "".join(next(c for c in cells if c["cell_type"] == "markdown")["source"])
    else:
        text = path.read_text(encoding="utf-8")
    heading = next(line for line in text.splitlines() if line.startswith("# "))
    return re.sub(r"[`*]", "", heading[2:]).strip()


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    """The site, built by the command line into a temporary folder."""
    out = tmp_path_factory.mktemp("site") / "site"
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, "-m", "it2p_lite", "site", "--out", str(out)], cwd=REPO,
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    assert str(out) in r.stdout and r.stdout.rstrip().endswith(" s"), r.stdout
    size = sum(f.stat().st_size for f in out.rglob("*") if f.is_file())
    print(f"site built in {time.perf_counter() - t0:.1f} s, {size / 1e6:.1f} MB in {out}")
    return out


@pytest.fixture(scope="module")
def served(site):
    """The site served over HTTP on a free port of 127.0.0.1."""
    class Quiet(http.server.SimpleHTTPRequestHandler):
        def log_message(self, *args):
            pass

    class Server(http.server.ThreadingHTTPServer):
        def handle_error(self, request, client_address):  # a browser that stopped reading
            if not isinstance(sys.exc_info()[1], ConnectionError):
                super().handle_error(request, client_address)
    server = Server(("127.0.0.1", 0), functools.partial(Quiet, directory=site))
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        yield f"http://127.0.0.1:{server.server_address[1]}"
    finally:
        server.shutdown()
        server.server_close()
        thread.join(10)


@pytest.fixture(scope="module")
def chromium():
    from it2p_lite.pick import scene as S
    if S.chromium() is None:
        if os.environ.get("CI"):
            pytest.fail("Chromium is required in CI (.ci/run installs it)")
        pytest.skip("Chromium is not installed (apt-get install chromium)")
    from playwright.sync_api import sync_playwright
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=S.chromium(), args=["--no-sandbox"])
        try:
            yield browser
        finally:
            browser.close()


def _status(url: str) -> int:
    try:
        with urllib.request.urlopen(url, timeout=30) as r:
            return r.status
    except urllib.error.HTTPError as e:
        return e.code


def _open(page, url: str) -> float:
    """Load a page, wait for its images and its math; the seconds it took."""
    t0 = time.perf_counter()
    response = page.goto(url, wait_until="load", timeout=WAIT_MS)
    assert response is not None and response.status == 200, url
    page.wait_for_function("Array.from(document.images).every(i => i.complete)", timeout=WAIT_MS)
    if page.evaluate("() => !!(window.MathJax && window.MathJax.Hub)"):
        page.evaluate("() => new Promise(done => MathJax.Hub.Queue(done))")
    return time.perf_counter() - t0


PROSE = """() => {
  const out = [], walk = document.createTreeWalker(document.querySelector('main') || document.body,
                                                   NodeFilter.SHOW_TEXT);
  for (let n = walk.nextNode(); n; n = walk.nextNode())
    if (!n.parentElement.closest('pre, code, script, style, .MathJax, .MJX_Assistive_MathML'))
      out.push(n.textContent);
  return out.join(' ');
}"""


def test_the_site_shows_every_page_its_images_links_and_math_offline(site, served, chromium, tmp_path):
    pages = {"index.html": _title(REPO / "README.md")}
    pages |= {f"notebooks/{p.stem}.html": _title(p) for p in LESSONS}
    pages |= {f"docs/{p.stem}.html": _title(p) for p in DOCS}
    assert len(LESSONS) == 9
    outside, failed = [], []  # requests that left 127.0.0.1; responses of 400 and more
    links, external, times = {}, set(), {}
    for name, title in pages.items():
        page = chromium.new_page(viewport={"width": 1300, "height": 900})  # each timed alone
        page.on("request", lambda r: urlsplit(r.url).scheme in ("http", "https")
                and not r.url.startswith(served) and outside.append(r.url))
        page.on("response", lambda r: r.status >= 400 and failed.append(f"{r.status} {r.url}"))
        times[name] = _open(page, f"{served}/{name}")
        assert title in page.title(), (name, page.title(), title)
        broken = page.evaluate("Array.from(document.images).filter(i => !i.naturalWidth).map(i => i.src)")
        assert not broken, (name, broken)
        for href in page.evaluate("Array.from(document.querySelectorAll('a[href]')).map(a => a.href)"):
            if href.startswith(served):
                links.setdefault(urldefrag(href).url.split("?")[0], name)
            elif urlsplit(href).scheme in ("http", "https"):
                external.add(href)
        if name.startswith("notebooks/"):
            text = page.evaluate(PROSE)
            assert not RAW_TEX.search(text), (name, RAW_TEX.search(text).group(0))
            assert "Math Processing Error" not in text, name
        if name == "notebooks/03_text2pickup.html":
            assert page.locator(".MathJax").count() > 20, "MathJax did not typeset lesson 03"
            page.screenshot(path=tmp_path / "lesson03.png")
            print(f"lesson 03 as the site shows it: {tmp_path / 'lesson03.png'}")
        page.close()
    print("page loads (s): " + ", ".join(f"{k} {v:.1f}" for k, v in times.items()))
    print(f"{len(links)} links inside the site; outside it: {sorted(external) or 'none'}")
    dead = {url: where for url, where in links.items() if _status(url) != 200}
    assert not dead, f"broken links (target: page): {dead}"
    assert not external, f"links out of the site: {sorted(external)}"
    assert not outside, f"fetched from outside 127.0.0.1: {outside}"
    assert not failed, failed


def test_lesson_08s_viewer_draws_the_scene_on_the_site(served, chromium, tmp_path):
    page = chromium.new_page(viewport={"width": 1300, "height": 900})
    _open(page, f"{served}/notebooks/08_pixel_to_pick.html")
    viewers = page.locator("iframe[srcdoc]")
    assert viewers.count() == 1, "lesson 08's page should hold its one 3-D viewer"
    viewer = viewers.first
    viewer.scroll_into_view_if_needed()
    frame = viewer.element_handle().content_frame()
    frame.wait_for_function("() => { const c = document.querySelector('canvas');"
                            " return c && c.width > 0 && c.height > 0; }", timeout=WAIT_MS)
    page.wait_for_timeout(2000)  # the scene's first frames
    viewer.screenshot(path=tmp_path / "viewer.png")
    counts = colour_pixels(tmp_path / "viewer.png")
    print(f"lesson 08's viewer on the site: {counts} ({tmp_path / 'viewer.png'})")
    assert counts["dark"] > 3000, counts                  # the robot
    for colour in ("purple", "green", "blue", "yellow", "red"):   # image 76's blocks
        assert counts[colour] > 10, (colour, counts)
    # the exercises as released: the stub, not the reference answer
    text = page.evaluate("() => document.querySelector('main').innerText")
    assert "YOUR CODE HERE" in text and "J @ J.T + damping" not in text


def test_the_answers_are_cleared_unless_asked_for(tmp_path):
    from it2p_lite.app import site
    for answers in (False, True):
        src = tmp_path / str(answers)
        src.mkdir()
        site.stage(REPO, src, answers)
        staged = json.loads((src / "notebooks" / "08_pixel_to_pick.ipynb").read_text())
        code = "".join("".join(c["source"]) for c in staged["cells"])
        assert ("J @ J.T + damping" in code) is answers and ("YOUR CODE HERE" in code) is not answers
        assert sum(len(c.get("outputs", [])) for c in staged["cells"]) > 20   # outputs kept


def test_a_broken_link_or_image_fails_the_build_in_one_line(tmp_path):
    course = tmp_path / "course"
    (course / "notebooks").mkdir(parents=True)
    cell = {"cell_type": "markdown", "metadata": {}, "source": "# Lesson 00 — a lesson\n\n$x^2$"}
    (course / "notebooks" / "00_a.ipynb").write_text(json.dumps(
        {"cells": [cell], "metadata": {}, "nbformat": 4, "nbformat_minor": 5}))
    (course / "README.md").write_text("# A course\n\nSee [the notes](docs/notes.md).\n")
    r = subprocess.run([sys.executable, "-m", "it2p_lite", "site", "--out", str(tmp_path / "out")],
                       cwd=course, capture_output=True, text=True, timeout=300)
    assert r.returncode == 2 and r.stderr.count("\n") == 1, r.stdout + r.stderr
    assert "README.md" in r.stderr and "docs/notes.md" in r.stderr, r.stderr
    assert not (tmp_path / "out").exists()
    # a folder that is not a site is never replaced
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "notes.txt").write_text("keep me")
    r = subprocess.run([sys.executable, "-m", "it2p_lite", "site", "--out", str(tmp_path / "mine")],
                       cwd=REPO, capture_output=True, text=True, timeout=300)
    assert r.returncode == 2 and "not a site" in r.stderr, r.stdout + r.stderr
    assert (tmp_path / "mine" / "notes.txt").read_text() == "keep me"
