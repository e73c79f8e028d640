"""Time laws: TOPP-RA against the toppra library, limits, consistency, self-motions, the speed law."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from nurbs_env import PathProblem, kernels
from nurbs_env.path import segment_durations
from nurbs_env.robots import kr15
from nurbs_env.robots.kr15 import ACCELERATION_LIMITS, GRAVITY, URDF_PATH, VELOCITY_LIMITS
from nurbs_env.scenarios import ScenarioError
from nurbs_env.scenarios.files import loads, to_toml
from nurbs_env.scenarios.random import random_scenario
from nurbs_env.time_law import JointSpline, TimeLaw, joint_arc_length, rest_to_rest_time, topp

toppra = pytest.importorskip("toppra", reason="toppra is the test oracle (pip install 'nurbs-env[test]')")
import toppra.algorithm  # noqa: E402
import toppra.constraint as tc  # noqa: E402

toppra.setup_logging("WARNING")

V = torch.tensor(VELOCITY_LIMITS, dtype=torch.float64)
A = torch.tensor(ACCELERATION_LIMITS, dtype=torch.float64)
#: Torque limits for the torque-limited checks [N m]: about 1.2x what the default accelerations need on
#: the paper's paths, and above gravity on every posture of the random scenarios used.
TAU = torch.tensor([700.0, 1100.0, 500.0, 40.0, 60.0, 30.0], dtype=torch.float64)


@pytest.fixture(scope="module")
def robot():
    return kr15()


@pytest.fixture(scope="module")
def smooth_paths(robot):
    """Joint paths (4, 100, 6) of random scenarios (|q5| >= 0.2 at the via points: no singular stop)."""
    rows = []
    for seed in (1, 2):
        problem = PathProblem(random_scenario(seed, robot, n_obstacles=0))
        r = problem.evaluate(np.random.default_rng(seed).uniform(1.0, 10.0, (6, 16)))
        ok = r.ik_converged.nonzero()[:, 0][:2]
        assert ok.numel() == 2
        rows.append(problem.evaluate(r.weights[ok], details=True).joints)
    return problem._nurbs.u, torch.cat(rows)


def _toppra_duration(s, q, constraints, grid):
    path = toppra.SplineInterpolator(s, q, bc_type="natural")  # the same representation: checked below
    return toppra.algorithm.TOPPRA(constraints, path, gridpoints=grid).compute_trajectory(0, 0).duration


def _box(v, a):
    v, a = v.numpy(), a.numpy()
    return [tc.JointVelocityConstraint(np.stack([-v, v], 1)), tc.JointAccelerationConstraint(np.stack([-a, a], 1))]


def test_spline_is_scipys_natural_cubic_spline_piecewise_at_breaks():
    from scipy.interpolate import CubicSpline

    g = torch.Generator().manual_seed(0)
    s = torch.cumsum(torch.rand(1, 12, generator=g, dtype=torch.float64) + 0.1, 1) - 0.1
    q = torch.randn(1, 12, 6, generator=g, dtype=torch.float64)
    breaks = torch.zeros(1, 12, dtype=torch.bool)
    breaks[0, 5] = True
    spline = JointSpline.through(s, q, breaks)
    for lo, hi in ((0, 6), (5, 12)):  # natural splines on both pieces, meeting at knot 5
        ref = CubicSpline(s[0, lo:hi].numpy(), q[0, lo:hi].numpy(), bc_type="natural")
        x = torch.linspace(float(s[0, lo]), float(s[0, hi - 1]), 301, dtype=torch.float64)[None]
        side = "left" if lo == 0 else "right"
        for got, order in zip(spline(x, side), range(3)):
            np.testing.assert_allclose(got[0].numpy(), ref(x[0].numpy(), order), atol=1e-9)


def test_topp_matches_toppra_on_smooth_paths(smooth_paths, backend):
    u, q = smooth_paths
    ours = backend.topp(u, q, V, A).duration
    s = joint_arc_length(q, V)
    for b in range(q.shape[0]):
        ref = _toppra_duration(s[b].numpy(), q[b].numpy(), _box(V, A), np.linspace(0, float(s[b, -1]), 2001))
        assert abs(float(ours[b]) / ref - 1) < 0.03, (b, float(ours[b]), ref)


def test_topp_with_torque_limits_matches_toppra(smooth_paths, robot, backend):
    u, q = smooth_paths
    q = q[:2]
    ours = backend.topp(u, q, V, A, TAU, robot)
    assert bool(ours.feasible.all())
    free = backend.topp(u, q, V, A).duration
    assert bool((ours.duration > free * 1.01).all())  # the torque limits bind

    def inverse_dynamics(qq, qd, qdd):
        f = lambda x: torch.as_tensor(np.atleast_2d(x))  # noqa: E731
        return robot.rnea(f(qq), f(qd), f(qdd)).numpy().reshape(np.shape(qq))

    torque = tc.JointTorqueConstraint(inverse_dynamics, np.stack([-TAU.numpy(), TAU.numpy()], 1), np.zeros(6),
                                      discretization_scheme=tc.DiscretizationType.Interpolation)
    s = joint_arc_length(q, V)
    for b in range(q.shape[0]):
        ref = _toppra_duration(s[b].numpy(), q[b].numpy(), _box(V, A) + [torque], np.linspace(0, float(s[b, -1]), 801))
        assert abs(float(ours.duration[b]) / ref - 1) < 0.03, (b, float(ours.duration[b]), ref)


def test_refined_grid_changes_the_time_little(smooth_paths, backend):
    u, q = smooth_paths
    coarse, fine = backend.topp(u, q, V, A).duration, backend.topp(u, q, V, A, stages=1600).duration
    assert bool((coarse >= fine * (1 - 1e-9)).all())  # the interpolation discretisation is conservative
    assert float((coarse / fine - 1).max()) < 0.03


def _dense(traj, per_stage: int = 8):
    """Path positions between every pair of grid points (B, G * per_stage)."""
    w = torch.linspace(0.0, 1.0, per_stage + 1, dtype=torch.float64)[:-1]
    s = traj.s[:, :-1, None] + w * (traj.s[:, 1:] - traj.s[:, :-1])[..., None]
    return torch.cat([s.flatten(1), traj.s[:, -1:]], 1)


@pytest.mark.parametrize("torques", [False, True])
def test_every_limit_holds_to_one_percent_on_a_dense_grid(smooth_paths, robot, torques, backend):
    u, q = smooth_paths
    tau = TAU if torques else None
    traj = backend.topp(u, q[:2], V, A, tau, robot if torques else None)
    _, qq, qd, qdd = traj.at_s(_dense(traj))
    assert float((qd.abs() / V).max()) <= 1.01
    assert float((qdd.abs() / A).max()) <= 1.01
    assert float((qd.abs() / V).max()) > 0.9 and float((qdd.abs() / A).max()) > 0.9  # and they are reached
    if torques:
        tau_t = robot.rnea(qq, qd, qdd)
        assert 0.9 < float((tau_t.abs() / TAU).max()) <= 1.01


def test_velocities_and_accelerations_are_the_derivatives_of_the_returned_motion(smooth_paths, backend):
    u, q = smooth_paths
    traj = backend.topp(u, q[:1], V, A)
    dt = traj.times[:, 1:] - traj.times[:, :-1]
    h = 1e-5
    keep = dt[0] > 20 * h
    mid = (0.5 * (traj.times[:, 1:] + traj.times[:, :-1]))[:, keep]  # (1, T) inside stages: s'' is constant there
    q0, qd, qdd = traj.at_times(mid)
    qm, _, _ = traj.at_times(mid - h)
    qp, _, _ = traj.at_times(mid + h)
    np.testing.assert_allclose(((qp - qm) / (2 * h)).numpy(), qd.numpy(), atol=1e-6 * float(V.max()))
    np.testing.assert_allclose(((qp - 2 * q0 + qm) / h**2).numpy(), qdd.numpy(), atol=2e-3 * float(A.max()))
    # and the path is the input's: the spline passes through every joint point at its time
    times, qk, _, _ = traj.at_s(traj.spline.s)
    np.testing.assert_allclose(qk.numpy(), q[:1].numpy(), atol=1e-12)
    assert bool((times[:, 1:] >= times[:, :-1]).all())


def test_problem_details_torques_are_the_rnea_of_the_returned_trajectory(robot, backend):
    import pinocchio as pin

    free = PathProblem("paper-free")
    problem = PathProblem(dataclasses.replace(free.scenario, time_law="topp", torque_limits=tuple(TAU.tolist())))
    r = problem.evaluate(np.random.default_rng(3).uniform(1.0, 10.0, (2, 16)), details=True)
    model = pin.buildModelFromUrdf(str(URDF_PATH))
    model.gravity.linear = np.array(GRAVITY)
    data = model.createData()
    qq, qd, qdd = (x[0, ::7].numpy() for x in (r.trajectory_joints, r.trajectory_velocities, r.trajectory_accelerations))
    ref = np.stack([pin.rnea(model, data, a, b, c) for a, b, c in zip(qq, qd, qdd)])
    np.testing.assert_allclose(r.trajectory_torques[0, ::7].numpy(), ref, atol=1e-6)
    assert float((r.trajectory_torques.abs() / TAU).max()) <= 1.01
    assert float((r.torques.abs() / TAU).max()) <= 1.01  # at the samples too
    np.testing.assert_allclose(r.times[:, -1].numpy(), r.terms["time"].numpy())
    np.testing.assert_allclose(r.trajectory_times[:, -1].numpy(), r.terms["time"].numpy())


@pytest.mark.parametrize("turn_by, tol", [(1.2, 1e-9), (4.0, 1e-5)])  # bang-bang (exact on the grid), trapezoid
def test_a_self_motion_at_a_singular_via_point_is_a_stop_and_a_rest_to_rest_move(turn_by, tol, backend):
    u = torch.linspace(0.0, 1.0, 41, dtype=torch.float64)
    a = torch.tensor([0.3, -1.2, 0.2, 0.4, 0.0, -0.3], dtype=torch.float64)  # q5 = 0: the wrist is singular
    b = torch.tensor([-0.5, -1.0, 0.5, 0.1, 0.6, 0.2], dtype=torch.float64)
    first = a + (u[:21, None] - 0.5) * (a - b) * 2 * torch.sin(3 * u[:21, None])  # arrives at a at u = 0.5
    turn = torch.tensor([0.0, 0.0, 0.0, turn_by, 0.0, -turn_by], dtype=torch.float64)  # q4, q6 counter-rotate
    second = a + turn + (u[20:, None] - 0.5) * (b - a)
    q = torch.cat([first, second])[None]  # (1, 42, 6): points 20 and 21 share u = 0.5
    uu = torch.cat([u[:21], u[20:]])
    pad = torch.cat([q, q[:, -1:].expand(1, 5, 6)], 1)  # padding: repeats of the last point
    traj = backend.topp(torch.cat([uu, torch.ones(5, dtype=torch.float64)]), pad, V, A)
    t_a, q_a, qd_a, _ = traj.at_s(traj.spline.s[:, 20:21])
    t_b, q_b, qd_b, _ = traj.at_s(traj.spline.s[:, 21:22])
    assert float(qd_a.abs().max()) == 0.0 and float(qd_b.abs().max()) == 0.0  # stopped at both ends
    expected = rest_to_rest_time(turn, V, A)  # q4 is the bottleneck
    peak = (A[3] * turn_by) ** 0.5  # bang-bang's peak speed of joint 4
    assert (float(peak) > float(V[3])) == (turn_by == 4.0)  # the second case is capped: a trapezoid
    assert abs(float(t_b - t_a) / float(expected) - 1) < tol
    # during the self-motion the flange stays put
    tt = torch.linspace(float(t_a), float(t_b), 50, dtype=torch.float64)[None]
    flange = kr15().fk(traj.at_times(tt)[0])[0, :, :3, 3]
    assert float((flange - flange[0]).norm(dim=-1).max()) < 1e-12
    # a parameter maps to its knot's position; the shared u of a self-motion to its arrival
    assert torch.equal(traj.s_at_u(uu[:5]), traj.spline.s[:, :5])
    assert torch.equal(traj.s_at_u(torch.tensor([0.5], dtype=torch.float64)), traj.spline.s[:, 20:21])
    # padding costs nothing
    same = backend.topp(uu, q, V, A)
    assert abs(float(same.duration) - float(traj.duration)) < 1e-9


def test_rest_to_rest_time_is_bang_bang_or_trapezoidal():
    v, a = torch.tensor([2.0]), torch.tensor([4.0])
    assert float(rest_to_rest_time(torch.tensor([0.5]), v, a)) == pytest.approx(2 * (0.5 / 4) ** 0.5)  # peak 1.41 < 2
    assert float(rest_to_rest_time(torch.tensor([3.0]), v, a)) == pytest.approx(3.0 / 2 + 2 / 4)  # trapezoid


def test_batched_equals_one_path_at_a_time(smooth_paths, backend):
    u, q = smooth_paths
    together = backend.topp(u, q, V, A).duration
    alone = torch.cat([backend.topp(u, q[b : b + 1], V, A).duration for b in range(q.shape[0])])
    np.testing.assert_allclose(together.numpy(), alone.numpy(), rtol=1e-12)


def test_speed_law_reproduces_todays_time_exactly():
    problem = PathProblem("paper-obstacle")
    w = np.random.default_rng(0).uniform(1.0, 10.0, (16, 16))
    with kernels.enabled(False):
        r = problem.evaluate(w, details=True)
    # Eq. 18 over the continuous (refined) joint path, as before the time law existed
    expected = segment_durations(r.refined_joints, problem.velocity_limits)  # (B, m-1)
    assert torch.equal(r.terms["time"], expected.sum(1))
    if kernels.available():  # the compiled backend's speed law: the sums in path order
        from nurbs_env.backend.compiled_timing import time_law

        compiled = time_law(problem.time_law, r.refined_u, r.refined_joints)
        torch.testing.assert_close(compiled.duration, r.terms["time"], rtol=1e-14, atol=0)
        assert torch.equal(compiled.details(problem.robot)["times"], r.refined_times)
    assert r.trajectory_times is None
    assert problem.time_law.name == "speed"


def test_gravity_beyond_a_torque_limit_is_an_infinite_time(smooth_paths, robot, backend):
    u, q = smooth_paths
    traj = backend.topp(u, q[:1], V, A, torch.full((6,), 1.0, dtype=torch.float64), robot)
    assert not bool(traj.feasible[0]) and float(traj.duration[0]) == float("inf")


def test_scenario_time_law_settings_validate_and_round_trip():
    base = PathProblem("paper-free").scenario
    with pytest.raises(ScenarioError, match="time_law"):
        dataclasses.replace(base, time_law="fast")
    with pytest.raises(ScenarioError, match="torque_limits"):
        dataclasses.replace(base, torque_limits=(1.0, 1.0, 1.0, 1.0, 1.0, 0.0))
    s = dataclasses.replace(base, time_law="topp", torque_limits=tuple(TAU.tolist()))
    assert loads(to_toml(s)) == s
    law = TimeLaw.from_scenario(s, kr15(), V)
    assert torch.equal(law.acceleration_limits, A) and torch.equal(law.torque_limits, TAU)
    with pytest.raises(ValueError, match="time_law"):
        TimeLaw("fast", V)
