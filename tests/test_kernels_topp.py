"""The compiled TOPP-RA (nurbs_env.kernels.reachability) against the torch time law it replaces on the CPU."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from nurbs_env import PathProblem, kernels
from nurbs_env.robots import kr15
from nurbs_env.scenarios.random import random_scenario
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
    with kernels.enabled(True):
        compiled = topp(*args)
    with kernels.enabled(False):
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
    with kernels.enabled(False):  # one joint path for both (the compiled joint path is tested on its own)
        fixed = problem.joint_path(w, problem.curve(w))
    problem.joint_path = lambda weights, control_points: fixed
    with kernels.enabled(True):
        compiled = problem.evaluate(w, details=True)
    with kernels.enabled(False):
        reference = problem.evaluate(w, details=True)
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


def test_inverse_dynamics_is_the_robots_rnea(robot):
    from nurbs_env.kernels.reachability import dynamics_constants, inverse_dynamics

    arm = dynamics_constants(robot)
    g = torch.Generator().manual_seed(1)
    q, qd, qdd = (torch.randn(20, 6, generator=g, dtype=torch.float64) * 2 for _ in range(3))
    for gravity in (True, False):
        want = robot.rnea(q, qd, qdd, gravity=gravity).numpy()
        got = np.empty((20, 6))
        for i in range(20):
            inverse_dynamics(*arm, q[i].numpy(), qd[i].numpy(), qdd[i].numpy(), gravity, got[i])
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-10)


def test_float32_and_autograd_stay_on_the_torch_path(paths):
    problem, u, q = paths
    law = problem.time_law
    q32 = q[:1].float()
    out = topp(u[:1].float(), q32, law.velocity_limits.float(), law.acceleration_limits.float())
    assert out.s.dtype == torch.float32  # the kernel would have returned float64
