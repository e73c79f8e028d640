"""The compiled kernels against the torch reference (nurbs_env.kernels)."""

import numpy as np
import pytest
import torch

from nurbs_env import kernels
from nurbs_env.robots import kr15

pytestmark = pytest.mark.skipif(not kernels.available(), reason="numba is not installed")


@pytest.fixture(scope="module")
def robot():
    return kr15()


def test_switch_follows_dtype_device_grad_and_the_context():
    x = torch.zeros(3, dtype=torch.float64)
    assert kernels.use_kernels(x)
    assert not kernels.use_kernels(x.float())
    assert not kernels.use_kernels(x.clone().requires_grad_())
    with kernels.enabled(False):
        assert not kernels.use_kernels(x)
        with kernels.enabled(True):
            assert kernels.use_kernels(x)
    assert kernels.use_kernels(x)


def test_frames_flange_and_jacobian_equal_the_robot(robot):
    from nurbs_env.kernels.forward_kinematics import arm_constants, flange_pose, frames, jacobian

    rot, trans, flange = arm_constants(robot)
    q = torch.rand(50, robot.dof, dtype=torch.float64, generator=torch.Generator().manual_seed(0)) * 6 - 3
    T_ref = robot.fk(q).numpy()
    origins_ref = robot.joint_origins(q).numpy()
    J_ref = robot.jacobian(q).numpy()
    dof = robot.dof
    R = np.empty((dof + 1, 3, 3))
    p = np.empty((dof + 1, 3))
    T = np.empty((4, 4))
    J = np.empty((6, dof))
    for i, qi in enumerate(q.numpy()):
        frames(rot, trans, qi, R, p)
        flange_pose(R, p, flange, T)
        jacobian(R, p, T[:3, 3].copy(), J)
        np.testing.assert_allclose(T, T_ref[i], atol=1e-13)
        np.testing.assert_allclose(p, origins_ref[i], atol=1e-13)
        np.testing.assert_allclose(J, J_ref[i], atol=1e-12)
