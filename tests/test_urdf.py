"""The shipped KR15 URDF: regenerated from the tables, loaded through pytorch-kinematics, and a
generic URDF arm (unaligned axes, fixed joints, a tool) read by ``Robot.from_urdf``."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

import pytorch_kinematics as pk
from nurbs_env.robots import PAPER_VIA_JOINTS, Robot, kr15, kr15_urdf
from nurbs_env.robots.kr15 import (
    JOINT_LIMITS,
    KUKA_AXIS_RANGES_DEG,
    KUKA_AXIS_SPEEDS_DEG,
    LINK_INERTIALS,
    MDH_TABLE,
    URDF_PATH,
    VELOCITY_LIMITS,
)


def test_shipped_urdf_is_the_generator_output():
    assert URDF_PATH.read_text("utf-8") == kr15_urdf()


def test_limits_in_the_paper_convention():
    deg = np.degrees(np.array(JOINT_LIMITS))  # (6, 2)
    # theta_j = A_j except theta_3 = A_3 - 90 deg (see kr15.py)
    expected = np.array(KUKA_AXIS_RANGES_DEG) - np.array([[0, 0], [0, 0], [90, 90], [0, 0], [0, 0], [0, 0]])
    assert np.allclose(deg, expected)
    assert np.allclose(deg[2], (-220.0, 64.0))
    assert np.allclose(np.degrees(VELOCITY_LIMITS), KUKA_AXIS_SPEEDS_DEG)
    robot = kr15()
    assert torch.allclose(robot.joint_limits, torch.tensor(JOINT_LIMITS, dtype=torch.float64).t())
    assert torch.allclose(robot.velocity_limits, torch.tensor(VELOCITY_LIMITS, dtype=torch.float64))


def test_paper_via_points_inside_the_limits():
    via = torch.tensor(PAPER_VIA_JOINTS, dtype=torch.float64)
    assert via.shape == (7, 6)
    lo, hi = kr15().joint_limits
    assert bool(((via > lo) & (via < hi)).all())
    # the paper's q0 is KUKA's HOME pose (A2 = -90, A3 = +90): link arm up, arm forward, horizontal
    origins = kr15().joint_origins(via[0])
    assert torch.allclose(origins[3] - origins[2], torch.tensor([0.0, 0.0, 0.65], dtype=torch.float64), atol=1e-15)
    assert torch.allclose(origins[4] - origins[3], torch.tensor([0.6, 0.0, 0.155], dtype=torch.float64), atol=1e-15)


def test_model_fields_equal_the_tables():
    robot = kr15()
    assert robot.dof == 6 and robot.name == "kuka_kr15"
    assert robot.joint_names == tuple(f"joint_{j}" for j in range(1, 7))
    for j, ((alpha, a, d), (mass, com, inertia)) in enumerate(zip(MDH_TABLE, LINK_INERTIALS)):
        c, s = math.cos(alpha), math.sin(alpha)
        rot_x = torch.tensor([[1, 0, 0], [0, c, -s], [0, s, c]], dtype=torch.float64)
        assert torch.allclose(robot.joint_rotations[j], rot_x, atol=1e-15, rtol=0)
        assert torch.allclose(robot.joint_translations[j], torch.tensor([a, -d * s, d * c], dtype=torch.float64), atol=1e-15)
        assert float(robot.masses[j]) == mass
        assert torch.equal(robot.coms[j], torch.tensor(com, dtype=torch.float64))
        assert torch.equal(robot.inertias[j], torch.diag(torch.tensor(inertia, dtype=torch.float64)))
    assert torch.equal(robot.joint_axes, torch.tensor([[0.0, 0, 1]] * 6, dtype=torch.float64))
    assert torch.equal(robot.flange, torch.eye(4, dtype=torch.float64))
    assert torch.equal(robot.gravity, torch.tensor([0.0, 0.0, -9.81], dtype=torch.float64))


def test_fk_equals_pytorch_kinematics_of_the_shipped_urdf():
    chain = pk.build_serial_chain_from_urdf(URDF_PATH.read_text("utf-8"), "flange").to(dtype=torch.float64)
    gen = torch.Generator().manual_seed(7)
    q = (torch.rand(500, 6, generator=gen, dtype=torch.float64) * 2 - 1) * math.pi
    ref = chain.forward_kinematics(q).get_matrix()  # (500, 4, 4)
    # pytorch-kinematics builds the joint offsets in float32 (urdf.py), hence 1e-6, not 1e-12
    assert torch.allclose(kr15().fk(q), ref, atol=1e-6, rtol=0)
    jac_ref = chain.jacobian(q)  # (500, 6, 6), [v; omega], base frame, at the end frame
    assert torch.allclose(kr15().jacobian(q), jac_ref, atol=1e-6, rtol=0)


def test_to_moves_every_tensor_field():
    robot = kr15().to(dtype=torch.float32)
    for name, value in vars(robot).items():
        if isinstance(value, torch.Tensor):
            assert value.dtype == torch.float32, name
    assert robot.dtype == torch.float32
    assert kr15(dtype=torch.float32).fk(torch.zeros(6)).dtype == torch.float32


# -------------------------------------------------------------------------------------- a generic arm

GENERIC_URDF = """<?xml version="1.0"?>
<robot name="generic_arm">
  <link name="world"/>
  <link name="base"><inertial><origin xyz="0 0 0.1"/><mass value="5"/>
    <inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial></link>
  <link name="l1"><inertial><origin xyz="0.1 0 0.2" rpy="0 0 0"/><mass value="3"/>
    <inertia ixx="0.1" ixy="0" ixz="0" iyy="0.2" iyz="0" izz="0.3"/></inertial></link>
  <link name="l2"><inertial><origin xyz="0.2 0.01 0" rpy="0.3 0 0"/><mass value="2"/>
    <inertia ixx="0.05" ixy="0.001" ixz="0" iyy="0.06" iyz="0" izz="0.07"/></inertial></link>
  <link name="l2_cover"><inertial><origin xyz="0 0 0.05"/><mass value="1"/>
    <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>
  <link name="l3"><inertial><origin xyz="0 0 0.1"/><mass value="1.5"/>
    <inertia ixx="0.02" ixy="0" ixz="0" iyy="0.02" iyz="0" izz="0.01"/></inertial></link>
  <link name="l4"/>
  <link name="tool"/>
  <joint name="mount" type="fixed"><parent link="world"/><child link="base"/>
    <origin xyz="0.1 -0.2 0.3" rpy="0 0 0.5"/></joint>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/>
    <origin xyz="0 0 0.4" rpy="0 0 0"/><axis xyz="0 0 -1"/>
    <limit lower="-3" upper="3" velocity="2" effort="10"/></joint>
  <joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/>
    <origin xyz="0.25 0 0" rpy="0.1 -0.2 0.3"/><axis xyz="0 1 0"/>
    <limit lower="-2" upper="1" velocity="2" effort="10"/></joint>
  <joint name="cover" type="fixed"><parent link="l2"/><child link="l2_cover"/>
    <origin xyz="0.3 0 0" rpy="0 0.4 0"/></joint>
  <joint name="j3" type="continuous"><parent link="l2_cover"/><child link="l3"/>
    <origin xyz="0.3 0.05 0" rpy="0 0 0"/><axis xyz="0.6 0 0.8"/></joint>
  <joint name="j4" type="revolute"><parent link="l3"/><child link="l4"/>
    <origin xyz="0 0 0.2" rpy="1.0 0 0"/><axis xyz="-1 0 0"/>
    <limit lower="-3" upper="3" velocity="3" effort="5"/></joint>
  <joint name="tool_joint" type="fixed"><parent link="l4"/><child link="tool"/>
    <origin xyz="0.05 0 0.12" rpy="0 1.5707963267948966 0"/></joint>
</robot>
"""


def test_generic_arm_equals_pinocchio_and_pytorch_kinematics():
    pin = pytest.importorskip("pinocchio")
    robot = Robot.from_urdf(GENERIC_URDF)  # end link: the unique leaf, "tool"
    assert robot.dof == 4 and robot.joint_names == ("j1", "j2", "j3", "j4")
    assert torch.isinf(robot.joint_limits[:, 2]).all()  # continuous joint
    model = pin.buildModelFromXML(GENERIC_URDF)
    data = model.createData()
    frame = model.getFrameId("tool")
    gen = torch.Generator().manual_seed(1)
    q = (torch.rand(200, 4, generator=gen, dtype=torch.float64) * 2 - 1) * math.pi
    pose, jac = robot.fk_jacobian(q)
    continuous = [model.joints[j].nq == 2 for j in range(1, model.njoints)]  # q as (cos, sin)
    assert continuous == [False, False, True, False]
    for i in range(len(q)):
        q_pin = np.concatenate([(np.cos(x), np.sin(x)) if c else (x,) for x, c in zip(q[i].tolist(), continuous)])
        pin.computeJointJacobians(model, data, q_pin)
        pin.updateFramePlacements(model, data)
        ref = data.oMf[frame].homogeneous
        ref_jac = pin.getFrameJacobian(model, data, frame, pin.LOCAL_WORLD_ALIGNED)
        assert np.abs(pose[i].numpy() - ref).max() < 1e-12
        assert np.abs(jac[i].numpy() - ref_jac).max() < 1e-12
    chain = pk.build_serial_chain_from_urdf(GENERIC_URDF, "tool").to(dtype=torch.float64)
    assert torch.allclose(pose, chain.forward_kinematics(q).get_matrix(), atol=1e-5, rtol=0)
    # the cover's inertial is merged into link l2 (composite mass and centre of mass)
    assert float(robot.masses[1]) == pytest.approx(3.0)
    cover_com = np.array([0.3, 0, 0]) + np.array([math.sin(0.4), 0, math.cos(0.4)]) * 0.05
    expected = (2.0 * np.array([0.2, 0.01, 0]) + 1.0 * cover_com) / 3.0
    assert np.allclose(robot.coms[1].numpy(), expected)
    # pinocchio's composite inertia of l2 (+ cover), expressed at joint 2
    inertia = model.inertias[2]
    assert float(robot.masses[1]) == pytest.approx(inertia.mass)
    assert np.allclose(robot.coms[1].numpy(), inertia.lever, atol=1e-12)
    assert np.allclose(robot.inertias[1].numpy(), inertia.inertia, atol=1e-12)


def test_from_urdf_rejects_bad_input():
    with pytest.raises(ValueError, match="end_link must name a link"):
        Robot.from_urdf(GENERIC_URDF, end_link="nope")
    prismatic = GENERIC_URDF.replace('name="j4" type="revolute"', 'name="j4" type="prismatic"')
    with pytest.raises(ValueError, match="must be revolute or continuous"):
        Robot.from_urdf(prismatic)
    with pytest.raises(ValueError, match="could not be parsed"):
        Robot.from_urdf("<robot")
    path_robot = Robot.from_urdf(URDF_PATH, end_link="flange")
    assert torch.equal(path_robot.joint_rotations, kr15().joint_rotations)
