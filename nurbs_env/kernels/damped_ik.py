"""The damped-least-squares IK of :meth:`nurbs_env.robots.Robot.ik`, as a numba kernel over the items.

The same iteration as the torch solver (:func:`nurbs_env.robots._ik.solve_ik`): per item, until its position error
<= ``pos_tol`` and rotation error <= ``rot_tol`` or after ``max_iterations`` updates::

    e  = [p_target - p; log(R_target R^T)]                    (6,) [m; rad], base frame
    dq = J^T (J J^T + (damping^2 + |e|^2) I)^-1 e             (Cholesky with pivots clamped at the damping)
    dq *= min(1, max_step / max|dq|),  q += dq

with the rotation error through the same Shepperd quaternion and quaternion logarithm, and no joint limits. The
results equal the torch solver's to rounding (identical verdicts and iteration counts but at exact ties of an error
with its tolerance). Items run in parallel (``prange`` over shares of the batch).
"""

from __future__ import annotations

import inspect
import weakref
from typing import NamedTuple

import numpy as np
from numba import prange

from ._presets import batch_kernel, helper, scratch_kernel
from .forward_kinematics import arm_constants, flange_pose, frames, jacobian
from .structures import IKSettings
from .wrist_ik import quaternion_matrix

__all__ = ["damped_ik", "solve_items"]


@helper
def _rotation_error(Rt, T, e):
    """e[3:6] = the rotation vector of R_t R^T for R = T[:3, :3], as ``rotation_vector(matrix_to_quaternion(.))``."""
    m00 = Rt[0, 0] * T[0, 0] + Rt[0, 1] * T[0, 1] + Rt[0, 2] * T[0, 2]
    m01 = Rt[0, 0] * T[1, 0] + Rt[0, 1] * T[1, 1] + Rt[0, 2] * T[1, 2]
    m02 = Rt[0, 0] * T[2, 0] + Rt[0, 1] * T[2, 1] + Rt[0, 2] * T[2, 2]
    m10 = Rt[1, 0] * T[0, 0] + Rt[1, 1] * T[0, 1] + Rt[1, 2] * T[0, 2]
    m11 = Rt[1, 0] * T[1, 0] + Rt[1, 1] * T[1, 1] + Rt[1, 2] * T[1, 2]
    m12 = Rt[1, 0] * T[2, 0] + Rt[1, 1] * T[2, 1] + Rt[1, 2] * T[2, 2]
    m20 = Rt[2, 0] * T[0, 0] + Rt[2, 1] * T[0, 1] + Rt[2, 2] * T[0, 2]
    m21 = Rt[2, 0] * T[1, 0] + Rt[2, 1] * T[1, 1] + Rt[2, 2] * T[1, 2]
    m22 = Rt[2, 0] * T[2, 0] + Rt[2, 1] * T[2, 1] + Rt[2, 2] * T[2, 2]
    p0 = 1.0 + m00 + m11 + m22
    p1 = 1.0 + m00 - m11 - m22
    p2 = 1.0 - m00 + m11 - m22
    p3 = 1.0 - m00 - m11 + m22
    best, top = 0, p0  # the first largest pivot, as torch.argmax
    if p1 > top:
        best, top = 1, p1
    if p2 > top:
        best, top = 2, p2
    if p3 > top:
        best = 3
    if best == 0:
        w, x, y, z = p0, m21 - m12, m02 - m20, m10 - m01
    elif best == 1:
        w, x, y, z = m21 - m12, p1, m01 + m10, m02 + m20
    elif best == 2:
        w, x, y, z = m02 - m20, m01 + m10, p2, m12 + m21
    else:
        w, x, y, z = m10 - m01, m02 + m20, m12 + m21, p3
    norm = np.sqrt(w * w + x * x + y * y + z * z)
    w, x, y, z = w / norm, x / norm, y / norm, z / norm
    if w < 0.0:
        w, x, y, z = -w, -x, -y, -z
    n = np.sqrt(x * x + y * y + z * z)
    if n < 1e-6:
        scale = 2.0 / max(w, 0.5)
    else:
        scale = 2.0 * np.arctan2(n, w) / n
    e[3] = x * scale
    e[4] = y * scale
    e[5] = z * scale


@helper
def _dls_step(J, e, mu, A, y, x, dq):
    """dq (dof,) = J^T (J J^T + mu I)^-1 e for J (6, dof), by Cholesky with pivots clamped at mu (as
    :func:`nurbs_env.robots._ik.dls_step`); A (6, 6), y (6,), x (6,) scratch."""
    m, dof = J.shape
    for i in range(m):
        for k in range(i, m):
            acc = J[i, 0] * J[k, 0]
            for j in range(1, dof):
                acc += J[i, j] * J[k, j]
            A[i, k] = acc
            A[k, i] = acc
        A[i, i] += mu
    for j in range(m):  # in place: A[j, j] = L[j, j], A[j + 1:, j] = L[j + 1:, j]
        d = np.sqrt(max(A[j, j], mu))
        A[j, j] = d
        for i in range(j + 1, m):
            A[i, j] /= d
        for i in range(j + 1, m):
            for k in range(j + 1, m):
                A[i, k] -= A[i, j] * A[k, j]
    for i in range(m):
        y[i] = e[i]
    for j in range(m):  # L y = e
        y[j] /= A[j, j]
        for i in range(j + 1, m):
            y[i] -= A[i, j] * y[j]
    for j in range(m - 1, -1, -1):  # L^T x = y
        acc = 0.0
        for i in range(j + 1, m):
            acc += A[i, j] * x[i]
        x[j] = (y[j] - acc) / A[j, j]
    for j in range(dof):
        acc = J[0, j] * x[0]
        for i in range(1, m):
            acc += J[i, j] * x[i]
        dq[j] = acc


class IKWork(NamedTuple):
    """The work arrays of one item's iteration (:func:`_solve_one`), for an arm of dof joints."""

    R: np.ndarray  #: (dof + 1, 3, 3) the joint frames' rotations (:func:`frames`)
    p: np.ndarray  #: (dof + 1, 3) [m] their origins
    T: np.ndarray  #: (4, 4) the flange pose
    Rt: np.ndarray  #: (3, 3) the target's rotation
    J: np.ndarray  #: (6, dof) the Jacobian
    e: np.ndarray  #: (6,) the error [m; rad]
    A: np.ndarray  #: (6, 6) the damped system and its Cholesky factor
    y: np.ndarray  #: (6,) the forward substitution (and the Jacobian's tip before it)
    x: np.ndarray  #: (6,) the back substitution
    dq: np.ndarray  #: (dof,) [rad] the step


@scratch_kernel
def _solve_one(arm, target, q, settings, work):
    """One item's iteration from q (dof,) (updated in place) to the pose target (7,) [m; w, x, y, z]; arm: the
    :class:`~nurbs_env.kernels.structures.Arm`, settings: :class:`~nurbs_env.kernels.structures.IKSettings`,
    work: :class:`IKWork`.

    Returns:
        (converged, iterations, position error [m], rotation error [rad]) at the final q.
    """
    rot, trans, flange = arm.rot, arm.trans, arm.flange
    max_iterations, pos_tol, rot_tol = settings.max_iterations, settings.pos_tol, settings.rot_tol
    damping, max_step = settings.damping, settings.max_step
    R, p, T, Rt, J, e, A, y, x, dq = work.R, work.p, work.T, work.Rt, work.J, work.e, work.A, work.y, work.x, \
        work.dq
    dof = q.shape[0]
    quaternion_matrix(target[3], target[4], target[5], target[6], Rt)
    lam2 = damping * damping
    it = 0
    while True:
        frames(rot, trans, q, R, p)
        flange_pose(R, p, flange, T)
        for a in range(3):
            e[a] = target[a] - T[a, 3]
        _rotation_error(Rt, T, e)
        pe = np.sqrt(e[0] * e[0] + e[1] * e[1] + e[2] * e[2])
        re = np.sqrt(e[3] * e[3] + e[4] * e[4] + e[5] * e[5])
        done = pe <= pos_tol and re <= rot_tol
        if done or it == max_iterations:
            return done, it, pe, re
        mu = lam2
        for a in range(6):
            mu += e[a] * e[a]
        for a in range(3):
            y[a] = T[a, 3]  # the flange origin, the Jacobian's tip (y is free until the step)
        jacobian(R, p, y, J)
        _dls_step(J, e, mu, A, y, x, dq)
        big = 1e-300
        for j in range(dof):
            big = max(big, abs(dq[j]))
        scale = min(max_step / big, 1.0)
        for j in range(dof):
            q[j] += dq[j] * scale
        it += 1


@batch_kernel
def solve_items(arm, targets, q0, settings, tasks):
    """The DLS IK of N items.

    Args:
        arm: the :class:`~nurbs_env.kernels.structures.Arm`
            (:func:`~nurbs_env.kernels.forward_kinematics.arm_constants`).
        targets: (N, 7) flange poses [m; unit quaternion w, x, y, z]; q0: (N, dof) starts [rad].
        settings: the :class:`~nurbs_env.kernels.structures.IKSettings` (as :meth:`Robot.ik`'s).
        tasks: shares of the batch (one per thread).

    Returns:
        q (N, dof) [rad], converged (N,) bool, iterations (N,) int64, pos_error (N,) [m], rot_error (N,) [rad].
    """
    N, dof = q0.shape
    q = q0.copy()
    converged = np.zeros(N, dtype=np.bool_)
    iterations = np.zeros(N, dtype=np.int64)
    pos_error = np.zeros(N)
    rot_error = np.zeros(N)
    for t in prange(tasks):
        work = IKWork(np.empty((dof + 1, 3, 3)), np.empty((dof + 1, 3)), np.empty((4, 4)), np.empty((3, 3)),
                      np.empty((6, dof)), np.empty(6), np.empty((6, 6)), np.empty(6), np.empty(6), np.empty(dof))
        for b in range(t * N // tasks, (t + 1) * N // tasks):
            done, it, pe, re = _solve_one(arm, targets[b], q[b], settings, work)
            converged[b] = done
            iterations[b] = it
            pos_error[b] = pe
            rot_error[b] = re
    return q, converged, iterations, pos_error, rot_error


_ARMS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()  # robot -> arm_constants(robot)


def damped_ik(robot, target, q0, *, max_iterations: int = 100, pos_tol: float = 1e-5, rot_tol: float = 1e-4,
              damping: float = 1e-4, max_step: float | None = None):
    """:meth:`Robot.ik` (unchecked) of CPU float64 tensors target (N, 7), q0 (N, dof) through :func:`solve_items`.

    ``max_step`` None takes ``Robot.ik``'s default. Returns :class:`~nurbs_env.robots.IKResult`.
    """
    import torch

    from . import MIN_ITEMS_DAMPED_IK, match_torch_threads
    from ..robots import IKResult

    if max_step is None:
        max_step = inspect.signature(type(robot).ik).parameters["max_step"].default
    arm = _ARMS.get(robot)
    if arm is None:
        arm = _ARMS[robot] = arm_constants(robot)
    tg = np.ascontiguousarray(target.detach().numpy(), dtype=np.float64).reshape(-1, 7)
    q = np.ascontiguousarray(q0.detach().numpy(), dtype=np.float64).reshape(tg.shape[0], -1)
    tasks = max(1, min(match_torch_threads(q.shape[0], MIN_ITEMS_DAMPED_IK), q.shape[0]))
    settings = IKSettings(int(max_iterations), float(pos_tol), float(rot_tol), float(damping), float(max_step))
    out = solve_items(arm, tg, q, settings, tasks)
    return IKResult(*(torch.from_numpy(a) for a in out))
