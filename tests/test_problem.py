"""PathProblem: the paper's cost for batches of weight vectors, against independent references."""

from __future__ import annotations

import dataclasses
import math
import os
from pathlib import Path

import numpy as np
import pytest
import torch

from nurbs_env import PathProblem, scenarios
from nurbs_env.problem import PathResult
from nurbs_env.robots import kr15
from nurbs_env.robots.kr15 import PAPER_VIA_JOINTS
from nurbs_env.rotations import matrix_to_quaternion

@pytest.fixture(scope="module")
def free() -> PathProblem:
    return PathProblem("paper-free")


@pytest.fixture(scope="module")
def obstacle() -> PathProblem:
    return PathProblem("paper-obstacle")


@pytest.fixture(scope="module")
def obstacle_sweep(obstacle):
    """10,000 random weight vectors and the box corners, evaluated once on paper-obstacle."""
    w = np.concatenate([_random_weights(10_000, seed=6), _corners()])
    return w, obstacle.evaluate(w)


def _random_weights(n: int, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).uniform(1.0, 10.0, (n, 16))


def _corners() -> np.ndarray:
    alternating = np.tile([1.0, 10.0], 8)
    return np.stack([np.ones(16), np.full(16, 10.0), alternating, alternating[::-1]])


# ---------------------------------------------------------------------------- via points and bound


def test_via_poses_are_fk_of_the_paper_joints(free):
    q = torch.tensor(PAPER_VIA_JOINTS, dtype=torch.float64)
    T = kr15().fk(q)
    quat = matrix_to_quaternion(T[:, :3, :3])
    assert torch.allclose(free.via_poses[:, :3], T[:, :3, 3], atol=1e-12)
    # same rotation up to the sign chosen for continuity, and consecutive quaternions in one hemisphere
    assert torch.allclose((free.via_poses[:, 3:] * quat).sum(-1).abs(), torch.ones(7, dtype=torch.float64), atol=1e-12)
    assert bool(((free.via_poses[1:, 3:] * free.via_poses[:-1, 3:]).sum(-1) > 0).all())


def test_fitness_bound_matches_the_paper_via_points(free):
    chord = (free.via_poses[1:, :3] - free.via_poses[:-1, :3]).norm(dim=-1).sum().item()
    assert chord == pytest.approx(4.95, abs=0.01)
    assert free.fitness_bound() == pytest.approx(1.0 / (1.0 + 4.95 + 6.72 + 1.73), abs=2e-4)
    assert free.fitness_bound() < 0.07


def test_no_weight_vector_exceeds_the_fitness_bound(free):
    w = np.concatenate([_random_weights(500, seed=1), _corners()])
    r = free.evaluate(w)
    assert float(r.fitness.max()) <= free.fitness_bound()


# ---------------------------------------------------------------------------- the curve


def test_curve_fits_via_poses_tangents_and_end_curvatures(free):
    from nurbs_env.nurbs import bspline_basis, evaluate

    w = torch.as_tensor(_random_weights(8, seed=2))
    r = free.evaluate(w, details=True)
    basis = bspline_basis(r.knots, free._nurbs.u_via, 4, 2)  # (3, K, 16)
    c = evaluate(r.control_points, w, basis)
    K = free.via_poses.shape[0]
    assert torch.allclose(c.points, free.via_poses.expand(8, K, 7), atol=1e-8)
    assert torch.allclose(c.first, free._nurbs.tangents.expand(8, K, 7), atol=1e-8 * free._nurbs.tangents.abs().max())
    assert c.second[:, [0, -1]].abs().max() < 1e-7


def test_sampled_path_equals_geomdl_rational_curve(free):
    from geomdl import NURBS

    from nurbs_env.nurbs import evaluate

    w = _random_weights(3, seed=3)
    r = free.evaluate(w, details=True)
    knots = r.knots.tolist()
    for b in range(3):
        curve = NURBS.Curve()
        curve.degree = 4
        cp = r.control_points[b].numpy()
        curve.ctrlptsw = [list(np.append(p * wi, wi)) for p, wi in zip(cp, w[b])]
        curve.knotvector = knots
        ref = np.array([curve.evaluate_single(float(u)) for u in r.u])  # (n, 7)
        assert np.allclose(r.poses[b, :, :3].numpy(), ref[:, :3], atol=1e-9)
        quat = ref[:, 3:] / np.linalg.norm(ref[:, 3:], axis=1, keepdims=True)
        assert np.allclose(r.poses[b, :, 3:].numpy(), quat, atol=1e-9)
        # first and second u-derivatives of the same curve, ours from the problem's precomputed basis
        ours = evaluate(r.control_points[b : b + 1], torch.as_tensor(w[b : b + 1]), free._nurbs.basis)
        derivs = np.array([curve.derivatives(float(u), order=2) for u in r.u])  # (n, 3, 7)
        scale = np.abs(derivs).max(axis=(0, 2))  # (3,)
        assert np.abs(ours.first[0].numpy() - derivs[:, 1]).max() < 1e-9 * scale[1]
        assert np.abs(ours.second[0].numpy() - derivs[:, 2]).max() < 1e-8 * scale[2]


def test_path_depends_only_on_weight_ratios(free, backend):
    w = _random_weights(5, seed=4) / 10.0 * 3.0 + 0.7  # in [1, 3.7]
    a, b = free.evaluate(w), free.evaluate(w * 2.7)
    assert torch.allclose(a.cost, b.cost, rtol=1e-9)
    assert torch.equal(a.ik_converged, b.ik_converged)


# ---------------------------------------------------------------------------- batch, purity, robustness


def test_batch_equals_per_item_loop_and_is_deterministic(obstacle, backend):
    w = np.concatenate([_random_weights(6, seed=5), _corners()[:2]])
    batch = obstacle.evaluate(w)
    again = obstacle.evaluate(w)
    assert torch.equal(batch.cost, again.cost) and torch.equal(batch.clearance, again.clearance)
    for i in range(len(w)):
        one = obstacle.evaluate(w[i])
        assert one.cost.shape == (1,)
        assert torch.allclose(one.cost, batch.cost[i : i + 1], rtol=1e-10)
        assert int(one.collisions) == int(batch.collisions[i])
        assert torch.allclose(one.clearance, batch.clearance[i : i + 1], atol=1e-7)


def test_evaluation_does_not_depend_on_the_thread_count(obstacle):
    """A seed fixes a study's results on any machine: the evaluation is the same to the bit on 1 and 2
    threads (the kernels work row by row; the SB3 networks are not, hence SB3Optimizer's torch_threads=1)."""
    w = _random_weights(512, seed=12)
    threads = torch.get_num_threads()
    try:
        results = []
        for t in (1, 2):
            torch.set_num_threads(t)
            results.append(obstacle.evaluate(w))
    finally:
        torch.set_num_threads(threads)
    one, two = results
    for key in ("cost", "fitness", "clearance", "collisions", "ik_converged"):
        assert torch.equal(getattr(one, key), getattr(two, key)), key
    assert bool((one.collisions > 0).any()) and bool((one.collisions == 0).any())  # both kinds of rows


def test_no_nan_over_many_random_weights_and_corners(obstacle, obstacle_sweep):
    _, r = obstacle_sweep
    for name, value in [("cost", r.cost), ("fitness", r.fitness), *r.terms.items()]:
        assert bool(torch.isfinite(value).all()), name
    assert bool(((r.fitness > 0) & (r.fitness <= obstacle.fitness_bound())).all())


def test_cost_is_the_sum_of_the_paper_terms(obstacle, backend):
    r = obstacle.evaluate(_random_weights(50, seed=7))
    n = obstacle.n_samples
    assert torch.allclose(r.cost, sum(r.terms.values()))
    assert torch.allclose(r.fitness, 1.0 / (1.0 + r.cost))
    assert torch.equal(r.terms["obstacle"], 1000.0 * n * r.collisions.double())
    expected_fs = torch.where(r.ik_converged, 0.0, 10.0 * n * obstacle.scenario.ik.max_iterations).double()
    assert torch.equal(r.terms["singularity"], expected_fs)


def test_details_are_consistent(free, backend):
    r = free.evaluate(_random_weights(4, seed=8), details=True)
    B, n = 4, free.n_samples
    assert r.poses.shape == (B, n, 7) and r.joints.shape == (B, n, 6) and r.torques.shape == (B, n, 6)
    assert r.control_points.shape == (B, 16, 7) and r.knots.shape == (21,) and r.u.shape == (n,)
    assert torch.allclose(r.times[:, 0], torch.zeros(B, dtype=torch.float64))
    assert torch.allclose(r.times[:, -1], r.terms["time"])
    # joints reproduce the sampled poses
    T = free.robot.fk(r.joints)
    assert (T[..., :3, 3] - r.poses[..., :3]).norm(dim=-1).max() < 1e-5
    # the samples are points of the refined path, which the cost terms are summed over
    rows = torch.arange(B)[:, None]
    idx = r.refined_sample_index
    assert torch.equal(r.refined_u[rows, idx], r.u.expand(B, n)) and torch.equal(r.refined_joints[rows, idx], r.joints)
    assert torch.equal(r.refined_times[rows, idx], r.times)
    q, t = r.refined_joints, r.refined_times
    # no joint exceeds its speed limit on any refined segment; the bottleneck joint is at its limit
    dt = (t[:, 1:] - t[:, :-1])[..., None]
    moving = dt[..., 0] > 1e-6  # (time stamps are cumulative sums: shorter segments lose the ratio to rounding)
    speed = (q[:, 1:] - q[:, :-1]).abs() / dt.clamp_min(1e-300) / free.robot.velocity_limits
    assert speed[moving].max() <= 1.0 + 1e-9
    assert torch.allclose(speed.amax(-1)[moving], torch.ones_like(speed.amax(-1)[moving]))
    # the joint path is inside the ranges
    lo, hi = free.robot.joint_limits
    assert bool(((q >= lo - 1e-9) & (q <= hi + 1e-9)).all())
    # f_q is the refined path's joint travel; f_dis its length, a little above the samples' polyline
    assert torch.allclose(r.terms["joint_distance"], (q[:, 1:] - q[:, :-1]).abs().sum((1, 2)))
    seg = (r.poses[:, 1:, :3] - r.poses[:, :-1, :3]).norm(dim=-1).sum(1)
    assert bool((r.terms["cartesian_distance"] >= seg - 1e-12).all())
    assert bool((r.terms["cartesian_distance"] <= seg * (1 + 1e-3)).all())
    assert bool(torch.isfinite(r.torques).all())
    assert torch.allclose(r.torques, free.robot.rnea(r.joints, r.joint_velocities, r.joint_accelerations))


def test_joint_velocities_respect_the_speed_limits_and_torques_match_rnea(free):
    r = free.evaluate(_random_weights(20, seed=9), details=True)
    assert (r.joint_velocities.abs() / free.robot.velocity_limits).max() <= 1.0 + 1e-9
    # at a sample the velocity lies between the refined path's segment velocities beside it
    q, t, idx = r.refined_joints, r.refined_times, r.refined_sample_index
    rows = torch.arange(q.shape[0])[:, None]
    dt = (t[:, 1:] - t[:, :-1])[..., None].clamp_min(1e-9)
    seg = (q[:, 1:] - q[:, :-1]) / dt  # (B, m-1, 6)
    inner = idx[:, 1:-1]
    before, after = seg[rows, inner - 1], seg[rows, inner]
    mid = r.joint_velocities[:, 1:-1]
    assert bool(((mid >= torch.minimum(before, after) - 1e-9) & (mid <= torch.maximum(before, after) + 1e-9)).all())
    assert torch.allclose(r.joint_velocities[:, 0], seg[:, 0])
    assert torch.allclose(r.joint_velocities[:, -1], seg[rows[:, 0], idx[:, -1] - 1])
    assert torch.allclose(r.torques, free.robot.rnea(r.joints, r.joint_velocities, r.joint_accelerations))


def test_acceleration_limits_bound_the_torques(free):
    """The time-optimal law under acceleration limits gives torques of the order of gravity's; the
    speed law's velocity steps give kN m spikes (the legacy forward-backward pass with
    ``acceleration_limits`` under ``time_law = "speed"`` drops the q''(s) s'^2 term at the polyline's
    corners and does not bound them either)."""
    acc = (5.0, 5.0, 5.0, 10.0, 10.0, 10.0)
    p = PathProblem(dataclasses.replace(free.scenario, acceleration_limits=acc, time_law="topp"))
    w = _random_weights(5, seed=17)
    limited, speed_only = p.evaluate(w, details=True), free.evaluate(w, details=True)
    assert limited.torques.abs().max() < speed_only.torques.abs().max()
    assert limited.torques.abs().max() < 3 * free.robot.gravity_torques(limited.joints).abs().max()


# ---------------------------------------------------------------------------- obstacle scenario


def test_paper_obstacle_all_ones_collides_and_some_path_is_free(obstacle, obstacle_sweep):
    ones = obstacle.evaluate(np.ones(16))
    assert int(ones.collisions) > 0 and float(ones.clearance) < 0
    weights, sweep = obstacle_sweep
    ok = ((sweep.collisions == 0) & sweep.ik_converged).nonzero().flatten()
    assert ok.numel() > 0, "no collision-free weight vector among 10,000 random ones"
    w = weights[int(ok[0])]
    r = obstacle.evaluate(w)
    assert int(r.collisions) == 0 and float(r.clearance) > 0
    # the free path stays free when rechecked at 2,000 samples
    fine = PathProblem(dataclasses.replace(obstacle.scenario, n_samples=2000))
    assert int(fine.evaluate(w).collisions) == 0


def test_free_fraction_on_paper_obstacle_is_small_but_nonzero(obstacle_sweep):
    _, r = obstacle_sweep
    frac = float((r.collisions == 0).double().mean())
    assert 0.001 < frac < 0.1


def test_swept_check_agrees_with_a_dense_recheck(obstacle, obstacle_sweep):
    """Grazing paths: no collision seen at 2,000 samples slips through the 100-sample check (which
    checks the joint-space motion between its samples), the verdicts mostly agree, and free paths'
    clearances agree to a few millimetres."""
    weights, r = obstacle_sweep
    near = (r.clearance > -0.02).nonzero().flatten()[:40]  # grazing paths, free or barely colliding
    assert near.numel() >= 10
    w = weights[near.numpy()]
    coarse = obstacle.evaluate(w)
    fine = PathProblem(dataclasses.replace(obstacle.scenario, n_samples=2000)).evaluate(w)
    assert bool((coarse.collisions[fine.collisions > 0] > 0).all())  # nothing slips through
    assert float(((coarse.collisions == 0) == (fine.collisions == 0)).double().mean()) >= 0.8
    free = (fine.clearance > 0) & (coarse.clearance > 0)
    assert bool((coarse.clearance[free] <= fine.clearance[free] + 1e-3).all())
    assert (coarse.clearance[free] - fine.clearance[free]).abs().max() < 5e-3


def test_no_obstacles_gives_infinite_clearance(free, backend):
    r = free.evaluate(_random_weights(3))
    assert bool(torch.isinf(r.clearance).all()) and int(r.collisions.sum()) == 0


# ---------------------------------------------------------------------------- bad input


@pytest.mark.parametrize(
    "weights, match",
    [
        (np.ones(15), r"shape \(B, 16\).*\(15,\)"),
        (np.ones((2, 3, 16)), r"shape \(B, 16\)"),
        (np.full(16, np.nan), "finite"),
        (np.full(16, np.inf), "finite"),
        (np.full(16, 0.5), r"bounds \[1, 10\]"),
        (np.full(16, 11.0), r"bounds \[1, 10\]"),
        (np.ones((0, 16)), r"B >= 1"),
        (np.ones(16, dtype=complex), "real numbers"),
        (np.ones(16, dtype=bool), "real numbers"),
        ("sixteen", "real numbers"),
    ],
)
def test_bad_weights_raise_value_error_naming_the_argument(free, weights, match):
    with pytest.raises(ValueError, match="weights") as err:
        free.evaluate(weights)
    assert err.match(match)


def test_via_joints_outside_the_ranges_or_repeated_positions_are_refused(tmp_path):
    base = scenarios.load("paper-free")
    joints = [list(q) for q in base.via_joints]
    joints[3][1] = 3.0  # joint 2 beyond +35 deg
    path = tmp_path / "bad.toml"
    path.write_text(scenarios.to_toml(dataclasses.replace(base, via_joints=tuple(map(tuple, joints)))))
    with pytest.raises(ValueError, match=r"bad.toml.*via_joints\[3\]\[1\].*outside its range"):
        PathProblem(str(path))
    joints = [list(q) for q in base.via_joints]
    joints[4] = list(joints[3])
    joints[4][5] = 0.5  # same flange position, other orientation
    with pytest.raises(ValueError, match=r"via_joints\[4\].*consecutive via positions must differ"):
        PathProblem(dataclasses.replace(base, via_joints=tuple(map(tuple, joints))))


def test_torch_and_numpy_inputs_agree(free):
    w = _random_weights(3, seed=14)
    assert torch.equal(free.evaluate(w).cost, free.evaluate(torch.as_tensor(w)).cost)
    assert free.evaluate(torch.as_tensor(w, dtype=torch.float32)).cost.dtype == torch.float64


def test_float32_problem_is_close_to_float64():
    w = _random_weights(4, seed=15)
    a = PathProblem("paper-free").evaluate(w)
    b = PathProblem("paper-free", dtype=torch.float32).evaluate(w)
    assert b.cost.dtype == torch.float32
    ok = a.ik_converged & b.ik_converged
    assert torch.allclose(a.cost[ok].float(), b.cost[ok], rtol=1e-3)


def test_scenario_by_file_path(tmp_path):
    path = tmp_path / "mine.toml"
    path.write_text(scenarios.to_toml(scenarios.load("paper-free")))
    p = PathProblem(str(path))
    w = _random_weights(2)
    assert torch.allclose(p.evaluate(w).cost, PathProblem("paper-free").evaluate(w).cost)


def test_via_points_given_as_poses_reproduce_the_joint_scenario(free):
    poses = free.via_poses.numpy()
    sc = dataclasses.replace(free.scenario, via_joints=None, via_poses=tuple(map(tuple, poses)))
    p = PathProblem(sc)
    assert torch.allclose(p.via_joints, free.via_joints, atol=1e-9)
    w = _random_weights(2)
    # the wrist split at the singular via points is read 1.5e-7 in u beside them, where q4 carries
    # errors of about eps / |sin q5| ~ 1e-9 rad: the via joints' 1e-16 differences show at 1e-9
    assert torch.allclose(p.evaluate(w).cost, free.evaluate(w).cost, rtol=1e-7)


def test_acceleration_limits_lengthen_the_travel_time(free):
    acc = tuple(math.radians(a) for a in (300, 300, 300, 600, 600, 900))
    p = PathProblem(dataclasses.replace(free.scenario, acceleration_limits=acc))
    w = _random_weights(3, seed=16)
    slow, fast = p.evaluate(w, details=True), free.evaluate(w)
    assert bool((slow.terms["time"] > fast.terms["time"]).all())
    dt = (slow.times[:, 1:] - slow.times[:, :-1])[..., None]
    speed = (slow.joints[:, 1:] - slow.joints[:, :-1]).abs() / dt / free.robot.velocity_limits
    assert speed.max() <= 1.0 + 1e-9


# ---------------------------------------------------------------------------- bounded memory


def test_a_batch_above_max_batch_is_evaluated_in_chunks_with_the_same_result(obstacle, backend):
    """Chunks of 7 give the one-call result: bit-equal where no batched matrix product is involved,
    else equal to rounding (BLAS blocks a product by batch size; the same happens between any two B)."""
    w = np.random.default_rng(3).uniform(1.0, 10.0, (23, 16))
    whole = obstacle.evaluate(w, details=True)
    chunked = PathProblem(obstacle.scenario, max_batch=7)
    assert chunked.max_batch == 7 and obstacle.max_batch >= 500
    parts = chunked.evaluate(w, details=True)
    assert len(parts) == 23
    assert torch.equal(whole.refined_count, parts.refined_count)
    for f in dataclasses.fields(whole):
        a, b = getattr(whole, f.name), getattr(parts, f.name)
        for key in (a if isinstance(a, dict) else [None]):
            x, y = (a[key], b[key]) if key is not None else (a, b)
            if x is None:  # a field of another time law
                assert y is None, f.name
                continue
            if f.name in PathResult.PADDED:  # rows padded with their last point: the width is the batch's
                m = int(whole.refined_count.max())
                assert y.shape[1] >= m and torch.equal(y[:, m:], y[:, m - 1:m].expand_as(y[:, m:])), f.name
                x, y = x[:, :m], y[:, :m]
            assert x.shape == y.shape and x.dtype == y.dtype, f.name
            if x.dtype.is_floating_point:
                torch.testing.assert_close(y, x, rtol=1e-9, atol=1e-9, msg=f"{f.name} {key or ''}")
            else:
                assert torch.equal(x, y), f.name
    # each chunk is exactly what evaluating it alone gives
    alone = chunked.evaluate(w[7:14])
    assert torch.equal(parts.cost[7:14], alone.cost) and torch.equal(parts.terms["time"][7:14], alone.terms["time"])
    with pytest.raises(ValueError, match="max_batch must be an integer >= 1"):
        PathProblem("paper-free", max_batch=0)


def test_an_unreachable_via_pose_names_the_field_and_the_file(tmp_path):
    base = scenarios.load("paper-free")
    poses = [[0.5, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0], [5.0, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0]]  # 5 m: out of reach
    path = tmp_path / "far.toml"
    path.write_text(scenarios.to_toml(dataclasses.replace(base, via_joints=None, via_poses=poses)))
    with pytest.raises(scenarios.ScenarioError, match=r"far.toml: via_poses\[\d\] is not reachable"):
        PathProblem(str(path))


MEMORY_SCRIPT = """
import resource, sys, numpy as np, torch
torch.set_num_threads(1)
from nurbs_env import PathProblem
B, max_batch = int(sys.argv[1]), int(sys.argv[2])
problem = PathProblem("paper-obstacle", max_batch=max_batch)
w = np.random.default_rng(0).uniform(1.0, 10.0, (B, 16))
problem.evaluate(w[:2])
size = int(open("/proc/self/statm").read().split()[0]) * resource.getpagesize()
cap = size + 192 * 2**20  # 192 MB of address space beyond what is mapped now
resource.setrlimit(resource.RLIMIT_AS, (cap, resource.getrlimit(resource.RLIMIT_AS)[1]))
try:
    r = problem.evaluate(w)
except (MemoryError, RuntimeError) as err:
    print("out of memory:", str(err)[:80]); sys.exit(3)
print("ok", len(r), bool(torch.isfinite(r.cost).all()))
"""


@pytest.mark.skipif(not Path("/proc/self/statm").exists(), reason="needs /proc to size the address-space cap")
def test_chunked_evaluation_fits_an_address_space_cap_that_one_call_exceeds():
    """B = 2,000 in one call needs about 1 GB; in chunks of 100, about 50 MB."""
    import subprocess
    import sys

    def run(max_batch: int) -> subprocess.CompletedProcess:
        return subprocess.run([sys.executable, "-c", MEMORY_SCRIPT, "2000", str(max_batch)], capture_output=True,
                              text=True, timeout=300,
                              # the torch path: the compiled kernels need far less memory (B = 2,000 fits at once)
                              env={**os.environ, "OMP_NUM_THREADS": "1", "NURBS_ENV_KERNELS": "0"})

    chunked = run(100)
    assert chunked.returncode == 0 and chunked.stdout.split() == ["ok", "2000", "True"], chunked.stderr
    whole = run(2000)
    assert whole.returncode == 3 and "out of memory" in whole.stdout, (whole.stdout, whole.stderr[-500:])
