"""The package's layers point down: every import of a package module, at module level or
inside a function, names a module listed before the importing one in ``it2p_lite.LAYERS``."""
import ast
from pathlib import Path

import it2p_lite

PKG = Path(it2p_lite.__file__).parent


def package_modules() -> dict[str, Path]:
    """{"interaction.policy": path, ...} for every module file (``__init__`` as the package)."""
    out = {}
    for p in PKG.rglob("*.py"):
        parts = p.relative_to(PKG).with_suffix("").parts
        out[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = p
    return out


def imports_of(name: str, path: Path, modules) -> list[tuple[str, int]]:
    """(imported package module, line) for every import statement in the file."""
    base = name.split(".") if path.name == "__init__.py" else name.split(".")[:-1]
    found = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                stem = base[:len(base) - node.level + 1] if node.level > 1 else base
                root = ".".join([*stem, *(node.module.split(".") if node.module else [])])
            elif (node.module or "").startswith("it2p_lite"):
                root = node.module[len("it2p_lite"):].lstrip(".")
            else:
                continue
            for alias in node.names:
                target = f"{root}.{alias.name}".lstrip(".")
                found.append((target if target in modules else root, node.lineno))
        elif isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.startswith("it2p_lite."):
                    found.append((alias.name[len("it2p_lite."):], node.lineno))
    return [(t, line) for t, line in found if t in modules and t != name]


def test_every_module_has_a_layer():
    modules = set(package_modules())
    packages = {m for m, p in package_modules().items() if p.name == "__init__.py"}
    layered = set(it2p_lite.LAYERS)
    assert modules - packages - {"__main__"} == layered, (
        f"not in LAYERS: {sorted(modules - packages - {'__main__'} - layered)}; "
        f"in LAYERS but missing: {sorted(layered - modules)}")
    assert len(it2p_lite.LAYERS) == len(layered), "a module is listed twice in LAYERS"


def test_imports_point_down_and_run_in_no_circle():
    modules = package_modules()
    rank = {m: k for k, m in enumerate(it2p_lite.LAYERS)}
    rank["__main__"] = len(rank)
    upward = []
    for name, path in modules.items():
        if path.name == "__init__.py":
            assert not imports_of(name, path, modules), f"{path}: a package's __init__ imports nothing"
            continue
        for target, line in imports_of(name, path, modules):
            if target not in rank:  # a subpackage as a whole: none are imported
                upward.append(f"{name}:{line} imports the package {target}")
            elif rank[target] >= rank[name]:
                upward.append(f"{name}:{line} imports {target}, which is not below it")
    assert not upward, "imports that do not point down:\n" + "\n".join(upward)


def test_the_checker_sees_imports_inside_functions(tmp_path):
    src = tmp_path / "m.py"
    src.write_text("def f():\n    from ..interaction import policy\n    from .. import data as D\n")
    modules = {"interaction.policy": None, "data": None, "pick.scene": None}
    assert imports_of("pick.scene", src, modules) == [("interaction.policy", 2), ("data", 3)]
