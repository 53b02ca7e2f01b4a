"""The pick as one page that needs no server. A :class:`RecordedWindow` stands where meshcat's
server would: the drawing commands build the scene tree in this process, and
:meth:`RecordedWindow.get_scene` writes the self-contained page the server would write
(meshcat's viewer, ~0.9 MB of JavaScript, and the scene). :class:`Viewer` packs that page into a
notebook output: an ``<iframe srcdoc>`` holding the page gzip-compressed, which unpacks itself in
the browser. It plays in JupyterLab, on a remote kernel, in a reopened (trusted) notebook and on
the course's website, with no process behind it.

Introduced in lesson 08 (``notebooks/08_pixel_to_pick.ipynb``).
"""
from __future__ import annotations

import base64
import functools
import gzip
import html
import re
from pathlib import Path

import meshcat
import umsgpack
from meshcat import Visualizer
from meshcat.servers.tree import SceneTree, find_node, walk

#: The most a packed viewer may add to a notebook (bytes of its HTML output).
MAX_BYTES = 2_000_000
#: Numbers in the scene are rounded to this many decimals (metres: a micrometre), so that the
#: page is the same on every machine (the IK's last digits are not).
DECIMALS = 6
_UUID = re.compile(r"[0-9a-f]{8}-[0-9a-f]{4}-[0-9a-f]{4}-[0-9a-f]{4}-[0-9a-f]{12}")
_VIEWER_JS = Path(meshcat.__file__).parent / "viewer" / "dist" / "main.min.js"


@functools.cache
def _viewer_js() -> str:
    """meshcat's viewer (0.85 MB of JavaScript), read once: every page holds it."""
    return _VIEWER_JS.read_text(encoding="utf-8")

_PAGE = """<!DOCTYPE html>
<html>
<head><meta charset="utf-8"><title>{title}</title>
<style>body {{ margin: 0; }} #meshcat-pane {{ width: 100vw; height: 100vh; overflow: hidden; }}{style}</style>
</head>
<body>
<div id="meshcat-pane"></div>
<script>{viewer}</script>
<script>
var viewer = new MeshCat.Viewer(document.getElementById("meshcat-pane"));
var commands = [{commands}];
commands.forEach(function (c) {{
  viewer.handle_command_bytearray(Uint8Array.from(atob(c), function (ch) {{ return ch.charCodeAt(0); }}));
}});
</script>
</body>
</html>
"""

# The srcdoc: the page, gzip-compressed and base64-encoded, unpacked by the browser itself
# (DecompressionStream: Chromium 80, Firefox 113, Safari 16.4) and written over this document.
_LOADER = """<!DOCTYPE html><html><head><meta charset="utf-8"></head>
<body style="margin: 0; font: 14px sans-serif">
<script type="application/gzip" id="packed-page">{packed}</script>
<script>
(async function () {{
  var text = document.getElementById("packed-page").textContent;
  var bytes = Uint8Array.from(atob(text), function (ch) {{ return ch.charCodeAt(0); }});
  var page = await new Response(new Blob([bytes]).stream()
                                .pipeThrough(new DecompressionStream("gzip"))).text();
  document.open(); document.write(page); document.close();
}})().catch(function (err) {{
  document.body.textContent = "This browser could not unpack the 3-D viewer (" + err + ").";
}});
</script>
</body></html>"""


class RecordedWindow:
    """A meshcat window with no server behind it: each command updates a scene tree kept here,
    the way meshcat's server keeps its own. Its identifiers (meshcat gives every geometry and
    material a random UUID) are renumbered in order of appearance and its numbers rounded to
    ``DECIMALS``, so the same drawing gives the same page."""

    web_url = None   # nothing to open: the page is what :meth:`get_scene` returns

    def __init__(self):
        self.tree = SceneTree()
        self._ids: dict[str, str] = {}

    def send(self, command) -> None:
        data = self._canonical(command.lower())
        kind = data["type"]
        if kind not in ("delete", "set_object", "set_property", "set_transform", "set_animation"):
            raise ValueError(f"a recorded scene cannot {kind!r} (it has no browser to ask)")
        path = [p for p in data["path"].split("/") if p]
        packed = umsgpack.packb(data)
        if kind == "delete":
            if not path:
                self.tree = SceneTree()
            else:
                parent = find_node(self.tree, path[:-1])
                if path[-1] in parent:
                    del parent[path[-1]]
            return
        node = find_node(self.tree, path)
        if kind == "set_object":
            node.object, node.properties = packed, []
        elif kind == "set_property":
            node.properties.append(packed)
        elif kind == "set_transform":
            node.transform = packed
        else:
            node.animation = packed

    def _canonical(self, value):
        if isinstance(value, float):
            return round(float(value), DECIMALS) + 0.0   # float: numpy rounds otherwise; + 0.0: no -0.0
        if isinstance(value, str):
            return _UUID.sub(self._renumber, value)
        if isinstance(value, dict):
            return {k: self._canonical(v) for k, v in value.items()}
        if isinstance(value, (list, tuple)):
            return [self._canonical(v) for v in value]
        return value

    def _renumber(self, match: re.Match) -> str:
        return self._ids.setdefault(match.group(0), f"00000000-0000-4000-8000-{len(self._ids):012x}")

    def commands(self) -> list[bytes]:
        """The scene as the commands that draw it, in meshcat's order (what its server sends
        a browser that connects)."""
        out = []
        for node in walk(self.tree):
            out += [node.object] if node.object is not None else []
            out += node.properties
            out += [node.transform] if node.transform is not None else []
            out += [node.animation] if node.animation is not None else []
        return out

    def get_scene(self, title: str = "Baxter's pick", style: str = "") -> str:
        """The self-contained page: meshcat's viewer and the scene's commands."""
        commands = ",\n".join(f'"{base64.b64encode(c).decode()}"' for c in self.commands())
        return _PAGE.format(title=html.escape(title), style=style,
                            viewer=_viewer_js(), commands=commands)


def recorder() -> Visualizer:
    """A meshcat ``Visualizer`` drawing into a :class:`RecordedWindow` (no server)."""
    return Visualizer(window=RecordedWindow())


class Viewer:
    """A self-contained page shown in a notebook cell's output (``_repr_html_``): an iframe
    whose ``srcdoc`` holds the page gzip-compressed. Raises ``ValueError`` if the output would
    be larger than ``max_bytes``."""

    def __init__(self, page: str, height: int = 420, max_bytes: int = MAX_BYTES):
        packed = base64.b64encode(gzip.compress(page.encode("utf-8"), 9, mtime=0)).decode()
        srcdoc = _LOADER.format(packed=packed).replace("&", "&amp;").replace('"', "&quot;")
        self.html = (f'<iframe srcdoc="{srcdoc}" title="3-D viewer" '
                     f'style="width: 100%; height: {int(height)}px; border: none"></iframe>')
        self.nbytes = len(self.html.encode("utf-8"))
        if self.nbytes > max_bytes:
            raise ValueError(f"the packed viewer would add {self.nbytes / 1e6:.1f} MB to the "
                             f"notebook (at most {max_bytes / 1e6:.1f} MB): draw less, or save "
                             f"the page (Scene.html) and open it")

    def _repr_html_(self) -> str:
        return self.html

    def __repr__(self) -> str:
        return f"<3-D viewer: a self-contained page, {round(self.nbytes / 1000)} kB packed>"
