"""The pick as a page with no server (``it2p_lite.pick.page``): the recorded scene is the one
meshcat's own server keeps, the same on every run, packed into a notebook output that unpacks
to exactly that page, capped in size, and drawn by Chromium with no server running."""
import base64
import gzip
import html.parser
import re

import pytest
import umsgpack

from it2p_lite.pick import kinematics as R
from it2p_lite.pick import page as P
from it2p_lite.pick import scene as S
from helpers import colour_pixels

BLOCKS = [("red", (40, 60)), ("yellow", (200, 80)), ("green", (125, 125)), ("blue", (60, 200))]


def _pick_scene(vis=None):
    sc = S.Scene(vis)
    tr = R.pick_trajectory(sc.camera.pixel_to_table(125, 125), steps=6)
    sc.draw(BLOCKS, tr.q[0])
    sc.look_at_pick(sc.blocks[2][1], tr.arm)
    sc.play(tr, block=2)
    return sc


def _commands(page: str) -> list:
    """The drawing commands a page holds (ours: a list of base64 strings; meshcat's server's:
    one ``fetch("data:...;base64,...")`` each), unpacked and renumbered in page order."""
    found = re.findall(r'data:application/octet-binary;base64,([A-Za-z0-9+/=]+)', page) or \
        re.findall(r'"([A-Za-z0-9+/=]+)"', page[page.index("var commands = ["):])
    canon = P.RecordedWindow()._canonical   # a fresh numbering: the first id seen is 0
    return [canon(umsgpack.unpackb(base64.b64decode(c))) for c in found]


class _Frame(html.parser.HTMLParser):
    def handle_starttag(self, tag, attrs):
        if tag == "iframe":
            self.attrs = dict(attrs)


def _unpacked(viewer: P.Viewer) -> str:
    frame = _Frame()
    frame.feed(viewer.html)
    packed = re.search(r'id="packed-page">([A-Za-z0-9+/=]+)</script>', frame.attrs["srcdoc"])
    return gzip.decompress(base64.b64decode(packed.group(1))).decode("utf-8")


def test_the_recorded_scene_is_the_one_meshcats_server_keeps():
    srv = S.MeshcatServer()
    try:
        served = _pick_scene(S.connect(srv)).html()
    finally:
        srv.stop()
    recorded = _pick_scene().html()
    ours, theirs = _commands(recorded), _commands(served)
    assert len(ours) == len(theirs) > 30
    assert ours == theirs
    kinds = {c["type"] for c in ours}
    assert kinds == {"set_object", "set_transform", "set_property", "set_animation"}, kinds


def test_the_page_is_the_same_on_every_run():
    a, b = _pick_scene(), _pick_scene()
    assert a.html() == b.html()
    ids = [c["object"]["object"]["uuid"] for c in _commands(a.html()) if c["type"] == "set_object"]
    assert ids[0] == "00000000-0000-4000-8000-000000000002"   # geometry 0, material 1, object 2
    # meshcat itself numbers nothing: a second drawing of the same box gets new random ids
    import meshcat.geometry as g
    assert g.Box([1, 1, 1]).uuid != g.Box([1, 1, 1]).uuid


def test_deleting_works_as_on_the_server():
    sc = _pick_scene()
    before = len(P.RecordedWindow.commands(sc.vis.window))
    sc.vis["blocks/1"].delete()
    sc.vis["robot"].delete()
    after = P.RecordedWindow.commands(sc.vis.window)
    assert 0 < len(after) < before
    paths = {c.get("path") for c in map(umsgpack.unpackb, after)}
    assert not any(p.startswith("/meshcat/robot") or p == "/meshcat/blocks/1" for p in paths)
    sc.reset()   # deletes the whole tree, then sets up the view again
    assert len(sc.vis.window.commands()) < 10


def test_a_recorded_scene_cannot_answer_what_only_a_browser_knows():
    from meshcat.commands import CaptureImage
    with pytest.raises(ValueError, match="no browser"):
        P.RecordedWindow().send(CaptureImage())
    assert S.Scene().url is None


def test_the_viewer_unpacks_to_the_page_and_is_capped():
    sc = _pick_scene()
    page = sc.html(controls=True)
    viewer = sc.viewer(height=300)
    assert _unpacked(viewer) == page
    assert viewer.nbytes < 0.5 * len(page) and viewer.nbytes < P.MAX_BYTES
    assert "height: 300px" in viewer.html and 'srcdoc="' in viewer.html
    assert re.fullmatch(r"<3-D viewer: a self-contained page, \d+ kB packed>", repr(viewer))
    with pytest.raises(ValueError, match=r"would add 0\.\d MB to the notebook \(at most 0\.1 MB\)"):
        P.Viewer(page, max_bytes=100_000)
    # a page that the attribute's quoting could break still comes back whole
    tricky = '<p title="a &amp; b">"quoted" & <b>bold</b></p>'
    assert _unpacked(P.Viewer(tricky)) == tricky


@pytest.mark.slow
@pytest.mark.browser
def test_the_viewer_draws_with_no_server_running(tmp_path):
    if S.chromium() is None:
        pytest.skip("Chromium is not installed (apt-get install chromium)")
    sc = S.Scene()
    sc.draw(BLOCKS, R.full_configuration("left", R.SEED["left"]))
    out = tmp_path / "cell.html"
    out.write_text(f"<!DOCTYPE html><html><body style='margin:0'>{sc.viewer(height=580)._repr_html_()}"
                   "</body></html>", encoding="utf-8")
    counts = colour_pixels(S.screenshot(out, tmp_path / "cell.png", size=(800, 600)))
    for colour, _ in BLOCKS:
        assert counts[colour] > 20, (colour, counts)
    assert counts["purple"] < 5 and counts["dark"] > 3000, counts
