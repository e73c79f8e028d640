"""The closed-form IK of the KR15 spherical wrist for one pose, as numba kernels.

The scalar counterparts of :func:`nurbs_env.robots.analytic_ik.branch_solution` and
:func:`~nurbs_env.robots.analytic_ik.nearest_solution` (the same solution, equal to rounding), to be called inside
the other kernels' loops, and :func:`closed_form_batch`, the batched call behind
:func:`nurbs_env.joint_path.closed_form` on the CPU in float64.

Fewer libm calls than the torch formulas (5 atan2 and 1 acos per solution instead of 6 atan2, 2 hypot, acos and
2 sin/cos pairs; libm calls dominate the closed form's time): sqrt(x^2 + y^2) for hypot (no overflow or
underflow at an arm's lengths and a rotation's entries), sin beta = +-sqrt((1 - c)(1 + c)) from the clamped
cos beta = c, q2 as the angle of one product of the two vectors whose angles the torch formula subtracts, and
(cos, sin) of q2 and q2 + q3 by angle addition from unit vectors already formed. Each differs from the torch
formula by a few ulps; the singular band's test ``sin q5 <= tol`` sees the same few ulps, so it can decide
otherwise only where sin q5 lies within ulps of ``tol`` (a set of measure zero, conditioned alike on both paths;
the rows, counts and verdicts are identical on every scenario tested, tests/test_kernels_joint_path.py).

:func:`geometry_constants` turns an :class:`~nurbs_env.robots.analytic_ik.MDHGeometry` into the float64 array
these functions take (indices ``G_*``).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import prange

from ._presets import batch_kernel, helper, scratch_kernel

__all__ = ["branch_solve", "branch_solve_trig", "branch_solve_wrist", "closed_form_batch", "geometry_constants",
           "nearest_solve", "nearest_work", "quaternion_matrix", "solve_pose"]

TWO_PI = 2.0 * math.pi
INV_TWO_PI = 1.0 / TWO_PI
HALF_PI = math.pi / 2
EPS = float(np.finfo(np.float64).eps)
# indices into the geometry array
G_CA0, G_SA0, G_A0, G_D1, G_A1, G_A2, G_L, G_PHI, G_CA3, G_SA3, G_A2SQ, G_LSQ, G_DEN, G_AXIS, G_REACH, G_CPHI, G_SPHI = \
    range(17)
G_SIZE = 17


def geometry_constants(geo) -> np.ndarray:
    """(:data:`G_SIZE`,) float64 constants of an :class:`~nurbs_env.robots.analytic_ik.MDHGeometry`, computed as the torch
    closed form computes them (Python floats)."""
    length, phi = geo.forearm
    values = [0.0] * G_SIZE
    values[G_CA0], values[G_SA0] = math.cos(geo.alpha0), math.sin(geo.alpha0)
    values[G_A0], values[G_D1], values[G_A1], values[G_A2] = geo.a0, geo.d1, geo.a1, geo.a2
    values[G_L], values[G_PHI] = length, phi
    values[G_CA3], values[G_SA3] = math.cos(geo.alpha3), math.sin(geo.alpha3)
    values[G_A2SQ], values[G_LSQ], values[G_DEN] = geo.a2**2, length**2, 2.0 * geo.a2 * length
    values[G_AXIS] = 16.0 * EPS * (abs(geo.a1) + abs(geo.a2) + length)
    values[G_REACH] = 1.0 + 64.0 * EPS
    values[G_CPHI], values[G_SPHI] = math.cos(phi), math.sin(phi)
    return np.array(values, dtype=np.float64)


@scratch_kernel
def _wrap(x):
    return x - TWO_PI * math.floor((x + math.pi) * INV_TWO_PI)


@scratch_kernel
def quaternion_matrix(w, x, y, z, R):
    """R (3, 3) out: the rotation of the quaternion (w, x, y, z), as
    :func:`nurbs_env.rotations.quaternion_to_matrix`."""
    s = 2.0 / (w * w + x * x + y * y + z * z)
    xx, yy, zz = s * x * x, s * y * y, s * z * z
    xy, xz, yz = s * x * y, s * x * z, s * y * z
    wx, wy, wz = s * w * x, s * w * y, s * w * z
    R[0, 0], R[0, 1], R[0, 2] = 1.0 - yy - zz, xy - wz, xz + wy
    R[1, 0], R[1, 1], R[1, 2] = xy + wz, 1.0 - xx - zz, yz - wx
    R[2, 0], R[2, 1], R[2, 2] = xz - wy, yz + wx, 1.0 - xx - yy


class Branch(NamedTuple):
    """One of the closed form's eight branches."""

    shoulder: float  #: +1.0 front (the wrist centre's own side of axis 1), -1.0 back
    elbow: float  #: +1.0 beta >= 0, -1.0 beta <= 0
    wrist: int  #: 0 unflipped, 1 flipped (q4 + pi, -q5, q6 + pi)


class WristFrame(NamedTuple):
    """(cos, sin) of the rotations from the base to the wrist's first frame, M = RotX(alpha3)^T Rz(q23)^T
    RotX(pi/2)^T Rz(q1)^T RotX(alpha0)^T (q23 = q2 + q3; the shoulder's sign folds the pi of a back branch)."""

    ca0: float
    sa0: float
    c1: float
    s1: float
    shoulder: float
    c23: float
    s23: float
    ca3: float
    sa3: float


@scratch_kernel
def _column(r0, r1, r2, f):
    """Column entries (M_0c, M_1c, M_2c) of M = RotX(alpha3)^T Rz(q23)^T RotX(pi/2)^T Rz(q1)^T RotX(alpha0)^T R
    from the rotation's column (r0, r1, r2); f: the :class:`WristFrame`."""
    ca0, sa0, c1, s1, shoulder, c23, s23, ca3, sa3 = f.ca0, f.sa0, f.c1, f.s1, f.shoulder, f.c23, f.s23, f.ca3, f.sa3
    g0 = r0
    g1 = ca0 * r1 + sa0 * r2
    g2 = -sa0 * r1 + ca0 * r2
    h0 = c1 * g0 + s1 * g1
    h1 = -s1 * g0 + c1 * g1
    k0 = shoulder * h0
    k2 = -shoulder * h1
    l0 = c23 * k0 + s23 * g2
    l1 = -s23 * k0 + c23 * g2
    return l0, ca3 * l1 + sa3 * k2, -sa3 * l1 + ca3 * k2


@scratch_kernel
def _wrist_matrix(r00, r01, r02, r10, r11, r12, r20, r21, r22, frame):
    """The entries of M (:class:`WristFrame`) R the closed form reads, R = (r00 .. r22) the pose's rotation."""
    m00, m10, _ = _column(r00, r10, r20, frame)
    m01, m11, _ = _column(r01, r11, r21, frame)
    m02, m12, m22 = _column(r02, r12, r22, frame)
    return m00, m01, m02, m10, m11, m12, m22


@scratch_kernel
def branch_solve(pose, g, shoulder, elbow, wrist, ref1, ref4, tol, out):
    """One branch of the closed form at one pose; returns whether the wrist centre is in reach.

    Args:
        pose: (7,) xyz [m] + quaternion (w, x, y, z) (normalised here as the rotation matrix does).
        g: (17,) :func:`geometry_constants`.
        shoulder, elbow: +1.0 or -1.0 (front / back; beta >= 0 / <= 0); wrist: 0 unflipped, 1 flipped.
        ref1, ref4: [rad] the free q1 (wrist centre on axis 1) and q4 (singular wrist).
        tol: |sin q5| band of the wrist singularity.
        out: (6,) [rad] out.
    """
    return _branch(pose, g, Branch(shoulder, elbow, wrist), ref1, ref4, tol, out, out, 0)


@scratch_kernel
def branch_solve_trig(pose, g, shoulder, elbow, wrist, ref1, ref4, tol, out, trig):
    """:func:`branch_solve` and trig (6, 2) out: (cos, sin) of each joint of ``out``, from the closed form's own
    quantities (no further sin or cos) to a few ulps, for a forward kinematics of the solution
    (:func:`~nurbs_env.kernels.forward_kinematics.frames_trig`)."""
    return _branch(pose, g, Branch(shoulder, elbow, wrist), ref1, ref4, tol, out, trig, 2)


@scratch_kernel
def branch_solve_wrist(pose, g, shoulder, elbow, wrist, ref1, ref4, tol, out, trig):
    """:func:`branch_solve_trig` that writes only the wrist's rows trig[3] and trig[4], (cos, sin) of q4 and q5
    (the same values), for the wrist pole's tests."""
    return _branch(pose, g, Branch(shoulder, elbow, wrist), ref1, ref4, tol, out, trig, 1)


@helper
def _branch(pose, g, branch, ref1, ref4, tol, out, trig, with_trig):
    """:func:`branch_solve` of the :class:`Branch` ``branch``; with ``with_trig`` 2 also :func:`branch_solve_trig`'s
    trig, with 1 its rows 3 and 4."""
    shoulder, elbow, wrist = branch.shoulder, branch.elbow, branch.wrist
    w, x, y, z = pose[3], pose[4], pose[5], pose[6]
    s = 2.0 / (w * w + x * x + y * y + z * z)
    xx, yy, zz = s * x * x, s * y * y, s * z * z
    xy, xz, yz = s * x * y, s * x * z, s * y * z
    wx, wy, wz = s * w * x, s * w * y, s * w * z
    ca0, sa0 = g[G_CA0], g[G_SA0]
    length = g[G_L]
    px = pose[0] - g[G_A0]
    py = ca0 * pose[1] + sa0 * pose[2]
    pz = -sa0 * pose[1] + ca0 * pose[2] - g[G_D1]
    # (no hypot: these squares neither overflow nor underflow at an arm's lengths and a rotation's entries)
    rho = math.sqrt(px * px + py * py)
    on_axis = rho <= g[G_AXIS]
    if on_axis:
        r1 = _wrap(ref1)
        q1_front, c1, s1 = r1, math.cos(r1), math.sin(r1)
    else:
        q1_front, c1, s1 = math.atan2(py, px), px / rho, py / rho
    q1 = _wrap(q1_front + (1.0 - shoulder) * HALF_PI)
    u = shoulder * rho - g[G_A1]
    z = pz
    cos_beta = (u * u + z * z - g[G_A2SQ] - g[G_LSQ]) / g[G_DEN]
    reach = abs(cos_beta) <= g[G_REACH]
    cb = min(max(cos_beta, -1.0), 1.0)
    beta = math.acos(cb) * elbow
    sb = elbow * math.sqrt((1.0 - cb) * (1.0 + cb))  # sin beta
    q3 = beta - g[G_PHI]
    c3 = cb * g[G_CPHI] + sb * g[G_SPHI]
    s3 = sb * g[G_CPHI] - cb * g[G_SPHI]
    # q2 = atan2(z, u) - atan2(L sin beta, a2 + L cos beta), as the angle of one product of the two vectors
    xa, ya = g[G_A2] + length * cb, length * sb
    x2, y2 = u * xa + z * ya, z * xa - u * ya
    q2 = math.atan2(y2, x2)
    h2 = math.sqrt(x2 * x2 + y2 * y2)
    if h2 > 0.0:
        c2, s2 = x2 / h2, y2 / h2
    else:  # the wrist centre on the shoulder's axis with the forearm folded back on the upper arm
        c2, s2 = math.cos(q2), math.sin(q2)
    c23, s23 = c2 * c3 - s2 * s3, s2 * c3 + c2 * s3  # of q23 = q2 + q3
    m00, m01, m02, m10, m11, m12, m22 = _wrist_matrix(
        1.0 - yy - zz, xy - wz, xz + wy, xy + wz, 1.0 - xx - zz, yz - wx, xz - wy, yz + wx, 1.0 - xx - yy,
        WristFrame(ca0, sa0, c1, s1, shoulder, c23, s23, g[G_CA3], g[G_SA3]))
    sin_q5 = math.sqrt(m02 * m02 + m12 * m12)
    singular = sin_q5 <= tol
    if singular:
        r4 = _wrap(ref4)
        q4 = r4
        c4, s4 = math.cos(r4), math.sin(r4)
        sin_q5 = c4 * m02 + s4 * m12
    else:
        q4 = math.atan2(m12, m02)
        c4, s4 = 0.0, 0.0
    q5 = math.atan2(sin_q5, m22)
    if m22 >= 0.0:
        v0, v1 = m00 + m11, m10 - m01
        q6 = math.atan2(v1, v0) - q4
    else:
        v0, v1 = m11 - m00, -m10 - m01
        q6 = q4 - math.atan2(v1, v0)
    out[0] = q1
    out[1] = _wrap(q2)
    out[2] = _wrap(q3)
    if wrist == 0:
        out[3], out[4], out[5] = q4, q5, _wrap(q6)
    else:
        out[3], out[4], out[5] = _wrap(q4 + math.pi), -q5, _wrap(q6 + math.pi)
    if with_trig > 0:
        # q1 = q1_front (+ pi behind); q3 = beta - phi; q4: the angle of (m02, m12); q5: of (m22, sin q5);
        # q6 = theta - q4 (m22 >= 0) or q4 - theta, theta the angle of (v0, v1); the wrist flip turns q4 and q6
        # by pi and negates q5
        if not singular:
            c4, s4 = m02 / sin_q5, m12 / sin_q5
        h5 = math.sqrt(sin_q5 * sin_q5 + m22 * m22)
        flip = 1.0 if wrist == 0 else -1.0
        trig[3, 0], trig[3, 1] = flip * c4, flip * s4
        trig[4, 0], trig[4, 1] = m22 / h5, flip * sin_q5 / h5
    if with_trig > 1:
        h6 = math.sqrt(v0 * v0 + v1 * v1)
        ct, st = v0 / h6, v1 / h6
        if m22 >= 0.0:
            c6, s6 = ct * c4 + st * s4, st * c4 - ct * s4
        else:
            c6, s6 = c4 * ct + s4 * st, s4 * ct - c4 * st
        trig[0, 0], trig[0, 1] = shoulder * c1, shoulder * s1
        trig[1, 0], trig[1, 1] = c2, s2
        trig[2, 0], trig[2, 1] = c3, s3
        trig[5, 0], trig[5, 1] = flip * c6, flip * s6
    return reach


class NearestWork(NamedTuple):
    """The work space of :func:`nearest_solve`, five (6,) float64 rows (:func:`nearest_work`)."""

    candidate: np.ndarray  #: a branch's solution [rad]
    remainder: np.ndarray  #: its offsets into the ranges [rad]
    best_remainder: np.ndarray  #: the best branch's offsets
    best_high: np.ndarray  #: 1.0 where the best branch takes the range's upper turn, else 0.0
    high: np.ndarray  #: the same of the branch at hand


@helper
def nearest_work(rows):
    """The :class:`NearestWork` in the rows of ``rows`` (5, >= 6), views of it."""
    return NearestWork(rows[0, :6], rows[1, :6], rows[2, :6], rows[3, :6], rows[4, :6])


@scratch_kernel
def nearest_solve(pose, q_ref, g, limits, tol, out, work):
    """The closed-form solution nearest ``q_ref`` (6,) within ``limits`` (2, 6) (unit weights), as
    :func:`~nurbs_env.robots.analytic_ik.nearest_solution`; ``q_ref`` where none fits. Returns whether one fits.

    work: :class:`NearestWork`. (No allocation here: a function that can fail to allocate makes its callers keep
    reference counts on their arrays, atomic operations that cost more than the closed form.)
    """
    cand, rem, best_rem, best_high, high = work.candidate, work.remainder, work.best_remainder, work.best_high, \
        work.high
    best_total = math.inf
    found = False
    for k in range(8):
        shoulder = -1.0 if k // 4 else 1.0
        elbow = -1.0 if (k // 2) % 2 else 1.0
        valid = branch_solve(pose, g, shoulder, elbow, k % 2, q_ref[0], q_ref[3], tol, cand)
        fits = valid
        total = 0.0
        for j in range(6):
            lower, upper = limits[0, j], limits[1, j]
            target = min(max(q_ref[j], lower), upper)
            r = target - cand[j]
            r -= TWO_PI * math.floor(r * INV_TWO_PI)
            low_ok = r <= target - lower
            high_ok = r >= TWO_PI - (upper - target)
            excess = r - (target - q_ref[j])
            use_high = high_ok and ((not low_ok) or excess > math.pi)
            total += abs(TWO_PI - excess if use_high else excess)
            fits = fits and (low_ok or high_ok)
            rem[j] = r
            high[j] = 1.0 if use_high else 0.0
        if fits and total < best_total:
            best_total = total
            found = True
            for j in range(6):
                best_rem[j] = rem[j]
                best_high[j] = high[j]
    for j in range(6):
        if found:
            target = min(max(q_ref[j], limits[0, j]), limits[1, j])
            low = target - best_rem[j]
            out[j] = low + TWO_PI if best_high[j] != 0.0 else low
        else:
            out[j] = q_ref[j]
    return found


@helper
def solve_pose(pose, q_ref, g, branch, limits, tol, out, work):
    """``branch`` (0..7) of the closed form at ``pose`` with the free angles from ``q_ref``, or (branch < 0) the
    solution nearest ``q_ref`` within ``limits`` (work: :class:`NearestWork`, :func:`nearest_solve`'s)."""
    if branch < 0:
        nearest_solve(pose, q_ref, g, limits, tol, out, work)
    else:
        branch_solve(pose, g, -1.0 if branch // 4 else 1.0, -1.0 if (branch // 2) % 2 else 1.0, branch % 2,
                     q_ref[0], q_ref[3], tol, out)


@batch_kernel
def closed_form_batch(poses, q_ref, g, branch, limits, tol):
    """(K, 6) [rad]: :func:`solve_pose` of poses (K, 7) with references q_ref (K, 6), in parallel."""
    K = poses.shape[0]
    out = np.empty((K, 6))
    for i in prange(K):
        work = nearest_work(np.empty((5, 6)))
        solve_pose(poses[i], q_ref[i], g, branch, limits, tol, out[i], work)
    return out

