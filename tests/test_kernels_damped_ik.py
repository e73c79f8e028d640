"""The compiled damped-least-squares IK (nurbs_env.kernels.damped_ik) against Robot.ik, and the joint path's use
of it for the samples the tracking kernel does not pass."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from nurbs_env import kernels
from nurbs_env.backend import joint_tables
from nurbs_env.problem import PathProblem
from nurbs_env.robots import kr15
from nurbs_env.rotations import matrix_to_quaternion, quaternion_angle
from nurbs_env.scenarios import random_scenario

needs_numba = pytest.mark.skipif(not kernels.available(), reason="numba is not installed")


def _poses(robot, q):
    T = robot.fk(q)
    return torch.cat((T[..., :3, 3], matrix_to_quaternion(T[..., :3, :3])), -1)


def _cases(robot):
    """(name, targets (N, 7), starts (N, 6)): reachable poses from perturbed starts, unreachable and near-singular."""
    g = torch.Generator().manual_seed(0)
    lo, hi = robot.joint_limits
    q = lo + (hi - lo) * torch.rand(300, 6, generator=g, dtype=torch.float64)
    near = q + 0.3 * (2 * torch.rand(q.shape, generator=g, dtype=torch.float64) - 1)
    yield "reachable, starts within 0.3 rad", _poses(robot, q), near
    yield "reachable, starts 1 rad off", _poses(robot, q), q + torch.randn(q.shape, generator=g, dtype=torch.float64)
    far = _poses(robot, q[:60]).clone()
    far[:, :3] *= 3.0  # outside the workspace
    yield "unreachable", far, q[:60]
    qs = q[:100].clone()
    qs[:, 4] = 1e-7 * torch.randn(100, generator=g, dtype=torch.float64)  # theta_5 ~ 0: wrist singular
    start = qs + 0.2 * torch.randn(qs.shape, generator=g, dtype=torch.float64)
    start[:50, 4] = 0.0  # starting exactly at the singularity
    yield "near-singular", _poses(robot, qs), start


def _compare(robot, targets, starts, name, **kw):
    """Asserts identical verdicts and counts, errors and converged joints to 1e-9; returns the rows' joint gaps."""
    from nurbs_env.kernels.damped_ik import damped_ik

    ref = robot.ik(targets, starts, **kw)
    got = damped_ik(robot, targets, starts, **kw)
    assert torch.equal(got.converged, ref.converged), name
    assert torch.equal(got.iterations, ref.iterations), name
    gap = (got.q - ref.q).abs().amax(-1)
    c = ref.converged
    assert not c.any() or gap[c].max().item() < 1e-9, (name, gap[c].max().item())
    # the kernel's errors are those of its own joints (independent of the torch solver)
    T = robot.fk(got.q)
    assert torch.allclose(got.pos_error, (T[:, :3, 3] - targets[:, :3]).norm(dim=-1), rtol=0, atol=1e-12), name
    angle = quaternion_angle(targets[:, 3:], matrix_to_quaternion(T[:, :3, :3]))
    assert torch.allclose(got.rot_error, angle, rtol=0, atol=1e-7), name
    assert not c.any() or (got.pos_error[c] - ref.pos_error[c]).abs().max().item() < 1e-12, name
    return gap


@needs_numba
@pytest.mark.usefixtures("one_torch_thread")
def test_damped_ik_equals_robot_ik():
    """Same converged flags and iteration counts as Robot.ik on 760 poses (reachable from near and far starts,
    unreachable, wrist-singular), also with few iterations and other tolerances; converged joints to 1e-9 rad
    (measured ~1e-11). Items that never converge run the full 100 iterations of an iteration that does not settle,
    so rounding may grow there: most still agree to 1e-12, and every item's final joints reproduce its own reported
    errors."""
    robot = kr15()
    not_converged = []
    for name, targets, starts in _cases(robot):
        gap = _compare(robot, targets, starts, name)
        not_converged.append(gap[~robot.ik(targets, starts).converged])
        _compare(robot, targets, starts, name + ", 3 iterations", max_iterations=3)
        _compare(robot, targets, starts, name + ", other tolerances", pos_tol=1e-7, rot_tol=1e-6, damping=1e-3,
                 max_step=0.2)
        _compare(robot, targets, starts, name + ", 0 iterations", max_iterations=0)
    gaps = torch.cat(not_converged)
    assert gaps.numel() >= 60  # the unreachable ones at least
    assert (gaps < 1e-12).float().mean() >= 0.8, gaps


def _failing_samples(problem, w, monkeypatch):
    """The (targets, starts) the joint path hands to the fallback IK for the weights w."""
    import nurbs_env.kernels.damped_ik as dik

    seen, orig = [], dik.damped_ik

    def record(robot, target, q0, **kw):
        seen.append((target.clone(), q0.clone(), kw))
        return orig(robot, target, q0, **kw)

    monkeypatch.setattr(dik, "damped_ik", record)
    problem.joint_path(w, problem.curve(w))
    monkeypatch.setattr(dik, "damped_ik", orig)
    return seen


@needs_numba
@pytest.mark.usefixtures("one_torch_thread")
def test_the_failing_samples_of_a_random_scenario(monkeypatch):
    """random-3 with 64 weight vectors (seed 0) has 2 samples the tracking kernel does not pass (the case that took
    the joint path from ~3 ms to ~100 ms): the kernel gives Robot.ik's verdicts and counts on them."""
    # torch against torch from a start 1 ulp off, after 1 / 5 / 10 / 100 iterations: ~1e-14 / ~1e-9 / ~4e-3 / ~0.3 rad
    robot = kr15()
    problem = PathProblem(random_scenario(3, robot), robot=robot)
    w = torch.as_tensor(np.random.default_rng(0).uniform(1, 10, (64, problem.dim)))
    seen = _failing_samples(problem, w, monkeypatch)
    assert seen and sum(t.shape[0] for t, _, _ in seen) >= 2
    for targets, starts, kw in seen:
        _compare(robot, targets, starts, "random-3", **kw)
        # Neither converges (~1 cm short, every iteration): the iterates amplify rounding ~10x per step, so after 100
        # iterations torch's own joints move ~0.1 rad for a start 1 ulp off, and only the verdicts and counts are
        # reproducible there. The first iterates agree:
        for k in (1, 5):
            gap = _compare(robot, targets, starts, f"random-3, {k} iterations", **{**kw, "max_iterations": k})
            assert gap.max().item() < 1e-8, (k, gap)


@needs_numba
@pytest.mark.usefixtures("one_torch_thread")
def test_evaluate_is_the_same_with_and_without_the_fallback_kernel(monkeypatch):
    """PathProblem.evaluate (details) with the compiled fallback IK against robot.ik in it: identical verdicts and
    counts, costs and joints equal, on random scenarios (random-3 among them, whose batch has failing samples)."""
    robot = kr15()
    for seed in (3, 4, 9):
        problem = PathProblem(random_scenario(seed, robot), robot=robot)
        w = torch.as_tensor(np.random.default_rng(0).uniform(1, 10, (64, problem.dim)))
        monkeypatch.setattr(joint_tables, "KERNEL_IK_FALLBACK", False)
        ref_jp, _ = problem.joint_path(w, problem.curve(w))
        ref = problem.evaluate(w, details=True)
        monkeypatch.setattr(joint_tables, "KERNEL_IK_FALLBACK", True)
        got_jp, _ = problem.joint_path(w, problem.curve(w))
        got = problem.evaluate(w, details=True)
        assert torch.equal(got_jp.converged, ref_jp.converged) and torch.equal(got_jp.iterations, ref_jp.iterations)
        assert torch.equal(got.ik_converged, ref.ik_converged) and torch.equal(got.collisions, ref.collisions)
        assert torch.equal(got.cost, ref.cost) and torch.equal(got.fitness, ref.fitness), seed
        assert torch.equal(got.joints, ref.joints), seed
        for key in ref.terms:
            assert torch.equal(got.terms[key], ref.terms[key]), (seed, key)
        if seed == 3:
            assert int((ref_jp.iterations > 0).sum()) >= 2  # the fallback did run here
