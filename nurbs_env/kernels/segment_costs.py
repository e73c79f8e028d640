"""The speed time law (Eq. 18, speed limits alone) and the path-length cost terms (Eqs. 19-20) as one pass
over each joint path: what :func:`nurbs_env.path.segment_durations` and :func:`nurbs_env.cost.joint_distance` /
:func:`~nurbs_env.cost.cartesian_distance` compute with several tensor passes; and :func:`path_costs`, everything
``PathProblem.evaluate`` computes after the time law and the collision check (f_s's verdict, the
terms of Eq. 17, their sum and the fitness) as one call.

Equal to the torch functions to rounding (the sums run in path order, torch's vectorised sums in another order:
about 1e-15 relative); the penalties, the sum of the terms and the fitness bit-equal (the same operations in the
same order). Parallel over the paths; float64 arrays, batch first.
"""

from __future__ import annotations

import numpy as np
import torch
from numba import prange

from . import PARALLEL_MIN_ITEMS, match_torch_threads
from ._presets import batch_kernel, row_kernel
from .structures import CostOutputs, CostRows, CostTables

__all__ = ["path_costs", "path_lengths", "speed_timing"]


@row_kernel
def _speed_row(b, joints, velocity_limits, durations, total):
    """Row b of :func:`speed_timing`: durations[b] (m-1,) and total[b]."""
    m, dof = joints.shape[1], joints.shape[2]
    s = 0.0
    for i in range(m - 1):
        t = 0.0
        for j in range(dof):
            x = abs(joints[b, i + 1, j] - joints[b, i, j]) / velocity_limits[j]
            if x > t:
                t = x
        durations[b, i] = t
        s += t
    total[b] = s


@batch_kernel
def _speed_timing(joints, velocity_limits, durations, total):  # (B, m, dof), (dof,) -> (B, m-1), (B,)
    for b in prange(joints.shape[0]):
        _speed_row(b, joints, velocity_limits, durations, total)


@row_kernel
def _speed_timing_serial(joints, velocity_limits, durations, total):  # few paths: no thread-team launch
    for b in range(joints.shape[0]):
        _speed_row(b, joints, velocity_limits, durations, total)


@row_kernel
def _row_lengths(b, joints, positions):
    """(f_q, f_dis) of row b: summed absolute joint motion [rad] and Cartesian length [m], in path order."""
    m, dof = joints.shape[1], joints.shape[2]
    q = 0.0
    c = 0.0
    for i in range(m - 1):
        for j in range(dof):
            q += abs(joints[b, i + 1, j] - joints[b, i, j])
        dx = positions[b, i + 1, 0] - positions[b, i, 0]
        dy = positions[b, i + 1, 1] - positions[b, i, 1]
        dz = positions[b, i + 1, 2] - positions[b, i, 2]
        c += np.sqrt(dx * dx + dy * dy + dz * dz)
    return q, c


@batch_kernel
def _path_lengths(joints, positions, joint_distance, cartesian_distance):  # (B, m, dof), (B, m, 3) -> (B,), (B,)
    for b in prange(joints.shape[0]):
        joint_distance[b], cartesian_distance[b] = _row_lengths(b, joints, positions)


def speed_timing(joints: torch.Tensor, velocity_limits: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Segment durations (B, m-1) [s] at the speed limits, dt_i = max_j |dq_ij| / v_max,j, and their sums f_t
    (B,) [s]; joints (B, m, dof) [rad], velocity_limits (dof,) [rad/s], float64 CPU tensors."""
    q = joints.contiguous().numpy()  # use_kernels: CPU float64, no gradient
    B, m, _ = q.shape
    durations, total = np.empty((B, max(m - 1, 0))), np.empty(B)
    if B < PARALLEL_MIN_ITEMS:
        _speed_timing_serial(q, velocity_limits.contiguous().numpy(), durations, total)
    else:
        match_torch_threads(B)
        _speed_timing(q, velocity_limits.contiguous().numpy(), durations, total)
    return torch.from_numpy(durations), torch.from_numpy(total)


def path_lengths(joints: torch.Tensor, positions: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """f_q (B,) [rad], the summed absolute joint motion, and f_dis (B,) [m], the Cartesian length, of joint paths
    (B, m, dof) [rad] with flange positions (B, m, 3) [m], float64 CPU tensors."""
    B = joints.shape[0]
    joint_distance, cartesian_distance = np.empty(B), np.empty(B)
    match_torch_threads(B)
    _path_lengths(joints.contiguous().numpy(), positions.contiguous().numpy(),
                  joint_distance, cartesian_distance)
    return torch.from_numpy(joint_distance), torch.from_numpy(cartesian_distance)


@row_kernel
def _row_costs(b, s, rows, tables, out):
    """Row b of :func:`path_costs` (scenario s): ``out.values[:, b]`` = f_t, f_q, f_dis, f_ob, f_s, f, fitness
    and ``out.feasible[b]`` (rows: :class:`~nurbs_env.kernels.structures.CostRows`, tables:
    :class:`~nurbs_env.kernels.structures.CostTables`, out: :class:`~nurbs_env.kernels.structures.CostOutputs`)."""
    converged, penalties, values = rows.converged, tables.penalties, out.values
    f_q, f_dis = _row_lengths(b, rows.joints, rows.positions)  # Eqs. 19-20
    ok = rows.within_limits[b] and rows.max_jump[b] <= tables.jump_threshold[s]
    for i in range(converged.shape[1]):
        ok = ok and converged[b, i]
    out.feasible[b] = ok
    f_t = rows.travel_time[b]
    f_ob = penalties[s, 0] * float(rows.collisions[b])
    f_s = penalties[s, 1] * (0.0 if ok else 1.0)
    f = f_t + f_q + f_dis + f_ob + f_s  # Eq. 17, left to right as PathProblem sums cost.terms
    values[0, b] = f_t
    values[1, b] = f_q
    values[2, b] = f_dis
    values[3, b] = f_ob
    values[4, b] = f_s
    values[5, b] = f
    values[6, b] = 1.0 / (1.0 + f)  # Eq. 23


@batch_kernel
def _path_costs_parallel(scenario, rows_t, tables_t, out_t):
    """:func:`path_costs` of many paths, its structures passed as plain tuples and rebuilt here by name: numba
    types a named tuple that Python passes in about 1.4 us, a plain tuple in its C dispatcher."""
    rows, tables, out = CostRows(*rows_t), CostTables(*tables_t), CostOutputs(*out_t)
    for b in prange(rows.joints.shape[0]):
        _row_costs(b, scenario[b], rows, tables, out)


@row_kernel
def _path_costs_serial(scenario, rows_t, tables_t, out_t):
    """:func:`_path_costs_parallel` on one thread, for few paths (no thread-team launch: a few us, more than the
    work)."""
    rows, tables, out = CostRows(*rows_t), CostTables(*tables_t), CostOutputs(*out_t)
    for b in range(rows.joints.shape[0]):
        _row_costs(b, scenario[b], rows, tables, out)


def path_costs(travel_time: torch.Tensor, joints: torch.Tensor, positions: torch.Tensor, converged: torch.Tensor,
               within_limits: torch.Tensor, max_jump: torch.Tensor, collisions: torch.Tensor,
               tables: CostTables, scenario: np.ndarray | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """Eq. 17's terms, their sum and the fitness of B paths in one pass per path (float64 CPU tensors).

    Args:
        travel_time: (B,) f_t [s] from the time law.
        joints: (B, m, dof) [rad] the refined joint paths (rows padded with their last point).
        positions: (B, m, 3) [m] their flange positions.
        converged: (B, n) bool, the iterative IK at the samples. within_limits: (B,) bool. max_jump: (B,) [rad].
        collisions: (B,) int64 samples in collision.
        tables: per scenario (S rows, :class:`~nurbs_env.kernels.structures.CostTables`): ``jump_threshold``
            (S,) [rad] (f_s where ``max_jump`` exceeds it) and ``penalties`` (S, 2): f_ob per sample in collision
            (1000 n) and f_s (10 n max_iterations) (:func:`nurbs_env.cost.penalty_weights`).
        scenario: (B,) int64 each row's scenario (default: all 0).

    Returns:
        ``(values (7, B), feasible (B,) bool)``: rows f_t, f_q, f_dis, f_ob, f_s (the terms in the order of
        :data:`nurbs_env.cost.TERMS`), their sum f and the fitness 1 / (1 + f); feasible as
        ``PathProblem.ik_feasible`` (IK converged at every sample, within the ranges, no jump).
    """
    B = joints.shape[0]
    if scenario is None:
        scenario = np.zeros(B, dtype=np.int64)
    values, feasible = np.empty((7, B)), np.empty(B, dtype=np.bool_)
    c = np.ascontiguousarray  # no copy where the tensor is contiguous (as the joint path builds them)
    rows = CostRows(c(joints.numpy()), c(positions.numpy()), c(travel_time.numpy()), c(converged.numpy()),
                    c(within_limits.numpy()), c(max_jump.numpy()), c(collisions.numpy()))
    out = CostOutputs(values, feasible)
    if B < PARALLEL_MIN_ITEMS:
        _path_costs_serial(scenario, rows[:], tables[:], out[:])
    else:
        match_torch_threads(B)
        _path_costs_parallel(scenario, rows[:], tables[:], out[:])
    return torch.from_numpy(values), torch.from_numpy(feasible)
