"""Settings in one place (issue 31): ``settings`` is the package's only reader of the
``IT2P_*`` variables, it loads no torch, and docs/design.md's table lists each of them."""
import ast
import re
import subprocess
import sys
from pathlib import Path

import pytest

from it2p_lite import settings

PKG = Path(settings.__file__).parent
DESIGN = PKG.parent / "docs" / "design.md"


def _reads(tree) -> list[tuple[str, int]]:
    """(variable, line) of each read of an IT2P_* variable: os.environ[...], .get(...), getenv."""
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Subscript) and isinstance(node.ctx, ast.Load):
            key = node.slice
        elif isinstance(node, ast.Call) and node.args and (
                getattr(node.func, "attr", None) in ("get", "getenv", "pop")):
            key = node.args[0]
        else:
            continue
        if isinstance(key, ast.Constant) and isinstance(key.value, str) and key.value.startswith("IT2P_"):
            found.append((key.value, node.lineno))
    return found


def test_only_settings_reads_the_environment():
    readers = {p.relative_to(PKG).as_posix(): _reads(ast.parse(p.read_text())) for p in PKG.rglob("*.py")}
    assert readers.pop("settings.py"), "the check finds no read at all"
    assert not {k: v for k, v in readers.items() if v}, "IT2P_* read outside settings"


def test_settings_loads_no_torch_and_the_docs_list_every_variable():
    code = "import sys, it2p_lite.settings; print('torch' in sys.modules)"
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert r.stdout.strip() == "False"
    table = dict(re.findall(r"^\| `(IT2P_\w+)` \| (.+) \|$", DESIGN.read_text(), re.M))
    assert set(table) == set(settings.VARIABLES)
    assert all(settings.VARIABLES[k] == v for k, v in table.items())


def test_what_each_setting_reads(monkeypatch, tmp_path):
    for value, on in (("", False), ("0", False), ("1", True), ("yes", True)):
        monkeypatch.setenv("IT2P_FAST", value)
        monkeypatch.setenv("IT2P_OFFLINE", value)
        assert settings.fast_mode() is on and settings.offline() is on
    monkeypatch.delenv("IT2P_DATA", raising=False)
    assert settings.data_folder() is None
    monkeypatch.setenv("IT2P_DATA", str(tmp_path))
    assert settings.data_folder() == tmp_path
    monkeypatch.setenv("IT2P_CACHE", str(tmp_path / "c"))
    assert settings.cache_folder() == tmp_path / "c"
    monkeypatch.setenv("IT2P_THREADS", "3")
    assert settings.lesson_threads() == 3 and settings.threads_set() == "3"
    monkeypatch.setenv("IT2P_THREADS", "many")
    with pytest.raises(ValueError, match="IT2P_THREADS must be a whole number"):
        settings.lesson_threads()
    assert settings.passed_on("IT2P_CACHE") == {"IT2P_CACHE": str(tmp_path / "c")}
    with pytest.raises(ValueError, match="not a setting"):
        settings.passed_on("HOME")


def test_torch_threads_are_set_for_a_block_and_given_back():
    import torch
    before = torch.get_num_threads()
    with settings.torch_threads(before + 1):
        assert torch.get_num_threads() == before + 1
    assert torch.get_num_threads() == before

    @settings.on_threads()
    def measured(x, threads=1):
        assert torch.get_num_threads() == threads
        raise RuntimeError(x)
    with pytest.raises(RuntimeError, match="boom"):
        measured("boom", threads=before + 1)
    assert torch.get_num_threads() == before  # given back on an error too


def test_each_networks_training_defaults_live_in_its_config(monkeypatch):
    """``train``'s command line starts from ``training.configs``' defaults (issue 31: they were
    hard-coded in the CLI), then its flags; the shipped manifest's runs used them."""
    import json

    from it2p_lite.app.cli import parse_args
    from it2p_lite.app.train import train_config
    from it2p_lite.training.configs import MODEL_TRAINING, training_defaults
    from it2p_lite.weights import WEIGHTS_DIR
    shipped = json.loads((WEIGHTS_DIR / "manifest.json").read_text())
    monkeypatch.delenv("IT2P_FAST", raising=False)  # fast mode shrinks every run
    for model, differs in MODEL_TRAINING.items():
        cfg = train_config(parse_args(["train", model]))
        assert all(getattr(cfg, k) == v for k, v in training_defaults(model).items())
        if model in shipped:
            assert all(shipped[model]["config"][k] == v for k, v in differs.items()), model
    assert train_config(parse_args(["train", "chooser", "--lr", "0.1"])).lr == 0.1
    assert train_config(parse_args(["train", "chooser", "--clear-every", "0"])).clear_every == 0
    assert train_config(parse_args(["train", "qgn"])).clear_every == 0
    assert training_defaults("t2p", "paper")["epochs"] == 300
