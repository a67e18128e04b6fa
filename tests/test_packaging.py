"""nser as a user installs it: the wheel carries the configs (``nser/conf``) and the console
commands, and works from a fresh virtual environment outside the checkout.

The wheel test builds from a copy of the source tree, installs the wheel without dependencies
into a virtual environment that sees this interpreter's packages (torch & co. are not installed
again), and runs a small evaluation from an unrelated folder with the checkout off ``sys.path``."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SOURCES = ("nser", "conf", "pyproject.toml", "setup.py", "README.md")


def build_wheel(tmp: Path) -> Path:
    """``pip wheel --no-deps --no-build-isolation`` of a copy of the source tree."""
    src = tmp / "src"
    src.mkdir()
    for name in SOURCES:
        path = ROOT / name
        if path.is_dir():
            shutil.copytree(path, src / name, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
        elif path.is_file():
            shutil.copy2(path, src / name)
    dist = tmp / "dist"
    cmd = [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q"]
    subprocess.run([*cmd, str(src), "-w", str(dist)], check=True, capture_output=True, timeout=300)
    (wheel,) = dist.glob("nser-*.whl")
    return wheel


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    return build_wheel(tmp_path_factory.mktemp("wheel"))


@pytest.mark.slow
def test_wheel_carries_every_config_and_the_commands(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    files = (p for p in (ROOT / "conf").rglob("*") if p.is_file() and "__pycache__" not in p.parts)
    configs = {f"nser/conf/{p.relative_to(ROOT / 'conf')}" for p in files}
    assert configs and configs <= names
    assert not any("__pycache__" in n for n in names)
    (ep,) = [n for n in names if n.endswith("entry_points.txt")]
    text = zipfile.ZipFile(wheel).read(ep).decode()
    for job in ("train", "evaluate", "pipeline", "fly", "generate", "label"):
        assert f"nser-{job} = nser.{job}:main" in text


@pytest.mark.slow
def test_installed_wheel_runs_a_job_from_an_unrelated_folder(wheel, tmp_path):
    venv = tmp_path / "venv"
    subprocess.run(
        [sys.executable, "-m", "venv", "--system-site-packages", "--without-pip", str(venv)],
        check=True,
        timeout=120,
    )
    py = venv / "bin" / "python"
    subprocess.run(  # this interpreter's pip, installing into the venv
        [str(py), "-m", "pip", "install", "--no-deps", "--no-index", "-q", str(wheel)],
        check=True,
        capture_output=True,
        timeout=300,
    )
    work = tmp_path / "work"
    work.mkdir()
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    env.update(PYTHONNOUSERSITE="1", HYDRA_FULL_ERROR="0", PATH=f"{venv / 'bin'}:{env['PATH']}")

    def run(*cmd: str, timeout: int = 600) -> subprocess.CompletedProcess:
        return subprocess.run(
            cmd, cwd=work, env=env, capture_output=True, text=True, timeout=timeout
        )

    where = run(
        str(py), "-c", "import nser, nser.app.job as j; print(nser.__file__); print(j.CONF_DIR)"
    )
    assert where.returncode == 0, where.stderr
    pkg, conf = where.stdout.split()
    assert pkg.startswith(str(venv)) and conf == str(Path(pkg).parent / "conf")
    helped = run(str(venv / "bin" / "nser-train"), "--help")
    assert helped.returncode == 0, helped.stderr
    assert "student_pretrain_sim" in helped.stdout
    res = run(
        str(venv / "bin" / "nser-evaluate"),
        "preset=quick",
        "eval.poses=[left]",
        "eval.runs_per_pose=1",
        "eval.workers=1",
        "eval.progress=false",
        "camera.width=160",
        "camera.height=90",
    )
    assert res.returncode == 0, res.stderr[-3000:]
    (summary,) = (work / "outputs" / "evaluate").glob("*/*/summary.json")
    s = json.loads(summary.read_text())
    assert s["status"] == "ok" and Path(s["output_dir"]).is_relative_to(work)
    assert (summary.parent / "evaluate.log").is_file()
    assert s["git_commit"] is None  # an installed wheel is no checkout


@pytest.mark.slow
def test_twin_env_is_registered_and_passes_gymnasiums_checker():
    """``gymnasium.make("nser/Twin-v0")`` builds the twin from the package's default configs
    (a tiny render size) and the environment passes ``check_env``."""
    import gymnasium as gym
    import numpy as np
    from gymnasium.utils.env_checker import check_env

    import nser.sim.env  # noqa: F401 - registers nser/Twin-v0

    env = gym.make("nser/Twin-v0", render_size=(48, 27), render_mode="rgb_array", max_steps=3)
    try:
        check_env(env.unwrapped)
        obs, _ = env.reset(seed=0, options={"pose": "left"})
        assert obs["rgb"].shape == (27, 48, 3) and obs["part"].shape == (27, 48)
        for _ in range(3):
            obs, reward, terminated, truncated, info = env.step(np.array([0, 20, 0]))
        assert truncated and not terminated and reward == -info["goal_distance_m"]
        assert env.render().shape == (27, 48, 3)
    finally:
        env.close()
    # the module form imports the registering module itself
    env = gym.make("nser.sim.env:nser/Twin-v0", render_size=(48, 27))
    assert type(env.unwrapped).__name__ == "TwinEnv"
    env.close()
