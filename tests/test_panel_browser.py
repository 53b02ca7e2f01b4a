"""The course in a real browser, as a student sees it: JupyterLab runs headless on 127.0.0.1
and headless Chromium, driven by Playwright, opens

* a notebook that builds lesson 07's panel: it types a command into its text box, presses
  "Go", clicks an answer button and reads what the robot says and where it picks; then types a
  command naming a colour the image has no block of. What is clicked is compared with the same
  dialogue played through the Python calls (``Conversation``), and the pick with the block the
  person meant;
* lesson 08 as saved, trusted, with no meshcat server running: its embedded viewer draws the
  robot and the blocks (a screenshot compared with a reference).

No output of either holds a localhost address."""
import json
import os
import re
import secrets
import shutil
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import cv2
import numpy as np
import pytest
from playwright.sync_api import TimeoutError as PlaywrightTimeout
from playwright.sync_api import sync_playwright

from it2p_lite import heatmaps
from it2p_lite.interaction.panel import Conversation
from it2p_lite.interaction.robot import Robot
from it2p_lite.pick import scene as S
from helpers import colour_pixels, meshcat_servers


IMAGE = 15
CELL = f"""from it2p_lite import data as D
from it2p_lite.interaction import panel
from it2p_lite.interaction.robot import Robot
ds = D.load_dataset()
p = panel.Panel(Robot(), ds, images=[{IMAGE}])   # the shipped policy, as predict uses it
p.widget"""
LESSON_08 = Path(__file__).resolve().parents[1] / "notebooks" / "08_pixel_to_pick.ipynb"
#: What the viewer of lesson 08 shows once its pick has played (made by this test; see below).
VIEWER_REFERENCE = Path(__file__).resolve().parent / "references" / "lesson08_viewer.png"
LOCALHOST = re.compile(r"127\.0\.0\.1|localhost|0\.0\.0\.0")
WAIT_MS = 180_000
PLAYED_MS = 8_000      # the pick's animation lasts about 3.5 s (70 steps of 50 ms)
MAX_DIFFERENCE = 6.0   # mean grey-level difference from the reference (0-255)  # a bound on every wait (the kernel loads torch and the networks)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def lab(tmp_path):
    """A JupyterLab server on 127.0.0.1 serving a notebook with the panel; stops after."""
    if S.chromium() is None:
        if os.environ.get("CI"):
            pytest.fail("Chromium is required in CI (.ci/run installs it)")
        pytest.skip("Chromium is not installed (apt-get install chromium)")
    nb = {"cells": [{"cell_type": "code", "metadata": {}, "execution_count": None,
                     "outputs": [], "source": CELL}],
          "metadata": {"kernelspec": {"name": "python3", "display_name": "Python 3",
                                      "language": "python"}},
          "nbformat": 4, "nbformat_minor": 5}
    (tmp_path / "panel.ipynb").write_text(json.dumps(nb))
    shutil.copy(LESSON_08, tmp_path / LESSON_08.name)
    port, token = _free_port(), secrets.token_hex(16)
    env = dict(os.environ, JUPYTER_CONFIG_DIR=str(tmp_path / "config"),
               JUPYTER_DATA_DIR=str(tmp_path / "data"),   # its notebook signatures too
               JUPYTERLAB_SETTINGS_DIR=str(tmp_path / "settings"),
               JUPYTERLAB_WORKSPACES_DIR=str(tmp_path / "workspaces"))
    # no "Jupyter news?" toast over the outputs
    note = tmp_path / "settings" / "@jupyterlab" / "apputils-extension" / "notification.jupyterlab-settings"
    note.parent.mkdir(parents=True)
    note.write_text(json.dumps({"fetchNews": "false", "checkForUpdates": False}))
    # as a student does with a notebook whose outputs they trust (File > Trust Notebook)
    subprocess.run([sys.executable, "-m", "jupyter", "trust", str(tmp_path / LESSON_08.name)],
                   env=env, check=True, capture_output=True)
    log = open(tmp_path / "lab.log", "w")
    proc = subprocess.Popen(
        [sys.executable, "-m", "jupyter", "lab", "--no-browser", "--ip=127.0.0.1",
         f"--port={port}", f"--IdentityProvider.token={token}", f"--ServerApp.root_dir={tmp_path}",
         "--LabApp.expose_app_in_browser=True", "--LabApp.news_url=", "--allow-root"],
        stdout=log, stderr=subprocess.STDOUT, env=env)
    base = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + 60
        while True:
            try:
                urllib.request.urlopen(f"{base}/api/status?token={token}", timeout=2)
                break
            except OSError:
                if proc.poll() is not None or time.monotonic() > deadline:
                    pytest.fail("JupyterLab did not start:\n" + (tmp_path / "lab.log").read_text()[-2000:])
                time.sleep(0.5)
        yield f"{base}/lab/tree/{{}}?token={token}"
    finally:
        proc.terminate()
        try:
            proc.wait(15)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)
        log.close()


def _mean_difference(png, reference) -> float:
    """Mean absolute grey-level difference of two screenshots (the first resized to the
    second); a missing reference fails, naming the screenshot to take as one."""
    assert reference.exists(), f"no reference {reference}: look at {png} and copy it there"
    a, b = (cv2.imread(str(p), cv2.IMREAD_GRAYSCALE).astype(float) for p in (png, reference))
    if a.shape != b.shape:
        a = cv2.resize(a, (b.shape[1], b.shape[0]), interpolation=cv2.INTER_AREA)
    return float(abs(a - b).mean())


def _outputs_html(page) -> str:
    """Everything the notebook's output areas hold, as HTML."""
    return page.evaluate("() => Array.from(document.querySelectorAll('.jp-OutputArea-output'))"
                         ".map(e => e.innerHTML).join('\\n')")


def _robot_lines(page, n):
    """Wait until the panel's transcript holds ``n`` robot lines; return the transcript."""
    page.wait_for_function(
        """n => Array.from(document.querySelectorAll('.jp-OutputArea-output pre'))
                .some(e => (e.textContent.match(/Robot:/g) || []).length >= n)""",
        arg=n, timeout=WAIT_MS)
    return page.locator(".jp-OutputArea-output pre", has_text="Robot:").inner_text().strip()


def test_typing_a_command_and_clicking_an_answer_picks_the_meant_block(lab, dataset, tmp_path):
    case = next(c for c in dataset.simulator[IMAGE] if c.text == "pick up the upper block")
    # the same dialogue through the Python calls, to compare with what the browser shows
    conv = Conversation(Robot())
    conv.look(IMAGE, dataset)
    question = conv.command(case.text)
    assert conv.waiting is not None, "the shipped policy should ask about this ambiguous command"
    answer = case.colour if conv.waiting != case.colour else "yes"
    picked = conv.answer(answer)
    x, y = conv.turns[-1].point
    assert heatmaps.is_success(x, y, case.x, case.y), "the Python dialogue should pick the meant block"

    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=S.chromium(), args=["--no-sandbox"])
        try:
            page = browser.new_page(viewport={"width": 1400, "height": 900})
            page.goto(lab.format("panel.ipynb"), timeout=WAIT_MS)
            page.wait_for_function("window.jupyterapp && document.querySelector('.jp-Notebook')",
                                   timeout=WAIT_MS)
            box = page.locator(".widget-text input")
            for attempt in range(3):  # a run sent while the kernel still connects can be lost
                page.wait_for_function(
                    "window.jupyterapp.shell.currentWidget && window.jupyterapp.shell.currentWidget"
                    ".sessionContext && window.jupyterapp.shell.currentWidget.sessionContext.session"
                    " && window.jupyterapp.shell.currentWidget.sessionContext.session.kernel"
                    " && window.jupyterapp.shell.currentWidget.sessionContext.session.kernel.status"
                    " === 'idle'", timeout=WAIT_MS)
                # not awaited: the command's promise ends only when the cell has run
                page.evaluate("() => { window.jupyterapp.commands.execute('notebook:run-all-cells'); }")
                try:
                    box.wait_for(timeout=WAIT_MS if attempt == 2 else 60_000)
                    break
                except PlaywrightTimeout:
                    status = page.evaluate("() => window.jupyterapp.shell.currentWidget"
                                           ".sessionContext.session.kernel.status")
                    if attempt == 2:
                        raise
                    if status == "busy":  # it is running the cell: wait, do not send it again
                        box.wait_for(timeout=WAIT_MS)
                        break
            assert not page.locator("button.jupyter-button", has_text=answer).first.is_enabled(), \
                "the answer buttons are off before the robot asks"
            box.fill(case.text)
            page.locator("button.jupyter-button", has_text="Go").click()
            said = _robot_lines(page, 1)
            assert said.splitlines() == [f"You: {case.text}", f"Robot: {question}"], said
            page.locator("button.jupyter-button").filter(has_text=re.compile(f"^{answer}$")).click()
            said = _robot_lines(page, 2)
            assert said.splitlines()[-2:] == [f"You: {answer}", f"Robot: {picked}"], said
            # the maps are drawn beside the transcript (one picture: image + pick, M_p, M_u)
            assert page.locator(".jp-OutputArea-output img").count() >= 1
            # a colour the image has no block of: the robot says so instead of picking
            assert "red" not in {b.colour for b in dataset.blocks(IMAGE)}
            box.fill("Pick up the red block, please.")
            page.locator("button.jupyter-button", has_text="Go").click()
            page.wait_for_function(
                """() => Array.from(document.querySelectorAll('.jp-OutputArea-output pre'))
                        .some(e => e.textContent.includes("Robot: I left out 'please'. I see no red block."))""",
                timeout=WAIT_MS)
            assert not page.locator("button.jupyter-button").filter(
                has_text=re.compile("^yes$")).is_enabled(), "nothing to answer after a refusal"
            page.screenshot(path=str(tmp_path / "panel.png"), full_page=True)
            shown = _outputs_html(page)
            assert "Robot:" in shown and not LOCALHOST.search(shown), LOCALHOST.search(shown)
        finally:
            browser.close()


def test_the_saved_lesson_08_plays_its_pick_with_no_server(lab, tmp_path):
    saved = json.loads(LESSON_08.read_text())
    outputs = json.dumps([c.get("outputs", []) for c in saved["cells"]])
    assert not LOCALHOST.search(outputs), "a saved output of lesson 08 names a local server"
    assert not meshcat_servers(), "a meshcat server is running: the viewer must not need one"
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=S.chromium(), args=["--no-sandbox"])
        try:
            page = browser.new_page(viewport={"width": 1200, "height": 900})
            page.goto(lab.format(LESSON_08.name), timeout=WAIT_MS)
            viewer = page.locator('iframe[title="3-D viewer"]')
            viewer.wait_for(timeout=WAIT_MS)   # present only if the notebook is trusted
            viewer.scroll_into_view_if_needed()
            frame = page.frame_locator('iframe[title="3-D viewer"]')
            frame.locator("canvas").wait_for(timeout=WAIT_MS)
            page.wait_for_timeout(PLAYED_MS)  # the pick plays once as the page opens, then rests
            shot = tmp_path / "lesson08_viewer.png"
            viewer.screenshot(path=str(shot))
            assert "could not unpack" not in frame.locator("body").inner_text()
            assert not LOCALHOST.search(_outputs_html(page))
        finally:
            browser.close()
    counts = colour_pixels(shot)
    assert counts["dark"] > 3000, counts               # the robot
    for colour in ("purple", "green", "blue", "yellow", "red"):   # image 76's blocks
        assert counts[colour] > 10, (colour, counts)
    blank = tmp_path / "blank.png"      # the measure tells an empty viewer from the reference
    cv2.imwrite(str(blank), np.full((300, 400), 255, np.uint8))
    assert _mean_difference(blank, VIEWER_REFERENCE) > 3 * MAX_DIFFERENCE
    difference = _mean_difference(shot, VIEWER_REFERENCE)
    assert difference < MAX_DIFFERENCE, (f"the viewer differs from {VIEWER_REFERENCE.name} by "
                                         f"{difference:.1f} grey levels on average; it is in {shot}")
