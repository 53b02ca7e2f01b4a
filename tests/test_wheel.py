"""Nothing assumes an editable checkout: the wheel built from the repository, installed into
a temporary folder, predicts from a working directory outside the repository."""
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def test_the_installed_wheel_predicts_outside_the_repository(dataset, tmp_path):
    wheels, site, work, src = (tmp_path / d for d in ("wheels", "site", "work", "src"))
    work.mkdir()
    src.mkdir()  # a copy of the sources: the build writes nothing into the checkout
    for name in ("pyproject.toml", "README.md", "LICENSE"):
        shutil.copy(REPO / name, src / name)
    shutil.copytree(REPO / "it2p_lite", src / "it2p_lite",
                    ignore=shutil.ignore_patterns("__pycache__", "*.egg-info"))
    pip = [sys.executable, "-m", "pip", "--disable-pip-version-check", "-q"]
    subprocess.run([*pip, "wheel", "--no-deps", "--no-build-isolation", "-w", str(wheels), str(src)],
                   check=True, capture_output=True, timeout=300)
    wheel, = wheels.glob("it2p_lite-*.whl")
    subprocess.run([*pip, "install", "--no-deps", "--target", str(site), str(wheel)],
                   check=True, capture_output=True, timeout=300)
    cases = work / "cases.jsonl"
    cmd = dataset.commands[15][0]
    cases.write_text(json.dumps({"image": str(dataset.image_path(15)), "command": cmd.text}) + "\n")
    env = {**os.environ, "PYTHONPATH": str(site), "IT2P_DATA": str(dataset.root),
           "IT2P_CACHE": str(tmp_path / "cache")}
    where = subprocess.run([sys.executable, "-c", "import it2p_lite; print(it2p_lite.__file__)"],
                           cwd=work, env=env, capture_output=True, text=True, timeout=60)
    assert where.stdout.strip().startswith(str(site)), where.stdout + where.stderr
    r = subprocess.run([sys.executable, "-m", "it2p_lite", "predict", "--cases", "cases.jsonl",
                        "--out", "out.jsonl", "--samples", "4"],
                       cwd=work, env=env, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    row = json.loads((work / "out.jsonl").read_text())
    assert abs(row["x"] - cmd.x) < 20 and abs(row["y"] - cmd.y) < 20 and len(row["questions"]) == 15
