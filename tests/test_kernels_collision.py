"""The compiled arm-clearance kernels (nurbs_env.kernels.arm_clearance) against the torch reference:
the certified motion clearance, the per-sample verdicts and the problem's collision stage, on
paper-obstacle and on random scenarios with one or two obstacles, free, grazing and colliding paths."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from nurbs_env import PathProblem, kernels
from nurbs_env.collision import ArmObstacleModel, samples_in_collision
from nurbs_env.scenarios.files import load

pytestmark = pytest.mark.skipif(not kernels.available(), reason="numba is not installed")

F64 = torch.float64


def _random_scenario(seed: int, n_obstacles: int, spread: float):
    """paper-obstacle's via joints with joints 1-3 moved at random (up to 0.3 rad), and ``n_obstacles``
    cylinders placed beside the all-ones path's wrist centre at random samples, their surface within
    ``spread`` [m] of the capsules (so that many paths graze or just collide)."""
    rng = np.random.default_rng(seed)
    base = load("paper-obstacle")
    via = np.array(base.via_joints)
    via[:, :3] += rng.uniform(-0.3, 0.3, (via.shape[0], 3))
    free = dataclasses.replace(base, name=f"random-{seed}", via_joints=tuple(map(tuple, via)), obstacles=())
    problem = PathProblem(free)
    jp, _ = problem.joint_path(*(lambda w: (w, problem.curve(w)))(torch.ones(1, 16, dtype=F64)))
    origins = problem.robot.joint_origins(jp.joints[0])  # (n, 7, 3)
    obstacles = []
    for _ in range(n_obstacles):
        i = int(rng.integers(10, 90))
        c = origins[i, 4]  # the wrist centre
        r = float(rng.uniform(0.04, 0.12))
        phi = float(rng.uniform(0, 2 * np.pi))
        off = r + free.link_radius + float(rng.uniform(-spread, spread))
        obstacles.append((float(c[0]) + off * np.cos(phi), float(c[1]) + off * np.sin(phi), r,
                          float(c[2]) - 0.6, float(c[2]) + float(rng.uniform(0.0, 0.2))))
    return dataclasses.replace(free, obstacles=tuple(obstacles))


@pytest.fixture(scope="module")
def cases(one_torch_thread):
    """(name, problem, weights (B, 16)): 300 weight vectors in all, random and, on paper-obstacle,
    grazing ones (bisected between a free and a colliding vector for the clearance's sign)."""
    out = []
    g = torch.Generator().manual_seed(3)
    paper = PathProblem("paper-obstacle")
    w = 1.0 + 9.0 * torch.rand(256, 16, generator=g, dtype=F64)
    c = paper.evaluate(w).clearance
    free, hit = w[c > 0], w[c < 0]
    a, b = free[torch.arange(24) % free.shape[0]], hit[:24]
    lo, hi = torch.zeros(a.shape[0], dtype=F64), torch.ones(a.shape[0], dtype=F64)
    grazing = []
    for _ in range(6):
        s = (lo + hi) / 2
        ws = a + s[:, None] * (b - a)
        cs = paper.evaluate(ws).clearance
        grazing.append(ws)
        lo, hi = torch.where(cs > 0, s, lo), torch.where(cs > 0, hi, s)
    out.append(("paper-obstacle", paper, torch.cat([w[:60], *grazing])))
    for seed, n_obstacles, spread in ((5, 1, 0.05), (10, 1, 0.1), (13, 2, 0.1), (6, 1, 0.1)):  # free to crowded
        problem = PathProblem(_random_scenario(seed, n_obstacles, spread))
        out.append((f"random-{seed}", problem, 1.0 + 9.0 * torch.rand(40, 16, generator=g, dtype=F64)))
    assert sum(w.shape[0] for _, _, w in out) >= 200
    return out


def _both(f):
    with kernels.enabled(True):
        on = f()
    with kernels.enabled(False):
        off = f()
    return on, off


def test_the_kernel_path_runs(monkeypatch, cases):
    """With the kernels on, motion_clearance goes through the compiled kernel (so the tests below compare
    two implementations), and not with them off, nor for float32."""
    from nurbs_env.kernels import arm_clearance

    calls = []
    real = arm_clearance.motion_clearance
    monkeypatch.setattr(arm_clearance, "motion_clearance", lambda *a: calls.append(1) or real(*a))
    _, problem, w = cases[0]
    jp, _ = problem.joint_path(w[:2], problem.curve(w[:2]))
    _both(lambda: problem.collision_model.motion_clearance(jp.refined.joints))
    assert len(calls) == 1
    model32 = problem.collision_model.to(dtype=torch.float32)
    model32.motion_clearance(jp.refined.joints.float())
    assert len(calls) == 1


def test_motion_clearance_equals_torch(cases):
    """points, segments to 1e-12 m (inf where torch has inf), configurations checked identical."""
    total = grazing = 0
    for name, problem, w in cases:
        jp, _ = problem.joint_path(w, problem.curve(w))
        on, off = _both(lambda: problem.collision_model.motion_clearance(jp.refined.joints))
        for field in ("points", "segments"):
            x, y = getattr(on, field), getattr(off, field)
            assert torch.equal(torch.isinf(x), torch.isinf(y)), (name, field)
            fin = torch.isfinite(y)
            assert (x[fin] - y[fin]).abs().max() <= 1e-12, (name, field)
            assert torch.equal(x < 0, y < 0), (name, field)
        assert torch.equal(on.configurations, off.configurations), name
        assert (on.clearance - off.clearance).abs().max() <= 1e-12
        total += w.shape[0]
        grazing += int((off.clearance.abs() < 0.02).sum())
    assert total >= 200 and grazing >= 40


def test_collision_stage_equals_torch(cases):
    """The problem's stage (curve refinement included): identical k and verdicts, clearance to 1e-12 m;
    every scenario has colliding paths, three of the five free ones too."""
    with_free = 0
    for name, problem, w in cases:
        cp = problem.curve(w)
        jp, _ = problem.joint_path(w, cp)
        (k_on, c_on), (k_off, c_off) = _both(lambda: problem.collisions(jp, w, cp))
        assert torch.equal(k_on, k_off), name
        assert (c_on - c_off).abs().max() <= 1e-12, name
        assert int((k_off > 0).sum()) > 0, name
        with_free += int((k_off == 0).any())
    assert with_free >= 3


def test_samples_in_collision_equals_torch_and_checks_its_index():
    g = torch.Generator().manual_seed(0)
    B, m, n = 64, 40, 12
    points = torch.randn(B, m, generator=g, dtype=F64) + 1.5
    segments = torch.minimum(points[:, 1:], points[:, :-1]) - 0.5 * torch.rand(B, m - 1, generator=g, dtype=F64)
    gaps = 1 + torch.randint(0, 3, (B, n - 1), generator=g)
    index = torch.cat([torch.zeros(B, 1, dtype=torch.int64), gaps.cumsum(1)], 1)
    on, off = _both(lambda: samples_in_collision(points, segments, index))
    assert torch.equal(on, off) and 0 < int(on.sum()) < on.numel()
    bad = index.clone()
    bad[5, 3] = bad[5, 2]
    with pytest.raises(ValueError, match="increase strictly"):
        samples_in_collision(points, segments, bad)


def test_two_obstacles_and_no_end_point_or_only_the_end_point():
    """Models the problem does not build: several obstacles, a link radius that makes the end point
    matter, and the end point alone (no capsules)."""
    from nurbs_env.robots import kr15

    robot = kr15()
    cyl = torch.tensor([[1.0, 0.2, 0.1, -0.5, 0.4], [0.6, -0.5, 0.05, 0.0, 0.9], [0.3, 0.9, 0.2, 0.5, 0.6]], dtype=F64)
    g = torch.Generator().manual_seed(1)
    start = torch.rand(30, 1, 6, generator=g, dtype=F64) * 2 - 1
    joints = start + torch.cumsum(0.05 * torch.randn(30, 25, 6, generator=g, dtype=F64), 1)
    for model in (ArmObstacleModel.build(robot, cyl, 0.08), ArmObstacleModel.build(robot, cyl, 0.0),
                  dataclasses.replace(ArmObstacleModel.build(robot, cyl, 0.08), links=torch.zeros(0, dtype=torch.int64),
                                      end_point=True)):
        on, off = _both(lambda: model.motion_clearance(joints))
        assert torch.equal(on.configurations, off.configurations)
        assert (on.points - off.points).abs().max() <= 1e-12 and (on.segments - off.segments).abs().max() <= 1e-12
        assert torch.equal(on.segments < 0, off.segments < 0) and 0 < int((off.segments < 0).sum()) < off.segments.numel()
