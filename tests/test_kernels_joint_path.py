"""The compiled joint path (nurbs_env.kernels.wrist_ik / curve_points / joint_tracking) against the torch path.

Both paths give the same refined rows (u, counts, sample positions, self-motions) and verdicts. Joints agree to
1e-12 rad, except joints 4 and 6 near the wrist pole, where the closed form itself determines them only to about
eps / |sin q5|: one-ulp differences between torch's and libm's sin/cos/atan2 show there, and both sides are
equally right. That deviation is exactly the conditioning: the tests bound |dq4| and |dq6| by 1e-12 + 1e-14 /
|sin q5| (i.e. |dq| |sin q5| <= 1e-14 + 1e-12 |sin q5|), while the wrist rotation they give agrees to 1e-11 (q4 + q6,
or q4 - q6 past q5 = pi/2) and the flange pose from FK at the two paths' joints to 1e-12.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import torch

from nurbs_env import PathProblem, kernels
from nurbs_env.backend import joint_tables
from nurbs_env.joint_path import closed_form, robot_mdh
from nurbs_env.robots import kr15
from nurbs_env.robots.analytic_ik import branch_solution, ik_candidates
from nurbs_env.rotations import matrix_to_quaternion
from nurbs_env.scenarios import random_scenario
from nurbs_env.scenarios.random import DIFFICULTIES

pytestmark = pytest.mark.skipif(not kernels.available(), reason="numba is not installed")

TOL = 1e-12


def _angle_gap(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    return torch.remainder(a - b + math.pi, 2 * math.pi) - math.pi


def _wrist_tolerance(q: torch.Tensor) -> torch.Tensor:
    """(...,) the agreement expected of q4 and q6: 1e-12 plus the closed form's conditioning eps / |sin q5|
    (an exactly singular point takes q4 from a neighbour within 1e-7 in u, hence the floor)."""
    return TOL + 1e-14 / torch.sin(q[..., 4]).abs().clamp_min(1e-6)


def _assert_joints_equal(got: torch.Tensor, want: torch.Tensor) -> float:
    """Joints (..., 6) equal as the module docstring says; returns the worst difference of joints 1-3 and 5."""
    d = (got - want).abs()
    arm = float(d[..., [0, 1, 2, 4]].max())
    assert arm <= TOL, arm
    tol = _wrist_tolerance(want)
    assert bool((d[..., 3] <= tol).all() and (d[..., 5] <= tol).all()), float(d[..., [3, 5]].max())
    cos5 = torch.cos(want[..., 4])
    combined = torch.where(cos5 >= 0, got[..., 3] + got[..., 5] - want[..., 3] - want[..., 5],
                           got[..., 3] - got[..., 5] - want[..., 3] + want[..., 5])
    assert float(combined.abs().max()) <= 1e-11, float(combined.abs().max())
    return arm


@pytest.fixture(scope="module")
def robot():
    return kr15()


def _poses(robot, q: torch.Tensor) -> torch.Tensor:
    T = robot.fk(q)
    return torch.cat([T[:, :3, 3], matrix_to_quaternion(T[:, :3, :3])], -1)


def test_closed_form_equals_torch_on_every_branch_and_singular_wrists(robot):
    gen = torch.Generator().manual_seed(3)
    q = (torch.rand(3000, 6, generator=gen, dtype=torch.float64) * 2 - 1) * 3.0
    q[:300, 4] = 0.0  # exactly singular wrists (|sin q5| ~ 1e-16 after FK)
    q[300:400, 4] = math.pi
    q[400:700, 4] = 1e-8 * torch.randn(300, generator=gen, dtype=torch.float64)  # at the band's edge (1.5e-8)
    q[700:1000, 4] = 1e-5 * torch.randn(300, generator=gen, dtype=torch.float64)  # near the pole
    poses = _poses(robot, q)
    q_ref = q + 0.2 * torch.randn(q.shape, generator=gen, dtype=torch.float64)
    mdh = robot_mdh(robot)
    worst = 0.0
    for branch in [*range(8), None]:
        got = joint_tables.closed_form(mdh, robot.joint_limits, branch)(poses, q_ref)  # the kernel (CPU float64)
        want = closed_form(mdh, robot.joint_limits, branch)(poses, q_ref)  # torch, whatever the switch
        assert got.shape == want.shape == (3000, 6)
        # angles wrapped to [-pi, pi] may land on the other end at +-pi
        gap = _angle_gap(got, want)
        band = slice(400, 700)  # in the band's edge the singular test itself may go either way
        outside = torch.ones(3000, dtype=torch.bool)
        outside[band] = False
        worst = max(worst, _assert_joints_equal(want[outside] + gap[outside], want[outside]))
        # in the band: the arm joints and q5 agree; the pose is reproduced by both
        assert float(gap[band][:, [0, 1, 2, 4]].abs().max()) <= TOL
        if branch is not None:
            fk_got, fk_want = robot.fk(got[band]), robot.fk(want[band])
            assert float((fk_got - fk_want).abs().max()) <= 1e-7  # both within |sin q5| <= tol of the pose
    print(f"\nclosed form kernel vs torch, 9 x 3,000 poses: arm joints and q5 worst {worst:.1e} rad")



def test_closed_form_trigonometry_is_that_of_its_joints(robot):
    """branch_solve_trig's (cos, sin) of each joint equal those of the joints it returns (bit for bit the same
    joints as branch_solve) to a few ulps, on every branch, singular and near-singular wrists included;
    the flange pose from them (frames_trig) equals FK at the joints."""
    from numba import njit

    from nurbs_env.backend.joint_tables import arm_tables as _arm
    from nurbs_env.kernels.forward_kinematics import flange_pose, frames, frames_trig
    from nurbs_env.kernels.wrist_ik import branch_solve, branch_solve_trig

    @njit
    def solve(poses, refs, g, branch, tol, rot, trans, flange):
        K = poses.shape[0]
        q, q2, trig = np.empty((K, 6)), np.empty((K, 6)), np.empty((K, 6, 2))
        fk, fk_trig = np.empty((K, 4, 4)), np.empty((K, 4, 4))
        R, p = np.empty((7, 3, 3)), np.empty((7, 3))
        shoulder, elbow = -1.0 if branch // 4 else 1.0, -1.0 if (branch // 2) % 2 else 1.0
        for k in range(K):
            branch_solve(poses[k], g, shoulder, elbow, branch % 2, refs[k, 0], refs[k, 3], tol, q2[k])
            branch_solve_trig(poses[k], g, shoulder, elbow, branch % 2, refs[k, 0], refs[k, 3], tol, q[k], trig[k])
            frames(rot, trans, q[k], R, p)
            flange_pose(R, p, flange, fk[k])
            frames_trig(rot, trans, trig[k], R, p)
            flange_pose(R, p, flange, fk_trig[k])
        return q, q2, trig, fk, fk_trig

    gen = torch.Generator().manual_seed(11)
    q = (torch.rand(2000, 6, generator=gen, dtype=torch.float64) * 2 - 1) * 3.0
    q[:200, 4] = 0.0  # singular wrists
    q[200:300, 4] = 1e-9 * torch.randn(100, generator=gen, dtype=torch.float64)
    q[300:400, 4] = math.pi
    q[400:500, 1], q[400:500, 2] = -math.pi / 2, 0.0  # an arm upright
    poses = _poses(robot, q).numpy()
    refs = (q + 0.3 * torch.randn(q.shape, generator=gen, dtype=torch.float64)).numpy()
    arm = _arm(robot)
    tol = math.sqrt(float(np.finfo(np.float64).eps))
    for branch in range(8):
        got, plain, trig, fk, fk_trig = solve(poses, refs, arm["geometry"], branch, tol, arm["rot"], arm["trans"],
                                              arm["flange"])
        assert np.array_equal(got, plain)
        assert float(np.abs(trig[..., 0] - np.cos(got)).max()) <= 4e-15
        assert float(np.abs(trig[..., 1] - np.sin(got)).max()) <= 4e-15
        assert float(np.abs(fk_trig - fk).max()) <= 1e-14


def _knot_vectors() -> list[np.ndarray]:
    """The paper's knots, a random non-uniform clamped vector and one with an interior knot of multiplicity p
    (empty spans, a corner)."""
    from nurbs_env.nurbs import DEGREE

    p = DEGREE
    inner = np.sort(np.random.default_rng(6).uniform(0.0, 1.0, 9))
    return [PathProblem("paper-free")._nurbs.knots.numpy(),
            np.concatenate([np.zeros(p + 1), inner, np.ones(p + 1)]),
            np.concatenate([np.zeros(p + 1), [0.3], np.full(p, 0.5), [0.8], np.ones(p + 1)])]


def test_span_polynomials_equal_the_cox_de_boor_curve_and_scipy():
    """span_pose (the per-path span polynomials, Horner) equals curve_pose (Cox-de Boor) and the rational curve by
    scipy's BSpline (independent) to 4e-15 of the control net's scale (curve_pose itself: 1e-15), at random
    parameters, at every knot and at the ends; basis_pose from a precomputed basis equals curve_pose bit for bit."""
    from numba import njit
    from scipy.interpolate import BSpline

    from nurbs_env.kernels.curve_points import (basis_functions, basis_pose, curve_pose, knot_span, span_coefficients,
                                                span_polynomials, span_pose)
    from nurbs_env.nurbs import DEGREE

    @njit
    def evaluate(cps, ws, knots, p, us):
        B, m, D = cps.shape
        basis = np.empty((m - p, p + 1, p + 1))
        centres = np.empty((m - p, 2))
        coef = np.empty((m - p, p + 1, D + 1))
        span_polynomials(knots, p, basis, centres)
        scratch = np.empty((3, p + 1))
        shape = (B, us.shape[0], D)
        by_span, by_basis, by_cdb = np.empty(shape), np.empty(shape), np.empty(shape)
        for b in range(B):
            span_coefficients(cps[b], ws[b], basis, p, coef)
            for k in range(us.shape[0]):
                span_pose(coef, centres, knots, p, us[k], by_span[b, k])
                curve_pose(cps[b], ws[b], knots, p, us[k], by_cdb[b, k], scratch)
                span = knot_span(knots, us[k], p, m)
                basis_functions(knots, p, span, us[k], scratch)
                basis_pose(cps[b], ws[b], p, span, scratch[0], by_basis[b, k])
        return by_span, by_basis, by_cdb

    gen = np.random.default_rng(12)
    for knots in _knot_vectors():
        m = knots.shape[0] - DEGREE - 1
        cps = gen.uniform(-1.5, 1.5, (6, m, 7))  # positions [m]; quaternions in one hemisphere (as poses)
        cps[..., 3] = gen.uniform(0.5, 1.5, (6, m))
        cps[..., 3:] /= np.linalg.norm(cps[..., 3:], axis=-1, keepdims=True)
        ws = gen.uniform(1.0, 10.0, (6, m))
        us = np.concatenate([gen.uniform(0.0, 1.0, 500), np.unique(knots)])
        by_span, by_basis, by_cdb = evaluate(cps, ws, knots, DEGREE, us)
        assert np.array_equal(by_basis, by_cdb)
        scale = 1.5
        assert float(np.abs(by_span - by_cdb).max()) <= 4e-15 * scale
        for b in range(cps.shape[0]):  # the rational curve [w P](u) / w(u), its quaternion normalised
            ref = BSpline(knots, cps[b] * ws[b][:, None], DEGREE)(us) / BSpline(knots, ws[b], DEGREE)(us)[:, None]
            ref[:, 3:] /= np.linalg.norm(ref[:, 3:], axis=1, keepdims=True)
            assert float(np.abs(by_span[b] - ref).max()) <= 4e-15 * scale
            assert float(np.abs(by_cdb[b] - ref).max()) <= 1e-15 * scale


def test_span_polynomials_are_the_basis_functions():
    """On every non-empty span the polynomials reproduce each basis function (Cox-de Boor at the same u) to
    1e-15 and sum to 1 (partition of unity); empty spans hold zeros."""
    from numba import njit

    from nurbs_env.kernels.curve_points import basis_functions, span_polynomials
    from nurbs_env.nurbs import DEGREE

    @njit
    def check(knots, p, fractions):
        m = knots.shape[0] - p - 1
        basis = np.empty((m - p, p + 1, p + 1))
        centres = np.empty((m - p, 2))
        span_polynomials(knots, p, basis, centres)
        scratch = np.empty((3, p + 1))
        worst, unity = 0.0, 0.0
        for s in range(m - p):
            i = s + p
            if not knots[i + 1] > knots[i]:
                worst = max(worst, np.abs(basis[s]).max())
                continue
            for f in fractions:
                u = knots[i] + f * (knots[i + 1] - knots[i])
                basis_functions(knots, p, i, u, scratch)
                x = (u - centres[s, 0]) * centres[s, 1]
                total = 0.0
                for j in range(p + 1):
                    v = 0.0
                    for k in range(p, -1, -1):
                        v = v * x + basis[s, k, j]
                    total += v
                    worst = max(worst, abs(v - scratch[0, j]))
                unity = max(unity, abs(total - 1.0))
        return worst, unity

    for knots in _knot_vectors():
        worst, unity = check(knots, DEGREE, np.linspace(0.0, 1.0, 41))
        assert worst <= 1e-15 and unity <= 1e-15, (worst, unity)


def _stage(problem: PathProblem, w: torch.Tensor):
    weights = problem.check_weights(w)
    return problem.joint_path(weights, problem.curve(weights))


def _compare(problem: PathProblem, w: np.ndarray) -> dict:
    (a, pa) = _stage(problem, w)
    with kernels.enabled(False):
        (b, pb) = _stage(problem, w)
    ra, rb = a.refined, b.refined
    assert torch.equal(ra.count, rb.count)
    assert ra.u.shape == rb.u.shape and ra.joints.shape == rb.joints.shape
    assert float((ra.u - rb.u).abs().max()) <= 1e-15
    assert torch.equal(ra.sample_index, rb.sample_index)
    assert torch.equal(ra.self_motion, rb.self_motion)
    assert float((ra.positions - rb.positions).abs().max()) <= 1e-13
    assert float((pa - pb).abs().max()) <= 1e-13
    worst = _assert_joints_equal(ra.joints, rb.joints)
    _assert_joints_equal(a.joints, b.joints)
    # the joints' deviation is the conditioning: the flange pose at both paths' joints is the same
    robot = problem.robot
    fk_a, fk_b = robot.fk(ra.joints.reshape(-1, 6)), robot.fk(rb.joints.reshape(-1, 6))
    fk = float((fk_a - fk_b).abs().max())
    assert fk <= 1e-12, fk
    conditioned = float(((ra.joints - rb.joints)[..., [3, 5]].abs() * torch.sin(rb.joints[..., 4:5]).abs()).max())
    assert torch.equal(a.converged, b.converged) and torch.equal(a.iterations, b.iterations)
    assert torch.equal(a.within_limits, b.within_limits)
    # the largest step: within the tolerance of the joints of the row
    jump_tol = 2 * _wrist_tolerance(rb.joints).amax(-1)
    assert bool(((a.max_jump - b.max_jump).abs() <= jump_tol).all())
    return dict(rows=len(w), arm=worst, wrist=float((ra.joints - rb.joints).abs().max()),
                points=int(ra.count.sum()), self_motions=int(ra.self_motion.sum()), conditioned=conditioned, fk=fk)


def _report(label: str, stats: dict) -> dict:
    print(f"\n{label}: {stats['rows']} paths, {stats['points']} refined points, {stats['self_motions']} self-motions "
          f"identical; joints 1-3, 5 worst {stats['arm']:.1e} rad, joints 4, 6 worst {stats['wrist']:.1e} rad "
          f"(|dq| |sin q5| {stats['conditioned']:.1e}), flange poses {stats['fk']:.1e}")
    return stats


def test_refined_joint_path_equals_torch_on_the_paper_scenarios():
    rng = np.random.default_rng(21)
    _report("paper-free", _compare(PathProblem("paper-free"), rng.uniform(1.0, 10.0, (100, 16))))
    _report("paper-obstacle", _compare(PathProblem("paper-obstacle"), rng.uniform(1.0, 10.0, (30, 16))))
    # the extremes' golden-section searches and the wrap run where a joint comes near its range
    w = np.concatenate([np.full((1, 16), 1.0), np.full((1, 16), 10.0), rng.choice([1.0, 10.0], (8, 16))])
    _report("paper-free, corner weights", _compare(PathProblem("paper-free"), w))


def _random_problems(robot):
    free = [random_scenario(seed, robot, n_obstacles=0) for seed in (1, 2)]
    n_obstacles, config = DIFFICULTIES["medium"]
    medium = random_scenario(3, robot, n_obstacles=n_obstacles, config=config)
    # via point 3 on another shoulder or elbow: no shared branch, the closed form takes the nearest solution
    via = torch.tensor(free[0].via_joints, dtype=torch.float64)
    cand, valid = ik_candidates(robot.fk(via), robot_mdh(robot), via)
    other = next(k for k in range(8)
                 if bool(valid[3, k]) and float(_angle_gap(cand[3, k, :3], via[3, :3]).abs().max()) > 0.1)
    via[3] = cand[3, other]
    mixed = dataclasses.replace(free[0], name="mixed-branches", via_joints=tuple(map(tuple, via.tolist())),
                                via_poses=None, witness=None)
    n_obstacles, config = DIFFICULTIES["hard"]
    hard = random_scenario(4, robot, n_obstacles=n_obstacles, config=config)
    return [("random-1 free", free[0]), ("random-2 free", free[1]), ("random-3 medium", medium),
            ("random-4 hard", hard), ("random-1, mixed branches", mixed)]


def test_refined_joint_path_equals_torch_on_random_scenarios(robot):
    rng = np.random.default_rng(5)
    branches = []
    for label, scenario in _random_problems(robot):
        problem = PathProblem(scenario)
        branches.append(problem._branch)
        lo, hi = problem.bounds
        w = rng.uniform(lo, hi, (25, 16))
        _report(label, _compare(problem, w))
        if scenario.obstacles:  # the verdicts downstream of the joint path: the same collision counts
            a = problem.evaluate(w)
            with kernels.enabled(False):
                b = problem.evaluate(w)
            assert torch.equal(a.collisions, b.collisions) and torch.equal(a.ik_converged, b.ik_converged)
            assert float(((a.fitness - b.fitness).abs() / b.fitness).max()) <= 1e-9
    assert branches[-1] is None and all(b is not None for b in branches[:-1])


def test_self_motions_at_the_wrist_pole_equal_torch():
    """A constructed curve with a corner exactly at the wrist pole (q5 = 0): a knot of multiplicity p makes the
    degree-p curve pass through one control point's pose, arriving tilted one way and leaving tilted another; a
    singular via point there gives the grid its arrival and departure entries, whose q4 (from the two sides)
    differ, so the row holds a self-motion segment: the kernel's branch that the scenarios never reach, against the
    torch path on the same curve."""
    from nurbs_env.backend.joint_tables import compiled_joint_path
    from nurbs_env.backend.reference import unit_quaternions as _unit_quaternions
    from nurbs_env.joint_path import Curves, TrackingGrid, refined_joint_path
    from nurbs_env.nurbs import DEGREE, bspline_basis

    problem = PathProblem("paper-free")
    robot = problem.robot
    knots = torch.tensor([0.0] * (DEGREE + 1) + [0.5] * DEGREE + [1.0] * (DEGREE + 1), dtype=torch.float64)
    m = knots.shape[0] - DEGREE - 1  # control points; the curve at u = 0.5 is control point DEGREE's pose
    wrist = torch.tensor([[0.0, 0.4, 0.0], [0.0, 0.0, 0.0], [1.5, 0.4, -1.5], [-1.0, 0.5, 1.0]],
                         dtype=torch.float64)  # (q4, q5, q6): tilted along q4 = 0, the pole, along 1.5, along -1
    q = problem.via_joints[2].expand(4, 6).clone()
    q[:, 3:] = wrist
    poses = _poses(robot, q)
    poses[:, 3:] *= torch.sign((poses[:, 3:] * poses[1, 3:]).sum(-1, keepdim=True))  # one quaternion hemisphere
    cp = torch.empty(2, m, 7, dtype=torch.float64)
    for row, after in enumerate((2, 3)):
        cp[row, :DEGREE], cp[row, DEGREE], cp[row, DEGREE + 1:] = poses[0], poses[1], poses[after]
    w = torch.ones(2, m, dtype=torch.float64)
    u_via = torch.tensor([0.0, 0.5, 1.0], dtype=torch.float64)
    via = q[:3]
    grid = TrackingGrid.build(problem._nurbs.u, u_via, torch.tensor([False, True, False]), 10.0 * math.sqrt(2.0**-52))
    a, pa = compiled_joint_path(robot, Curves(cp, w, knots, DEGREE), grid, u_via, via, branch=problem._branch)

    def pose_at(rows, u):
        basis = bspline_basis(knots, u, DEGREE, 0)[0] * w[rows]  # (K, m)
        return _unit_quaternions(torch.einsum("km,kmd->kd", basis, cp[rows]) / basis.sum(-1, keepdim=True))

    with kernels.enabled(False):
        n0 = grid.u.shape[0]
        grid_poses = pose_at(torch.arange(2).repeat_interleave(n0), grid.u.repeat(2)).reshape(2, n0, 7)
        b, pb = refined_joint_path(robot, pose_at, grid, grid_poses, u_via, via, branch=problem._branch)
    ra, rb = a.refined, b.refined
    assert torch.equal(ra.count, rb.count) and torch.equal(ra.sample_index, rb.sample_index)
    assert torch.equal(ra.self_motion, rb.self_motion)
    assert bool(ra.self_motion.any(-1).all())  # each row stops at the pole and turns its wrist there
    assert float((ra.u - rb.u).abs().max()) <= 1e-15 and float((pa - pb).abs().max()) <= 1e-13
    worst = _assert_joints_equal(ra.joints, rb.joints)
    assert float((robot.fk(ra.joints.reshape(-1, 6)) - robot.fk(rb.joints.reshape(-1, 6))).abs().max()) <= 1e-12
    assert torch.equal(a.within_limits, b.within_limits) and torch.equal(a.converged, b.converged)
    assert bool(((a.max_jump - b.max_jump).abs() <= 1e-12).all())
    print(f"\nconstructed corner at the pole: {int(ra.self_motion.sum())} self-motions identical, joints 1-3, 5 worst "
          f"{worst:.1e} rad, joints 4, 6 worst {float((ra.joints - rb.joints).abs().max()):.1e} rad")


def test_evaluate_details_equal_torch():
    problem = PathProblem("paper-obstacle")
    w = np.random.default_rng(8).uniform(1.0, 10.0, (12, 16))
    a = problem.evaluate(w, details=True)
    with kernels.enabled(False):
        b = problem.evaluate(w, details=True)
    for f in dataclasses.fields(a):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, dict):
            assert x.keys() == y.keys()
            pairs = [(f"{f.name}.{k}", x[k], y[k]) for k in x]
        else:
            pairs = [(f.name, x, y)]
        for name, u, v in pairs:
            if not isinstance(u, torch.Tensor):
                continue
            assert u.shape == v.shape and u.dtype == v.dtype, name
            if name.endswith("joints"):
                _assert_joints_equal(u, v)
            elif name in ("joint_velocities", "joint_accelerations", "torques"):
                # differences over the shortest segments (beside the singular via points) amplify the wrist
                # joints' 1e-9 rad of conditioning
                assert float((u - v).abs().max()) <= 1e-4 * float(v.abs().max()), name
            elif u.is_floating_point():
                rel = float((u - v).abs().max()) / max(1.0, float(v.abs().max()))
                assert rel <= 1e-9, (name, rel)
            else:
                assert torch.equal(u, v), name
    assert torch.equal(a.collisions, b.collisions) and torch.equal(a.ik_converged, b.ik_converged)
    rel = float(((a.fitness - b.fitness).abs() / b.fitness).max())
    print(f"\nevaluate(details=True) kernel vs torch, paper-obstacle: fitness rel. diff worst {rel:.1e}")
    assert rel <= 1e-9


def test_float32_problems_track_in_float64_through_the_kernel():
    w = np.random.default_rng(2).uniform(1.0, 10.0, (6, 16))
    p32 = PathProblem("paper-free", dtype=torch.float32)
    a = p32.evaluate(w)
    with kernels.enabled(False):
        b = p32.evaluate(w)
    assert a.fitness.dtype == torch.float32
    assert torch.allclose(a.fitness, b.fitness, rtol=1e-6)
    assert torch.equal(a.ik_converged, b.ik_converged)


def test_rows_longer_than_the_first_capacity_and_samples_that_iterate(monkeypatch):
    """A batch run again with more room, and samples the kernel leaves to the iterative IK, give the same."""
    from nurbs_env.backend.joint_tables import compiled_joint_path
    from nurbs_env.joint_path import Curves
    from nurbs_env.nurbs import DEGREE

    problem = PathProblem("paper-free")
    weights = problem.check_weights(np.random.default_rng(4).uniform(1.0, 10.0, (5, 16)))
    cp = problem.curve(weights)
    args = (problem.robot, Curves(cp, weights, problem._nurbs.knots, DEGREE), problem._grid, problem.u_via,
            problem.via_joints)
    a, _ = compiled_joint_path(*args, branch=problem._branch)
    small, _ = compiled_joint_path(*args, branch=problem._branch, capacity=1)
    for x, y in zip(a.refined, small.refined):
        assert torch.equal(x, y)
    # a tolerance below rounding: the kernel decides no sample, all go through robot.ik from the tracked joints
    tight = dict(max_iterations=3, pos_tol=1e-18, rot_tol=1e-4)
    # (robot.ik itself for them: against 1e-18 an error of 0 or 1e-16 decides, i.e. the order of the rounding, and
    # the compiled fallback's differs; tests/test_kernels_damped_ik.py compares the two at real tolerances)
    monkeypatch.setattr(joint_tables, "KERNEL_IK_FALLBACK", False)
    b, poses = compiled_joint_path(*args, branch=problem._branch, **tight)
    ik = problem.robot.ik(poses, b.joints, **tight)
    assert torch.equal(b.converged, ik.converged) and torch.equal(b.iterations, ik.iterations)
    assert int((b.iterations == 3).sum()) > b.iterations.numel() // 2



def test_output_buffers_are_recycled_only_once_no_result_holds_them():
    """The kernel's outputs live in buffers kept for the next call: a result still held keeps its values (the next
    call takes new buffers), a result let go gives its buffers to the next call."""
    problem = PathProblem("paper-free")
    rng = np.random.default_rng(8)
    w1, w2 = (problem.check_weights(rng.uniform(1.0, 10.0, (7, 16))) for _ in range(2))
    a, pa = _stage(problem, w1)
    held = [t.clone() for t in (*a.refined, a.joints, a.converged, a.within_limits, a.max_jump, pa)]
    b, pb = _stage(problem, w2)
    for x, y in zip((*a.refined, a.joints, a.converged, a.within_limits, a.max_jump, pa), held):
        assert torch.equal(x, y)
    kept = joint_tables._SCRATCH.out[0]  # (the address range only: a reference here would keep it busy)
    start = kept.__array_interface__["data"][0]
    end = start + kept.nbytes
    del kept
    within = lambda t: start <= t.data_ptr() < end  # noqa: E731
    assert within(b.refined.joints) and not within(a.refined.joints)
    del a, b, pa, pb
    c, _ = _stage(problem, w1)
    assert within(c.refined.joints)  # the buffers of b, let go
    assert torch.equal(c.refined.joints, held[1]) and torch.equal(c.joints, held[6])


def _use_compiled_in_child(queue) -> None:
    from nurbs_env.kernels import use_kernels

    queue.put(use_kernels(torch.zeros(3, dtype=torch.float64)))


def test_a_forked_child_of_a_process_that_ran_the_parallel_kernel_takes_the_torch_path():
    """numba terminates a forked child that starts OpenMP threads its parent had running (seen: "Terminating:
    fork() called from a process already using GNU OpenMP"); such a child takes the torch path."""
    import multiprocessing

    from nurbs_env.kernels import use_kernels

    PathProblem("paper-free").evaluate(np.full((3, 16), 4.0))  # starts the parallel threads here
    assert use_kernels(torch.zeros(3, dtype=torch.float64))
    ctx = multiprocessing.get_context("fork")
    queue = ctx.Queue()
    child = ctx.Process(target=_use_compiled_in_child, args=(queue,))
    child.start()
    try:
        in_child = queue.get(timeout=60)
    finally:
        child.join(timeout=30)
        if child.exitcode is None:
            child.kill()
    assert child.exitcode == 0 and in_child is False
