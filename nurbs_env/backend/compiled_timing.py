"""The compiled time laws: TOPP-RA, the speed law and the inverse dynamics of the details, as numba kernels.

:func:`topp` is :func:`nurbs_env.time_law.topp` by :mod:`nurbs_env.kernels.reachability` (one loop per path: the
same grid, padding, x, s'' and times, bit for bit under velocity and acceleration limits, to 1e-11 relative with
torque limits); :func:`time_law` applies a :class:`~nurbs_env.time_law.TimeLaw` as :meth:`TimeLaw.__call__
<nurbs_env.time_law.TimeLaw.__call__>` does, by the kernels; :func:`inverse_dynamics` is ``robot.rnea`` by the
RNEA kernel, whose fixed-order recursion gives a configuration the same bits in any batch and on any CPU (torch's
vectorised trigonometry does not). CPU float64 tensors without gradients.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor

from .. import fixed_order
from ..kernels import MIN_ITEMS_TOPP, match_torch_threads
from ..kernels.structures import Dynamics, ToppLimits, ToppOutputs, ToppPaths, ToppSettings
from ..time_law import GRID_STAGES, MAX_SPLIT, TOLERANCE, JointSpline, TimeLaw, Timing, Trajectory, spline_knots

__all__ = ["inverse_dynamics", "time_law", "topp"]


def topp(u: Tensor, joints: Tensor, velocity_limits: Tensor, acceleration_limits: Tensor,
         torque_limits: Tensor | None = None, robot=None, stages: int = GRID_STAGES, tolerance: float = TOLERANCE,
         refinements: int = 3) -> Trajectory:
    """:func:`nurbs_env.time_law.topp` (the same arguments and result) by the compiled kernel."""
    u, knots, stops = spline_knots(u, joints, velocity_limits, torque_limits, robot)
    return _topp_paths(u, joints, knots, stops, velocity_limits, acceleration_limits, torque_limits, robot, stages,
                       tolerance, refinements)


def time_law(law: TimeLaw, u: Tensor, joints: Tensor) -> Timing:
    """``law(u, joints)`` (:meth:`nurbs_env.time_law.TimeLaw.__call__`) by the kernels: the speed law without
    acceleration limits by :func:`nurbs_env.kernels.segment_costs.speed_timing`, TOPP-RA by :func:`topp`; the
    speed law with acceleration limits is the torch code's (its forward-backward pass has no kernel)."""
    if law.name == "speed":
        if law.acceleration_limits is not None:
            return law(u, joints)
        from ..kernels.segment_costs import speed_timing

        durations, duration = speed_timing(joints, law.velocity_limits)  # (B, m-1), (B,)
        return Timing(duration, joints, durations=durations)
    traj = topp(u, joints, law.velocity_limits, law.acceleration_limits, law.torque_limits, law.robot, law.stages)
    return Timing(traj.duration, joints, trajectory=traj)


def inverse_dynamics(robot):
    """``robot.rnea`` by the RNEA kernel (:func:`nurbs_env.kernels.reachability.inverse_dynamics_many`):
    ``(q, qd, qdd) (..., dof) -> torques (..., dof)`` [N m], for :meth:`nurbs_env.time_law.Timing.details`."""
    from ..kernels.reachability import dynamics_constants, inverse_dynamics_many

    def rnea(q: Tensor, qd: Tensor, qdd: Tensor) -> Tensor:
        flat = [np.ascontiguousarray(x.detach().reshape(-1, x.shape[-1]).numpy()) for x in (q, qd, qdd)]
        tau = np.empty_like(flat[0])
        inverse_dynamics_many(dynamics_constants(robot), *flat, tau)
        return torch.from_numpy(tau).reshape(q.shape)

    return rnea


def _topp_paths(u: Tensor, joints: Tensor, knots: Tensor, stops: Tensor, velocity_limits: Tensor,
                acceleration_limits: Tensor, torque_limits: Tensor | None, robot, stages: int, tolerance: float,
                refinements: int) -> Trajectory:
    """:func:`nurbs_env.time_law.topp` by the compiled kernel (:mod:`nurbs_env.kernels.reachability`), one loop per path: the same
    grid, x, s'' and times as the torch code (its padding included)."""
    from ..kernels.reachability import dynamics_constants, topp_paths

    B, m, dof = joints.shape
    as_np = lambda x: x.detach().contiguous().numpy()  # noqa: E731
    torque = torque_limits is not None
    if torque:
        arm = dynamics_constants(robot)
    else:  # never read
        arm = Dynamics(np.zeros((dof, 3, 3)), np.zeros((dof, 3)), np.zeros(dof), np.zeros((dof, 3)),
                       np.zeros((dof, 3, 3)), np.zeros(3))
    tau = as_np(torque_limits) if torque else np.ones(dof)
    fractions = fixed_order.linspace(stages + 1, dtype=joints.dtype)[1:-1]  # as the torch grid's
    total = knots[:, -1:]
    n_inner = int((stops & (knots > 0) & (knots < total)).sum(1).max())
    width = m + stages + n_inner  # the initial grid; grown below if a refined one does not fit
    width += width // 2
    paths = ToppPaths(as_np(knots), as_np(joints), as_np(stops))
    limits = ToppLimits(as_np(velocity_limits), as_np(acceleration_limits), tau, torque)
    settings = ToppSettings(as_np(fractions), float(tolerance), int(refinements), MAX_SPLIT)
    second = np.empty((B, m, dof))
    feasible = np.empty(B, dtype=np.bool_)
    length = np.empty(B, dtype=np.int64)
    new = np.empty((B, refinements + 1), dtype=np.int64)
    match_torch_threads(B, MIN_ITEMS_TOPP)
    while True:
        s, x, times = np.empty((B, width)), np.empty((B, width)), np.empty((B, width))
        sdd = np.empty((B, width - 1))
        topp_paths(paths, limits, arm, settings, ToppOutputs(s, x, sdd, times, second, feasible, length, new))
        if int(length.max()) <= width:
            break
        width = int(length.max())
    # the torch grid's width: its initial grid (the widest row's midpoints) plus, per round, the most points added
    full = m + stages - 1 + int(new[:, 0].max()) + int(new[:, 1:].max(0).sum())
    s, x, sdd, times = (torch.from_numpy(a) for a in (s, x, sdd, times))
    if full <= width:
        s, x, sdd, times = (a.contiguous() for a in (s[:, :full], x[:, :full], sdd[:, :full - 1], times[:, :full]))
    else:  # padding as the torch code's: the end point, at rest, at the path's duration
        more = full - width
        s = torch.cat([s, s[:, -1:].expand(B, more)], 1)
        x = torch.cat([x, x.new_zeros(B, more)], 1)
        sdd = torch.cat([sdd, sdd.new_zeros(B, more)], 1)
        times = torch.cat([times, times[:, -1:].expand(B, more)], 1)
    spline = JointSpline(knots, joints, torch.from_numpy(second))
    return Trajectory(spline, u, s, x, sdd, times, torch.from_numpy(feasible))
