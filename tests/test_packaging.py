"""The wheel built from this checkout: its contents, and that it installs and runs on its own.

The wheel is built without build isolation (``pip wheel --no-deps --no-build-isolation``, so no index is
needed) from a copy of the package's files in a temporary folder (a build in the checkout would leave
``build/`` and ``*.egg-info`` there, and a stale ``build/`` can carry removed modules into a wheel). It is
installed with ``--no-deps`` into a fresh virtual environment that sees the dependencies of the running one
through a ``.pth`` file, written only after the install, so that pip there never sees (nor touches) the
``nurbs-env`` installed here. The checks run from the temporary folder, without ``PYTHONPATH``, so that
``nurbs_env`` is imported from the wheel and not from the source tree.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
ENV_ID = "nurbs_env:nurbs_env/KR15Obstacle-v1"  # the environment the smoke test makes and steps
VERSION = "0.2.0"
SOURCES = ("pyproject.toml", "README.md", "LICENSE", "nurbs_env", "optimizers")
# files the wheel must carry besides the modules
DATA = ("nurbs_env/py.typed", "nurbs_env/robots/data/kr15.urdf", "nurbs_env/scenarios/data/paper-free.toml",
        "nurbs_env/scenarios/data/paper-obstacle.toml", "nurbs_env/scenarios/data/references.json",
        "nurbs_env/scenarios/data/difficulty.json", "nurbs_env/study/data/archive.json.gz")

SMOKE = f"""
import json, pathlib, sys
import numpy as np
import gymnasium as gym
import nurbs_env
env = gym.make({ENV_ID!r})
obs, info = env.reset(seed=0)
obs, reward, terminated, truncated, info = env.step(np.full(env.action_space.shape, 0.5, dtype=env.action_space.dtype))
print(json.dumps({{"file": nurbs_env.__file__, "version": nurbs_env.__version__, "reward": float(reward),
                   "terminated": bool(terminated), "prefix": sys.prefix}}))
"""


def _setuptools_version() -> tuple[int, ...] | None:
    try:
        import setuptools
    except ImportError:
        return None
    return tuple(int(p) for p in setuptools.__version__.split(".")[:2] if p.isdigit())


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    """The wheel built from a copy of this checkout's package files."""
    version = _setuptools_version()
    if version is None or version < (77,):
        pytest.skip(f"building the wheel without isolation needs setuptools >= 77 here (found {version}); "
                    "pip install 'nurbs-env[test]'")
    tmp = tmp_path_factory.mktemp("wheel")
    src = tmp / "src"
    src.mkdir()
    for name in SOURCES:
        path = ROOT / name
        if path.is_dir():
            shutil.copytree(path, src / name, ignore=shutil.ignore_patterns("__pycache__", "*.pyc", "*.nbi", "*.nbc"))
        else:
            shutil.copy2(path, src / name)
    done = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "--no-index",
                           "-q", "-w", str(tmp / "dist"), str(src)], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stdout + done.stderr
    (built,) = (tmp / "dist").glob("nurbs_env-*.whl")
    return built


def test_the_wheel_carries_the_licence_the_type_marker_and_the_data(wheel):
    assert wheel.name == f"nurbs_env-{VERSION}-py3-none-any.whl"
    names = set(zipfile.ZipFile(wheel).namelist())
    info = f"nurbs_env-{VERSION}.dist-info"
    assert f"{info}/licenses/LICENSE" in names
    for path in DATA:
        assert path in names, path
    assert {"nurbs_env/__init__.py", "nurbs_env/cli.py", "optimizers/__init__.py"} <= names
    assert not any("__pycache__" in n or n.startswith(("tests/", "examples/", "docs/")) for n in names)
    metadata = zipfile.ZipFile(wheel).read(f"{info}/METADATA").decode()
    assert f"Version: {VERSION}" in metadata and "License-Expression: MIT" in metadata
    entry_points = zipfile.ZipFile(wheel).read(f"{info}/entry_points.txt").decode()
    assert "nurbs-env = nurbs_env.cli:main" in entry_points


def _requirement_extras(metadata: str) -> dict[str, set[str]]:
    """extra -> the names of the requirements it adds, from a METADATA text."""
    out: dict[str, set[str]] = {}
    for line in metadata.splitlines():
        if line.startswith("Requires-Dist:") and "extra ==" in line:
            requirement, extra = line.removeprefix("Requires-Dist:").split(";")
            name = requirement.strip().split("[")[0].split(">")[0].split("=")[0].split("<")[0]
            out.setdefault(extra.split("==")[1].strip().strip("'\""), set()).add(name)
    return out


def test_the_extra_all_holds_no_test_tools_and_dev_holds_them(wheel):
    metadata = zipfile.ZipFile(wheel).read(f"nurbs_env-{VERSION}.dist-info/METADATA").decode()
    extras = _requirement_extras(metadata)
    assert extras["all"] == {"nurbs-env"} and extras["dev"] == {"nurbs-env"}  # self-references
    lines = {line.split(";")[1].strip(): line.split(";")[0] for line in metadata.splitlines()
             if line.startswith("Requires-Dist: nurbs-env[")}

    def included(extra):
        return set(lines[f'extra == "{extra}"'].split("[")[1].rstrip("]").split(","))

    assert included("all") == {"sb3", "cma", "plot", "ray", "nevergrad", "optuna", "pyswarms", "ioh", "pymoo"}
    assert included("dev") == {"all", "rllib-deps", "test", "docs"}
    assert {"ray", "dm-tree", "pyarrow"} <= {name.replace("_", "-").lower() for name in extras["rllib-deps"]}
    assert "gymnasium" not in extras["rllib-deps"]  # RLlib's pin of gymnasium==1.2.2 stays out of dev
    assert {"pytest", "pin", "geomdl", "toppra"} <= extras["test"]
    assert {"mkdocs", "mkdocstrings"} <= extras["docs"]


def test_the_wheel_installs_into_a_fresh_venv_and_runs(wheel, tmp_path):
    venv = tmp_path / "venv"
    try:
        subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True, capture_output=True,
                       timeout=120)
    except (subprocess.CalledProcessError, OSError) as exc:
        pytest.skip(f"cannot create a virtual environment here: {exc}")
    bindir = venv / ("Scripts" if os.name == "nt" else "bin")
    python = bindir / ("python.exe" if os.name == "nt" else "python")
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME", "VIRTUAL_ENV")}
    # pip (of this environment) installs into the new one, which sees nothing else yet
    done = subprocess.run([sys.executable, "-m", "pip", "--python", str(python), "install", "--no-deps",
                           "--no-index", "-q", str(wheel)], capture_output=True, text=True, timeout=300, env=env)
    assert done.returncode == 0, done.stdout + done.stderr
    # only now: the dependencies (torch, gymnasium, ...) from this environment, after the new one's own
    site = Path(subprocess.run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                               capture_output=True, text=True, check=True, env=env).stdout.strip())
    here = {sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"]}
    (site / "_nurbs_env_test_deps.pth").write_text("\n".join(sorted(here)) + "\n")

    # the torch path (no compile of the numba kernels, which would take a minute in a fresh install)
    run_env = {**env, "NURBS_ENV_KERNELS": "0"}
    done = subprocess.run([str(python), "-c", SMOKE], cwd=tmp_path, capture_output=True, text=True, timeout=300,
                          env=run_env)
    assert done.returncode == 0, done.stdout + done.stderr
    out = json.loads(done.stdout.strip().splitlines()[-1])
    assert Path(out["file"]).resolve().is_relative_to(venv.resolve()), out["file"]  # the wheel, not the tree
    assert out["version"] == VERSION
    assert 0.0 < out["reward"] < 1.0 and out["terminated"]

    script = bindir / ("nurbs-env.exe" if os.name == "nt" else "nurbs-env")
    done = subprocess.run([str(script), "--version"], cwd=tmp_path, capture_output=True, text=True, timeout=120,
                          env=run_env)
    assert (done.returncode, done.stdout) == (0, f"nurbs-env {VERSION}\n"), done.stderr
