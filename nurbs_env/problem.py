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

import functools
import math
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np
import torch
from torch import Tensor

from . import cost, fixed_order
from . import kernels as _kernels
from ._interrupts import keeps_interrupts
from .collision import ArmObstacleModel, CurveTables, ObstacleTables, compiled_collisions, samples_in_collision
from .nurbs import DEGREE, NurbsPath, bspline_basis
from .joint_path import (
    Curves, JointPath, TrackingGrid, _nearest_equivalent, closed_form, compiled_curve_solver, compiled_joint_path,
    refined_joint_path, robot_mdh, sampled_joint_path, singular_via_points, solve_joint_path, via_branch,
)
from .path import interpolate_joints
from .robots import Robot, kr15
from .robots.analytic_ik import nearest_solution
from .rotations import make_continuous, matrix_to_quaternion, quaternion_to_matrix
from .scenarios.files import load as load_scenario
from .scenarios.scenario import Scenario, ScenarioError
from .time_law import TimeLaw, Timing
from .validation import check_weights

__all__ = ["MEMORY_BUDGET", "PathProblem", "PathResult"]

#: The floating dtypes a PathProblem computes in: float64 (the default) and float32 (GPU throughput).
#: float16 and bfloat16 cannot resolve the IK's tolerances (1e-5 m on a 1.6 m arm needs 1e-5 relative
#: precision; float16 has 1e-3), and complex dtypes have no order for the cost.
SUPPORTED_DTYPES = (torch.float32, torch.float64)

MEMORY_BUDGET = 256 * 2**20
"""Bytes one ``evaluate`` chunk may take (default): a batch larger than :attr:`PathProblem.max_batch`
is evaluated in chunks of that size, so memory stays bounded whatever B is."""
BYTES_PER_VECTOR = 320_000
BYTES_PER_SAMPLE = 2_000
"""Peak memory of ``evaluate`` per weight vector [bytes]: ``BYTES_PER_VECTOR + BYTES_PER_SAMPLE n``,
rounded up from the measured 500 kB at n = 100 (the refined joint path adds its points), 1.7 MB at
n = 1,000 and 18 MB at n = 10,000 (``nurbs-env bench problem`` prints the peak of each evaluation)."""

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
    Times, velocities, accelerations and torques follow the scenario's time law. Under
    ``time_law = "speed"`` velocities and accelerations are finite differences over the refined
    path's times; under ``"topp"`` they are the derivatives of the time-optimal parametrisation
    (:mod:`nurbs_env.time_law`), which also fills trajectory_times (B, G) [s], trajectory_joints
    (B, G, 6) [rad], trajectory_velocities (B, G, 6) [rad/s], trajectory_accelerations (B, G, 6)
    [rad/s^2] and trajectory_torques (B, G, 6) [N m]: the same trajectory on its TOPP-RA grid (G
    points, stops included; accelerations those of the stage that starts at each point). None under
    ``"speed"``.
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
    trajectory_times: Tensor | None = None
    trajectory_joints: Tensor | None = None
    trajectory_velocities: Tensor | None = None
    trajectory_accelerations: Tensor | None = None
    trajectory_torques: Tensor | None = None

    def __len__(self) -> int:
        return self.fitness.shape[0]

    #: fields shared by every row (not batched): the parameters and the knot vector
    SHARED = ("u", "knots")
    #: fields whose rows are padded with their last point to the batch's widest row (dim 1)
    PADDED = ("refined_u", "refined_joints", "refined_times", "trajectory_times", "trajectory_joints",
              "trajectory_velocities", "trajectory_accelerations", "trajectory_torques")

    @classmethod
    def concatenate(cls, parts: list[PathResult]) -> PathResult:
        """The results of consecutive batches as one result (rows in order; ``u``, ``knots`` of the
        first; the refined rows padded with their last point to the widest part)."""
        if not parts:
            raise ValueError("parts must hold at least one PathResult; got none")

        def pad(x: Tensor, m: int) -> Tensor:
            return torch.cat([x, x[:, -1:].expand(-1, m - x.shape[1], *x.shape[2:])], 1)

        def join(name: str, values: list):
            if values[0] is None or name in cls.SHARED:
                return values[0]
            if isinstance(values[0], dict):
                return {k: torch.cat([v[k] for v in values]) for k in values[0]}
            if name in cls.PADDED:
                m = max(v.shape[1] for v in values)
                values = [pad(v, m) for v in values]
            return torch.cat(values)

        return cls(**{f.name: join(f.name, [getattr(p, f.name) for p in parts]) for f in fields(cls)})


class PathProblem:
    """The NURBS-weight design problem of the paper on one scenario.

    Args:
        scenario: a :class:`~nurbs_env.scenarios.Scenario`, a built-in name (``"paper-free"``,
            ``"paper-obstacle"``) or the path of a TOML scenario file.
        robot: the arm (default :func:`nurbs_env.robots.kr15`); moved to ``dtype``/``device``.
        dtype, device: of every tensor computed (float64 CPU by default).
        max_batch: most weight vectors evaluated at once; ``evaluate`` splits a larger batch into
            chunks of this size (results those of one call). Default: from :data:`MEMORY_BUDGET`
            and the samples, ``MEMORY_BUDGET // (BYTES_PER_VECTOR + BYTES_PER_SAMPLE n)`` (516 at
            n = 100: about 256 MB per chunk; B = 200,000 then fits a 2 GiB address-space cap).
        kernels: the compiled CPU kernels (:mod:`nurbs_env.kernels`) for this problem's ``evaluate``:
            None (default) follows the process-wide switch (``NURBS_ENV_KERNELS``,
            ``kernels.enabled``); False always takes the torch path; True switches them on for its
            calls even inside ``kernels.enabled(False)`` (they still run only where they can: numba
            importable, float64 CPU tensors without gradients). Both paths give the same results.

    Attributes:
        scenario, robot, dim (16), bounds (lower (16,), upper (16,)) numpy float64, n_samples,
        via_poses (K, 7), via_joints (K, 6) [rad], obstacles (M, 5) (x0, y0, r, z_min, z_max) [m],
        time_law (:class:`~nurbs_env.time_law.TimeLaw`, the scenario's, with its limits), max_batch, kernels,
        collision_model (:class:`~nurbs_env.collision.ArmObstacleModel`: link capsules, end effector).
    """

    @keeps_interrupts  # the via points' IK may run in the kernels
    def __init__(
        self,
        scenario: Scenario | str | Path,
        *,
        robot: Robot | None = None,
        dtype: torch.dtype = torch.float64,
        device: str | torch.device = "cpu",
        max_batch: int | None = None,
        kernels: bool | None = None,
    ) -> None:
        if kernels is not None and not isinstance(kernels, bool):
            raise ValueError(f"kernels must be None, True or False; got {kernels!r}")
        self.kernels = kernels
        if dtype not in SUPPORTED_DTYPES:
            raise ValueError(f"dtype must be one of torch.float32, torch.float64 (the precisions the kernels and "
                             f"tolerances are made for); got {dtype!r}")
        source = None if isinstance(scenario, Scenario) else str(scenario)
        if not isinstance(scenario, Scenario):
            scenario = load_scenario(scenario)
        self.scenario = scenario
        self.robot = (robot if robot is not None else kr15()).to(device=device, dtype=dtype)
        self.dtype, self.device = dtype, torch.device(device)
        as_tensor = lambda x: torch.as_tensor(np.asarray(x, dtype=np.float64), device=self.device).to(dtype)  # noqa: E731

        try:
            self.via_joints, self.via_poses = self._via_points(scenario, as_tensor)
        except ScenarioError as err:
            raise err.with_source(source or f"scenario {scenario.name!r}") from None
        self._check_via_points(source)
        tangents = None if scenario.tangents is None else as_tensor(scenario.tangents)
        curvatures = None if scenario.end_curvatures is None else as_tensor(scenario.end_curvatures)
        self._nurbs = NurbsPath.build(self.via_poses, tangents, curvatures, n_samples=int(scenario.n_samples))
        self._branch = via_branch(self.robot, self.via_joints)  # closed-form branch of the via points
        delta = 10.0 * math.sqrt(torch.finfo(dtype).eps)  # one-sided points beside singular via points (u)
        self._grid = TrackingGrid.build(self._nurbs.u, self._nurbs.u_via, singular_via_points(self.via_joints), delta)
        self._grid_basis = bspline_basis(self._nurbs.knots, self._grid.u, DEGREE, 0)[0]  # (n0, 16)
        self.obstacles = as_tensor(scenario.obstacles).reshape(-1, 5)  # (M, 5)
        self.velocity_limits = (
            self.robot.velocity_limits if scenario.velocity_limits is None else as_tensor(scenario.velocity_limits)
        )
        self.acceleration_limits = (
            None if scenario.acceleration_limits is None else as_tensor(scenario.acceleration_limits)
        )
        self.time_law = TimeLaw.from_scenario(scenario, self.robot, self.velocity_limits)
        self.collision_model = ArmObstacleModel.build(self.robot, self.obstacles, float(scenario.link_radius))
        lower, upper = scenario.weight_bounds
        self.bounds = (np.full(self.dim, float(lower)), np.full(self.dim, float(upper)))
        if max_batch is None:
            max_batch = max(1, MEMORY_BUDGET // (BYTES_PER_VECTOR + BYTES_PER_SAMPLE * self.n_samples))
        if isinstance(max_batch, bool) or not isinstance(max_batch, int) or max_batch < 1:
            raise ValueError(f"max_batch must be an integer >= 1 or None; got {max_batch!r}")
        self.max_batch = max_batch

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
        if getattr(self, "_fitness_bound", None) is None:  # a constant of the problem, computed once
            f = cost.lower_bound(self.via_poses[:, :3], self.via_joints, self.velocity_limits)
            self._fitness_bound = 1.0 / (1.0 + f)
        return self._fitness_bound

    # ------------------------------------------------------------------ evaluation

    @keeps_interrupts
    def evaluate(self, weights, details: bool = False) -> PathResult:
        """The paper's cost and fitness for a batch of weight vectors.

        The stages, each a public method: :meth:`curve` (the 16 x 16 solve) -> :meth:`joint_path`
        (the continuous IK solution, refined) -> :meth:`timing` (Eq. 18 over the refined path) ->
        :meth:`collisions` -> :meth:`cost_terms`. A batch larger than :attr:`max_batch` is evaluated
        chunk by chunk (memory bounded by the chunk, results those of one call). With the compiled kernels
        the cost terms, the verdict of :meth:`ik_feasible`, their sum and the fitness are one compiled pass
        (:func:`nurbs_env.kernels.segment_costs.path_costs`).

        Invariance: on the CPU in float64 with the compiled kernels (the default) every output of a row is
        the same bits whatever batch, chunk, row order, thread count or :class:`ScenarioBatch` evaluates it,
        and on every x86-64 CPU with FMA, for the same versions of this package, torch, numpy and numba and
        the same libm (glibc picks its FMA builds of the trigonometry on such CPUs): no BLAS or LAPACK call and no vectorised reduction or transcendental runs on the problem's data
        (the products, solves and sums are in a fixed order, :mod:`nurbs_env.fixed_order`, or compiled
        without fast-math). The torch path (kernels off, float32, CUDA) uses torch's matrix products and
        vectorised kernels: its rows may differ in the last digits by batch shape and CPU (up to about
        1e-9 relative in the cost). :mod:`nurbs_env.objective_version` versions the function.

        Args:
            weights: (B, 16) or (16,) NURBS weights inside ``bounds``, torch tensor or numpy array.
            details: also return the path, joints, times, joint velocities/accelerations and torques.

        Returns:
            :class:`PathResult` with batch size B (1 for a (16,) input).

        Raises:
            ValueError: not real numbers, wrong shape, non-finite or out-of-bounds weights
                (:func:`nurbs_env.validation.check_weights`).
            ScenarioError: a cost came out NaN or infinite (:meth:`check_costs`), which the scenario's
                validation should have prevented.
            KeyboardInterrupt: Ctrl-C, also inside a compiled kernel (:mod:`nurbs_env._interrupts`).
        """
        w = self.check_weights(weights)
        if self.kernels is not None:
            with _kernels.enabled(self.kernels):
                result = self._evaluate_chunks(w, details)
        else:
            result = self._evaluate_chunks(w, details)
        self.check_costs(result)
        return result

    __call__ = evaluate

    def check_costs(self, result: PathResult) -> None:
        """Raise :class:`ScenarioError` (one line: how many rows, the first one's cost and terms) unless every
        cost of ``result`` is finite, or +inf with an infinite time under ``time_law = "topp"`` with torque
        limits (a path on which gravity alone exceeds a limit between the via points cannot be followed: its
        time is inf, its fitness 0, by design). A NaN cost, or another infinite one, means a scenario value the
        validation let through: it is never returned."""
        refuse_nonfinite_costs(result, self.scenario.name,
                               self.scenario.time_law == "topp" and self.scenario.torque_limits is not None)

    def check_weights(self, weights) -> Tensor:
        """Weights (B, 16) checked as ``evaluate`` checks them (the envs' actions go through the same
        :func:`nurbs_env.validation.check_weights`); ``ValueError`` naming what is wrong."""
        return check_weights(weights, self.dim, self.bounds, self.dtype, self.device)

    def _evaluate_chunks(self, w: Tensor, details: bool) -> PathResult:
        if w.shape[0] <= self.max_batch:
            return self._evaluate(w, details)
        return PathResult.concatenate([self._evaluate(chunk, details) for chunk in w.split(self.max_batch)])

    def _evaluate(self, weights, details: bool = False) -> PathResult:
        """:meth:`evaluate` of one chunk of at most :attr:`max_batch` checked weight vectors (B, 16)."""
        w = weights
        control_points = self.curve(w)
        jp, poses = self.joint_path(w, control_points)
        timing = self.timing(jp)
        collisions, clearance = self.collisions(jp, w, control_points)
        terms, total, fitness, feasible = self._costs(jp, timing, collisions)
        out = dict(weights=w, fitness=fitness, cost=total, terms=terms,
                   collisions=collisions, clearance=clearance, ik_converged=feasible)
        if details:
            out.update(self._details(jp, poses, timing, control_points))
        return PathResult(**out)

    def _costs(self, jp: JointPath, timing: Timing, collisions: Tensor) -> tuple[dict[str, Tensor], Tensor, Tensor,
                                                                                Tensor]:
        """(cost terms, cost f, fitness, IK-feasible) (B,) each, from the stages' outputs: one compiled pass on
        the kernels' path, the torch terms summed in the order of Eq. 17 otherwise."""
        refined = jp.refined
        if _kernels.use_kernels(timing.duration, refined.joints):  # positions and verdicts: of the same path
            from .kernels.segment_costs import path_costs  # the torch path's values (f_q, f_dis to rounding), one pass

            values, feasible = path_costs(timing.duration, refined.joints, refined.positions, jp.converged,
                                          jp.within_limits, jp.max_jump, collisions, self._cost_tables)
            *values, total, fitness = values.unbind(0)  # (B,) each
            return dict(zip(cost.TERMS, values, strict=True)), total, fitness, feasible
        feasible = self.ik_feasible(jp)
        terms = self._cost_terms(jp, timing, collisions, feasible)
        values = iter(terms.values())
        total = next(values)
        for value in values:  # f_t + f_q + f_dis + f_ob + f_s, in the order of Eq. 17
            total = total + value
        return terms, total, cost.fitness(total), feasible

    # ------------------------------------------------------------------ stages

    def curve(self, weights: Tensor) -> Tensor:
        """Control points (B, 16, 7) of the NURBS through the via points (Eq. 16), weights (B, 16) checked
        (:meth:`check_weights`: not checked again here). Summed in a fixed order on both paths (the same bits):
        a row's control points do not depend on its batch."""
        if _kernels.use_kernels(weights):
            return compiled_control_points(weights, self._control_maps, np.zeros(weights.shape[0], dtype=np.int64))
        return self._nurbs.control_points(weights, check=False)

    @functools.cached_property
    def _control_maps(self) -> np.ndarray:
        """(1, 16, 16 x 7) the control map of :meth:`curve` as the compiled stage's one-scenario table."""
        return np.ascontiguousarray(self._nurbs.control_map.numpy()[None])

    def poses_at(self, weights: Tensor, control_points: Tensor, rows: Tensor, u: Tensor) -> Tensor:
        """Poses (K, 7) of the curves ``rows`` (K,) at ``u`` (K,): xyz [m] + unit quaternion (w, x, y, z)."""
        return _unit_quaternions(self._nurbs.points_at(control_points, weights, rows, u))

    def joint_path(self, weights: Tensor, control_points: Tensor) -> tuple[JointPath, Tensor]:
        """The joint path of each curve and the sample poses (B, n, 7).

        ``ik.method = "analytic"`` (default): the continuous IK solution refined where a joint moves
        more than :data:`~nurbs_env.joint_path.MAX_STEP` (:func:`~nurbs_env.joint_path.refined_joint_path`);
        the paper's iterative IK runs at the n samples from it and decides f_s; on the CPU in float64 as
        compiled kernels (:func:`~nurbs_env.joint_path.compiled_joint_path`, the same results). ``"iterative"``:
        the paper's damped pseudo-inverse IK alone at the n samples, chained sample to sample (not refined).
        """
        ik = self.ik
        B = weights.shape[0]
        if ik.method == "analytic" and self.dtype != torch.float64:
            # The branch decisions near the wrist pole need float64: tracked in float32, 4 of 12 random
            # paths of paper-free took other wrist turns (up to 5.7 rad more joint travel).
            twin = self._float64_twin()
            w64 = weights.to(torch.float64)
            jp, poses = twin.joint_path(w64, twin.curve(w64))
            return _cast(jp, self.dtype), poses.to(self.dtype)
        pose_at = lambda rows, u: self.poses_at(weights, control_points, rows, u)  # noqa: E731
        if ik.method == "analytic" and _kernels.use_kernels(weights, control_points, self.via_joints):
            return compiled_joint_path(
                self.robot, Curves(control_points, weights, self._nurbs.knots, DEGREE), self._grid, self._nurbs.u_via,
                self.via_joints, branch=self._branch, max_iterations=ik.max_iterations, pos_tol=ik.pos_tol,
                rot_tol=ik.rot_tol, damping=ik.damping,
            )
        if ik.method == "analytic":
            grid = _unit_quaternions(self._nurbs.points_on(control_points, weights, self._grid_basis))  # (B, n0, 7)
            return refined_joint_path(
                self.robot, pose_at, self._grid, grid, self._nurbs.u_via, self.via_joints, branch=self._branch,
                max_iterations=ik.max_iterations, pos_tol=ik.pos_tol, rot_tol=ik.rot_tol, damping=ik.damping,
            )
        u, is_sample = self._sampled_grid  # the samples and every via point
        points = pose_at(torch.arange(B, device=self.device).repeat_interleave(u.shape[0]), u.repeat(B))
        points = points.reshape(B, u.shape[0], 7)
        joints, result = solve_joint_path(
            self.robot, points, interpolate_joints(u, self._nurbs.u_via, self.via_joints), method=ik.method,
            max_iterations=ik.max_iterations, pos_tol=ik.pos_tol, rot_tol=ik.rot_tol, damping=ik.damping,
            branch=self._branch,
        )
        jp = sampled_joint_path(joints, u, points[..., :3], result.converged, result.iterations,
                                self.robot.joint_limits, is_sample)
        return jp, points[:, is_sample]

    @functools.cached_property
    def _sampled_grid(self) -> tuple[Tensor, Tensor]:
        """The points of the ``iterative`` IK's path: the samples and the via parameters, (m,) u and (m,) bool
        is-a-sample; a via point that is a sample appears once. Summed over them, the path's length, joint
        travel and time are at least the via chords' (the fitness bound)."""
        u, u_via = self._nurbs.u, self._nurbs.u_via
        extra = u_via[~torch.isin(u_via, u)]
        grid, order = torch.sort(torch.cat([u, extra]), stable=True)
        is_sample = torch.cat([torch.ones_like(u, dtype=torch.bool), torch.zeros_like(extra, dtype=torch.bool)])
        return grid, is_sample[order]

    def _float64_twin(self) -> PathProblem:
        """This problem in float64 on the same device (built once), for the joint-path stage."""
        if getattr(self, "_twin", None) is None:
            self._twin = PathProblem(self.scenario, robot=self.robot, dtype=torch.float64, device=self.device)
        return self._twin

    def timing(self, jp: JointPath) -> Timing:
        """The scenario's time law (:mod:`nurbs_env.time_law`) over the refined path: f_t (B,) [s]
        (``"speed"``: Eq. 18, the speed-limited minimum time; ``"topp"``: time-optimal under velocity,
        acceleration and torque limits) and its trajectory."""
        return self.time_law(jp.refined.u, jp.refined.joints)

    def collisions(self, jp: JointPath, weights: Tensor, control_points: Tensor) -> tuple[Tensor, Tensor]:
        """Samples in collision (B,) int64 and the clearance (B,) [m] of the arm along the refined joint
        path: every configuration of it and the motion between neighbours, certified
        (:meth:`_collisions`). With ``ik.method = "analytic"`` that motion is the curve's own IK: each
        motion is refined in u (the IK solved at inserted points, :meth:`curve_solver`) until its
        straight joint-space chord decides it (:meth:`~nurbs_env.collision.ArmObstacleModel.curve_clearance`);
        the inserted points serve the verdicts and the clearance only (f_q, f_t are summed over
        ``jp.refined``). With ``"iterative"`` the motion is the straight chord between the samples. On the CPU
        in float64 the stage is one compiled call (:func:`~nurbs_env.collision.compiled_collisions`, the same
        results); without obstacles it does no work (counts 0, clearance +inf).

        Args:
            jp: :meth:`joint_path`'s result; weights (B, 16), control_points (B, 16, 7): its curves.
        """
        refined = jp.refined
        B = refined.joints.shape[0]
        if self.collision_model.obstacles.shape[0] == 0:  # nothing to check (what the stage gives without obstacles)
            return (torch.zeros(B, dtype=torch.int64, device=refined.joints.device),
                    torch.full((B,), math.inf, dtype=refined.joints.dtype, device=refined.joints.device))
        analytic = self.ik.method == "analytic"
        if refined.joints.shape[1] >= 2 and _kernels.use_kernels(weights, control_points, refined.joints,
                                                                 self.via_joints):
            collisions, clearance, _ = compiled_collisions(
                self._obstacle_tables, refined.joints, refined.sample_index, u=refined.u, count=refined.count,
                curves=self._curve_tables if analytic else None, control_points=control_points, weights=weights)
            return collisions, clearance
        solve = self.curve_solver(weights, control_points) if analytic else None
        return self._collisions(refined.joints, refined.sample_index, u=refined.u, count=refined.count, solve=solve)

    @functools.cached_property
    def _obstacle_tables(self) -> ObstacleTables:
        """The scenario's obstacles as one-scenario tables of the compiled collision stage."""
        return ObstacleTables.build(self.collision_model)

    @functools.cached_property
    def _curve_tables(self) -> CurveTables:
        """The curves' closed-form IK as one-scenario tables of the compiled collision stage."""
        return CurveTables.build(self.robot, [self._nurbs.knots], DEGREE, [self._nurbs.u_via], [self.via_joints],
                                 [self._branch])

    def curve_solver(self, weights: Tensor, control_points: Tensor):
        """The IK of the curves at any u, ``(rows (K,), u (K,), near (K, 6)) -> (K, 6)`` [rad]: the closed
        form of the via points' branch at ``poses_at(rows, u)`` (reference joints interpolated from the via
        points, as :func:`~nurbs_env.joint_path.refined_joint_path` solves), the equivalent (wrist flip,
        2 pi turns) nearest ``near`` (a :data:`~nurbs_env.collision.CurveSolver`)."""
        if _kernels.use_kernels(weights, control_points, self.via_joints):
            return compiled_curve_solver(self.robot, Curves(control_points, weights, self._nurbs.knots, DEGREE),
                                         self._nurbs.u_via, self.via_joints, branch=self._branch)
        solve = closed_form(robot_mdh(self.robot), self.robot.joint_limits, self._branch)

        def at(rows: Tensor, u: Tensor, near: Tensor) -> Tensor:
            poses = self.poses_at(weights, control_points, rows, u)  # (K, 7)
            return _nearest_equivalent(near, solve(poses, interpolate_joints(u, self._nurbs.u_via, self.via_joints)))

        return at

    def ik_feasible(self, jp: JointPath) -> Tensor:
        """(B,) bool: IK converged at every sample, the path fits the ranges and has no jump (f_s = 0)."""
        return jp.converged.all(dim=1) & jp.within_limits & (jp.max_jump <= self.ik.jump_threshold)

    def cost_terms(self, jp: JointPath, timing: Timing, collisions: Tensor) -> dict[str, Tensor]:
        """The paper's terms (Eq. 17), each (B,): f_t of the time law, f_q summed over the refined
        path, f_dis its Cartesian length, f_ob from the samples in collision, f_s from
        :meth:`ik_feasible`."""
        return self._cost_terms(jp, timing, collisions, self.ik_feasible(jp))

    def _cost_terms(self, jp: JointPath, timing: Timing, collisions: Tensor, feasible: Tensor) -> dict[str, Tensor]:
        refined = jp.refined
        return cost.terms(timing.duration, refined.joints, refined.positions, collisions, ~feasible,
                          self.ik.max_iterations, n_samples=self.n_samples)

    @functools.cached_property
    def _cost_tables(self) -> dict[str, np.ndarray]:
        """The inputs of the compiled cost pass (:func:`nurbs_env.kernels.segment_costs.path_costs`) that depend on
        the problem alone, one scenario row: ``jump_threshold`` (1,) [rad], ``penalties`` (1, 2)."""
        penalties = cost.penalty_weights(self.n_samples, self.ik.max_iterations)
        return {"jump_threshold": np.array([float(self.ik.jump_threshold)]),
                "penalties": np.array([penalties], dtype=np.float64)}

    def _details(self, jp: JointPath, poses: Tensor, timing: Timing, control_points: Tensor) -> dict:
        """The trajectory at the samples and on the refined path (see :class:`PathResult`)."""
        refined = jp.refined
        law = timing.details(self.robot)  # times, velocities, accelerations, torques at the refined points
        index = refined.sample_index  # (B, n)
        take = lambda x: torch.gather(x, 1, index[..., None].expand(-1, -1, x.shape[-1]))  # noqa: E731
        trajectory = {k: v for k, v in law.items() if k.startswith("trajectory_")}
        return dict(
            u=self._nurbs.u, knots=self._nurbs.knots, control_points=control_points, poses=poses,
            joints=jp.joints, times=torch.gather(law["times"], 1, index), joint_velocities=take(law["joint_velocities"]),
            joint_accelerations=take(law["joint_accelerations"]), torques=take(law["torques"]),
            refined_u=refined.u, refined_joints=refined.joints, refined_times=law["times"],
            refined_count=refined.count, refined_sample_index=index, **trajectory,
        )

    # ------------------------------------------------------------------ pieces

    def _via_points(self, scenario: Scenario, as_tensor) -> tuple[Tensor, Tensor]:
        """Via joints (K, 6) and sign-continuous via poses (K, 7) from the scenario's joints or poses."""
        if scenario.via_joints is not None:
            via_joints = as_tensor(scenario.via_joints)  # (K, 6)
            T = self.robot.fk_fixed_order(via_joints)  # (K, 4, 4), the same bits on every CPU
            poses = torch.cat([T[..., :3, 3], matrix_to_quaternion(T[..., :3, :3])], -1)  # (K, 7)
        else:
            poses = as_tensor(scenario.via_poses)  # (K, 7)
            poses = torch.cat([poses[:, :3], poses[:, 3:] / fixed_order.norm(poses[:, 3:])[:, None]], -1)
            via_joints = self._via_joints_from_poses(poses)
        poses = torch.cat([poses[:, :3], make_continuous(poses[None, :, 3:], dim=-2)[0]], -1)
        return via_joints, poses

    def _check_via_points(self, source: str | None) -> None:
        """Via joints inside the robot's ranges, consecutive via positions distinct, torque limits (of
        ``time_law = "topp"``) that hold the arm against gravity at every via point: else ScenarioError."""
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
        if self.scenario.torque_limits is not None and self.scenario.time_law == "topp":
            hold = self.robot.gravity_torques(self.via_joints).abs()  # (K, dof) [N m] to hold each via point still
            limits = torch.as_tensor(self.scenario.torque_limits, dtype=hold.dtype, device=hold.device)  # (dof,)
            short = hold > limits  # (K, dof)
            if bool(short.any()):
                k, j = short.nonzero()[0].tolist()
                raise ScenarioError(
                    f"torque_limits[{j}]", f"is {self.scenario.torque_limits[j]!r} N m, below the "
                    f"{float(hold[k, j]):.6g} N m gravity alone needs at via point {k} ({field}[{k}]): no path "
                    f"through it can be followed (time and cost inf); every via point needs at least "
                    f"{float(hold[:, j].max()):.6g} N m on joint {j + 1}", where)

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
                raise ScenarioError(f"via_poses[{k}]", "is not reachable within the joint limits (no closed-form IK "
                                    f"solution inside the ranges of {self.robot.name})")
            rows.append(q)
            q_prev = q
        return torch.stack(rows)

    def _collisions(self, joints: Tensor, sample_index: Tensor | None = None, *, u: Tensor | None = None,
                    count: Tensor | None = None, solve=None) -> tuple[Tensor, Tensor]:
        """Samples in collision (B,) and clearance (B,) [m] along joint paths (B, m, dof).

        ``joints`` are the samples (``sample_index`` None) or a finer joint path through them, with
        ``sample_index`` (B, n) the samples' positions in it (e.g. ``jp.refined.joints`` and
        ``jp.refined.sample_index``; padded rows are fine). Without ``solve`` the motion between
        consecutive configurations is the straight line in joint space, certified by
        :meth:`~nurbs_env.collision.ArmObstacleModel.motion_clearance`; with ``solve`` (a
        :data:`~nurbs_env.collision.CurveSolver`), ``u`` (B, m) and ``count`` (B,) it is the curve's IK,
        certified by :meth:`~nurbs_env.collision.ArmObstacleModel.curve_clearance`. Sample i counts as in
        collision when anything from it up to and including sample i+1 collides
        (:func:`~nurbs_env.collision.samples_in_collision`); clearance is the minimum over the whole
        continuous motion.
        """
        if solve is None:
            motion = self.collision_model.motion_clearance(joints)
        else:
            motion = self.collision_model.curve_clearance(joints, u, solve, count=count)
        if sample_index is None:
            sample_index = torch.arange(joints.shape[1], device=joints.device).expand(joints.shape[0], -1)  # (B, n)
        hit = samples_in_collision(motion.points, motion.segments, sample_index)  # (B, n)
        return hit.sum(dim=1), motion.clearance

def refuse_nonfinite_costs(result: PathResult, name: str, torque_limited: bool) -> None:
    """:meth:`PathProblem.check_costs` of ``result`` (B rows) on scenario ``name``; ``torque_limited``: whether
    the time law is TOPP with torque limits (then +inf cost with +inf time is allowed)."""
    cost = result.cost  # (B,)
    bad = ~torch.isfinite(cost) | torch.isnan(result.fitness)  # (B,)
    if torque_limited:
        bad &= ~(torch.isposinf(cost) & torch.isposinf(result.terms["time"]))
    if not bool(bad.any()):
        return
    i = int(bad.nonzero()[0])
    terms = ", ".join(f"{k} {float(v[i])!r}" for k, v in result.terms.items())
    raise ScenarioError(f"scenario {name!r}", f"gives a non-finite cost for {int(bad.sum())} of {cost.shape[0]} "
                        f"weight vectors (row {i}: cost {float(cost[i])!r}; {terms}): a scenario value outside what "
                        "its validation checks; please report it with the scenario file")


def compiled_control_points(weights: Tensor, maps: np.ndarray, scenario: np.ndarray) -> Tensor:
    """(B, m, 7) control points of rows ``weights`` (B, m) (CPU float64) on the control maps ``maps`` (S, m, 7 m)
    of their scenarios ``scenario`` (B,) int64, by :func:`nurbs_env.kernels.curve_points.control_points` (the
    same bits as :meth:`nurbs_env.nurbs.NurbsPath.control_points`)."""
    from .kernels.curve_points import control_points

    B, m = weights.shape
    out = np.empty((B, m, maps.shape[2] // m))
    control_points(np.ascontiguousarray(weights.detach().numpy()), maps, np.ascontiguousarray(scenario), out)
    return torch.from_numpy(out)


def _unit_quaternions(points: Tensor) -> Tensor:
    """Curve points (..., 7) as poses: xyz [m] and the quaternion part normalised."""
    quat = points[..., 3:] / points[..., 3:].norm(dim=-1, keepdim=True).clamp_min(1e-12)
    return torch.cat([points[..., :3], quat], -1)


def _cast(x, dtype: torch.dtype):
    """A (nested) named tuple of tensors with its floating tensors cast to ``dtype``."""
    if isinstance(x, Tensor):
        return x.to(dtype) if x.is_floating_point() else x
    return type(x)(*(_cast(v, dtype) for v in x))
