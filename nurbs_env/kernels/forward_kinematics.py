"""Forward kinematics and the geometric Jacobian of one configuration, as numba kernels.

The scalar counterparts of :meth:`nurbs_env.robots.Robot.fk`, :meth:`~nurbs_env.robots.Robot.joint_origins` and
:meth:`~nurbs_env.robots.Robot.jacobian` for an arm whose joints all turn about their local +z (every modified-DH
arm, the KR15 included), to be called from the other kernels inside their loop over paths and points. Frame j is
``T_{j-1} [F_j, t_j; 0, 1] RotZ(q_j)`` with the fixed parts of :class:`~nurbs_env.robots.Robot`, and the flange is
``T_dof @ flange``.

:func:`arm_constants` turns a Robot into the plain float64 arrays these functions take (an
:class:`~nurbs_env.kernels.structures.Arm`).
"""

from __future__ import annotations

import numpy as np
import torch

from ._presets import helper, scratch_kernel
from .structures import Arm

__all__ = ["arm_constants", "flange_pose", "flange_pose_trig", "frames", "frames_trig", "jacobian"]


def arm_constants(robot) -> Arm:
    """The :class:`~nurbs_env.kernels.structures.Arm` of a robot: rotations (dof, 3, 3), translations (dof, 3)
    [m], flange (4, 4), as contiguous float64 arrays.

    Raises:
        ValueError: some joint axis is not +z (the kernels cover only that layout).
    """
    axes = robot.joint_axes.detach().to("cpu", torch.float64)
    axes = axes / axes.norm(dim=-1, keepdim=True)
    if not torch.allclose(axes, torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64).expand_as(axes), atol=0.0):
        raise ValueError(f"the kernels need every joint axis to be +z; got joint_axes {axes.tolist()}")

    def arr(t):
        return np.ascontiguousarray(t.detach().to("cpu", torch.float64).numpy())

    return Arm(arr(robot.joint_rotations), arr(robot.joint_translations), arr(robot.flange))


@scratch_kernel
def frames(rot, trans, q, R, p):
    """World rotation and origin of every joint frame, after its joint's rotation.

    Args:
        rot: (dof, 3, 3), trans: (dof, 3) [m]: the arm's fixed parts (:func:`arm_constants`).
        q: (dof,) [rad].
        R: (dof + 1, 3, 3) out; R[0] is the base (identity), R[j] the frame of joint j.
        p: (dof + 1, 3) out [m]; p[0] = 0, p[j] the origin of joint frame j (``Robot.joint_origins``).
    """
    _base(R, p)
    for j in range(q.shape[0]):
        _joint_frame(rot, trans, j, np.cos(q[j]), np.sin(q[j]), R, p)


@scratch_kernel
def frames_trig(rot, trans, trig, R, p):
    """:func:`frames` of the joints whose (cos, sin) are ``trig`` (dof, 2) (e.g. from
    :func:`~nurbs_env.kernels.wrist_ik.branch_solve_trig`)."""
    _base(R, p)
    for j in range(trig.shape[0]):
        _joint_frame(rot, trans, j, trig[j, 0], trig[j, 1], R, p)


@scratch_kernel
def flange_pose_trig(rot, trans, flange, trig, out):
    """out (4, 4): the flange pose (:func:`flange_pose` after :func:`frames_trig`, the same operations) of the joints
    whose (cos, sin) are ``trig`` (dof, 2), the frames kept in registers (a third faster than through memory)."""
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0
    p0, p1, p2 = 0.0, 0.0, 0.0
    for j in range(trig.shape[0]):
        t0, t1, t2 = trans[j, 0], trans[j, 1], trans[j, 2]
        p0 = p0 + r00 * t0 + r01 * t1 + r02 * t2
        p1 = p1 + r10 * t0 + r11 * t1 + r12 * t2
        p2 = p2 + r20 * t0 + r21 * t1 + r22 * t2
        f00, f01, f02 = rot[j, 0, 0], rot[j, 0, 1], rot[j, 0, 2]
        f10, f11, f12 = rot[j, 1, 0], rot[j, 1, 1], rot[j, 1, 2]
        f20, f21, f22 = rot[j, 2, 0], rot[j, 2, 1], rot[j, 2, 2]
        a0, a1, a2 = r00 * f00 + r01 * f10 + r02 * f20, r00 * f01 + r01 * f11 + r02 * f21, r00 * f02 + r01 * f12 + r02 * f22
        b0, b1, b2 = r10 * f00 + r11 * f10 + r12 * f20, r10 * f01 + r11 * f11 + r12 * f21, r10 * f02 + r11 * f12 + r12 * f22
        e0, e1, e2 = r20 * f00 + r21 * f10 + r22 * f20, r20 * f01 + r21 * f11 + r22 * f21, r20 * f02 + r21 * f12 + r22 * f22
        c, s = trig[j, 0], trig[j, 1]
        r00, r01, r02 = c * a0 + s * a1, -s * a0 + c * a1, a2
        r10, r11, r12 = c * b0 + s * b1, -s * b0 + c * b1, b2
        r20, r21, r22 = c * e0 + s * e1, -s * e0 + c * e1, e2
    for b in range(4):
        out[0, b] = p0 * flange[3, b] + r00 * flange[0, b] + r01 * flange[1, b] + r02 * flange[2, b]
        out[1, b] = p1 * flange[3, b] + r10 * flange[0, b] + r11 * flange[1, b] + r12 * flange[2, b]
        out[2, b] = p2 * flange[3, b] + r20 * flange[0, b] + r21 * flange[1, b] + r22 * flange[2, b]
    out[3, 0], out[3, 1], out[3, 2], out[3, 3] = 0.0, 0.0, 0.0, 1.0


@helper
def _base(R, p):
    for a in range(3):
        p[0, a] = 0.0
        for b in range(3):
            R[0, a, b] = 1.0 if a == b else 0.0


@helper
def _joint_frame(rot, trans, j, c, s, R, p):
    """R[j + 1], p[j + 1] from frame j and joint j's cos c and sin s."""
    for a in range(3):
        acc = p[j, a]
        for l in range(3):
            acc += R[j, a, l] * trans[j, l]
        p[j + 1, a] = acc
        for b in range(3):  # (R_prev F)[a, b]
            m = 0.0
            for l in range(3):
                m += R[j, a, l] * rot[j, l, b]
            R[j + 1, a, b] = m
        x = R[j + 1, a, 0]
        y = R[j + 1, a, 1]
        R[j + 1, a, 0] = c * x + s * y  # (R_prev F RotZ(q))[a, 0]
        R[j + 1, a, 1] = -s * x + c * y


@scratch_kernel
def flange_pose(R, p, flange, out):
    """out (4, 4) = [R[-1], p[-1]; 0, 1] @ flange: the pose of ``Robot.fk`` from :func:`frames`' output."""
    d = R.shape[0] - 1
    for a in range(3):
        for b in range(4):
            m = p[d, a] * flange[3, b]
            for l in range(3):
                m += R[d, a, l] * flange[l, b]
            out[a, b] = m
    out[3, 0] = 0.0
    out[3, 1] = 0.0
    out[3, 2] = 0.0
    out[3, 3] = 1.0


@scratch_kernel
def jacobian(R, p, tip, J):
    """Geometric Jacobian at the point ``tip`` (3,) [m] (the flange origin for ``Robot.jacobian``).

    Args:
        R, p: :func:`frames`' output.
        tip: (3,) [m].
        J: (6, dof) out, rows [v; omega]: column j is [z_j x (tip - p_j); z_j] for joint frame j's z axis z_j.
    """
    dof = J.shape[1]
    for j in range(dof):
        zx = R[j + 1, 0, 2]
        zy = R[j + 1, 1, 2]
        zz = R[j + 1, 2, 2]
        rx = tip[0] - p[j + 1, 0]
        ry = tip[1] - p[j + 1, 1]
        rz = tip[2] - p[j + 1, 2]
        J[0, j] = zy * rz - zz * ry
        J[1, j] = zz * rx - zx * rz
        J[2, j] = zx * ry - zy * rx
        J[3, j] = zx
        J[4, j] = zy
        J[5, j] = zz
