"""The torch backend: the stages of an evaluation as torch code, on any device and dtype, with autograd.

The reference implementation (:mod:`nurbs_env.backend`). Its stages take one scenario (``len(scenes) == 1``);
:mod:`nurbs_env.backend.pipeline` evaluates a batch on several scenarios one scenario at a time. It calls only
torch functions (:mod:`nurbs_env.nurbs`, :mod:`nurbs_env.joint_path`, :mod:`nurbs_env.time_law`,
:mod:`nurbs_env.collision`, :mod:`nurbs_env.cost`), none of which runs a kernel.

The one exception is the joint path of a float32 problem: the branch decisions near the wrist pole need
float64, so that stage runs on the problem's float64 twin (:meth:`~nurbs_env.problem.PathProblem.float64_twin`),
which picks its own backend, and is cast back.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import torch
from torch import Tensor

from .. import cost
from ..collision import samples_in_collision
from ..joint_path import (
    JointPath, _nearest_equivalent, closed_form, refined_joint_path, robot_mdh, sampled_joint_path, solve_joint_path,
)
from ..path import interpolate_joints
from ..time_law import Timing, topp

__all__ = ["TORCH", "TorchBackend", "unit_quaternions"]


def unit_quaternions(points: Tensor) -> Tensor:
    """Curve points (..., 7) as poses: xyz [m] and the quaternion part normalised."""
    quat = points[..., 3:] / points[..., 3:].norm(dim=-1, keepdim=True).clamp_min(1e-12)
    return torch.cat([points[..., :3], quat], -1)


def _cast(x, dtype: torch.dtype):
    """A (nested) named tuple of tensors with its floating tensors cast to ``dtype``."""
    if isinstance(x, Tensor):
        return x.to(dtype) if x.is_floating_point() else x
    return type(x)(*(_cast(v, dtype) for v in x))


def _one(scenes):
    """The problem of a one-scenario ``scenes`` (the torch stages take one scenario's data)."""
    if len(scenes) != 1:
        raise ValueError(f"the torch backend's stages take one scenario; got {len(scenes)} (evaluate them through "
                         "nurbs_env.backend.pipeline, which groups the rows by scenario)")
    return scenes.first


def poses_at(p, weights: Tensor, control_points: Tensor, rows: Tensor, u: Tensor) -> Tensor:
    """Poses (K, 7) of the curves ``rows`` (K,) of problem ``p`` at ``u`` (K,): xyz [m] + unit quaternion."""
    return unit_quaternions(p.nurbs.points_at(control_points, weights, rows, u))


def collisions_along(p, joints: Tensor, sample_index: Tensor | None = None, *, u: Tensor | None = None,
                     count: Tensor | None = None, solve=None) -> tuple[Tensor, Tensor]:
    """Samples in collision (B,) and clearance (B,) [m] of problem ``p``'s arm along joint paths (B, m, dof).

    ``joints`` are the samples (``sample_index`` None) or a finer joint path through them, with ``sample_index``
    (B, n) the samples' positions in it (padded rows are fine). Without ``solve`` the motion between consecutive
    configurations is the straight line in joint space, certified by
    :meth:`~nurbs_env.collision.ArmObstacleModel.motion_clearance`; with ``solve`` (a
    :data:`~nurbs_env.collision.CurveSolver`), ``u`` (B, m) and ``count`` (B,) it is the curve's IK, certified by
    :meth:`~nurbs_env.collision.ArmObstacleModel.curve_clearance`. Sample i counts as in collision when anything
    from it up to and including sample i+1 collides (:func:`~nurbs_env.collision.samples_in_collision`);
    clearance is the minimum over the whole continuous motion.
    """
    model = p.collision_model
    motion = model.motion_clearance(joints) if solve is None else model.curve_clearance(joints, u, solve, count=count)
    if sample_index is None:
        sample_index = torch.arange(joints.shape[1], device=joints.device).expand(joints.shape[0], -1)  # (B, n)
    hit = samples_in_collision(motion.points, motion.segments, sample_index)  # (B, n)
    return hit.sum(dim=1), motion.clearance


def no_obstacles(jp: JointPath) -> tuple[Tensor, Tensor, None]:
    """The collision stage without obstacles: counts 0, clearance +inf (B,) each."""
    joints = jp.refined.joints
    B = joints.shape[0]
    return (torch.zeros(B, dtype=torch.int64, device=joints.device),
            torch.full((B,), math.inf, dtype=joints.dtype, device=joints.device), None)


def ik_feasible(p, jp: JointPath) -> Tensor:
    """(B,) bool: IK converged at every sample, the path fits the ranges and has no jump (f_s = 0)."""
    return jp.converged.all(dim=1) & jp.within_limits & (jp.max_jump <= p.ik.jump_threshold)


def details(p, jp: JointPath, poses: Tensor, timing: Timing, control_points: Tensor, rnea=None) -> dict:
    """The trajectory at the samples and on the refined path (the fields of
    :class:`~nurbs_env.problem.PathResult`); ``rnea`` as :meth:`~nurbs_env.time_law.Timing.details` takes it."""
    refined = jp.refined
    law = timing.details(p.robot, rnea)  # times, velocities, accelerations, torques at the refined points
    index = refined.sample_index  # (B, n)
    take = lambda x: torch.gather(x, 1, index[..., None].expand(-1, -1, x.shape[-1]))  # noqa: E731
    trajectory = {k: v for k, v in law.items() if k.startswith("trajectory_")}
    return dict(
        u=p.nurbs.u, knots=p.nurbs.knots, control_points=control_points, poses=poses,
        joints=jp.joints, times=torch.gather(law["times"], 1, index), joint_velocities=take(law["joint_velocities"]),
        joint_accelerations=take(law["joint_accelerations"]), torques=take(law["torques"]),
        refined_u=refined.u, refined_joints=refined.joints, refined_times=law["times"],
        refined_count=refined.count, refined_sample_index=index, **trajectory,
    )


def sum_terms(terms: dict[str, Tensor]) -> tuple[Tensor, Tensor]:
    """(cost f, fitness) (B,) of the terms, summed in the order of Eq. 17: f_t + f_q + f_dis + f_ob + f_s."""
    values = iter(terms.values())
    total = next(values)
    for value in values:
        total = total + value
    return total, cost.fitness(total)


class TorchBackend:
    """The stages as torch code (see the module docstring); ``rows`` are ignored (one scenario)."""

    name = "torch"
    topp = staticmethod(topp)  # TOPP-RA of joint paths (the time law's solver), for tests and tools

    def per_row_scenarios(self, scenes) -> bool:
        return False  # one scenario per pass: the pipeline groups a batch's rows by scenario

    def curve(self, scenes, weights: Tensor, rows=None) -> Tensor:
        return _one(scenes).nurbs.control_points(weights, check=False)

    def joint_path(self, scenes, weights: Tensor, control_points: Tensor, rows=None) -> tuple[JointPath, Tensor]:
        p = _one(scenes)
        ik = p.ik
        B = weights.shape[0]
        if ik.method == "analytic" and p.dtype != torch.float64:
            # The branch decisions near the wrist pole need float64: tracked in float32, 4 of 12 random
            # paths of paper-free took other wrist turns (up to 5.7 rad more joint travel).
            twin = p.float64_twin()
            w64 = weights.to(torch.float64)
            jp, poses = twin.joint_path(w64, twin.curve(w64))
            return _cast(jp, p.dtype), poses.to(p.dtype)
        pose_at = lambda rows, u: poses_at(p, weights, control_points, rows, u)  # noqa: E731
        if ik.method == "analytic":
            grid = unit_quaternions(p.nurbs.points_on(control_points, weights, p.grid_basis))  # (B, n0, 7)
            return refined_joint_path(
                p.robot, pose_at, p.grid, grid, p.nurbs.u_via, p.via_joints, branch=p.branch,
                max_iterations=ik.max_iterations, pos_tol=ik.pos_tol, rot_tol=ik.rot_tol, damping=ik.damping,
            )
        u, is_sample = p.sampled_grid  # the samples and every via point
        points = pose_at(torch.arange(B, device=p.device).repeat_interleave(u.shape[0]), u.repeat(B))
        points = points.reshape(B, u.shape[0], 7)
        joints, result = solve_joint_path(
            p.robot, points, interpolate_joints(u, p.nurbs.u_via, p.via_joints), method=ik.method,
            max_iterations=ik.max_iterations, pos_tol=ik.pos_tol, rot_tol=ik.rot_tol, damping=ik.damping,
            branch=p.branch,
        )
        jp = sampled_joint_path(joints, u, points[..., :3], result.converged, result.iterations,
                                p.robot.joint_limits, is_sample)
        return jp, points[:, is_sample]

    def timing(self, scenes, jp: JointPath) -> Timing:
        return scenes.first.time_law(jp.refined.u, jp.refined.joints)

    def collisions(self, scenes, jp: JointPath, weights: Tensor, control_points: Tensor, rows=None):
        p = _one(scenes)
        if p.collision_model.obstacles.shape[0] == 0:
            return no_obstacles(jp)
        refined = jp.refined
        solve = self.curve_solver(scenes, weights, control_points) if p.ik.method == "analytic" else None
        collisions, clearance = collisions_along(p, refined.joints, refined.sample_index, u=refined.u,
                                                 count=refined.count, solve=solve)
        return collisions, clearance, None

    def curve_solver(self, scenes, weights: Tensor, control_points: Tensor,
                     rows=None) -> Callable[[Tensor, Tensor, Tensor], Tensor]:
        p = _one(scenes)
        solve = closed_form(robot_mdh(p.robot), p.robot.joint_limits, p.branch)

        def at(rows: Tensor, u: Tensor, near: Tensor) -> Tensor:
            poses = poses_at(p, weights, control_points, rows, u)  # (K, 7)
            return _nearest_equivalent(near, solve(poses, interpolate_joints(u, p.nurbs.u_via, p.via_joints)))

        return at

    def cost_terms(self, scenes, jp: JointPath, timing: Timing, collisions: Tensor):
        p = scenes.first  # the cost scales are shared by the scenes
        feasible = ik_feasible(p, jp)
        refined = jp.refined
        terms = cost.terms(timing.duration, refined.joints, refined.positions, collisions, ~feasible,
                           p.ik.max_iterations, n_samples=p.n_samples)
        total, fitness = sum_terms(terms)
        return terms, total, fitness, feasible

    def details(self, scenes, jp: JointPath, poses: Tensor, timing: Timing, control_points: Tensor,
                rows=None) -> dict:
        return details(scenes.first, jp, poses, timing, control_points)


TORCH = TorchBackend()
