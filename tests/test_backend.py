"""The backends of the evaluation (nurbs_env.backend): chosen in one place, by the documented rule, and the torch
modules never run a kernel behind the caller's back."""

from __future__ import annotations

import ast
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from nurbs_env import PathProblem, kernels
from nurbs_env.backend import BACKENDS, get, select

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "nurbs_env"
needs_numba = pytest.mark.skipif(not kernels.available(), reason="numba is not installed")


def _calls(name: str) -> list[str]:
    """``file:line`` of every call of a function called ``name`` (``name(...)`` or ``x.name(...)``) in the package."""
    out = []
    for path in sorted(PACKAGE.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Call):
                f = node.func
                if (isinstance(f, ast.Name) and f.id == name) or (isinstance(f, ast.Attribute) and f.attr == name):
                    out.append(f"{path.relative_to(ROOT)}:{node.lineno}")
    return out


def test_the_backend_is_selected_in_one_place():
    """``backend.select`` is called once in the package (``Scenes.backend``), and the kernels' own test
    ``use_kernels`` only by it: no stage, torch function or caller decides by itself."""
    assert [c.split(":")[0] for c in _calls("select")] == ["nurbs_env/backend/__init__.py"]
    assert [c.split(":")[0] for c in _calls("use_kernels")] == ["nurbs_env/backend/__init__.py"] * 2
    # the switch is set only by select (for kernels=True) and the benchmark's torch column, a user of the switch
    assert sorted({c.split(":")[0] for c in _calls("enabled")}) == [
        "nurbs_env/backend/__init__.py", "nurbs_env/benchmarks/problem_evaluations.py"]


def test_the_fixture_lists_every_backend():
    assert sorted(BACKENDS) == ["compiled", "torch"]  # a new backend: add it to conftest's ``backend`` fixture
    assert [get(name).name for name in BACKENDS] == list(BACKENDS)
    with pytest.raises(ValueError, match="backend must be one of 'compiled', 'torch'; got 'gpu'"):
        get("gpu")


@needs_numba
def test_the_rule_of_the_choice():
    x = torch.zeros(3, dtype=torch.float64)
    assert select(None, x).name == "compiled" and select(True, x).name == "compiled"
    assert select(False, x).name == "torch"
    assert select(None, x.float()).name == "torch" and select(True, x.float()).name == "torch"
    assert select(None, x.clone().requires_grad_()).name == "torch"
    with kernels.enabled(False):
        assert select(None, x).name == "torch" and select(True, x).name == "compiled"
    p = PathProblem("paper-free", kernels=False)
    assert p.backend(p.check_weights(np.ones(16))).name == "torch"
    assert PathProblem("paper-free", dtype=torch.float32).backend(torch.ones(1, 16)).name == "torch"


TORCH_ONLY = r"""
import json, sys
import numpy as np, torch
from nurbs_env import PathProblem, cost, kernels
from nurbs_env.collision import samples_in_collision
from nurbs_env.joint_path import closed_form, robot_mdh
from nurbs_env.scenarios import load
from nurbs_env.time_law import topp
import dataclasses
assert kernels.is_enabled()
w = np.random.default_rng(0).uniform(1, 10, (3, 16))
for name in ("paper-free", "paper-obstacle"):
    for law in ("speed", "topp"):
        p = PathProblem(dataclasses.replace(load(name), time_law=law), kernels=False)
        r = p.evaluate(w, details=True)
joints = r.refined_joints
m = p.collision_model.motion_clearance(joints)
samples_in_collision(m.points, m.segments, r.refined_sample_index)
solve = p.curve_solver(r.weights, r.control_points)  # the torch backend's (kernels=False)
p.collision_model.curve_clearance(joints, r.refined_u, solve, count=r.refined_count)
cost.terms(r.terms["time"], joints, joints[..., :3], r.collisions, ~r.ik_converged, 100)
law = p.time_law
topp(r.refined_u, joints, law.velocity_limits, law.acceleration_limits)
law(r.refined_u, joints)
closed_form(robot_mdh(p.robot), p.robot.joint_limits, None)(r.poses, r.joints)
print(json.dumps(sorted(m for m in sys.modules if m.startswith("nurbs_env.kernels.") or m == "numba")))
"""


def test_torch_functions_run_no_kernel_with_the_kernels_on():
    """With the kernels switched on, the torch backend's evaluation and the torch functions called directly on
    CPU float64 tensors (closed form, motion clearance, verdicts, cost terms, time laws) import no kernel module
    (they are imported on first use): the torch modules hold torch code only."""
    done = subprocess.run([sys.executable, "-c", TORCH_ONLY], cwd=ROOT, capture_output=True, text=True, timeout=600,
                          env={**__import__("os").environ, "NURBS_ENV_KERNELS": "1"})
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout.strip().splitlines()[-1]) == []
