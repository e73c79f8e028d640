"""The compiled TOPP-RA (nurbs_env.kernels.reachability) against the torch time law it replaces on the CPU."""

from __future__ import annotations

import dataclasses
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from nurbs_env import PathProblem, kernels
from nurbs_env.robots import kr15
from nurbs_env.scenarios.random import random_scenario
from nurbs_env.backend import get as backend
from nurbs_env.backend.compiled_timing import topp as compiled_topp
from nurbs_env.time_law import topp

pytestmark = pytest.mark.skipif(not kernels.available(), reason="numba is not installed")

#: Torque limits [N m] that bind on the paper's and the random scenarios' paths (as in tests/test_time_law.py).
TAU = (700.0, 1100.0, 500.0, 40.0, 60.0, 30.0)


@pytest.fixture(scope="module")
def robot():
    return kr15()


def _problem(kind: str, robot):
    if kind.startswith("random"):
        difficulty, seed = kind.split("-")[1:]
        scenario = random_scenario(int(seed), robot, n_obstacles=int(difficulty))
    else:
        scenario = PathProblem(kind).scenario
    return PathProblem(dataclasses.replace(scenario, time_law="topp"))


@pytest.fixture(scope="module", params=["paper-free", "paper-obstacle", "random-0-1", "random-2-4", "random-3-7"])
def paths(request, robot):
    """(problem, u (B, m), joints (B, m, 6)) of 2 weight vectors on one scenario (the paper's have singular via
    points: self-motions and stops)."""
    problem = _problem(request.param, robot)
    w = torch.as_tensor(np.random.default_rng(5).uniform(1.0, 10.0, (2, 16)))
    jp, _ = problem.joint_path(w, problem.curve(w))
    return problem, jp.refined.u, jp.refined.joints


def _both(u, q, problem, torque_limits=None):
    law = problem.time_law
    tau = None if torque_limits is None else q.new_tensor(torque_limits)
    args = (u, q, law.velocity_limits, law.acceleration_limits, tau, problem.robot)
    compiled = compiled_topp(*args)
    reference = topp(*args)
    return compiled, reference


def _assert_same(compiled, reference, rtol):
    assert torch.equal(compiled.feasible, reference.feasible)
    assert compiled.s.shape == reference.s.shape  # the same refinement decisions, padding included
    assert torch.equal(compiled.spline.second, reference.spline.second)
    for name in ("s", "x", "sdd", "times"):
        got, want = getattr(compiled, name), getattr(reference, name)
        if rtol == 0:
            assert torch.equal(got, want), name
        else:
            np.testing.assert_allclose(got.numpy(), want.numpy(), rtol=rtol, atol=rtol * float(want[torch.isfinite(want)].abs().max()), err_msg=name)


def test_box_limits_give_the_torch_trajectory(paths):
    problem, u, q = paths
    compiled, reference = _both(u, q, problem)
    # the same operations in the same order (torch's fused addcmul is an fma in the kernel): equal here; torch's
    # own result moves by an ulp with the batch's layout (1e-16: its vectorised and scalar loops), so 1e-13
    _assert_same(compiled, reference, rtol=1e-13)
    np.testing.assert_allclose(compiled.duration.numpy(), reference.duration.numpy(), rtol=1e-14)


def test_torque_limits_give_the_torch_trajectory(paths):
    problem, u, q = paths
    compiled, reference = _both(u, q, problem, TAU)
    # the kernel's RNEA is the same recursion as the torch one, not the same operations: equal to round-off
    _assert_same(compiled, reference, rtol=1e-9)
    np.testing.assert_allclose(compiled.duration.numpy(), reference.duration.numpy(), rtol=1e-11)


def test_gravity_beyond_a_torque_limit_is_infeasible_on_both_paths(paths):
    problem, u, q = paths
    compiled, reference = _both(u, q, problem, (1.0,) * 6)
    assert not bool(compiled.feasible.any())
    _assert_same(compiled, reference, rtol=1e-13)


def test_evaluate_details_are_the_same_on_both_paths():
    free = PathProblem("paper-free")
    problem = PathProblem(dataclasses.replace(free.scenario, time_law="topp", torque_limits=TAU))
    w = torch.as_tensor(np.random.default_rng(8).uniform(1.0, 10.0, (2, 16)))
    scenes, torch_stages, compiled_stages = problem._scenes, backend("torch"), backend("compiled")
    cp = torch_stages.curve(scenes, w)
    jp, poses = torch_stages.joint_path(scenes, w, cp)  # one joint path for both (tested on its own)
    timing = {b.name: b.timing(scenes, jp) for b in (torch_stages, compiled_stages)}
    compiled, reference = (SimpleNamespace(terms={"time": timing[b.name].duration},
                                           **b.details(scenes, jp, poses, timing[b.name], cp))
                           for b in (compiled_stages, torch_stages))
    np.testing.assert_allclose(compiled.terms["time"].numpy(), reference.terms["time"].numpy(), rtol=1e-11)
    for name in ("times", "torques", "trajectory_times", "trajectory_joints", "trajectory_velocities",
                 "trajectory_accelerations", "trajectory_torques"):
        got, want = getattr(compiled, name), getattr(reference, name)
        assert got.shape == want.shape, name
        np.testing.assert_allclose(got.numpy(), want.numpy(), rtol=1e-9, atol=1e-9 * float(want.abs().max()), err_msg=name)


def test_pair_bound_is_the_pair_enumeration():
    from nurbs_env.kernels.reachability import pair_bound, pair_enumeration

    rng = np.random.default_rng(0)
    for it in range(3000):
        R = 12 if it % 2 else 24
        k = rng.normal(size=R) * 10 ** rng.uniform(-3, 3)
        if it % 5 == 0:
            k[3] = k[7]  # equal slopes
        if it % 7 == 0:
            k = np.round(k, 1)  # many ties
        hi = np.abs(rng.normal(size=R)) * 10 ** rng.uniform(-2, 2, size=R)
        lo = -hi if it % 3 == 0 else -np.abs(rng.normal(size=R))
        if it % 11 == 0:
            lo[2] = 0.5  # an interval without 0: the enumeration itself
        assert pair_bound(k, hi, lo) == pair_enumeration(k, hi, lo), it
    assert pair_bound(np.ones(12), np.ones(12), -np.ones(12)) == np.inf  # parallel rows never close


def test_pair_at_least_certifies_only_values_the_pair_bound_reaches():
    from nurbs_env.kernels.reachability import pair_at_least, pair_bound

    rng = np.random.default_rng(1)
    said = 0
    for it in range(3000):
        R = 12 if it % 2 else 24
        k = rng.normal(size=R) * 10 ** rng.uniform(-3, 3)
        hi = np.abs(rng.normal(size=R)) * 10 ** rng.uniform(-2, 2, size=R)
        lo = -hi if it % 3 == 0 else -np.abs(rng.normal(size=R))
        if it % 11 == 0:
            lo[2] = 0.5  # an interval without 0
        pair = pair_bound(k, hi, lo)
        for c in (pair * (1 - 1e-6), pair * (1 - 1e-15), pair, np.nextafter(pair, np.inf), 2 * pair, -1.0, 0.0):
            if pair_at_least(k, hi, lo, c):
                assert pair >= c, (it, c, pair)
                said += c > 0
    assert said > 2000  # it certifies values a little below the bound, not only c <= 0
    k = np.ones(12)
    k[4] = np.nan
    assert not pair_at_least(k, np.ones(12), -np.ones(12), -1.0)  # a NaN row gives a NaN bound


def test_inverse_dynamics_is_the_robots_rnea(robot):
    from nurbs_env.kernels.reachability import dynamics_constants, inverse_dynamics

    arm = dynamics_constants(robot)
    g = torch.Generator().manual_seed(1)
    q, qd, qdd = (torch.randn(20, 6, generator=g, dtype=torch.float64) * 2 for _ in range(3))
    for gravity in (True, False):
        want = robot.rnea(q, qd, qdd, gravity=gravity).numpy()
        got = np.empty((20, 6))
        for i in range(20):
            inverse_dynamics(arm, q[i].numpy(), qd[i].numpy(), qdd[i].numpy(), gravity, got[i])
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-10)


def test_float32_and_autograd_stay_on_the_torch_path(paths):
    problem, u, q = paths
    law = problem.time_law
    q32 = q[:1].float()
    out = topp(u[:1].float(), q32, law.velocity_limits.float(), law.acceleration_limits.float())
    assert out.s.dtype == torch.float32  # the torch code, whatever the switch


def test_rows_too_wide_for_the_output_grow_their_work_arrays_and_report_their_length(paths):
    """topp_paths writes a row only where its grid fits the output width; a grid that outgrows the work arrays
    (sized to that width) grows them, in the initial grid or in a refinement round, and reports the same length."""
    from nurbs_env.kernels.reachability import topp_paths
    from nurbs_env.kernels.structures import Dynamics, ToppLimits, ToppOutputs, ToppPaths, ToppSettings
    from nurbs_env.time_law import MAX_SPLIT, spline_knots

    problem, u, q = paths
    law = problem.time_law
    B, m, dof = q.shape
    _, knots, stops = spline_knots(u, q, law.velocity_limits)
    fractions = torch.linspace(0.0, 1.0, 401, dtype=torch.float64)[1:-1].numpy()
    arm = Dynamics(np.zeros((dof, 3, 3)), np.zeros((dof, 3)), np.zeros(dof), np.zeros((dof, 3)),
                   np.zeros((dof, 3, 3)), np.zeros(3))

    def call(width):
        out = (np.zeros((B, width)), np.zeros((B, width)), np.zeros((B, width - 1)), np.zeros((B, width)),
               np.empty((B, m, dof)), np.empty(B, dtype=bool), np.empty(B, dtype=np.int64),
               np.empty((B, 4), dtype=np.int64))
        topp_paths(ToppPaths(knots.numpy(), q.numpy(), stops.numpy()),
                   ToppLimits(law.velocity_limits.numpy(), law.acceleration_limits.numpy(), np.ones(dof), False), arm,
                   ToppSettings(fractions, 0.01, 3, MAX_SPLIT), ToppOutputs(*out))
        return out

    wide = call(4 * (m + 400))
    length, new = wide[6], wide[7]
    initial = m + 399 + new[:, 0]
    assert (length >= initial).all()
    for width in (int(initial.min()) // 2, int(initial.min()) + 1, int(length.max())):
        small = call(width)
        np.testing.assert_array_equal(small[6], length)
        fit = length <= width
        for k in range(4):
            cols = width - 1 if k == 2 else width
            np.testing.assert_array_equal(small[k][fit, :cols], wide[k][fit, :cols])
    assert fit.all()


def test_spline_second_is_the_torch_splines_reduction(paths):
    """spline_second skips the rows its cyclic reduction has closed: the same values as JointSpline.through on
    the scenario's paths, on rows without breaks (every level open), with many breaks, and where the shortcut is
    off (a NaN or a huge entry)."""
    from nurbs_env.kernels.reachability import spline_second
    from nurbs_env.time_law import JointSpline, spline_knots

    problem, u, q = paths
    _, knots, stops = spline_knots(u, q, problem.time_law.velocity_limits)
    g = torch.Generator().manual_seed(3)
    m = 150
    s = torch.cumsum(torch.rand(4, m, generator=g, dtype=torch.float64), 1)
    s[:, 0] = 0.0
    joints = torch.randn(4, m, 6, generator=g, dtype=torch.float64)
    few = torch.zeros(4, m, dtype=torch.bool)
    many = torch.rand(4, m, generator=g) < 0.2
    odd = joints.clone()
    odd[0, 70, 2] = float("nan")
    odd[1, 20, 0] = 1e305
    cases = [(knots, q, stops), (s, joints, few), (s, joints, many), (s, odd, few)]
    for k, (ss, qq, br) in enumerate(cases):
        want = JointSpline.through(ss, qq, br).second.numpy()
        got = np.empty_like(want)
        for b in range(ss.shape[0]):
            spline_second(ss[b].numpy(), qq[b].numpy(), br[b].numpy(), got[b])
        np.testing.assert_array_equal(got, want, err_msg=str(k))  # NaN where torch's is NaN
    assert np.isnan(got[0]).any() and np.isfinite(got[2:]).all()


@pytest.mark.parametrize("tolerance", [0.002, 0.05])
def test_other_tolerances_give_the_torch_refinement(paths, tolerance):
    """The kernel screens out stages whose excess is surely below tolerance / 2 (no quotients): the same splits,
    grid and times as the torch code at a finer and a coarser tolerance."""
    problem, u, q = paths
    law = problem.time_law
    args = (u, q, law.velocity_limits, law.acceleration_limits)
    compiled = compiled_topp(*args, tolerance=tolerance)
    reference = topp(*args, tolerance=tolerance)
    _assert_same(compiled, reference, rtol=1e-13)
