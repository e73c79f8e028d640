"""The joint path is the continuous IK solution of the curve: independent of n, equal to a fine walk."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import torch

from nurbs_env import PathProblem
from nurbs_env.joint_path import MAX_STEP, TrackingGrid, robot_mdh
from nurbs_env.robots import kr15
from nurbs_env.robots.analytic_ik import ik_candidates
from nurbs_env.rotations import quaternion_to_matrix
from nurbs_env.scenarios import random_scenario

FINE = 4951  # every 50th of 4951 samples is a sample of 100


def _stage(problem: PathProblem, w: np.ndarray):
    """The joint-path stage and its cost terms f_q, f_t, and the IK verdict."""
    weights = problem.check_weights(w)
    jp, _ = problem.joint_path(weights, problem.curve(weights))
    return jp, problem.timing(jp).duration, problem.ik_feasible(jp)


def _compare(problem: PathProblem, w: np.ndarray, label: str) -> dict:
    fine = PathProblem(dataclasses.replace(problem.scenario, n_samples=FINE))
    coarse_jp, coarse_t, coarse_ok = _stage(problem, w)
    fine_jp, fine_t, fine_ok = _stage(fine, w)
    step = (FINE - 1) // (problem.n_samples - 1)
    gap = (coarse_jp.joints - fine_jp.joints[:, ::step]).abs().amax(dim=(1, 2))  # (B,)
    f_q = lambda jp: (jp.refined.joints[:, 1:] - jp.refined.joints[:, :-1]).abs().sum((1, 2))  # noqa: E731
    rel_q = ((f_q(coarse_jp) - f_q(fine_jp)).abs() / f_q(fine_jp)).numpy()
    rel_t = ((coarse_t - fine_t).abs() / fine_t).numpy()
    agree = float((coarse_ok == fine_ok).double().mean())
    print(f"\n{label}: joints n=100 vs n={FINE}: worst {float(gap.max()):.1e} rad; IK verdicts agree {agree:.1%}; "
          f"f_q rel. diff median {np.median(rel_q):.1e} p95 {np.percentile(rel_q, 95):.1e} worst {rel_q.max():.1e}; "
          f"f_t median {np.median(rel_t):.1e} p95 {np.percentile(rel_t, 95):.1e} worst {rel_t.max():.1e}; "
          f"refined points median {int(coarse_jp.refined.count.median())} max {int(coarse_jp.refined.count.max())}")
    return dict(gap=float(gap.max()), agree=agree, rel_q=float(np.median(rel_q)), rel_t=float(np.median(rel_t)))


def _check(stats: dict) -> None:
    assert stats["gap"] < 1e-6
    assert stats["agree"] >= 0.995
    assert stats["rel_q"] <= 0.01 and stats["rel_t"] <= 0.01


def test_joint_path_does_not_depend_on_the_number_of_samples_on_the_paper_scenarios():
    w = np.random.default_rng(11).uniform(1.0, 10.0, (200, 16))
    _check(_compare(PathProblem("paper-free"), w, "paper-free"))
    # paper-obstacle has the same via points and settings: the same joint path stage, bit for bit
    free, obstacle = PathProblem("paper-free"), PathProblem("paper-obstacle")
    a, b = _stage(free, w[:20]), _stage(obstacle, w[:20])
    assert torch.equal(a[0].refined.joints, b[0].refined.joints) and torch.equal(a[1], b[1])


def test_joint_path_does_not_depend_on_the_number_of_samples_on_random_scenarios():
    robot = kr15()
    rows = []
    for seed in range(5):  # 200 weight vectors over 5 scenarios
        w = np.random.default_rng(100 + seed).uniform(1.0, 10.0, (40, 16))
        rows.append(_compare(PathProblem(random_scenario(seed, robot)), w, f"random-{seed}"))
    for stats in rows:
        _check(stats)


def _walk(problem: PathProblem, w: np.ndarray, start: torch.Tensor, steps_per_sample: int) -> torch.Tensor:
    """Reference: walk the curve in tiny uniform steps, taking at every step the closed-form
    candidate (8 branches, 2 pi shifts) nearest the previous configuration. (P, n, 6) at the samples."""
    weights = problem.check_weights(w)
    cp = problem.curve(weights)
    n = problem.n_samples
    u = torch.linspace(0.0, 1.0, (n - 1) * steps_per_sample + 1, dtype=torch.float64)  # (N,)
    P, N = weights.shape[0], u.shape[0]
    rows = torch.arange(P).repeat_interleave(N)
    poses = problem.poses_at(weights, cp, rows, u.repeat(P)).reshape(P, N, 7)
    T = torch.zeros(P, N, 4, 4, dtype=torch.float64)
    T[..., :3, :3] = quaternion_to_matrix(poses[..., 3:])
    T[..., :3, 3] = poses[..., :3]
    T[..., 3, 3] = 1.0
    cand, valid = ik_candidates(T, robot_mdh(problem.robot))  # (P, N, 8, 6), (P, N, 8)
    q = start.clone()  # (P, 6)
    out = [q]
    for k in range(1, N):
        c = cand[:, k]  # (P, 8, 6)
        c = c + 2 * math.pi * torch.round((q[:, None] - c) / (2 * math.pi))  # nearest 2 pi shift per joint
        d = (c - q[:, None]).abs().sum(-1).masked_fill(~valid[:, k], math.inf)  # (P, 8)
        q = c[torch.arange(P), d.argmin(-1)]
        out.append(q)
    return torch.stack(out, 1)[:, ::steps_per_sample]  # (P, n, 6)


def test_refined_chain_equals_a_fine_sequential_walk():
    problem = PathProblem("paper-free")
    w = np.random.default_rng(5).uniform(1.0, 10.0, (4, 16))
    jp, _, _ = _stage(problem, w)
    walked = _walk(problem, w, jp.joints[:, 0], steps_per_sample=200)
    inner = (jp.joints[:, 1:-1] - walked[:, 1:-1]).abs().amax()
    assert float(inner) < 1e-6, float(inner)
    # at the singular end point only q4 + q6 is defined; the rest agrees
    end, ref = jp.joints[:, -1], walked[:, -1]
    assert torch.allclose(end[:, [0, 1, 2, 4]], ref[:, [0, 1, 2, 4]], atol=1e-6)
    assert torch.allclose(end[:, 3] + end[:, 5], ref[:, 3] + ref[:, 5], atol=1e-6)


def test_refined_steps_respect_the_bound_and_samples_sit_in_the_rows():
    problem = PathProblem("paper-free")
    w = np.random.default_rng(6).uniform(1.0, 10.0, (16, 16))
    jp, _, ok = _stage(problem, w)
    r = jp.refined
    step = (r.joints[:, 1:] - r.joints[:, :-1]).abs().amax(-1)  # (B, m-1)
    moving = r.u[:, 1:] > r.u[:, :-1]
    assert float(step[moving].max()) <= MAX_STEP
    assert bool((r.u[:, 1:] >= r.u[:, :-1]).all())
    rows = torch.arange(w.shape[0])[:, None]
    assert torch.equal(r.u[rows, r.sample_index], problem._nurbs.u.expand(w.shape[0], -1))
    # the padding repeats each row's last point
    m = r.u.shape[1]
    pad = torch.arange(m)[None] >= r.count[:, None]
    assert bool((r.u[pad] == 1.0).all())
    # every refined configuration reproduces the curve's pose there
    T = problem.robot.fk(r.joints)
    assert float((T[..., :3, 3] - r.positions).norm(dim=-1).max()) < 1e-9


def test_tracking_grid_splits_singular_via_points():
    u = torch.linspace(0, 1, 5, dtype=torch.float64)
    u_via = torch.tensor([0.0, 0.3, 1.0], dtype=torch.float64)
    grid = TrackingGrid.build(u, u_via, torch.tensor([True, True, False]), 1e-6)
    assert grid.is_sample.sum() == 5
    at = (grid.u == 0.3).nonzero().flatten().tolist()
    assert len(at) == 2 and grid.side[at].tolist() == [1, 2]  # arrival, then departure
    assert bool(((grid.u - 0.3).abs() - 1e-6).abs().lt(1e-15).sum() == 2)
    assert grid.side[0] == 2 and grid.side[-1] == 0  # u = 0 departs; the end via point is not singular
