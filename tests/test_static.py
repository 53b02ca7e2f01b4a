"""pyflakes over the package and the tests: no undefined name (``reproduce`` once called a
function it never imported, and only a full run would have found it), no unused import that
is not marked as a re-export (``# noqa``), no f-string without a placeholder."""
from pathlib import Path

from pyflakes import api, messages

REPO = Path(__file__).resolve().parent.parent


class _Collected:
    def __init__(self):
        self.found = []

    def flake(self, message):
        self.found.append(message)

    def unexpectedError(self, filename, message):
        self.found.append(f"{filename}: {message}")

    def syntaxError(self, filename, message, lineno, offset, text):
        self.found.append(f"{filename}:{lineno}: {message}")


def _marked(message) -> bool:
    line = Path(message.filename).read_text(encoding="utf-8").splitlines()[message.lineno - 1]
    return isinstance(message, messages.UnusedImport) and "noqa" in line


def test_pyflakes_finds_nothing_in_the_package_and_the_tests():
    report = _Collected()
    paths = sorted((REPO / "it2p_lite").rglob("*.py")) + sorted((REPO / "tests").rglob("*.py"))
    for path in paths:
        api.checkPath(str(path), report)
    found = [m for m in report.found if isinstance(m, str) or not _marked(m)]
    assert not found, "\n".join(map(str, found))
    assert len(paths) > 100


def test_it_would_find_an_undefined_name(tmp_path):
    bad = tmp_path / "bad.py"
    bad.write_text("def f():\n    return lighting_rows()\n")
    report = _Collected()
    api.checkPath(str(bad), report)
    assert [type(m) for m in report.found] == [messages.UndefinedName]
