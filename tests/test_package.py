"""The wheel is a working library on its own: built, installed into a bare folder, used from outside the repo."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]

# Run in a fresh interpreter whose only vibeact is the installed wheel (TARGET first on the path, the working
# directory outside the repository); prints what it did as JSON.
USE_THE_WHEEL = r"""
import json, os, sys
from pathlib import Path

target, repo, work = Path(sys.argv[1]), Path(sys.argv[2]), Path(sys.argv[3])
import vibeact
from vibeact.clone.scene import ASSETS_DIR, ObjectPlacement, build_scene

scene = build_scene(objects=[ObjectPlacement("cube")])

import gymnasium as gym
import vibeact.envs  # noqa: F401  (registers the tasks)

env = gym.make("vibeact/CubeRotation-v0", tactile="full")
obs, _ = env.reset(seed=0)
obs, reward, *_ = env.step(env.action_space.sample())

from vibeact.clone.label import label_dataset
from vibeact.data.dataset import open_dataset
from vibeact.data.example import write_example_session
from vibeact.data.ingest import ingest

write_example_session(work / "raw" / "s0", seconds=1.5, episodes=1, seed=3)
ingest([work / "raw"], "local/wheel", work / "ds", progress=False)
report = label_dataset(open_dataset("local/wheel", work / "ds"), work / "labelled", progress=False)
labelled = open_dataset("local/wheel", report.root)
from vibeact.data.validate import validate_dataset

valid = validate_dataset(report.root)

ours = {name: getattr(m, "__file__", None) for name, m in sys.modules.items() if name.split(".")[0] == "vibeact"}
print(json.dumps({
    "version": vibeact.__version__,
    "assets": str(ASSETS_DIR),
    "bodies": scene.model.nbody,
    "obs_keys": sorted(obs),
    "labelled": labelled.has_labels,
    "valid": [valid.ok, valid.table()],
    "frames": labelled.num_frames,
    "modules": ours,
    "repo_on_path": [p for p in sys.path if p and Path(p).resolve() == repo],
}))
"""


def _copy_sources(dst: Path) -> None:
    """The files a fresh clone has (no venv, build outputs or caches: the wheel is built from sources only)."""
    skip = shutil.ignore_patterns(".git", ".venv", "outputs", "build", "dist", "*.egg-info", "__pycache__",
                                  ".pytest_cache", ".ruff_cache", "datasets", "notebooks")
    shutil.copytree(REPO, dst, ignore=skip)


@pytest.mark.slow
def test_the_wheel_builds_a_scene_makes_an_env_and_labels_from_outside_the_repo(tmp_path):
    src, wheels, target, work = tmp_path / "src", tmp_path / "wheels", tmp_path / "site", tmp_path / "work"
    _copy_sources(src)
    pip = [sys.executable, "-m", "pip", "--disable-pip-version-check", "-q"]
    subprocess.run([*pip, "wheel", "--no-deps", "--no-build-isolation", "-w", str(wheels), str(src)], check=True,
                   cwd=tmp_path, timeout=600)
    (wheel,) = wheels.glob("vibeact-*.whl")
    subprocess.run([*pip, "install", "--no-deps", "--target", str(target), str(wheel)], check=True, cwd=tmp_path,
                   timeout=600)
    work.mkdir()
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIBEACT_ASSETS")}
    env["PYTHONPATH"] = str(target)
    script = tmp_path / "use_the_wheel.py"
    script.write_text(USE_THE_WHEEL)
    out = subprocess.run([sys.executable, "-P", str(script), str(target), str(REPO), str(work)], cwd=work, env=env,
                         check=True, capture_output=True, text=True, timeout=900)
    got = json.loads(out.stdout.strip().splitlines()[-1])

    # every vibeact module came from the installed wheel, none from the checkout (nor an editable install of it)
    assert got["modules"] and got["repo_on_path"] == []
    for name, file in got["modules"].items():
        assert file is None or Path(file).is_relative_to(target), (name, file)
    # the MJCF and grasps are inside the installed package, found through importlib.resources
    assert Path(got["assets"]) == target / "vibeact" / "assets"
    shipped = {p.relative_to(target / "vibeact" / "assets") for p in (target / "vibeact" / "assets").rglob("*")}
    for f in (REPO / "vibeact" / "assets").rglob("*"):
        assert f.relative_to(REPO / "vibeact" / "assets") in shipped, f
    version = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["version"]
    assert got["version"] == version
    assert got["bodies"] > 20 and "point_cloud" in got["obs_keys"]
    # 1.5 s at 100 fps, one episode: the labelled dataset keeps every frame
    assert got["labelled"] and got["frames"] > 100
    assert got["valid"][0], got["valid"][1]  # labels with their provenance, audio spans inside the files

    cli = subprocess.run([sys.executable, "-P", "-m", "vibeact.cli", "--version"], cwd=work, env=env,
                         capture_output=True, text=True, timeout=300)
    assert cli.stdout.strip() == f"vibeact {version}"
