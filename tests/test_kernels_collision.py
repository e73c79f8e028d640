"""The compiled arm-clearance kernels (nurbs_env.kernels.arm_clearance) against the torch reference:
the certified motion clearance, the per-sample verdicts and the problem's collision stage (one compiled call,
the curve refinement's IK inside it), on paper-obstacle and on random scenarios with one or two obstacles,
free, grazing and colliding paths, and on batches that mix scenarios (the obstacle and curve tables)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from nurbs_env import PathProblem, kernels
from nurbs_env.backend import collision_tables as compiled
from nurbs_env.backend.collision_tables import CurveTables, ObstacleTables, compiled_collisions
from nurbs_env.collision import ArmObstacleModel, samples_in_collision
from nurbs_env.nurbs import DEGREE
from nurbs_env.scenarios import random_scenario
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


def _motion(model, joints, **kwargs):
    """(the compiled backend's motion clearance, the torch method's) of ``model`` along ``joints``."""
    return compiled.motion_clearance(model, joints, **kwargs), model.motion_clearance(joints, **kwargs)


def test_the_kernel_path_runs(monkeypatch, cases):
    """The compiled backend's motion_clearance goes through the compiled kernel (so the tests below compare
    two implementations); the torch method never does, whatever the switch, nor for float32."""
    from nurbs_env.kernels import arm_clearance

    calls = []
    real = arm_clearance.motion_clearance
    monkeypatch.setattr(arm_clearance, "motion_clearance", lambda *a: calls.append(1) or real(*a))
    _, problem, w = cases[0]
    jp, _ = problem.joint_path(w[:2], problem.curve(w[:2]))
    _both(lambda: problem.collision_model.motion_clearance(jp.refined.joints))
    assert len(calls) == 0
    _motion(problem.collision_model, jp.refined.joints)
    assert len(calls) == 1
    model32 = problem.collision_model.to(dtype=torch.float32)
    model32.motion_clearance(jp.refined.joints.float())
    assert len(calls) == 1


def _assert_same_motion(on, off, name):
    """Two MotionClearances' points and segments equal to 1e-12 m, with the same infinities and signs."""
    for field in ("points", "segments"):
        x, y = getattr(on, field), getattr(off, field)
        assert torch.equal(torch.isinf(x), torch.isinf(y)), (name, field)
        fin = torch.isfinite(y)
        assert (x[fin] - y[fin]).abs().max() <= 1e-12, (name, field)
        assert torch.equal(x < 0, y < 0), (name, field)


def test_motion_clearance_equals_torch(cases):
    """points, segments to 1e-12 m (inf where torch has inf), configurations checked identical."""
    total = grazing = 0
    for name, problem, w in cases:
        jp, _ = problem.joint_path(w, problem.curve(w))
        on, off = _motion(problem.collision_model, jp.refined.joints)
        _assert_same_motion(on, off, name)
        assert torch.equal(on.configurations, off.configurations), name
        assert (on.clearance - off.clearance).abs().max() <= 1e-12
        total += w.shape[0]
        grazing += int((off.clearance.abs() < 0.02).sum())
    assert total >= 200 and grazing >= 40


def test_motion_clearance_from_a_known_clearance(cases):
    """``known`` (a clearance attained on a longer path, the curve refinement's pieces): the two paths agree to
    1e-12 m with the same configurations checked; against no ``known``, fewer configurations are checked, the
    signs of points and segments are unchanged, and the clearance is min(known, the path's own) to ``tolerance``."""
    name, problem, w = cases[1]
    model = problem.collision_model
    jp, _ = problem.joint_path(w, problem.curve(w))
    joints = jp.refined.joints
    plain = model.motion_clearance(joints)
    known = plain.clearance + 0.05 * (torch.arange(w.shape[0], dtype=F64) % 3 - 1)  # below, at and above it
    on, off = _motion(model, joints, known=known)
    _assert_same_motion(on, off, name)
    assert torch.equal(on.configurations, off.configurations), name
    assert (off.configurations <= plain.configurations).all() and (off.configurations < plain.configurations).any()
    assert torch.equal(off.segments < 0, plain.segments < 0) and torch.equal(off.points < 0, plain.points < 0)
    lo = torch.minimum(known, plain.clearance)
    assert (torch.minimum(known, off.clearance) - lo).abs().max() <= model.tolerance
    with pytest.raises(ValueError, match="known must be a tensor of shape"):
        model.motion_clearance(joints, known=known[:-1])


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


def _fused(problem, jp, w, cp):
    r = jp.refined
    curves = CurveTables.build(problem.robot, [problem.nurbs.knots], DEGREE, [problem.u_via], [problem.via_joints],
                               [problem.branch])
    return compiled_collisions(ObstacleTables.build(problem.collision_model), r.joints, r.sample_index, u=r.u,
                               count=r.count, curves=curves, control_points=cp, weights=w)


def test_fused_stage_equals_curve_clearance(cases):
    """The one-call stage's clearances along the refined path (the points, each motion's minimum over the curve's
    IK) equal the torch curve_clearance's to 1e-12 m, with the same configurations checked (the same points
    inserted), the same signs, and the per-sample verdicts equal."""
    inserted = 0
    for name, problem, w in cases:
        cp = problem.curve(w)
        jp, _ = problem.joint_path(w, cp)
        r = jp.refined
        k, c, on = _fused(problem, jp, w, cp)
        with kernels.enabled(False):
            off = problem.collision_model.curve_clearance(r.joints, r.u, problem.curve_solver(w, cp), count=r.count)
            hit = samples_in_collision(off.points, off.segments, r.sample_index)
        assert torch.equal(on.configurations, off.configurations), name
        _assert_same_motion(on, off, name)
        assert torch.equal(k, hit.sum(1)) and (c - off.clearance).abs().max() <= 1e-12, name
        plain = problem.collision_model.motion_clearance(r.joints)
        inserted += int((off.configurations - plain.configurations).sum())
    assert inserted > 1000  # the curve refinement did work


def test_the_stage_is_one_kernel_call(monkeypatch, cases):
    """PathProblem.collisions on the CPU in float64 is one call of the fused kernel: no solver callback, no
    separate motion or verdict kernel."""
    import nurbs_env.backend.compiled as compiled_backend
    from nurbs_env.kernels import arm_clearance

    calls = []
    real = arm_clearance.curve_collisions
    monkeypatch.setattr(arm_clearance, "curve_collisions", lambda *a: calls.append(1) or real(*a))
    for name in ("motion_clearance", "samples_in_collision"):
        monkeypatch.setattr(arm_clearance, name, None)
    for name in ("compiled_curve_solver", "tabled_curve_solver"):
        monkeypatch.setattr(compiled_backend, name, None)
    _, problem, w = cases[0]
    cp = problem.curve(w[:8])
    jp, _ = problem.joint_path(w[:8], cp)
    k, c = problem.collisions(jp, w[:8], cp)
    assert len(calls) == 1 and k.dtype == torch.int64 and k.shape == c.shape == (8,)


def test_no_obstacles_no_work(monkeypatch):
    """paper-free: no kernel, no torch clearance; the counts 0 and the clearance +inf that the torch stage gives."""
    from nurbs_env.kernels import arm_clearance

    problem = PathProblem("paper-free")
    w = 1.0 + 9.0 * torch.rand(5, 16, generator=torch.Generator().manual_seed(2), dtype=F64)
    cp = problem.curve(w)
    jp, _ = problem.joint_path(w, cp)
    from nurbs_env.backend.reference import collisions_along

    k_ref, c_ref = collisions_along(problem, jp.refined.joints, jp.refined.sample_index)
    monkeypatch.setattr(arm_clearance, "curve_collisions", None)
    for flag in (True, False):
        with kernels.enabled(flag):
            k, c = problem.collisions(jp, w, cp)
        assert torch.equal(k, k_ref) and torch.equal(c, c_ref) and torch.isinf(c).all() and (k == 0).all()
        assert k.dtype == torch.int64 and c.dtype == F64


@pytest.fixture(scope="module")
def mixed(one_torch_thread):
    """Problems sharing the KR15 (paper-obstacle, paper-free and four scenarios of
    nurbs_env.scenarios.random_scenario with one or two obstacles), each with 12 weight vectors (random, and the
    random scenarios' witness), their curves and refined joint paths, and the torch stage's results."""
    from nurbs_env.robots import kr15

    robot = kr15()
    problems = [PathProblem("paper-obstacle"), PathProblem("paper-free")]
    problems += [PathProblem(random_scenario(seed, robot, n_obstacles=n))
                 for seed, n in ((3, 1), (6, 2), (8, 2), (9, 2))]
    g = torch.Generator().manual_seed(4)
    out = []
    for problem in problems:
        w = 1.0 + 9.0 * torch.rand(12, 16, generator=g, dtype=F64)
        if problem.scenario.witness is not None:
            w[0] = torch.tensor(problem.scenario.witness, dtype=F64)
        cp = problem.curve(w)
        jp, _ = problem.joint_path(w, cp)
        with kernels.enabled(False):
            k, c = problem.collisions(jp, w, cp)
        out.append((problem, w, cp, jp, k, c))
    return out


def _pad(x, m):
    return torch.cat([x, x[:, -1:].expand(x.shape[0], m - x.shape[1], *x.shape[2:])], 1)


def test_mixed_scenario_batch_equals_each_problem(mixed):
    """One call over rows of six scenarios in shuffled order (obstacle tables with 0, 1 and 2 obstacles, curve
    tables per scenario) gives each row its own problem's torch result: k identical, clearance to 1e-12 m."""
    problems = [p for p, *_ in mixed]
    obstacles = ObstacleTables.build([p.collision_model for p in problems])
    assert obstacles.cylinders.shape == (6, 2, 5) and obstacles.counts.tolist()[:2] == [1, 0]
    curves = CurveTables.build(problems[0].robot, [p.nurbs.knots for p in problems], DEGREE,
                               [p.u_via for p in problems], [p.via_joints for p in problems],
                               [p.branch for p in problems])
    m = max(jp.refined.joints.shape[1] for _, _, _, jp, _, _ in mixed)
    cat = lambda f: torch.cat([f(row) for row in mixed])  # noqa: E731
    joints = cat(lambda r: _pad(r[3].refined.joints, m))
    u = cat(lambda r: _pad(r[3].refined.u, m))
    index, count = cat(lambda r: r[3].refined.sample_index), cat(lambda r: r[3].refined.count)
    w, cp = cat(lambda r: r[1]), cat(lambda r: r[2])
    scenario = torch.cat([torch.full((r[1].shape[0],), i, dtype=torch.int64) for i, r in enumerate(mixed)])
    k_ref, c_ref = cat(lambda r: r[4]), cat(lambda r: r[5])
    perm = torch.randperm(scenario.shape[0], generator=torch.Generator().manual_seed(0))
    k, c, _ = compiled_collisions(obstacles, joints[perm], index[perm], scenario=scenario[perm], u=u[perm],
                                  count=count[perm], curves=curves, control_points=cp[perm], weights=w[perm])
    assert torch.equal(k, k_ref[perm])
    assert torch.equal(torch.isinf(c), torch.isinf(c_ref[perm])) and int(torch.isinf(c).sum()) == 12
    fin = torch.isfinite(c)
    assert (c[fin] - c_ref[perm][fin]).abs().max() <= 1e-12
    assert int((k_ref > 0).sum()) > 10 and int(((k_ref == 0) & torch.isfinite(c_ref)).sum()) >= 4
    with pytest.raises(ValueError, match="scenario must be"):
        compiled_collisions(obstacles, joints, index, scenario=scenario + 1, u=u, count=count, curves=curves,
                            control_points=cp, weights=w)
    bad = index.clone()
    bad[3, 4] = bad[3, 3]
    with pytest.raises(ValueError, match="increase strictly"):
        compiled_collisions(obstacles, joints, bad, scenario=scenario, u=u, count=count, curves=curves,
                            control_points=cp, weights=w)
    other = dataclasses.replace(problems[0].collision_model, tolerance=1e-3)
    with pytest.raises(ValueError, match="must share"):
        ObstacleTables.build([problems[0].collision_model, other])


def test_iterative_ik_stage_equals_torch(mixed):
    """With ik.method = "iterative" the fused call certifies the straight chords between the samples (no curve):
    the torch stage's results."""
    base = mixed[0][0].scenario
    problem = PathProblem(dataclasses.replace(base, ik=dataclasses.replace(base.ik, method="iterative")))
    w = mixed[0][1]
    cp = problem.curve(w)
    jp, _ = problem.joint_path(w, cp)
    (k_on, c_on), (k_off, c_off) = _both(lambda: problem.collisions(jp, w, cp))
    assert torch.equal(k_on, k_off) and (c_on - c_off).abs().max() <= 1e-12 and int((k_off > 0).sum()) > 0


def test_samples_in_collision_equals_torch_and_checks_its_index():
    g = torch.Generator().manual_seed(0)
    B, m, n = 64, 40, 12
    points = torch.randn(B, m, generator=g, dtype=F64) + 1.5
    segments = torch.minimum(points[:, 1:], points[:, :-1]) - 0.5 * torch.rand(B, m - 1, generator=g, dtype=F64)
    gaps = 1 + torch.randint(0, 3, (B, n - 1), generator=g)
    index = torch.cat([torch.zeros(B, 1, dtype=torch.int64), gaps.cumsum(1)], 1)
    on, off = compiled.samples_in_collision(points, segments, index), samples_in_collision(points, segments, index)
    assert torch.equal(on, off) and 0 < int(on.sum()) < on.numel()
    bad = index.clone()
    bad[5, 3] = bad[5, 2]
    for check in (compiled.samples_in_collision, samples_in_collision):
        with pytest.raises(ValueError, match="increase strictly"):
            check(points, segments, bad)


def test_two_obstacles_and_no_end_point_or_only_the_end_point():
    """Models the problem does not build: several obstacles, a link radius that makes the end point
    matter, every path's minimum to the absolute tolerance (relative_tolerance 0), and the end point alone (no
    capsules)."""
    from nurbs_env.robots import kr15

    robot = kr15()
    cyl = torch.tensor([[1.0, 0.2, 0.1, -0.5, 0.4], [0.6, -0.5, 0.05, 0.0, 0.9], [0.3, 0.9, 0.2, 0.5, 0.6]], dtype=F64)
    g = torch.Generator().manual_seed(1)
    start = torch.rand(30, 1, 6, generator=g, dtype=F64) * 2 - 1
    joints = start + torch.cumsum(0.05 * torch.randn(30, 25, 6, generator=g, dtype=F64), 1)
    for model in (ArmObstacleModel.build(robot, cyl, 0.08), ArmObstacleModel.build(robot, cyl, 0.0),
                  ArmObstacleModel.build(robot, cyl, 0.08, relative_tolerance=0.0),
                  dataclasses.replace(ArmObstacleModel.build(robot, cyl, 0.08), links=torch.zeros(0, dtype=torch.int64),
                                      end_point=True)):
        on, off = _motion(model, joints)
        assert torch.equal(on.configurations, off.configurations)
        assert (on.points - off.points).abs().max() <= 1e-12 and (on.segments - off.segments).abs().max() <= 1e-12
        assert torch.equal(on.segments < 0, off.segments < 0) and 0 < int((off.segments < 0).sum()) < off.segments.numel()
