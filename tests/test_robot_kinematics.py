"""Robot kinematics and IK of the KR15 against pinocchio (built here from the MDH table),
finite differences, per-item loops and float32; IK convergence, singular and unreachable targets."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from nurbs_env.robots import PAPER_VIA_JOINTS, IKResult, kr15
from nurbs_env.robots.kr15 import MDH_TABLE
from nurbs_env.rotations import matrix_to_quaternion, quaternion_angle

pin = pytest.importorskip("pinocchio")

F64 = torch.float64


@pytest.fixture(scope="module")
def robot():
    return kr15()


@pytest.fixture(scope="module")
def pin_kr15():
    """pinocchio model from Table 1: joint j = fixed RotX(alpha) TransX(a) TransZ(d), then RotZ."""
    model = pin.Model()
    parent = 0
    for j, (alpha, a, d) in enumerate(MDH_TABLE):
        c, s = math.cos(alpha), math.sin(alpha)
        rot = np.array([[1.0, 0, 0], [0, c, -s], [0, s, c]])
        parent = model.addJoint(parent, pin.JointModelRZ(), pin.SE3(rot, np.array([a, -d * s, d * c])), f"j{j + 1}")
    frame = model.addFrame(pin.Frame("flange", parent, 0, pin.SE3.Identity(), pin.FrameType.OP_FRAME))
    return model, model.createData(), frame


def random_q(n: int, seed: int, dtype=F64) -> torch.Tensor:
    gen = torch.Generator().manual_seed(seed)
    return ((torch.rand(n, 6, generator=gen, dtype=F64) * 2 - 1) * math.pi).to(dtype)


def pose7(robot, q: torch.Tensor) -> torch.Tensor:
    t = robot.fk(q)
    return torch.cat((t[..., :3, 3], matrix_to_quaternion(t[..., :3, :3])), -1)


# ------------------------------------------------------------------------------------ kinematics


def test_fk_jacobian_origins_equal_pinocchio(robot, pin_kr15):
    model, data, frame = pin_kr15
    q = random_q(600, 0)
    pose, jac = robot.fk_jacobian(q)
    origins = robot.joint_origins(q)  # (600, 7, 3)
    assert torch.equal(robot.fk(q), pose) and torch.equal(robot.jacobian(q), jac)
    worst = np.zeros(3)
    for i, qi in enumerate(q.numpy()):
        pin.computeJointJacobians(model, data, qi)  # also runs forward kinematics
        pin.updateFramePlacements(model, data)
        ref_pose = data.oMf[frame].homogeneous
        ref_jac = pin.getFrameJacobian(model, data, frame, pin.LOCAL_WORLD_ALIGNED)  # [v; omega]
        ref_origins = np.stack([data.oMi[j].translation for j in range(7)])
        worst = np.maximum(worst, [np.abs(pose[i].numpy() - ref_pose).max(), np.abs(jac[i].numpy() - ref_jac).max(),
                                   np.abs(origins[i].numpy() - ref_origins).max()])
    assert (worst <= 1e-9).all(), worst


def test_jacobian_equals_finite_differences_of_fk(robot):
    q = random_q(50, 1)
    h = 1e-6
    jac = robot.jacobian(q)  # (50, 6, 6)
    for j in range(6):
        dq = torch.zeros(6, dtype=F64)
        dq[j] = h
        tp, tm = robot.fk(q + dq), robot.fk(q - dq)
        v = (tp[:, :3, 3] - tm[:, :3, 3]) / (2 * h)  # (50, 3)
        rot = robot.fk(q)[:, :3, :3]
        w_hat = (tp[:, :3, :3] - tm[:, :3, :3]) / (2 * h) @ rot.transpose(1, 2)  # skew(omega)
        w = torch.stack((w_hat[:, 2, 1], w_hat[:, 0, 2], w_hat[:, 1, 0]), -1)
        assert torch.allclose(jac[:, :3, j], v, atol=1e-8), j
        assert torch.allclose(jac[:, 3:, j], w, atol=1e-8), j


def test_batched_equals_per_item_loop_any_leading_shape(robot):
    q = random_q(24, 2).reshape(2, 3, 4, 6)
    pose, jac = robot.fk_jacobian(q)
    origins = robot.joint_origins(q)
    assert pose.shape == (2, 3, 4, 4, 4) and jac.shape == (2, 3, 4, 6, 6) and origins.shape == (2, 3, 4, 7, 3)
    flat = q.reshape(-1, 6)
    for i in range(len(flat)):
        item_pose, item_jac = robot.fk_jacobian(flat[i])  # (6,) -> (4, 4), (6, 6)
        assert torch.allclose(item_pose, pose.reshape(-1, 4, 4)[i], atol=1e-15, rtol=0)
        assert torch.allclose(item_jac, jac.reshape(-1, 6, 6)[i], atol=1e-15, rtol=0)
        assert torch.allclose(robot.joint_origins(flat[i]), origins.reshape(-1, 7, 3)[i], atol=1e-15, rtol=0)
    assert robot.fk(q[:0]).shape == (0, 3, 4, 4, 4)


def test_float32_within_1e_4_of_float64(robot):
    q = random_q(300, 3)
    r32 = kr15(dtype=torch.float32)
    pose, jac = r32.fk_jacobian(q.float())
    assert pose.dtype == torch.float32 and jac.dtype == torch.float32
    ref_pose, ref_jac = robot.fk_jacobian(q)
    assert (pose.double() - ref_pose).abs().max() <= 1e-4
    assert (jac.double() - ref_jac).abs().max() <= 1e-4
    assert (r32.joint_origins(q.float()).double() - robot.joint_origins(q)).abs().max() <= 1e-4
    # dtype follows the input, whatever the model's dtype
    assert (robot.fk(q.float()).double() - ref_pose).abs().max() <= 1e-4


def test_autograd_through_fk_and_jacobian(robot):
    q = random_q(3, 12).requires_grad_()
    pose, jac = robot.fk_jacobian(q)  # the differentiable path
    with torch.no_grad():
        ref_pose, ref_jac = robot.fk_jacobian(q)  # the buffered path
    assert torch.allclose(jac, ref_jac, atol=1e-15, rtol=0) and torch.allclose(pose, ref_pose, atol=1e-15, rtol=0)
    grad = torch.autograd.grad(pose[:, 0, 3].sum(), q)[0]  # d x / d q = first row of the Jacobian
    assert torch.allclose(grad, ref_jac[:, 0, :], atol=1e-12)
    assert torch.autograd.gradcheck(robot.jacobian, (q,))


@pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device here")
def test_device_follows_input_cuda(robot):
    q = random_q(100, 4)
    pose, jac = robot.fk_jacobian(q.cuda())
    assert pose.device.type == "cuda" and jac.device.type == "cuda"
    ref_pose, ref_jac = robot.fk_jacobian(q)
    assert torch.allclose(pose.cpu(), ref_pose, atol=1e-12) and torch.allclose(jac.cpu(), ref_jac, atol=1e-12)
    target = pose7(robot, q)
    res = robot.to("cuda").ik(target.cuda(), (q + 0.1).cuda())
    assert res.q.device.type == "cuda" and bool(res.converged.all())


def test_bad_input_raises_value_error_naming_the_argument(robot):
    with pytest.raises(ValueError, match=r"q must have shape \(\.\.\., 6\).*\(3, 5\)"):
        robot.fk(torch.zeros(3, 5))
    with pytest.raises(ValueError, match="q must be finite"):
        robot.jacobian(torch.tensor([0.0, float("nan"), 0, 0, 0, 0]))
    with pytest.raises(ValueError, match="q must be finite"):
        robot.joint_origins(torch.tensor([0.0, float("inf"), 0, 0, 0, 0]))
    target = pose7(robot, torch.zeros(6, dtype=F64))
    with pytest.raises(ValueError, match=r"target must have shape \(\.\.\., 7\)"):
        robot.ik(target[:6], torch.zeros(6, dtype=F64))
    with pytest.raises(ValueError, match="unit quaternion"):
        robot.ik(target * torch.tensor([1, 1, 1, 2, 2, 2, 2], dtype=F64), torch.zeros(6, dtype=F64))
    with pytest.raises(ValueError, match="target must be finite"):
        robot.ik(target * float("nan"), torch.zeros(6, dtype=F64))
    with pytest.raises(ValueError, match="q0 must have shape"):
        robot.ik(target, torch.zeros(5, dtype=F64))
    with pytest.raises(ValueError, match="same leading shape"):
        robot.ik(target.expand(3, 7), torch.zeros(2, 6, dtype=F64))
    with pytest.raises(ValueError, match="max_iterations"):
        robot.ik(target, torch.zeros(6, dtype=F64), max_iterations=-1)
    with pytest.raises(ValueError, match="damping"):
        robot.ik(target, torch.zeros(6, dtype=F64), damping=0.0)
    # the unchecked path of hot loops computes the same thing
    q = random_q(5, 5)
    assert torch.equal(robot.fk(q, check=False), robot.fk(q))


# ------------------------------------------------------------------------------------ inverse kinematics


def test_ik_converges_on_1000_reachable_poses(robot):
    gen = torch.Generator().manual_seed(11)
    lo, hi = robot.joint_limits.clamp(-math.pi, math.pi)
    q_true = lo + (hi - lo) * torch.rand(1000, 6, generator=gen, dtype=F64)
    q0 = q_true + (torch.rand(1000, 6, generator=gen, dtype=F64) * 2 - 1) * 0.3  # within 0.3 rad
    target = pose7(robot, q_true)
    res = robot.ik(target, q0)
    assert isinstance(res, IKResult)
    assert res.q.shape == (1000, 6) and res.converged.shape == (1000,) and res.iterations.dtype == torch.int64
    assert float(res.converged.double().mean()) >= 0.99
    assert torch.isfinite(res.q).all()
    # independent check of the reported errors and of convergence, from fk of the answer
    reached = pose7(robot, res.q)
    pos_err = (reached[:, :3] - target[:, :3]).norm(dim=-1)
    rot_err = quaternion_angle(reached[:, 3:], target[:, 3:])
    assert torch.allclose(pos_err, res.pos_error, atol=1e-12)
    assert torch.allclose(rot_err, res.rot_error, atol=1e-7)
    ok = res.converged
    assert bool((pos_err[ok] <= 1e-5).all()) and bool((rot_err[ok] <= 1e-4).all())
    assert int(res.iterations.max()) <= 100


def test_ik_at_the_wrist_singularity_of_the_paper_via_points(robot):
    via = torch.tensor(PAPER_VIA_JOINTS, dtype=F64)  # theta_5 = 0 in every one
    target = pose7(robot, via)
    assert float(torch.linalg.matrix_rank(robot.jacobian(via)).max()) < 6  # singular indeed
    gen = torch.Generator().manual_seed(5)
    starts = via + (torch.rand(7, 6, generator=gen, dtype=F64) * 2 - 1) * 0.3
    res = robot.ik(target, starts)
    assert bool(res.converged.all()) and torch.isfinite(res.q).all()
    # from the singular configuration itself to a nearby target, and from the exact solution
    res2 = robot.ik(pose7(robot, via + 0.1), via)
    assert bool(res2.converged.all()) and torch.isfinite(res2.q).all()
    res3 = robot.ik(target, via)
    assert bool(res3.converged.all()) and bool((res3.iterations == 0).all()) and torch.equal(res3.q, via)


def test_ik_unreachable_target_is_not_converged_and_finite(robot):
    q0 = torch.tensor(PAPER_VIA_JOINTS[1:3], dtype=F64)
    target = torch.tensor([[3.0, 0.0, 0.5, 1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 2.5, 0.0, 1.0, 0.0, 0.0]], dtype=F64)
    res = robot.ik(target, q0, max_iterations=50)
    assert not bool(res.converged.any())
    assert bool((res.iterations == 50).all())
    assert torch.isfinite(res.q).all() and torch.isfinite(res.pos_error).all() and torch.isfinite(res.rot_error).all()
    assert bool((res.pos_error > 1.0).all())


def test_ik_freezes_converged_items_and_matches_per_item(robot):
    q_true = random_q(6, 8).reshape(2, 3, 6)
    target = pose7(robot, q_true)
    q0 = q_true.clone()
    q0[0] += 0.2  # the first row needs work, the second starts at its solution
    res = robot.ik(target, q0)
    assert res.q.shape == (2, 3, 6) and res.converged.shape == (2, 3)
    assert bool((res.iterations[1] == 0).all()) and torch.equal(res.q[1], q0[1])
    for i in range(3):
        one = robot.ik(target[0, i], q0[0, i])
        assert one.q.shape == (6,) and one.converged.shape == ()
        assert torch.allclose(one.q, res.q[0, i], atol=1e-12) and int(one.iterations) == int(res.iterations[0, i])


def test_ik_float32(robot):
    r32 = kr15(dtype=torch.float32)
    q_true = random_q(200, 9)
    target = pose7(robot, q_true).float()
    res = r32.ik(target, (q_true + 0.2).float(), pos_tol=1e-4, rot_tol=1e-3)
    assert res.q.dtype == torch.float32 and torch.isfinite(res.q).all()
    assert float(res.converged.float().mean()) >= 0.99


def test_dls_step_equals_a_dense_solve_and_survives_singular_jacobians():
    from nurbs_env.robots._ik import dls_step

    gen = torch.Generator().manual_seed(13)
    jac = torch.randn(200, 6, 6, generator=gen, dtype=F64)  # (B, 6, dof)
    jac[:100, :, 5] = jac[:100, :, 3]  # rank-deficient half, like theta_5 = 0
    err = torch.randn(200, 6, generator=gen, dtype=F64)
    mu = torch.full((200,), 1e-8, dtype=F64)
    mu[::2] = 0.3
    eye = torch.eye(6, dtype=F64)
    ref = (jac.mT @ torch.linalg.solve(jac @ jac.mT + mu[:, None, None] * eye, err.unsqueeze(-1))).squeeze(-1)
    got = dls_step(jac.permute(2, 1, 0).contiguous(), err.t().contiguous(), mu).t()  # batch-last in, (B, dof)
    assert torch.allclose(got, ref, rtol=1e-6, atol=1e-6)
    # float32 with a damping below its resolution: finite, never NaN
    got32 = dls_step(jac.float().permute(2, 1, 0).contiguous(), err.float().t().contiguous(), mu.float())
    assert torch.isfinite(got32).all()


def test_rnea_delegates_to_dynamics(robot):
    from nurbs_env.robots import dynamics
    q = random_q(4, 10)
    qd, qdd = torch.full_like(q, 0.3), torch.full_like(q, -0.2)
    assert torch.equal(robot.rnea(q, qd, qdd), dynamics.rnea(robot, q, qd, qdd, gravity=True))
    zero = torch.zeros_like(q)
    assert torch.equal(robot.gravity_torques(q), dynamics.gravity_torques(robot, q))
    assert torch.allclose(robot.gravity_torques(q), dynamics.rnea(robot, q, zero, zero, gravity=True), atol=1e-10)
    assert torch.equal(robot.rnea(q, qd, qdd, check=False), robot.rnea(q, qd, qdd))
