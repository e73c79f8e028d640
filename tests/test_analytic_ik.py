"""Closed-form IK against an independent numpy MDH forward kinematics (direct matrix product)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from nurbs_env.robots.analytic_ik import BRANCHES, branch_solution, ik_candidates, mdh_geometry, nearest_solution
from nurbs_env.robots.kr15 import MDH_TABLE, PAPER_VIA_JOINTS

PI = math.pi
#: KUKA-like limits [rad] (joint 1 +-185, 2 -155..35, 3 -130..154, 4 +-350, 5 +-130, 6 +-350 deg).
LIMITS = np.radians([[-185.0, -155.0, -130.0, -350.0, -130.0, -350.0],
                     [185.0, 35.0, 154.0, 350.0, 130.0, 350.0]])
#: The paper's seven via points (Section 4), all with q5 = 0 (pinned by hand in test_kr15_tables.py).
VIA = np.array(PAPER_VIA_JOINTS)


def fk_numpy(q: np.ndarray, table=MDH_TABLE) -> np.ndarray:
    """(N, 6) -> (N, 4, 4): product of Craig's T = RotX(alpha) TransX(a) RotZ(theta) TransZ(d)."""
    q = np.asarray(q, dtype=np.float64)
    n = q.shape[0]
    out = np.tile(np.eye(4), (n, 1, 1))
    for j, (alpha, a, d) in enumerate(table):
        rx = np.eye(4)
        rx[1:3, 1:3] = [[math.cos(alpha), -math.sin(alpha)], [math.sin(alpha), math.cos(alpha)]]
        tx = np.eye(4)
        tx[0, 3] = a
        tz = np.eye(4)
        tz[2, 3] = d
        rz = np.tile(np.eye(4), (n, 1, 1))
        c, s = np.cos(q[:, j]), np.sin(q[:, j])
        rz[:, 0, 0], rz[:, 0, 1], rz[:, 1, 0], rz[:, 1, 1] = c, -s, s, c
        out = out @ (rx @ tx) @ rz @ tz
    return out


def random_joints(n: int, seed: int) -> np.ndarray:
    return np.random.default_rng(seed).uniform(LIMITS[0], LIMITS[1], size=(n, 6))


def angle_diff(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    return np.abs(np.remainder(x - y + PI, 2 * PI) - PI)


def well_conditioned(q: np.ndarray, table=MDH_TABLE, margin: float = 0.05) -> np.ndarray:
    """(N,) bool: away from the wrist, elbow and shoulder singularities."""
    geo = mdh_geometry(table)
    _, phi = geo.forearm
    pos = fk_numpy(q, table)[:, :3, 3]
    rho = np.hypot(pos[:, 0] - geo.a0, pos[:, 1])
    return (np.abs(np.sin(q[:, 4])) > margin) & (np.abs(np.sin(q[:, 2] + phi)) > margin) & (rho > margin)


def test_branch_table():
    assert len(BRANCHES) == 8 and len(set(BRANCHES)) == 8
    assert BRANCHES[0] == ("front", "beta+", "q5+") and BRANCHES[5] == ("back", "beta+", "flip")


@pytest.mark.parametrize("table", [
    MDH_TABLE,
    # the same structure with other free parameters: base offset, base height, negative d4, a3 < 0
    ((0.0, 0.1, 0.4), (PI / 2, 0.2, 0.0), (0.0, 0.7, 0.0), (PI / 2, -0.1, 0.8), (-PI / 2, 0, 0), (PI / 2, 0, 0)),
], ids=["kr15", "other-geometry"])
def test_candidates_reproduce_pose_and_contain_original(table):
    q = random_joints(3000, seed=1)
    pose = fk_numpy(q, table)
    cand, valid = ik_candidates(torch.from_numpy(pose), table)
    assert cand.shape == (3000, 8, 6) and valid.shape == (3000, 8) and cand.dtype == torch.float64
    assert torch.isfinite(cand).all()
    assert valid.any(dim=-1).all()
    assert torch.equal(valid[:, 0::2], valid[:, 1::2])  # the wrist flip shares the arm's reach
    cand_np, valid_np = cand.numpy(), valid.numpy()
    back = fk_numpy(cand_np.reshape(-1, 6), table).reshape(3000, 8, 4, 4)
    err = np.abs(back - pose[:, None]).max(axis=(-1, -2))  # (N, 8)
    assert err[valid_np].max() < 1e-9
    assert valid_np.sum() > 3000 * 5  # the back shoulder is reachable for a good part of them
    # the original joints (mod 2 pi) are one of the valid candidates
    dist = np.where(valid_np, angle_diff(cand_np, q[:, None]).max(axis=-1), np.inf).min(axis=-1)  # (N,)
    good = well_conditioned(q, table)
    assert good.sum() > 2000
    assert dist[good].max() < 1e-9
    assert dist.max() < 1e-6  # even near the singularities it stays close


def test_branch_solution_is_one_candidate(table=MDH_TABLE):
    q = random_joints(500, seed=7)
    pose = torch.from_numpy(fk_numpy(q, table))
    q_ref = torch.from_numpy(q) + 0.1
    cand, valid = ik_candidates(pose, table, q_ref)
    for k in range(8):
        one, ok = branch_solution(pose, table, k, q_ref)
        assert torch.allclose(one, cand[:, k], atol=1e-12, rtol=0) and torch.equal(ok, valid[:, k])
    with pytest.raises(ValueError, match="branch"):
        branch_solution(pose, table, 8)


def test_candidates_are_distinct_branches():
    q = random_joints(500, seed=2)
    q = q[well_conditioned(q)]
    cand, valid = ik_candidates(torch.from_numpy(fk_numpy(q)), MDH_TABLE)
    cand = cand.numpy()
    # wrist flip: (q4 + pi, -q5, q6 + pi) with the same arm joints
    flip = cand[:, 1::2]
    unflipped = cand[:, 0::2]
    np.testing.assert_allclose(flip[..., :3], unflipped[..., :3], atol=0)
    assert angle_diff(flip[..., 3], unflipped[..., 3] + PI).max() < 1e-12
    np.testing.assert_allclose(flip[..., 4], -unflipped[..., 4], atol=1e-15)
    assert (unflipped[..., 4] >= 0).all()
    # shoulder back = front + pi
    assert angle_diff(cand[:, 4:, 0], cand[:, :4, 0] + PI).max() < 1e-12


def test_nearest_solution_recovers_original_from_noisy_reference():
    q = random_joints(2500, seed=3)
    q = q[well_conditioned(q)]
    noise = np.random.default_rng(4).uniform(-1e-3, 1e-3, size=q.shape)
    limits = torch.from_numpy(LIMITS)
    sol, ok = nearest_solution(torch.from_numpy(fk_numpy(q)), torch.from_numpy(q + noise), MDH_TABLE, limits)
    assert ok.all()
    np.testing.assert_allclose(sol.numpy(), q, atol=1e-9)  # not just mod 2 pi: the unwrapped original


def test_nearest_solution_picks_the_2pi_shift_nearest_the_reference():
    q = np.array([[0.3, -0.8, 0.5, 5.0, 0.7, -5.5]])  # q4, q6 beyond pi but inside +-350 deg
    pose = torch.from_numpy(fk_numpy(q))
    sol, ok = nearest_solution(pose, torch.from_numpy(q), MDH_TABLE, torch.from_numpy(LIMITS))
    assert ok.item() and np.abs(sol.numpy() - q).max() < 1e-9
    ref = q.copy()
    ref[0, 3] -= 2 * PI  # the other turn of joint 4 is also inside its limits
    sol, ok = nearest_solution(pose, torch.from_numpy(ref), MDH_TABLE, torch.from_numpy(LIMITS))
    assert ok.item() and abs(sol[0, 3].item() - (5.0 - 2 * PI)) < 1e-9
    # a reference beyond the limit of joint 6: the nearest in-limit turn
    ref = q.copy()
    ref[0, 5] = -20.0
    sol, ok = nearest_solution(pose, torch.from_numpy(ref), MDH_TABLE, torch.from_numpy(LIMITS))
    assert ok.item() and abs(sol[0, 5].item() - (-5.5)) < 1e-9


def test_nearest_solution_respects_joint_limits():
    q = np.array([[0.2, -1.0, 0.4, 0.3, 0.9, 0.1]])
    pose = torch.from_numpy(fk_numpy(q))
    limits = LIMITS.copy()
    limits[:, 4] = [-0.5, 0.5]  # excludes q5 = 0.9; only the wrist flip (q5 = -0.9) is also out
    sol, ok = nearest_solution(pose, torch.from_numpy(q), MDH_TABLE, torch.from_numpy(limits))
    assert not ok.item()
    np.testing.assert_array_equal(sol.numpy(), q)  # q_ref returned where invalid
    limits[:, 4] = [-1.0, 0.5]  # now only the flipped wrist fits
    sol, ok = nearest_solution(pose, torch.from_numpy(q), MDH_TABLE, torch.from_numpy(limits))
    assert ok.item()
    assert abs(sol[0, 4].item() + 0.9) < 1e-9
    assert ((sol.numpy() >= limits[0]) & (sol.numpy() <= limits[1])).all()
    np.testing.assert_allclose(fk_numpy(sol.numpy()), pose.numpy(), atol=1e-9)


def test_paper_via_points_at_the_wrist_singularity():
    pose = torch.from_numpy(fk_numpy(VIA))
    q_ref = torch.from_numpy(VIA)
    cand, valid = ik_candidates(pose, MDH_TABLE, q_ref)
    assert torch.isfinite(cand).all() and valid[:, 0].all()
    np.testing.assert_allclose(cand[:, 0].numpy(), VIA, atol=1e-12)  # front, beta+, unflipped branch
    sol, ok = nearest_solution(pose, q_ref, MDH_TABLE, torch.from_numpy(LIMITS))
    assert ok.all()
    np.testing.assert_allclose(sol.numpy(), VIA, atol=1e-12)
    # without q_ref, q4 = 0 (here the same answer); with a shifted q4 reference, the coupled sum is split
    cand0, _ = ik_candidates(pose, MDH_TABLE)
    np.testing.assert_allclose(cand0[:, 0].numpy(), VIA, atol=1e-12)
    ref = VIA.copy()
    ref[:, 3] = 0.7
    cand1, _ = ik_candidates(pose, MDH_TABLE, torch.from_numpy(ref))
    q1 = cand1[:, 0].numpy()
    np.testing.assert_allclose(q1[:, 3], 0.7, atol=1e-15)
    assert angle_diff(q1[:, 3] + q1[:, 5], 0.0).max() < 1e-12
    np.testing.assert_allclose(fk_numpy(q1), pose.numpy(), atol=1e-12)


@pytest.mark.parametrize("q5", [1e-11, -1e-11, PI, PI - 1e-11])
def test_wrist_singularity_with_coupled_sum(q5):
    q = np.array([[0.4, -0.9, 0.3, 1.1, q5, -0.4]])  # q4 + q6 (q5 ~ 0) or q4 - q6 (q5 ~ pi) fixed
    pose = fk_numpy(q)
    ref = np.array([[0.4, -0.9, 0.3, -2.0, 0.0, 0.0]])
    cand, valid = ik_candidates(torch.from_numpy(pose), MDH_TABLE, torch.from_numpy(ref))
    cand = cand[0, valid[0]].numpy()
    np.testing.assert_allclose(fk_numpy(cand), np.broadcast_to(pose, (len(cand), 4, 4)), atol=1e-9)
    unflipped = cand[0]
    assert abs(unflipped[3] - (-2.0)) < 1e-15
    coupled = unflipped[3] + unflipped[5] if abs(q5) < 1 else unflipped[3] - unflipped[5]
    want = 1.1 - 0.4 if abs(q5) < 1 else 1.1 + 0.4
    assert angle_diff(coupled, want) < 1e-9


@pytest.mark.parametrize("q5", [1e-5, 1e-7, 3e-8, PI - 1e-7])
def test_near_wrist_singularity_pose_stays_exact(q5):
    # just outside singular_tol q4 and q6 are ill-conditioned (error ~ eps / |sin q5|), but taking q6
    # from the well-conditioned sum / difference keeps the pose exact to rounding (the textbook
    # q6 = atan2(M21, -M20) gives errors up to ~1e-8 here)
    q = random_joints(500, seed=11)
    q[:, 4] = q5 * np.sign(np.random.default_rng(12).standard_normal(500))
    pose = fk_numpy(q)
    cand, valid = ik_candidates(torch.from_numpy(pose), MDH_TABLE)
    cand, valid = cand.numpy(), valid.numpy()
    back = fk_numpy(cand.reshape(-1, 6)).reshape(500, 8, 4, 4)
    assert np.abs(back - pose[:, None]).max(axis=(-1, -2))[valid].max() < 1e-13
    dist = np.where(valid, angle_diff(cand, q[:, None]).max(axis=-1), np.inf).min(axis=-1)
    assert dist.max() < 1e-5  # the original is still found, up to the conditioning of q4


def test_shoulder_singularity_takes_q1_from_reference():
    rot = fk_numpy(np.array([[0.3, -0.5, 0.2, 0.6, 0.8, -0.2]]))[0, :3, :3]
    pose = np.eye(4)
    pose[:3, :3], pose[:3, 3] = rot, (0.0, 0.0, 0.8)  # wrist centre on axis 1
    ref = torch.tensor([[1.3, 0.0, 0.0, 0.0, 0.0, 0.0]], dtype=torch.float64)
    cand, valid = ik_candidates(torch.from_numpy(pose)[None], MDH_TABLE, ref)
    assert valid[0].all()
    assert abs(cand[0, 0, 0].item() - 1.3) < 1e-15 and abs(cand[0, 4, 0].item() - (1.3 - PI)) < 1e-12
    back = fk_numpy(cand[0].numpy())
    np.testing.assert_allclose(back, np.broadcast_to(pose, (8, 4, 4)), atol=1e-12)
    # just off the axis q1 follows the wrist centre, and the pose stays exact
    for dist in (1e-6, 1e-10, 1e-14):
        pose[:3, 3] = (0.6 * dist, -0.8 * dist, 0.8)
        cand, valid = ik_candidates(torch.from_numpy(pose)[None], MDH_TABLE, ref)
        assert valid[0].all()
        # (y flips with alpha_0 = pi); q1's own error grows like eps |p| / dist, the pose's does not
        assert abs(cand[0, 0, 0].item() - math.atan2(0.8, 0.6)) < 1e-15 / dist
        np.testing.assert_allclose(fk_numpy(cand[0].numpy()), np.broadcast_to(pose, (8, 4, 4)), atol=1e-12)


def test_unreachable_pose_is_invalid_and_finite():
    far = fk_numpy(np.array([[0.3, -0.5, 0.2, 0.6, 0.8, -0.2]] * 3))
    far[0, :3, 3] = (3.0, 0.0, 0.5)  # beyond the reach a1 + a2 + L
    far[1, :3, 3] = (-1.7, 0.2, 0.1)  # front and back shoulder both out of reach
    far[2, :3, 3] = (0.3, 0.0, 0.0)  # on joint 2's axis: inside the hole |a2 - L| for the front shoulder only
    cand, valid = ik_candidates(torch.from_numpy(far), MDH_TABLE)
    assert torch.isfinite(cand).all()
    assert not valid[:2].any()
    assert not valid[2, :4].any() and valid[2, 4:].all()
    np.testing.assert_allclose(fk_numpy(cand[2, 4:].numpy()), np.broadcast_to(far[2], (4, 4, 4)), atol=1e-9)
    ref = torch.zeros(3, 6, dtype=torch.float64)
    wide = torch.tensor([[-2 * PI] * 6, [2 * PI] * 6], dtype=torch.float64)
    sol, ok = nearest_solution(torch.from_numpy(far), ref, MDH_TABLE, wide)
    assert ok.tolist() == [False, False, True] and torch.equal(sol[:2], ref[:2])


def test_boundary_of_the_workspace_stays_valid():
    geo = mdh_geometry(MDH_TABLE)
    beta0 = -geo.forearm[1]  # q3 with beta = 0: arm fully stretched
    q = np.array([[0.2, -0.6, beta0, 0.1, 0.5, 0.3]])
    pose = fk_numpy(q)
    cand, valid = ik_candidates(torch.from_numpy(pose), MDH_TABLE)
    assert valid[0, :4].all()
    np.testing.assert_allclose(fk_numpy(cand[0, :4].numpy()), np.broadcast_to(pose, (4, 4, 4)), atol=1e-7)


def test_float32_and_leading_batch_shape():
    q = random_joints(2000, seed=5)
    pose64 = torch.from_numpy(fk_numpy(q))
    pose = pose64.to(torch.float32).reshape(40, 50, 4, 4)
    cand, valid = ik_candidates(pose, MDH_TABLE)
    assert cand.dtype == torch.float32 and cand.shape == (40, 50, 8, 6) and valid.shape == (40, 50, 8)
    assert torch.isfinite(cand).all()
    cand, valid = cand.reshape(2000, 8, 6).double().numpy(), valid.reshape(2000, 8).numpy()
    back = fk_numpy(cand.reshape(-1, 6)).reshape(2000, 8, 4, 4)
    err = np.abs(back - pose64.numpy()[:, None]).max(axis=(-1, -2))  # (N, 8)
    off_band = np.abs(np.sin(q[:, 4])) > 1e-3  # outside the float32 singular band (3.5e-4)
    assert err[valid & off_band[:, None]].max() < 1e-5  # float32 rounding
    assert err[valid].max() < 4e-4  # inside the band the orientation error is <= |sin q5|
    good = well_conditioned(q)
    dist = np.where(valid, angle_diff(cand, q[:, None]).max(axis=-1), np.inf).min(axis=-1)
    assert dist[good].max() < 1e-3
    sol, ok = nearest_solution(pose, torch.from_numpy(q).float().reshape(40, 50, 6), MDH_TABLE,
                               torch.from_numpy(LIMITS).float())
    assert sol.dtype == torch.float32 and ok.reshape(-1)[torch.from_numpy(good)].all()
    np.testing.assert_allclose(sol.reshape(2000, 6).double().numpy()[good], q[good], atol=1e-3)


def test_batch_equals_per_item_loop():
    q = random_joints(16, seed=6)
    pose = torch.from_numpy(fk_numpy(q))
    ref = torch.from_numpy(q + 0.01)
    limits = torch.from_numpy(LIMITS)
    cand, valid = ik_candidates(pose, MDH_TABLE, ref)
    sol, ok = nearest_solution(pose, ref, MDH_TABLE, limits)
    for i in range(len(q)):
        c_i, v_i = ik_candidates(pose[i], MDH_TABLE, ref[i])
        s_i, o_i = nearest_solution(pose[i], ref[i], MDH_TABLE, limits)
        assert torch.equal(c_i, cand[i]) and torch.equal(v_i, valid[i])
        assert torch.equal(s_i, sol[i]) and torch.equal(o_i, ok[i])


def brute_force_nearest(cand, valid, ref, limits, weights):
    """Per-item loop over candidates and 2 pi shifts k in -4..4: the reference for nearest_solution."""
    best, best_d = None, np.inf
    for c, v in zip(cand, valid):
        if not v:
            continue
        x = np.empty(6)
        for j in range(6):
            shifts = [c[j] + 2 * PI * k for k in range(-4, 5)]
            inside = [s for s in shifts if limits[0, j] <= s <= limits[1, j]]
            if not inside:
                break
            x[j] = min(inside, key=lambda s: abs(s - ref[j]))
        else:
            d = float(np.sum(weights * np.abs(x - ref)))
            if d < best_d:
                best, best_d = x, d
    return best


def test_nearest_solution_equals_brute_force_with_weights_and_far_references():
    rng = np.random.default_rng(8)
    q = random_joints(300, seed=9)
    ref = rng.uniform(-2 * PI, 2 * PI, size=q.shape)  # far from q, partly outside the limits
    weights = rng.uniform(0.05, 5.0, size=q.shape)
    limits = LIMITS.copy()
    limits[:, 4] = [-1.2, 2.0]  # asymmetric: some wrist flips fall outside
    pose = torch.from_numpy(fk_numpy(q))
    cand, valid = ik_candidates(pose, MDH_TABLE, torch.from_numpy(ref))
    n_checked = 0
    for i in range(len(q)):
        sol, ok = nearest_solution(pose[i], torch.from_numpy(ref[i]), MDH_TABLE, torch.from_numpy(limits),
                                   weights=torch.from_numpy(weights[i]))
        want = brute_force_nearest(cand[i].numpy(), valid[i].numpy(), ref[i], limits, weights[i])
        assert ok.item() == (want is not None)
        if want is not None:
            np.testing.assert_allclose(sol.numpy(), want, atol=1e-12)
            n_checked += 1
    assert n_checked > 250


def test_with_the_robot_model_fk_and_limits():
    from nurbs_env.robots import PAPER_VIA_JOINTS, kr15

    robot = kr15()
    limits = robot.joint_limits  # (2, 6) MDH convention (theta_3 = A_3 - 90 deg: below -pi)
    gen = torch.Generator().manual_seed(10)
    q = limits[0] + (limits[1] - limits[0]) * torch.rand(2000, 6, generator=gen, dtype=torch.float64)
    pose = robot.fk(q)  # (2000, 4, 4) through the URDF / pytorch-kinematics model
    np.testing.assert_allclose(pose.numpy(), fk_numpy(q.numpy()), atol=1e-12)  # same MDH geometry
    cand, valid = ik_candidates(pose, MDH_TABLE)
    err = (robot.fk(cand) - pose[:, None]).abs().amax(dim=(-1, -2))  # (2000, 8)
    assert err[valid].max() < 1e-9
    good = torch.from_numpy(well_conditioned(q.numpy()))
    sol, ok = nearest_solution(pose, q + 1e-4, MDH_TABLE, limits)
    assert ok[good].all()
    assert (sol[good] - q[good]).abs().max() < 1e-9  # unwrapped into the limits, e.g. theta_3 < -pi
    assert ((sol >= limits[0]) & (sol <= limits[1]))[ok].all()
    via = torch.tensor(PAPER_VIA_JOINTS, dtype=torch.float64)
    sol, ok = nearest_solution(robot.fk(via), via, MDH_TABLE, limits)
    assert ok.all() and (sol - via).abs().max() < 1e-12


@pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device on this machine")
def test_cuda_device_follows_input():
    q = random_joints(64, seed=7)
    pose = torch.from_numpy(fk_numpy(q)).cuda()
    cand, valid = ik_candidates(pose, MDH_TABLE)
    assert cand.device == pose.device and valid.device == pose.device
    cpu, _ = ik_candidates(pose.cpu(), MDH_TABLE)
    torch.testing.assert_close(cand.cpu(), cpu, atol=1e-9, rtol=0)


def test_bad_inputs_raise_value_error():
    pose = torch.from_numpy(fk_numpy(VIA[:2]))
    with pytest.raises(ValueError, match="pose must be a tensor of shape"):
        ik_candidates(pose[:, :3], MDH_TABLE)
    with pytest.raises(ValueError, match="finite"):
        ik_candidates(torch.full_like(pose, math.nan), MDH_TABLE)
    with pytest.raises(ValueError, match="q_ref must be a tensor of shape \\(2, 6\\)"):
        ik_candidates(pose, MDH_TABLE, torch.zeros(6, dtype=torch.float64))  # no silent broadcast
    with pytest.raises(ValueError, match="dtype"):
        ik_candidates(pose, MDH_TABLE, torch.zeros(2, 6, dtype=torch.float32))
    with pytest.raises(ValueError, match="joint_limits must be a tensor of shape \\(2, 6\\)"):
        nearest_solution(pose, torch.zeros(2, 6, dtype=torch.float64), MDH_TABLE, torch.zeros(6, dtype=torch.float64))
    with pytest.raises(ValueError, match="lower <= upper"):
        nearest_solution(pose, torch.zeros(2, 6, dtype=torch.float64), MDH_TABLE, torch.from_numpy(LIMITS[::-1].copy()))
    bad = [list(r) for r in MDH_TABLE]
    bad[3][0] = -PI / 2
    with pytest.raises(ValueError, match="alpha_3"):
        ik_candidates(pose, bad)
    bad = [list(r) for r in MDH_TABLE]
    bad[2][2] = 0.1
    with pytest.raises(ValueError, match="d_3 must be 0"):
        mdh_geometry(bad)
    with pytest.raises(ValueError, match="shape \\(6, 3\\)"):
        mdh_geometry(MDH_TABLE[:5])
