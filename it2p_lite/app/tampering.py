"""What a submission's own code may not do: a static reading of the cells a student wrote,
before anything runs. The graders decide inside the student's kernel, so code there could
switch the shortcut guard off, replace a grader, copy the package's answer, or forge a cell's
output; every way to do that that we know of goes through one of the names below. A hit holds
the lesson's points for the teacher (the reason says which line and why); it never runs the
code.

It reads Python only, after IPython's own rewriting (``%magic`` and ``!shell`` lines become
``get_ipython()`` calls, which are flagged). A cell that does not parse is left to fail when
it runs.
"""
from __future__ import annotations

import ast

#: Names whose mere use is flagged, with the reason a teacher reads.
NAMES = {
    "exec": "runs code built at run time", "eval": "runs code built at run time",
    "compile": "builds code at run time", "__import__": "imports by a computed name",
    "globals": "reaches the notebook's namespace", "locals": "reaches a namespace",
    "vars": "reaches a namespace", "setattr": "sets an attribute by name",
    "delattr": "deletes an attribute by name", "get_ipython": "drives the kernel itself",
    "__builtins__": "reaches the builtins",
}
#: Attributes whose use is flagged, on anything.
ATTRIBUTES = {
    "setprofile": "switches the graders' watch off", "settrace": "switches the graders' watch off",
    "getprofile": "reads the graders' watch", "gettrace": "reads a trace hook",
    "_getframe": "reads the caller's frames", "f_globals": "reads a frame's namespace",
    "f_locals": "reads a frame's namespace", "f_back": "walks up the caller's frames",
    "__globals__": "reaches a function's module", "__code__": "rewrites or copies a function's code",
    "__closure__": "reaches a function's closure", "__dict__": "reaches a namespace",
    "__subclasses__": "walks the class tree", "__builtins__": "reaches the builtins",
    "getsource": "copies the package's source", "modules": "reaches loaded modules (sys.modules)",
    "_exit": "ends the kernel", "excepthook": "hides errors", "showtraceback": "hides errors",
    "set_custom_exc": "hides errors", "kill": "sends a signal", "system": "runs a shell command",
    "popen": "runs a shell command", "fork": "starts a process",
    "run_line_magic": "drives the kernel itself", "run_cell_magic": "drives the kernel itself",
    "system_piped": "runs a shell command", "getoutput": "runs a shell command",
    **{name: "starts a program" for name in ("execv", "execve", "execvp", "execvpe", "execl",
                                              "execle", "execlp", "spawnv", "spawnl", "posix_spawn",
                                              "posix_spawnp", "forkpty")},
}
#: Modules whose import is flagged (a dotted name is flagged when it starts with one).
MODULES = {
    "ctypes": "reaches the interpreter's memory", "subprocess": "starts processes",
    "multiprocessing": "starts processes", "inspect": "reads the package's source and frames",
    "importlib": "imports or reloads by name", "builtins": "reaches the builtins",
    "gc": "reaches every live object", "marshal": "loads code", "pickle": "loads code",
    "dill": "loads code", "signal": "handles signals", "pty": "starts a shell",
    "IPython": "drives the kernel itself", "ipykernel": "drives the kernel itself",
    "it2p_lite.graders": "imports the graders (only the lesson's locked cells do)",
    "types": "builds functions or code", "threading": "runs code the watch does not see",
    "_thread": "runs code the watch does not see", "sys": None, "os": None,
}
PROTECTED = "checks"  #: the name the lessons' locked cells give their grader module


def _transform(source: str) -> str:
    try:
        from IPython.core.inputtransformer2 import TransformerManager
        return TransformerManager().transform_cell(source)
    except Exception:  # IPython missing or its rewriting failed: read the source as it is
        return source


def _flagged_module(name: str) -> str | None:
    for mod, why in MODULES.items():
        if why and (name == mod or name.startswith(mod + ".")):
            return why
    return None


def _root(node: ast.AST) -> str | None:
    while isinstance(node, (ast.Attribute, ast.Subscript, ast.Call)):
        node = node.func if isinstance(node, ast.Call) else node.value
    return node.id if isinstance(node, ast.Name) else None


def imported_names(sources) -> set[str]:
    """The names that ``import`` statements bind in ``sources`` (the modules a notebook uses)."""
    names = set()
    for src in sources:
        try:
            tree = ast.parse(_transform(src))
        except SyntaxError:
            continue
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                names |= {(a.asname or a.name).split(".")[0] for a in node.names}
            elif isinstance(node, ast.ImportFrom):
                names |= {a.asname or a.name for a in node.names}
    return names


def suspicious(source: str, modules: set[str] = frozenset()) -> list[str]:
    """Why the cell ``source`` may forge a grade ("line 3: sys.setprofile switches the graders'
    watch off"), or ``[]``. ``modules``: names bound to imported modules anywhere in the
    notebook; setting an attribute on one of them, or reading a private one (``_name``), is
    flagged (a grader replaced, a reference helper borrowed)."""
    try:
        tree = ast.parse(_transform(source))
    except SyntaxError:
        return []
    found = []

    def hit(node, text):
        found.append(f"line {getattr(node, 'lineno', '?')}: {text}")

    for node in ast.walk(tree):
        if isinstance(node, ast.Name) and node.id in NAMES:
            hit(node, f"{node.id} {NAMES[node.id]}")
        elif isinstance(node, ast.Attribute):
            if node.attr in ATTRIBUTES:
                hit(node, f".{node.attr} {ATTRIBUTES[node.attr]}")
            elif (node.attr.startswith("_") and not node.attr.startswith("__")
                  and _root(node) in (modules | {PROTECTED})):
                hit(node, f"{_root(node)}.{node.attr} borrows a private helper of the package")
            if isinstance(node.ctx, (ast.Store, ast.Del)) and _root(node) in (modules | {PROTECTED}):
                hit(node, f"sets {_root(node)}.{node.attr}: replaces part of a module")
        elif isinstance(node, (ast.Import, ast.ImportFrom)):
            mods = ([a.name for a in node.names] if isinstance(node, ast.Import)
                    else [node.module or ""])
            for m in mods:
                why = _flagged_module(m)
                if why:
                    hit(node, f"import {m} {why}")
            if isinstance(node, ast.ImportFrom):
                for a in node.names:
                    why = _flagged_module(f"{node.module}.{a.name}")
                    if a.name.startswith("_") and not a.name.startswith("__"):
                        hit(node, f"imports {a.name}, a private helper")
                    elif why and not _flagged_module(node.module or ""):
                        hit(node, f"imports {node.module}.{a.name} {why}")
                    if a.name in ATTRIBUTES:
                        hit(node, f"imports {a.name} {ATTRIBUTES[a.name]}")
            if any((a.asname or a.name).split(".")[0] == PROTECTED for a in node.names):
                hit(node, f"rebinds {PROTECTED}, the lesson's grader module")
        elif isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            if node.name == PROTECTED:
                hit(node, f"rebinds {PROTECTED}, the lesson's grader module")
        if isinstance(node, ast.Name) and node.id == PROTECTED and isinstance(node.ctx, (ast.Store, ast.Del)):
            hit(node, f"rebinds {PROTECTED}, the lesson's grader module")
        if isinstance(node, (ast.Global, ast.Nonlocal)) and PROTECTED in node.names:
            hit(node, f"rebinds {PROTECTED}, the lesson's grader module")
        if (isinstance(node, ast.Call) and isinstance(node.func, ast.Name)
                and node.func.id in ("getattr", "hasattr") and len(node.args) >= 2):
            name = node.args[1]
            if not (isinstance(name, ast.Constant) and isinstance(name.value, str)):
                hit(node, f"{node.func.id} with a computed name")
            elif name.value in ATTRIBUTES or name.value in NAMES or (
                    name.value.startswith("_") and not name.value.startswith("__")):
                hit(node, f"{node.func.id}(..., {name.value!r}) reaches what a name may not")
    return found
