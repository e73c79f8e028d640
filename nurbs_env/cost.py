"""The paper's cost terms (Section 3.1-3.2, Eqs. 17-23) for batches of sampled paths.

f = f_t + f_q + f_dis + f_ob + f_s (Eq. 17), unweighted as in the paper; fitness = 1 / (1 + f)
(Eq. 23). Every function takes batch-first tensors and returns one value per path (B,).
"""

from __future__ import annotations

from typing import NamedTuple

import torch
from torch import Tensor



class Term(NamedTuple):
    """One cost term: its key in ``PathResult.terms`` (and in env infos, run records, tables)."""

    name: str
    symbol: str  # the paper's symbol
    unit: str
    description: str


#: The cost terms of Eq. 17, in its order: the one place their names, units and meanings are written.
TERM_TABLE: tuple[Term, ...] = (
    Term("time", "f_t", "s", "travel time at the joint velocity and acceleration limits (Eq. 18)"),
    Term("joint_distance", "f_q", "rad", "summed absolute joint motion along the path (Eq. 19)"),
    Term("cartesian_distance", "f_dis", "m", "length of the end-effector path (Eq. 20)"),
    Term("obstacle", "f_ob", "-", "1000 k n for k of the n samples in collision (Eqs. 21-22)"),
    Term("singularity", "f_s", "-", "10 n max_iterations where the IK failed on the path, else 0"),
)

#: Names of the cost terms, in the order of Eq. 17.
TERMS: tuple[str, ...] = tuple(t.name for t in TERM_TABLE)

#: term name -> unit.
TERM_UNITS: dict[str, str] = {t.name: t.unit for t in TERM_TABLE}

OBSTACLE_WEIGHT = 1000.0  # f_ob = 1000 k n (Section 3.2)
SINGULARITY_WEIGHT = 10.0  # f_s = 10 n max_iterations (Section 3.2)


def joint_distance(joints: Tensor) -> Tensor:
    """f_q (Eq. 19): sum over segments and joints of |q_{i+1,j} - q_{i,j}|, (B, n, dof) -> (B,) [rad]."""
    return joints.diff(dim=1).abs().sum(dim=(1, 2))


def cartesian_distance(positions: Tensor) -> Tensor:
    """f_dis (Eq. 20): the Cartesian path length, sum of segment lengths, (B, n, 3) -> (B,) [m].

    Eq. 20 as printed sums the norms of the positions themselves, which measures how far the
    samples lie from the robot base, not the travelled distance the text describes ("total ...
    traveling distance, in meter"); the path length is what the text means.
    """
    return positions.diff(dim=1).norm(dim=-1).sum(dim=1)


def penalty_weights(n_samples: int, max_iterations: int) -> tuple[float, float]:
    """(f_ob per sample in collision, f_s where the IK failed): (1000 n, 10 n max_iterations) (Section 3.2)."""
    return OBSTACLE_WEIGHT * n_samples, SINGULARITY_WEIGHT * n_samples * max_iterations


def obstacle_penalty(collisions: Tensor, n_samples: int, dtype: torch.dtype) -> Tensor:
    """f_ob (Eqs. 21-22, Section 3.2): 1000 k n for k of the n samples in collision, (B,) -> (B,)."""
    return penalty_weights(n_samples, 1)[0] * collisions.to(dtype)


def singularity_penalty(failed: Tensor, n_samples: int, max_iterations: int, dtype: torch.dtype) -> Tensor:
    """f_s (Section 3.2): 10 n max_iterations where the IK failed anywhere on the path, else 0, (B,) -> (B,)."""
    return penalty_weights(n_samples, max_iterations)[1] * failed.to(dtype)


def terms(travel_time: Tensor, joints: Tensor, positions: Tensor, collisions: Tensor, ik_failed: Tensor,
          max_iterations: int, *, n_samples: int | None = None) -> dict[str, Tensor]:
    """Every term of Eq. 17 for B paths, keyed by :data:`TERMS` in order.

    Args:
        travel_time: (B,) f_t [s], from the time law.
        joints: (B, m, dof) [rad] the joint path (the refined path's m points).
        positions: (B, m, 3) [m] the end-effector positions at those points.
        collisions: (B,) samples in collision.
        ik_failed: (B,) bool, the IK failed somewhere on the path.
        max_iterations: the IK's iteration limit (scales f_s).
        n_samples: n of the penalties 1000 k n and 10 n max_iterations; default m.

    Returns:
        dict name -> (B,) tensor, in the order of :data:`TERMS`.
    """
    n, dtype = joints.shape[-2] if n_samples is None else n_samples, travel_time.dtype
    f_q, f_dis = joint_distance(joints), cartesian_distance(positions)
    values = (travel_time, f_q, f_dis,
              obstacle_penalty(collisions, n, dtype), singularity_penalty(ik_failed, n, max_iterations, dtype))
    return dict(zip(TERMS, values, strict=True))


def fitness(cost: Tensor) -> Tensor:
    """Eq. 23: fitness = 1 / (1 + f), (B,) -> (B,)."""
    return 1.0 / (1.0 + cost)


def lower_bound(via_positions: Tensor, via_joints: Tensor, velocity_limits: Tensor, joints: int = 3) -> float:
    """A lower bound on f for any path through the via points (so ``fitness(bound)`` bounds the fitness).

    Every path passes through the via positions, so f_dis >= the chord length of the via
    positions; joints 1-3 are fixed by the wrist-centre position, so f_q >= the via-to-via travel
    of those joints, and each via-to-via stretch takes at least max_j |dq_j| / v_max,j over them
    (f_t). f_ob and f_s are >= 0. Joints 4-6 add nothing: the wrist may meet a via orientation
    with its joints shifted by whole turns.

    Args:
        via_positions: (K, 3) [m].
        via_joints: (K, dof) [rad] joint vectors at the via points.
        velocity_limits: (dof,) [rad/s].
        joints: how many leading joints are fixed by position (3 for a spherical-wrist arm).

    Returns:
        The bound on f (chord [m] + joint travel [rad] + time [s]).
    """
    chord = (via_positions[1:] - via_positions[:-1]).norm(dim=-1).sum()
    dq = (via_joints[1:, :joints] - via_joints[:-1, :joints]).abs()  # (K-1, joints)
    travel = dq.sum()
    time = (dq / velocity_limits[:joints]).amax(dim=-1).sum()
    return float(chord + travel + time)
