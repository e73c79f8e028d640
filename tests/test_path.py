"""The path layer: branch chaining, wrapping, timing and time derivatives, against direct references."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from nurbs_env.path import (
    continuous_joint_path,
    interpolate_joints,
    resplit_singular_wrists,
    segment_durations,
    time_derivatives,
    time_stamps,
    wrap_into_limits,
)
from nurbs_env.robots import kr15

TWO_PI = 2 * math.pi


def _flip(q):
    q = q.clone()
    q[..., 3] += math.pi
    q[..., 4] *= -1
    q[..., 5] += math.pi
    return q


def test_chaining_undoes_random_branch_flips_and_turns():
    gen = torch.Generator().manual_seed(0)
    B, n = 5, 60
    t = torch.linspace(0, 1, n, dtype=torch.float64)
    smooth = torch.stack([torch.sin(3 * t + k) * (0.5 + 0.2 * k) for k in range(6)], -1)  # (n, 6)
    smooth = smooth.expand(B, n, 6).clone()
    smooth[..., 4] += 0.6  # keep the wrist away from q5 = 0
    scrambled = smooth.clone()
    flip = torch.rand(B, n, generator=gen) < 0.3
    flip[:, 0] = False
    scrambled[flip] = _flip(scrambled[flip])
    turns = torch.randint(-2, 3, (B, n, 6), generator=gen).double()
    turns[:, 0] = 0
    turns[..., 4] = 0
    scrambled = scrambled + TWO_PI * turns
    chained = continuous_joint_path(scrambled)
    assert torch.allclose(chained, smooth, atol=1e-9)
    # and a per-sample loop choosing the nearest of the equivalent solutions agrees
    ref = scrambled.clone()
    for i in range(1, n):
        cands = torch.stack([ref[:, i], _flip(ref[:, i])], 1)  # (B, 2, 6)
        prev = ref[:, i - 1, None]
        k = torch.round((cands - prev) / TWO_PI)
        k[..., 4] = 0
        cands = cands - TWO_PI * k
        best = (cands - prev).abs().sum(-1).argmin(1)
        ref[:, i] = cands[torch.arange(B), best]
    assert torch.allclose(chained, ref, atol=1e-9)


def test_resplit_keeps_the_pose_at_a_singular_wrist():
    robot = kr15()
    q = torch.tensor([[[0.1, -1.2, 0.3, 0.9, 0.0, -0.2], [0.1, -1.2, 0.3, 0.4, 0.2, 0.1]]], dtype=torch.float64)
    out = resplit_singular_wrists(q)
    assert out[0, 0, 3] == q[0, 1, 3]  # q4 taken from the neighbour
    assert torch.allclose(robot.fk(out), robot.fk(q), atol=1e-12)
    assert torch.equal(out[0, 1], q[0, 1])


def test_wrap_into_limits_prefers_no_shift_and_reports_misfits():
    lim = torch.tensor([[-3.0] * 6, [3.0] * 6], dtype=torch.float64)
    q = torch.zeros(3, 4, 6, dtype=torch.float64)
    q[1, :, 3] = torch.tensor([7.0, 7.5, 8.0, 8.5])  # fits after -2 pi
    q[2, :, 3] = torch.tensor([-2.0, 0.0, 2.0, 4.0])  # span 6 > range, cannot fit
    out, within = wrap_into_limits(q, lim)
    assert torch.equal(out[0], q[0])
    assert torch.allclose(out[1, :, 3], q[1, :, 3] - TWO_PI)
    assert within.tolist() == [True, True, False]


def test_interpolate_joints_is_exact_at_via_parameters():
    u_via = torch.tensor([0.0, 0.3, 0.55, 1.0], dtype=torch.float64)
    via = torch.randn(4, 6, dtype=torch.float64, generator=torch.Generator().manual_seed(1))
    assert torch.allclose(interpolate_joints(u_via, u_via, via), via)
    mid = interpolate_joints(torch.tensor([0.15], dtype=torch.float64), u_via, via)
    assert torch.allclose(mid[0], (via[0] + via[1]) / 2)


def test_speed_limited_durations():
    q = torch.tensor([[[0, 0], [1, 0.5], [1, 2.5]]], dtype=torch.float64)
    v = torch.tensor([2.0, 1.0], dtype=torch.float64)
    assert torch.allclose(segment_durations(q, v), torch.tensor([[0.5, 2.0]], dtype=torch.float64))
    assert torch.allclose(time_stamps(segment_durations(q, v)), torch.tensor([[0.0, 0.5, 2.5]], dtype=torch.float64))


def _sequential_accel_pass(dq, vmax, amax):
    """Reference: the forward-backward pass written as plain loops over samples (one path)."""
    n = dq.shape[0] + 1
    seg = 1.0 / np.max(dq / vmax, axis=1)
    lim = np.full(n, np.inf)
    lim[:-1] = np.minimum(lim[:-1], seg)
    lim[1:] = np.minimum(lim[1:], seg)
    x = lim**2
    x[0] = x[-1] = 0.0
    acc = np.min(amax / dq, axis=1)
    for i in range(1, n):
        x[i] = min(x[i], x[i - 1] + 2 * acc[i - 1])
    for i in range(n - 2, -1, -1):
        x[i] = min(x[i], x[i + 1] + 2 * acc[i])
    s = np.sqrt(x)
    return np.maximum(2.0 / (s[1:] + s[:-1]), 1.0 / seg)


def test_acceleration_limited_durations_match_a_sequential_pass():
    rng = np.random.default_rng(2)
    q = np.cumsum(rng.uniform(-0.1, 0.1, (3, 40, 6)), axis=1)
    vmax, amax = np.full(6, 2.0), np.full(6, 5.0)
    got = segment_durations(torch.as_tensor(q), torch.as_tensor(vmax), torch.as_tensor(amax)).numpy()
    for b in range(3):
        ref = _sequential_accel_pass(np.abs(np.diff(q[b], axis=0)), vmax, amax)
        assert np.allclose(got[b], ref, rtol=1e-12)
    assert bool((got >= segment_durations(torch.as_tensor(q), torch.as_tensor(vmax)).numpy() - 1e-15).all())


def test_time_derivatives_equal_numpy_gradient_inside_and_are_exact_for_quadratics():
    rng = np.random.default_rng(3)
    t = np.cumsum(rng.uniform(0.01, 0.3, (2, 30)), axis=1)
    q = np.cumsum(rng.normal(0, 0.1, (2, 30, 6)), axis=1)
    qd, _ = time_derivatives(torch.as_tensor(q), torch.as_tensor(t))
    for b in range(2):
        ref = np.gradient(q[b], t[b], axis=0)
        assert np.allclose(qd[b, 1:-1].numpy(), ref[1:-1], atol=1e-12)
    tq = torch.tensor([[0.0, 0.1, 0.35, 0.4, 0.9, 1.3]], dtype=torch.float64)
    quad = torch.stack([3 * tq**2 - tq + 2, -0.5 * tq**2], -1)  # (1, 6, 2)
    qd, qdd = time_derivatives(quad, tq)
    assert torch.allclose(qd[:, 1:-1], torch.stack([6 * tq - 1, -tq], -1)[:, 1:-1], atol=1e-12)
    assert torch.allclose(qdd, torch.tensor([6.0, -1.0], dtype=torch.float64).expand_as(qdd), atol=1e-10)


@pytest.mark.parametrize("method", ["analytic", "iterative"])
def test_both_ik_methods_give_a_converged_continuous_path(method):
    import dataclasses

    from nurbs_env import PathProblem

    base = PathProblem("paper-free")
    sc = dataclasses.replace(base.scenario, ik=dataclasses.replace(base.scenario.ik, method=method))
    r = PathProblem(sc).evaluate(np.ones(16), details=True)
    assert bool(r.ik_converged.all())
    T = base.robot.fk(r.joints)
    assert (T[..., :3, 3] - r.poses[..., :3]).norm(dim=-1).max() < 1e-5


def test_robot_mdh_reads_the_table_back_from_the_urdf_model():
    from nurbs_env.joint_path import robot_mdh
    from nurbs_env.robots.analytic_ik import mdh_geometry
    from nurbs_env.robots.kr15 import MDH_TABLE

    import dataclasses

    got, ref = dataclasses.astuple(robot_mdh(kr15())), dataclasses.astuple(mdh_geometry(MDH_TABLE))
    assert all(math.isclose(a, b, abs_tol=1e-12) for a, b in zip(got, ref, strict=True))
