"""Batched damped-least-squares inverse kinematics (the solver behind ``Robot.ik``).

Batch-last internally, like ``_kinematics``. Items that have converged are frozen: each iteration
works only on the still-active items (an index set, no Python loop over the batch), and the loop
ends as soon as none is left.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, NamedTuple

import torch
from torch import Tensor

from ..rotations import matrix_to_quaternion, quaternion_to_matrix, rotation_vector
from ._kinematics import jacobian_t

if TYPE_CHECKING:
    from .robot import Robot


class IKResult(NamedTuple):
    """Result of :meth:`Robot.ik`; every field has the batch shape ``...`` of the target.

    q: (..., dof) joint angles [rad] (the last iterate where not converged).
    converged: (...) bool, position and rotation error within tolerance at ``q``.
    iterations: (...) int64, number of updates applied to that item.
    pos_error: (...) flange position error |p_target - p| [m] at ``q``.
    rot_error: (...) rotation angle between target and flange orientation [rad] at ``q``.
    """

    q: Tensor
    converged: Tensor
    iterations: Tensor
    pos_error: Tensor
    rot_error: Tensor


def dls_step(jac_t: Tensor, err: Tensor, mu: Tensor) -> Tensor:
    """dq = J^T (J J^T + mu I)^-1 e, batch last, by an unrolled Cholesky factorisation.

    The m x m system (m = 6) is factorised column by column with whole-batch vector operations,
    far cheaper than a batched LAPACK call for many tiny matrices.

    Args:
        jac_t: (dof, m, B) transposed Jacobians.
        err: (m, B) task-space errors.
        mu: (B,) damping, > 0.
    Returns:
        (dof, B) joint steps. The exact pivots of J J^T + mu I are >= mu; clamping them at mu
        changes only round-off and rules out a zero or negative pivot: never NaN.
    """
    m = jac_t.shape[1]
    a = jac_t.new_empty(m, m, jac_t.shape[-1])  # (m, m, B) = J J^T + mu I, one triangle computed
    n = jac_t.shape[0]
    for i in range(m):
        row = jac_t[0, i:] * jac_t[0, i]  # (m - i, B): sum over joints of J[i, j] J[i:, j]
        for j in range(1, n):
            row = torch.addcmul(row, jac_t[j, i:], jac_t[j, i])
        a[i, i:] = row
        a[i + 1 :, i] = row[1:]
    a.diagonal(dim1=0, dim2=1).add_(mu.unsqueeze(-1))
    diag, cols = [], []  # diag[j] = L[j, j] (B,), cols[j] = L[j+1:, j] (m-j-1, B)
    for j in range(m):
        d = a[0, 0].clamp_min(mu).sqrt()  # (B,)
        col = a[1:, 0] / d  # (m-j-1, B)
        diag.append(d)
        cols.append(col)
        if j + 1 < m:
            a = a[1:, 1:] - col.unsqueeze(1) * col.unsqueeze(0)  # (m-j-1, m-j-1, B) Schur complement
    y = []
    rhs = err  # (m, B)
    for j in range(m):  # forward substitution: L y = e
        y.append(rhs[0] / diag[j])
        rhs = rhs[1:] - cols[j] * y[j]
    x = [err[0]] * m
    for j in reversed(range(m)):  # back substitution: L^T x = y
        acc = y[j]
        if j + 1 < m:
            acc = acc - (cols[j] * torch.stack(x[j + 1 :])).sum(0)
        x[j] = acc / diag[j]
    dq = jac_t[:, 0] * x[0]  # (dof, B) = J^T x
    for i in range(1, m):
        dq = torch.addcmul(dq, jac_t[:, i], x[i])
    return dq


def _norm3(v: Tensor) -> Tensor:
    """Euclidean norm over the first dimension of (3, B), as multiply-adds (cheaper than a strided
    reduction over a batch-last tensor)."""
    return torch.addcmul(torch.addcmul(v[0] * v[0], v[1], v[1]), v[2], v[2]).sqrt()


def solve_ik(
    robot: Robot,
    target: Tensor,
    q0: Tensor,
    max_iterations: int,
    pos_tol: float,
    rot_tol: float,
    damping: float,
    max_step: float,
) -> IKResult:
    """Unchecked DLS IK; see :meth:`Robot.ik` for the method and the arguments."""
    batch = tuple(q0.shape[:-1])
    n = robot.dof
    q = q0.reshape(-1, n).clone()  # (B, dof)
    b = q.shape[0]
    tgt = target.reshape(-1, 7)
    p_t = tgt[:, :3].t().contiguous()  # (3, B)
    r_t = quaternion_to_matrix(tgt[:, 3:]).permute(2, 1, 0).contiguous()  # (3, 3, B), [k, i] = R_t[i, k]
    converged = torch.zeros(b, dtype=torch.bool, device=q.device)
    iterations = torch.zeros(b, dtype=torch.int64, device=q.device)
    pos_error = q.new_zeros(b)
    rot_error = q.new_zeros(b)
    idx = torch.arange(b, device=q.device)  # active items
    everyone = True  # idx is still arange(B): skip the gathers
    lam2 = damping * damping
    for it in range(max_iterations + 1):
        qa = q if everyone else q.index_select(0, idx)  # (A, dof)
        cols, pos, axes, origins = robot._chain(qa, True)
        pa = p_t if everyone else p_t.index_select(1, idx)
        ra = r_t if everyone else r_t.index_select(2, idx)  # (3, 3, A)
        e_pos = pa - pos  # (3, A)
        # R_t R^T [i, j] = sum_k R_t[i, k] R[j, k]
        r_err = sum(ra[k].unsqueeze(1) * cols[k].unsqueeze(0) for k in range(3))  # (3, 3, A)
        e_rot = rotation_vector(matrix_to_quaternion(r_err.permute(2, 0, 1))).t()  # (3, A)
        pe = _norm3(e_pos)  # (A,)
        re = _norm3(e_rot)  # (A,)
        done = (pe <= pos_tol) & (re <= rot_tol)  # (A,)
        pos_error[idx] = pe
        rot_error[idx] = re
        converged[idx] = done
        if it == max_iterations:
            break
        n_done = int(done.sum())
        if n_done == done.numel():
            break
        if n_done:
            keep = ~done
            idx, pos, e_pos, e_rot = idx[keep], pos[:, keep], e_pos[:, keep], e_rot[:, keep]
            axes = [a[:, keep] for a in axes]
            origins = [o[:, keep] for o in origins]
            everyone = False
        err = torch.cat((e_pos, e_rot), 0)  # (6, A)
        mu = lam2 + (err * err).sum(0)  # (A,)
        dq = dls_step(jacobian_t(pos, axes, origins), err, mu)  # (dof, A)
        scale = (max_step / dq.abs().amax(0).clamp_min(1e-300)).clamp(max=1.0)  # (A,)
        step = (dq * scale).t()  # (A, dof)
        if everyone:
            q += step
            iterations += 1
        else:
            q.index_add_(0, idx, step)
            iterations.index_add_(0, idx, torch.ones_like(idx))
    return IKResult(
        q=q.reshape(*batch, n),
        converged=converged.reshape(batch),
        iterations=iterations.reshape(batch),
        pos_error=pos_error.reshape(batch),
        rot_error=rot_error.reshape(batch),
    )
