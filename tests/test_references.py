"""References that cannot go stale (issue 31): every dotted name of the package that the
README, docs/, the notebooks' markdown, the package's docstrings and the graders' hints
mention (``data.read_image``, ``interaction.policy.Policy.decide``, ``Robot.heatmaps``)
resolves to something that exists. A name counts as the package's when its first part is one
of its modules (by its full or last name), one of its classes, ``it2p_lite``, or a notebook's
alias of one of those (``D`` for ``data`` in a lesson that imports it so)."""
import ast
import importlib
import inspect
import json
import re
from functools import lru_cache
from pathlib import Path

import pytest

import it2p_lite

ROOT = Path(it2p_lite.__file__).resolve().parent.parent
PKG = ROOT / "it2p_lite"
#: what ends a file name, not an attribute: ``data.py``, ``manifest.json``
FILE_ENDINGS = {"py", "md", "json", "jsonl", "pt", "csv", "html", "png", "jpg", "ipynb", "txt",
                "toml", "cfg", "npz", "npy", "lock", "partial", "part", "sh", "yml", "yaml", "tex",
                "zip", "whl", "gz", "log", "svg", "tmp", "pdf"}
DOTTED = re.compile(r"(?<![\w./-])([A-Za-z_]\w*(?:\.[A-Za-z_]\w*)+)(?:\(\S*?\))?(?![\w/*-])")


def _modules() -> dict[str, str]:
    """{dotted name in the package: the same} for every module and subpackage."""
    out = {}
    for p in PKG.rglob("*.py"):
        parts = p.relative_to(PKG).with_suffix("").parts
        parts = parts[:-1] if parts[-1] == "__init__" else parts
        if parts and parts[-1] != "__main__":
            out[".".join(parts)] = ".".join(parts)
    return out


MODULES = _modules()
BY_LAST = {}
for _m in MODULES:
    BY_LAST.setdefault(_m.rsplit(".", 1)[-1], []).append(_m)


@lru_cache(None)
def _module(name: str):
    return importlib.import_module(f"it2p_lite.{name}" if name else "it2p_lite")


@lru_cache(None)
def _classes() -> dict[str, list[type]]:
    out: dict[str, list[type]] = {}
    for m in MODULES:
        mod = _module(m)
        for name, obj in vars(mod).items():
            if inspect.isclass(obj) and obj.__module__ == mod.__name__:
                out.setdefault(name, []).append(obj)
    return out


def _has(obj, name: str):
    """``obj.name``, also an instance attribute a class sets (``self.name = ...``) or a
    dataclass field; a sentinel object when it exists but has no value on the class."""
    if hasattr(obj, name):
        return getattr(obj, name)
    if inspect.isclass(obj):
        if name in getattr(obj, "__dataclass_fields__", {}) or name in getattr(obj, "__annotations__", {}):
            return object()
        for klass in obj.__mro__:
            try:
                if re.search(rf"\bself\.{name}\b\s*(?::[^=]*)?=", inspect.getsource(klass)):
                    return object()
            except (OSError, TypeError):
                pass
    raise AttributeError(name)


def _chain(obj, parts) -> bool:
    for p in parts:
        try:
            obj = _has(obj, p)
        except AttributeError:
            return False
    return True


def _own_chain(cls, parts) -> bool:
    """``_chain`` from a package class, its first attribute one the package defines (not
    torch's ``nn.Module.train``, say)."""
    own = [k for k in cls.__mro__ if k.__module__.startswith("it2p_lite")]
    first = parts[0]
    if not any(first in vars(k) or first in getattr(k, "__dataclass_fields__", {}) for k in own):
        try:
            if not any(re.search(rf"\bself\.{first}\b\s*(?::[^=]*)?=", inspect.getsource(k)) for k in own):
                return False
        except (OSError, TypeError):
            return False
    return _chain(cls, parts)


def _from_module(module: str, parts) -> bool:
    """Does ``module`` (a package module) have ``parts`` (submodules, then attributes)?"""
    while parts and f"{module}.{parts[0]}".lstrip(".") in MODULES:
        module, parts = f"{module}.{parts[0]}".lstrip("."), parts[1:]
    return _chain(_module(module), parts)


def resolves(name: str) -> bool | None:
    """True or False for a name of the package; None for a name that is not one."""
    first, *rest = name.split(".")
    if rest[-1] in FILE_ENDINGS:
        return None
    if first == "it2p_lite":
        return _from_module("", rest)
    if first in MODULES or first in BY_LAST:
        candidates = [first] if first in MODULES else BY_LAST[first]
        if any(_from_module(m, rest) for m in candidates):
            return True
        if first in MODULES:
            return False
        # a variable named as a module's last name ("robot.look"): one of the package's classes
        return any(_own_chain(c, rest) for cs in _classes().values() for c in cs)
    if first in _classes():
        return any(_own_chain(c, rest) or _chain(c, rest) for c in _classes()[first])
    return None


def _spans(text: str, ticks: str = "`") -> list[str]:
    pattern = re.escape(ticks) + r"([^`\n]+?)" + re.escape(ticks)
    return re.findall(pattern, text)


def _names(spans) -> list[str]:
    return [m.group(1) for s in spans for m in DOTTED.finditer(s)]


def _notebook_aliases(nb) -> dict[str, str]:
    """{alias: dotted name in the package} from the notebook's import statements."""
    out = {}
    for c in nb["cells"]:
        if c["cell_type"] != "code":
            continue
        try:
            tree = ast.parse("".join(c["source"]))
        except SyntaxError:
            continue
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("it2p_lite"):
                base = node.module[len("it2p_lite"):].lstrip(".")
                for a in node.names:
                    out[a.asname or a.name] = f"{base}.{a.name}".lstrip(".")
            elif isinstance(node, ast.Import):
                for a in node.names:
                    if a.name.startswith("it2p_lite") and a.asname:
                        out[a.asname] = a.name[len("it2p_lite"):].lstrip(".")
    return out


def _sources():
    """(where, [dotted names]) of each text that mentions names."""
    for p in [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]:
        yield p.relative_to(ROOT), _names(_spans(p.read_text()))
    for p in sorted((ROOT / "notebooks").glob("*.ipynb")):
        nb = json.loads(p.read_text())
        aliases = _notebook_aliases(nb)
        names = []
        for c in nb["cells"]:
            if c["cell_type"] == "markdown":
                for n in _names(_spans("".join(c["source"]))):
                    first, _, rest = n.partition(".")
                    names.append(f"it2p_lite.{aliases[first]}.{rest}".replace("it2p_lite..", "it2p_lite.")
                                 if first in aliases and first not in MODULES else n)
        yield p.relative_to(ROOT), names
    for p in sorted(PKG.rglob("*.py")):
        tree = ast.parse(p.read_text())
        docs = [ast.get_docstring(n) or "" for n in ast.walk(tree)
                if isinstance(n, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef))]
        names = _names(_spans("\n".join(docs), "``"))
        if p.parent.name == "graders":  # hints: every string, backticks or not
            strings = [n.value for n in ast.walk(tree) if isinstance(n, ast.Constant) and isinstance(n.value, str)]
            names += [m.group(1) for s in strings if s not in docs for m in DOTTED.finditer(s)]
        yield p.relative_to(ROOT), names


def test_the_resolver_tells_a_stale_name_from_a_live_one():
    assert resolves("data.read_image") and resolves("interaction.policy.Policy.decide")
    assert resolves("Robot.heatmaps") and resolves("policy.shipped_policy")
    assert resolves("it2p_lite.LAYERS") and resolves("Decision.action")
    assert resolves("D.load_dataset") is None  # not a name of the package (a lesson's alias)
    assert resolves("train.train") is False  # app.train has none (training.loop.train is)
    assert resolves("train.train_config") and resolves("loop.train")
    assert resolves("training.train") is False and resolves("Policy.choose_fast") is False
    assert resolves("torch.load") is None and resolves("weights.json") is None


def test_every_name_the_texts_mention_exists():
    stale = [f"{where}: {name}" for where, names in _sources() for name in dict.fromkeys(names)
             if resolves(name) is False]
    assert not stale, "names that do not resolve:\n" + "\n".join(stale)


@pytest.mark.parametrize("text", ["README.md", "docs/design.md"])
def test_the_main_texts_mention_names_at_all(text):
    """The check reads what it should: the README and the design page name the package's
    modules and functions (a pattern that matched nothing would pass any text)."""
    names = dict(_sources())[Path(text)]
    assert sum(resolves(n) is True for n in names) >= 10, names
