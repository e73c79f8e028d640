"""The paper's path problem as one batched function of the NURBS weights: ``PathProblem.evaluate``.

A weight vector w in [1, 10]^16 (the paper's bounds; the curve depends only on the ratios of the
weights, so w and c w give the same path and the bounds only normalise the search) defines a
degree-4 NURBS through the scenario's via poses (:mod:`nurbs_env.nurbs`). ``evaluate`` samples it,
solves the IK of every sample, times the joint path, checks the arm against the obstacles and sums
the paper's cost f (Eq. 17, :mod:`nurbs_env.cost`); fitness = 1 / (1 + f) (Eq. 23).

It is a pure function of its input: no state is carried from one call to the next, so a result never
depends on what was evaluated before, and the same input gives an identical output.

Fitness bound: every path passes through the via points, so f >= chord length of the via positions
+ via-to-via travel of joints 1-3 + the matching minimum time (:func:`nurbs_env.cost.lower_bound`);
on the paper's via points about 4.95 m + 6.72 rad + 1.73 s = 13.4, i.e. fitness <= 0.069. The paper's
PSO-WC switch at fitness 0.1 can therefore never fire on its scenarios.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from pathlib import Path

import numpy as np
import torch
from torch import Tensor

from . import cost
from .collision import ArmObstacleModel, samples_in_collision
from .nurbs import DEGREE, NurbsPath, bspline_basis
from .joint_path import (
    JointPath, TrackingGrid, refined_joint_path, robot_mdh, sampled_joint_path, singular_via_points,
    solve_joint_path, via_branch,
)
from .path import interpolate_joints, segment_durations, time_derivatives, time_stamps
from .robots import Robot, kr15
from .robots.analytic_ik import nearest_solution
from .rotations import make_continuous, matrix_to_quaternion, quaternion_to_matrix
from .scenarios import Scenario, ScenarioError, load as load_scenario

__all__ = ["PathProblem", "PathResult"]

@dataclass(frozen=True)
class PathResult:
    """What :meth:`PathProblem.evaluate` returns for B weight vectors (batch first).

    Always: weights (B, 16); fitness (B,) = 1 / (1 + cost); cost (B,) = sum of ``terms``;
    terms: dict of (B,) tensors keyed by :data:`nurbs_env.cost.TERMS` (``time`` [s], ``joint_distance``
    [rad], ... : units and meanings in ``cost.TERM_TABLE``); collisions (B,) int64 samples in collision; clearance (B,)
    minimum signed distance of the arm to the obstacles [m] (inf without obstacles, < 0 inside);
    ik_converged (B,) bool: the IK succeeded at every sample with a continuous joint path inside the
    joint ranges (f_s = 0).

    With ``details=True`` (else None): u (n,), knots (21,), control_points (B, 16, 7), poses (B, n, 7)
    xyz [m] + unit quaternion (w, x, y, z), joints (B, n, 6) [rad], times (B, n) [s] from 0 to f_t,
    joint_velocities (B, n, 6) [rad/s], joint_accelerations (B, n, 6) [rad/s^2], torques (B, n, 6) [N m]
    (all at the n samples); and the refined joint path that the cost terms are summed over
    (:mod:`nurbs_env.joint_path`): refined_u (B, m), refined_joints (B, m, 6) [rad], refined_times (B, m)
    [s], refined_count (B,) points per row (rows are padded with their last point), refined_sample_index
    (B, n) where each sample sits in those rows.
    """

    weights: Tensor
    fitness: Tensor
    cost: Tensor
    terms: dict[str, Tensor]
    collisions: Tensor
    clearance: Tensor
    ik_converged: Tensor
    u: Tensor | None = None
    knots: Tensor | None = None
    control_points: Tensor | None = None
    poses: Tensor | None = None
    joints: Tensor | None = None
    times: Tensor | None = None
    joint_velocities: Tensor | None = None
    joint_accelerations: Tensor | None = None
    torques: Tensor | None = None
    refined_u: Tensor | None = None
    refined_joints: Tensor | None = None
    refined_times: Tensor | None = None
    refined_count: Tensor | None = None
    refined_sample_index: Tensor | None = None

    def __len__(self) -> int:
        return self.fitness.shape[0]


class PathProblem:
    """The NURBS-weight design problem of the paper on one scenario.

    Args:
        scenario: a :class:`~nurbs_env.scenarios.Scenario`, a built-in name (``"paper-free"``,
            ``"paper-obstacle"``) or the path of a TOML scenario file.
        robot: the arm (default :func:`nurbs_env.robots.kr15`); moved to ``dtype``/``device``.
        dtype, device: of every tensor computed (float64 CPU by default).

    Attributes:
        scenario, robot, dim (16), bounds (lower (16,), upper (16,)) numpy float64, n_samples,
        via_poses (K, 7), via_joints (K, 6) [rad], obstacles (M, 5) (x0, y0, r, z_min, z_max) [m],
        collision_model (:class:`~nurbs_env.collision.ArmObstacleModel`: link capsules, end effector).
    """

    def __init__(
        self,
        scenario: Scenario | str | Path,
        *,
        robot: Robot | None = None,
        dtype: torch.dtype = torch.float64,
        device: str | torch.device = "cpu",
    ) -> None:
        source = None if isinstance(scenario, Scenario) else str(scenario)
        if not isinstance(scenario, Scenario):
            scenario = load_scenario(scenario)
        self.scenario = scenario
        self.robot = (robot if robot is not None else kr15()).to(device=device, dtype=dtype)
        self.dtype, self.device = dtype, torch.device(device)
        as_tensor = lambda x: torch.as_tensor(np.asarray(x, dtype=np.float64), device=self.device).to(dtype)  # noqa: E731

        self.via_joints, self.via_poses = self._via_points(scenario, as_tensor)
        self._check_via_points(source)
        tangents = None if scenario.tangents is None else as_tensor(scenario.tangents)
        curvatures = None if scenario.end_curvatures is None else as_tensor(scenario.end_curvatures)
        self._nurbs = NurbsPath.build(self.via_poses, tangents, curvatures, n_samples=int(scenario.n_samples))
        self._q_ref = interpolate_joints(self._nurbs.u, self._nurbs.u_via, self.via_joints)  # (n, 6)
        self._branch = via_branch(self.robot, self.via_joints)  # closed-form branch of the via points
        delta = 100.0 * math.sqrt(torch.finfo(dtype).eps)  # one-sided points beside singular via points (u)
        self._grid = TrackingGrid.build(self._nurbs.u, self._nurbs.u_via, singular_via_points(self.via_joints), delta)
        self._grid_basis = bspline_basis(self._nurbs.knots, self._grid.u, DEGREE, 0)[0]  # (n0, 16)
        self.obstacles = as_tensor(scenario.obstacles).reshape(-1, 5)  # (M, 5)
        self.velocity_limits = (
            self.robot.velocity_limits if scenario.velocity_limits is None else as_tensor(scenario.velocity_limits)
        )
        self.acceleration_limits = (
            None if scenario.acceleration_limits is None else as_tensor(scenario.acceleration_limits)
        )
        self.collision_model = ArmObstacleModel.build(self.robot, self.obstacles, float(scenario.link_radius))
        lower, upper = scenario.weight_bounds
        self.bounds = (np.full(self.dim, float(lower)), np.full(self.dim, float(upper)))

    # ------------------------------------------------------------------ properties

    @property
    def dim(self) -> int:
        """Number of NURBS weights (16 for 7 via points)."""
        return self._nurbs.n_control_points

    @property
    def tangents(self) -> Tensor:
        """(K, 7) the tangents dC/du assigned at the via points (the scenario's, or the defaults)."""
        return self._nurbs.tangents

    @property
    def u_via(self) -> Tensor:
        """(K,) chord-length parameters of the via points."""
        return self._nurbs.u_via

    @property
    def n_samples(self) -> int:
        return self._nurbs.n_samples

    @property
    def ik(self):
        """The scenario's IK settings."""
        return self.scenario.ik

    def fitness_bound(self) -> float:
        """Upper bound on the fitness of any path through the via points (see the module docstring)."""
        f = cost.lower_bound(self.via_poses[:, :3], self.via_joints, self.velocity_limits)
        return 1.0 / (1.0 + f)

    # ------------------------------------------------------------------ evaluation

    def evaluate(self, weights, details: bool = False) -> PathResult:
        """The paper's cost and fitness for a batch of weight vectors.

        The stages, each a public method: :meth:`curve` (the 16 x 16 solve) -> :meth:`joint_path`
        (the continuous IK solution, refined) -> :meth:`timing` (Eq. 18 over the refined path) ->
        :meth:`collisions` -> :meth:`cost_terms`.

        Args:
            weights: (B, 16) or (16,) NURBS weights inside ``bounds``, torch tensor or numpy array.
            details: also return the path, joints, times, joint velocities/accelerations and torques.

        Returns:
            :class:`PathResult` with batch size B (1 for a (16,) input).

        Raises:
            ValueError: wrong shape, non-finite or out-of-bounds weights.
        """
        w = self._check_weights(weights)
        control_points = self.curve(w)
        jp, poses = self.joint_path(w, control_points)
        durations = self.timing(jp)
        collisions, clearance = self.collisions(jp)
        terms = self.cost_terms(jp, durations, collisions)
        total = sum(terms.values())
        out = dict(weights=w, fitness=cost.fitness(total), cost=total, terms=terms,
                   collisions=collisions, clearance=clearance, ik_converged=self.ik_feasible(jp))
        if details:
            out.update(self._details(jp, poses, durations, control_points))
        return PathResult(**out)

    __call__ = evaluate

    # ------------------------------------------------------------------ stages

    def curve(self, weights: Tensor) -> Tensor:
        """Control points (B, 16, 7) of the NURBS through the via points (Eq. 16), weights (B, 16) checked."""
        return self._nurbs.control_points(weights)

    def poses_at(self, weights: Tensor, control_points: Tensor, rows: Tensor, u: Tensor) -> Tensor:
        """Poses (K, 7) of the curves ``rows`` (K,) at ``u`` (K,): xyz [m] + unit quaternion (w, x, y, z)."""
        return _unit_quaternions(self._nurbs.points_at(control_points, weights, rows, u))

    def joint_path(self, weights: Tensor, control_points: Tensor) -> tuple[JointPath, Tensor]:
        """The joint path of each curve and the sample poses (B, n, 7).

        ``ik.method = "analytic"`` (default): the continuous IK solution refined where a joint moves
        more than :data:`~nurbs_env.joint_path.MAX_STEP` (:func:`~nurbs_env.joint_path.refined_joint_path`);
        the paper's iterative IK runs at the n samples from it and decides f_s. ``"iterative"``: the
        paper's damped pseudo-inverse IK alone at the n samples, chained sample to sample (not refined).
        """
        ik = self.ik
        B = weights.shape[0]
        pose_at = lambda rows, u: self.poses_at(weights, control_points, rows, u)  # noqa: E731
        if ik.method == "analytic":
            grid = _unit_quaternions(self._nurbs.points_on(control_points, weights, self._grid_basis))  # (B, n0, 7)
            return refined_joint_path(
                self.robot, pose_at, self._grid, grid, self._nurbs.u_via, self.via_joints, branch=self._branch,
                max_iterations=ik.max_iterations, pos_tol=ik.pos_tol, rot_tol=ik.rot_tol, damping=ik.damping,
            )
        u = self._nurbs.u
        poses = pose_at(torch.arange(B, device=self.device).repeat_interleave(u.shape[0]), u.repeat(B))
        poses = poses.reshape(B, u.shape[0], 7)
        joints, result = solve_joint_path(
            self.robot, poses, self._q_ref, method=ik.method, max_iterations=ik.max_iterations,
            pos_tol=ik.pos_tol, rot_tol=ik.rot_tol, damping=ik.damping, branch=self._branch,
        )
        jp = sampled_joint_path(joints, u, poses[..., :3], result.converged, result.iterations, self.robot.joint_limits)
        return jp, poses

    def timing(self, jp: JointPath) -> Tensor:
        """Durations (B, m-1) [s] of the refined path's segments under the scenario's limits (Eq. 18)."""
        return segment_durations(jp.refined.joints, self.velocity_limits, self.acceleration_limits)

    def collisions(self, jp: JointPath) -> tuple[Tensor, Tensor]:
        """Samples in collision (B,) int64 and the clearance (B,) [m] of the arm along the joint path."""
        return self._collisions(jp.joints)

    def ik_feasible(self, jp: JointPath) -> Tensor:
        """(B,) bool: IK converged at every sample, the path fits the ranges and has no jump (f_s = 0)."""
        return jp.converged.all(dim=1) & jp.within_limits & (jp.max_jump <= self.ik.jump_threshold)

    def cost_terms(self, jp: JointPath, durations: Tensor, collisions: Tensor) -> dict[str, Tensor]:
        """The paper's terms (Eq. 17), each (B,): f_t and f_q summed over the refined path, f_dis its
        Cartesian length, f_ob from the samples in collision, f_s from :meth:`ik_feasible`."""
        refined = jp.refined
        return cost.terms(durations, refined.joints, refined.positions, collisions, ~self.ik_feasible(jp),
                          self.ik.max_iterations, n_samples=self.n_samples)

    def _details(self, jp: JointPath, poses: Tensor, durations: Tensor, control_points: Tensor) -> dict:
        """The trajectory at the samples and on the refined path (see :class:`PathResult`)."""
        refined = jp.refined
        times = time_stamps(durations)  # (B, m)
        qd, qdd = time_derivatives(refined.joints, times, refined.count)  # (B, m, 6)
        take = lambda x: torch.gather(x, 1, refined.sample_index[..., None].expand(-1, -1, x.shape[-1]))  # noqa: E731
        joints, qd, qdd = jp.joints, take(qd), take(qdd)
        return dict(
            u=self._nurbs.u, knots=self._nurbs.knots, control_points=control_points, poses=poses,
            joints=joints, times=torch.gather(times, 1, refined.sample_index), joint_velocities=qd,
            joint_accelerations=qdd, torques=self.robot.rnea(joints, qd, qdd, check=False),
            refined_u=refined.u, refined_joints=refined.joints, refined_times=times, refined_count=refined.count,
            refined_sample_index=refined.sample_index,
        )


    # ------------------------------------------------------------------ pieces

    def _check_weights(self, weights) -> Tensor:
        name = "weights"
        if isinstance(weights, np.ndarray) or not isinstance(weights, Tensor):
            try:
                array = np.asarray(weights)
                if array.dtype.kind not in "fiu":
                    raise TypeError(f"dtype {array.dtype}")
                weights = torch.as_tensor(array.astype(np.float64))
            except (TypeError, ValueError) as err:
                raise ValueError(f"{name} must be a (B, {self.dim}) or ({self.dim},) array of real numbers; "
                                 f"got {weights!r}") from err
        given = tuple(weights.shape)
        if weights.ndim == 1:
            weights = weights[None]
        if weights.ndim != 2 or weights.shape[1] != self.dim or weights.shape[0] == 0:
            raise ValueError(f"{name} must have shape (B, {self.dim}) or ({self.dim},) with B >= 1; got shape {given}")
        if weights.dtype.is_complex or weights.dtype == torch.bool:
            raise ValueError(f"{name} must be real numbers; got dtype {weights.dtype}")
        if not weights.dtype.is_floating_point and weights.dtype not in (torch.int32, torch.int64):
            raise ValueError(f"{name} must be real numbers; got dtype {weights.dtype}")
        w = weights.to(device=self.device, dtype=self.dtype)
        finite = torch.isfinite(w)
        if not bool(finite.all()):
            bad = (~finite).nonzero()[0].tolist()
            raise ValueError(f"{name} must be finite; got {w[bad[0], bad[1]].item()} at index {tuple(bad)}")
        lo, hi = (float(b[0]) for b in self.bounds)
        outside = (w < lo) | (w > hi)
        if bool(outside.any()):
            bad = outside.nonzero()[0].tolist()
            raise ValueError(
                f"{name} must lie in the bounds [{lo:g}, {hi:g}]; got {w[bad[0], bad[1]].item():g} at index {tuple(bad)}"
            )
        return w

    def _via_points(self, scenario: Scenario, as_tensor) -> tuple[Tensor, Tensor]:
        """Via joints (K, 6) and sign-continuous via poses (K, 7) from the scenario's joints or poses."""
        if scenario.via_joints is not None:
            via_joints = as_tensor(scenario.via_joints)  # (K, 6)
            T = self.robot.fk(via_joints)  # (K, 4, 4)
            poses = torch.cat([T[..., :3, 3], matrix_to_quaternion(T[..., :3, :3])], -1)  # (K, 7)
        else:
            poses = as_tensor(scenario.via_poses)  # (K, 7)
            poses = torch.cat([poses[:, :3], poses[:, 3:] / poses[:, 3:].norm(dim=-1, keepdim=True)], -1)
            via_joints = self._via_joints_from_poses(poses)
        poses = torch.cat([poses[:, :3], make_continuous(poses[None, :, 3:], dim=-2)[0]], -1)
        return via_joints, poses

    def _check_via_points(self, source: str | None) -> None:
        """Via joints inside the robot's ranges, consecutive via positions distinct: else ScenarioError."""
        where = source or f"scenario {self.scenario.name!r}"
        field = "via_joints" if self.scenario.via_joints is not None else "via_poses"
        lower, upper = self.robot.joint_limits
        outside = (self.via_joints < lower - 1e-9) | (self.via_joints > upper + 1e-9)  # (K, dof)
        if bool(outside.any()):
            k, j = outside.nonzero()[0].tolist()
            raise ScenarioError(
                f"{field}[{k}][{j}]" if field == "via_joints" else f"{field}[{k}]",
                f"puts joint {j + 1} at {float(self.via_joints[k, j]):.6g} rad, outside its range "
                f"[{float(lower[j]):.6g}, {float(upper[j]):.6g}] rad ({self.robot.name})",
                where,
            )
        gaps = (self.via_poses[1:, :3] - self.via_poses[:-1, :3]).norm(dim=-1)  # (K-1,)
        if bool((gaps < 1e-9).any()):
            k = int((gaps < 1e-9).nonzero()[0]) + 1
            raise ScenarioError(f"{field}[{k}]", f"puts the flange where {field}[{k - 1}] does: "
                                "consecutive via positions must differ (chord-length parameters)", where)

    def _via_joints_from_poses(self, poses: Tensor) -> Tensor:
        """Closed-form IK of via poses, each nearest the previous solution (the first nearest zero)."""
        T = torch.zeros(poses.shape[0], 4, 4, dtype=poses.dtype, device=poses.device)
        T[:, :3, :3] = quaternion_to_matrix(poses[:, 3:])
        T[:, :3, 3] = poses[:, :3]
        T[:, 3, 3] = 1.0
        geometry = robot_mdh(self.robot)
        q_prev = torch.zeros(6, dtype=poses.dtype, device=poses.device)
        rows = []
        for k in range(poses.shape[0]):  # K via points, each seeded by the last
            q, valid = nearest_solution(T[k], q_prev, geometry, self.robot.joint_limits)
            if not bool(valid):
                raise ValueError(f"scenario {self.scenario.name!r}: via pose {k} is not reachable within the joint limits")
            rows.append(q)
            q_prev = q
        return torch.stack(rows)

    def _collisions(self, joints: Tensor, sample_index: Tensor | None = None) -> tuple[Tensor, Tensor]:
        """Samples in collision (B,) and clearance (B,) [m] along joint paths (B, m, dof).

        ``joints`` are the samples (``sample_index`` None) or a finer joint path through them, with
        ``sample_index`` (B, n) the samples' positions in it (e.g. ``jp.refined.joints`` and
        ``jp.refined.sample_index``; padded rows are fine). The motion between consecutive
        configurations is the straight line in joint space, certified by
        :meth:`~nurbs_env.collision.ArmObstacleModel.motion_clearance`; sample i counts as in collision
        when anything from it up to and including sample i+1 collides
        (:func:`~nurbs_env.collision.samples_in_collision`); clearance is the minimum over the whole
        continuous motion.
        """
        motion = self.collision_model.motion_clearance(joints)
        if sample_index is None:
            sample_index = torch.arange(joints.shape[1], device=joints.device).expand(joints.shape[0], -1)  # (B, n)
        hit = samples_in_collision(motion.points, motion.segments, sample_index)  # (B, n)
        return hit.sum(dim=1), motion.clearance

def _unit_quaternions(points: Tensor) -> Tensor:
    """Curve points (..., 7) as poses: xyz [m] and the quaternion part normalised."""
    quat = points[..., 3:] / points[..., 3:].norm(dim=-1, keepdim=True).clamp_min(1e-12)
    return torch.cat([points[..., :3], quat], -1)
