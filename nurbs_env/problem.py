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

from dataclasses import dataclass, field, fields
from pathlib import Path

import numpy as np
import torch
from torch import Tensor

from . import cost as C
from .collision import ArmObstacleModel, samples_in_collision
from .nurbs import NurbsPath
from .path import (
    interpolate_joints, robot_mdh, segment_durations, solve_joint_path, time_derivatives, time_stamps, via_branch,
)
from .robots import Robot, kr15
from .robots.analytic_ik import nearest_solution
from .rotations import make_continuous, matrix_to_quaternion, quaternion_to_matrix
from .scenarios import Scenario, ScenarioError, load as load_scenario

__all__ = ["PathProblem", "PathResult"]

@dataclass(frozen=True)
class PathResult:
    """What :meth:`PathProblem.evaluate` returns for B weight vectors (batch first).

    Always: weights (B, 16); fitness (B,) = 1 / (1 + cost); cost (B,) = sum of ``terms``;
    terms: dict of (B,) tensors ``time`` [s], ``joint_distance`` [rad], ``cartesian_distance`` [m],
    ``obstacle`` [-], ``singularity`` [-]; collisions (B,) int64 samples in collision; clearance (B,)
    minimum signed distance of the arm to the obstacles [m] (inf without obstacles, < 0 inside);
    ik_converged (B,) bool: the IK succeeded at every sample with a continuous joint path inside the
    joint ranges (f_s = 0).

    With ``details=True`` (else None): u (n,), knots (21,), control_points (B, 16, 7), poses (B, n, 7)
    xyz [m] + unit quaternion (w, x, y, z), joints (B, n, 6) [rad], times (B, n) [s] from 0 to f_t,
    joint_velocities (B, n, 6) [rad/s], joint_accelerations (B, n, 6) [rad/s^2], torques (B, n, 6) [N m].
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
        f = C.lower_bound(self.via_poses[:, :3], self.via_joints, self.velocity_limits)
        return 1.0 / (1.0 + f)

    # ------------------------------------------------------------------ evaluation

    def evaluate(self, weights, details: bool = False) -> PathResult:
        """The paper's cost and fitness for a batch of weight vectors.

        Args:
            weights: (B, 16) or (16,) NURBS weights inside ``bounds``, torch tensor or numpy array.
            details: also return the path, joints, times, joint velocities/accelerations and torques.

        Returns:
            :class:`PathResult` with batch size B (1 for a (16,) input).

        Raises:
            ValueError: wrong shape, non-finite or out-of-bounds weights.
        """
        w = self._check_weights(weights)
        ik = self.ik
        samples = self._nurbs.sample(w)
        xyz = samples.points[..., :3]  # (B, n, 3)
        quat = samples.points[..., 3:]
        quat = quat / quat.norm(dim=-1, keepdim=True).clamp_min(1e-12)  # (B, n, 4)
        poses = torch.cat([xyz, quat], -1)  # (B, n, 7)

        jp = solve_joint_path(
            self.robot, poses, self._q_ref, method=ik.method, max_iterations=ik.max_iterations,
            pos_tol=ik.pos_tol, rot_tol=ik.rot_tol, damping=ik.damping, branch=self._branch,
        )
        joints = jp.joints  # (B, n, 6)
        ik_ok = jp.converged.all(dim=1) & jp.within_limits & (jp.max_jump <= ik.jump_threshold)  # (B,)
        durations = segment_durations(joints, self.velocity_limits, self.acceleration_limits)  # (B, n-1)
        collisions, clearance = self._collisions(joints)

        n = self.n_samples
        terms = {
            "time": durations.sum(dim=1),
            "joint_distance": C.joint_distance(joints),
            "cartesian_distance": C.cartesian_distance(xyz),
            "obstacle": C.obstacle_penalty(collisions, n, self.dtype),
            "singularity": C.singularity_penalty(~ik_ok, n, ik.max_iterations, self.dtype),
        }
        total = sum(terms.values())
        out = dict(weights=w, fitness=C.fitness(total), cost=total, terms=terms,
                   collisions=collisions, clearance=clearance, ik_converged=ik_ok)
        if details:
            times = time_stamps(durations)
            qd, qdd = time_derivatives(joints, times)
            out.update(
                u=self._nurbs.u, knots=self._nurbs.knots, control_points=samples.control_points, poses=poses,
                joints=joints, times=times, joint_velocities=qd, joint_accelerations=qdd,
                torques=self.robot.rnea(joints, qd, qdd, check=False),
            )
        return PathResult(**out)

    __call__ = evaluate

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

    def _collisions(self, joints: Tensor) -> tuple[Tensor, Tensor]:
        """Samples in collision (B,) and clearance (B,) [m] of joint paths (B, n, dof) at the samples.

        The motion between consecutive samples is the straight line in joint space, certified by
        :meth:`~nurbs_env.collision.ArmObstacleModel.motion_clearance`; sample i counts as in
        collision when anything from it up to and including sample i+1 collides
        (:func:`~nurbs_env.collision.samples_in_collision`); clearance is the minimum over the whole
        continuous motion.
        """
        motion = self.collision_model.motion_clearance(joints)
        index = torch.arange(joints.shape[1], device=joints.device).expand(joints.shape[0], -1)  # (B, n)
        hit = samples_in_collision(motion.points, motion.segments, index)  # (B, n)
        return hit.sum(dim=1), motion.clearance
