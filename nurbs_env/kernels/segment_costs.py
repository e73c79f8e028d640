"""The speed time law (Eq. 18, speed limits alone) and the path-length cost terms (Eqs. 19-20) as one pass
over each joint path: what :func:`nurbs_env.path.segment_durations` and :func:`nurbs_env.cost.joint_distance` /
:func:`~nurbs_env.cost.cartesian_distance` compute with several tensor passes.

Equal to the torch functions to rounding (the sums run in path order, torch's vectorised sums in another order:
about 1e-15 relative). Parallel over the paths; float64 arrays, batch first.
"""

from __future__ import annotations

import numpy as np
import torch
from numba import njit, prange

from . import match_torch_threads

__all__ = ["path_lengths", "speed_timing"]


@njit(parallel=True, cache=True)
def _speed_timing(joints, velocity_limits, durations, total):  # (B, m, dof), (dof,) -> (B, m-1), (B,)
    B, m, dof = joints.shape
    for b in prange(B):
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


@njit(parallel=True, cache=True)
def _path_lengths(joints, positions, joint_distance, cartesian_distance):  # (B, m, dof), (B, m, 3) -> (B,), (B,)
    B, m, dof = joints.shape
    for b in prange(B):
        q = 0.0
        c = 0.0
        for i in range(m - 1):
            for j in range(dof):
                q += abs(joints[b, i + 1, j] - joints[b, i, j])
            dx = positions[b, i + 1, 0] - positions[b, i, 0]
            dy = positions[b, i + 1, 1] - positions[b, i, 1]
            dz = positions[b, i + 1, 2] - positions[b, i, 2]
            c += np.sqrt(dx * dx + dy * dy + dz * dz)
        joint_distance[b] = q
        cartesian_distance[b] = c


def speed_timing(joints: torch.Tensor, velocity_limits: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Segment durations (B, m-1) [s] at the speed limits, dt_i = max_j |dq_ij| / v_max,j, and their sums f_t
    (B,) [s]; joints (B, m, dof) [rad], velocity_limits (dof,) [rad/s], float64 CPU tensors."""
    q = joints.contiguous().numpy()  # use_kernels: CPU float64, no gradient
    B, m, _ = q.shape
    durations, total = np.empty((B, max(m - 1, 0))), np.empty(B)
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
