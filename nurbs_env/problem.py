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
from pathlib import Path

import numpy as np
import torch
from torch import Tensor

from . import cost, fixed_order
from ._interrupts import keeps_interrupts
from .backend import Backend, Scenes
from .backend import pipeline
from .backend.pipeline import PathResult
from .backend.reference import ik_feasible, poses_at
from .collision import ArmObstacleModel
from .joint_path import JointPath, TrackingGrid, robot_mdh, singular_via_points, via_branch
from .nurbs import DEGREE, NurbsPath, bspline_basis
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
        kernels: which backend (:mod:`nurbs_env.backend`) this problem's ``evaluate`` and stages run on:
            None (default) follows the process-wide switch (``NURBS_ENV_KERNELS``,
            ``kernels.enabled``); False always takes the torch backend; True takes the compiled backend
            even inside ``kernels.enabled(False)`` (where it can run: numba importable, float64 CPU
            tensors without gradients; else the torch one). Both give the same results.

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
        self._scenes = Scenes((self,))  # this problem as the stages' one scenario (and its compiled tables)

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

        The stages of one backend (:mod:`nurbs_env.backend`, picked once per call by :meth:`backend`), each
        also a public method here: :meth:`curve` (the 16 x 16 solve) -> :meth:`joint_path` (the continuous IK
        solution, refined) -> :meth:`timing` (Eq. 18 over the refined path) -> :meth:`collisions` ->
        :meth:`cost_terms` (:mod:`nurbs_env.backend.pipeline`). A batch larger than :attr:`max_batch` is
        evaluated chunk by chunk (memory bounded by the chunk, results those of one call). On the compiled
        backend the cost terms, the verdict of :meth:`ik_feasible`, their sum and the fitness are one compiled
        pass (:func:`nurbs_env.kernels.segment_costs.path_costs`).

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
        result = pipeline.evaluate(self.backend(w), self._scenes, w, None, details, max_batch=self.max_batch)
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

    def backend(self, *tensors: Tensor) -> Backend:
        """The backend (:mod:`nurbs_env.backend`) that this problem's stages run on for inputs ``tensors``:
        :meth:`nurbs_env.backend.Scenes.backend` under :attr:`kernels`."""
        return self._scenes.backend(self.kernels, *tensors)

    # ------------------------------------------------------------------ what the stages read

    @property
    def nurbs(self) -> NurbsPath:
        """The scenario's NURBS (knots, sample parameters u (n,), via parameters, the control map)."""
        return self._nurbs

    @property
    def grid(self) -> TrackingGrid:
        """The tracking grid of the joint path (:class:`~nurbs_env.joint_path.TrackingGrid`)."""
        return self._grid

    @property
    def grid_basis(self) -> Tensor:
        """(n0, 16) the B-spline basis at the tracking grid's parameters."""
        return self._grid_basis

    @property
    def branch(self) -> int | None:
        """The closed-form IK branch of the via points (:func:`~nurbs_env.joint_path.via_branch`), or None."""
        return self._branch

    @functools.cached_property
    def sampled_grid(self) -> tuple[Tensor, Tensor]:
        """The points of the ``iterative`` IK's path: the samples and the via parameters, (m,) u and (m,) bool
        is-a-sample; a via point that is a sample appears once. Summed over them, the path's length, joint
        travel and time are at least the via chords' (the fitness bound)."""
        u, u_via = self._nurbs.u, self._nurbs.u_via
        extra = u_via[~torch.isin(u_via, u)]
        grid, order = torch.sort(torch.cat([u, extra]), stable=True)
        is_sample = torch.cat([torch.ones_like(u, dtype=torch.bool), torch.zeros_like(extra, dtype=torch.bool)])
        return grid, is_sample[order]

    def float64_twin(self) -> PathProblem:
        """This problem in float64 on the same device (built once; itself when float64), for the joint path of a
        float32 problem."""
        if self.dtype == torch.float64:
            return self
        if getattr(self, "_twin", None) is None:
            self._twin = PathProblem(self.scenario, robot=self.robot, dtype=torch.float64, device=self.device,
                                     kernels=self.kernels)
        return self._twin

    # ------------------------------------------------------------------ stages

    def curve(self, weights: Tensor) -> Tensor:
        """Control points (B, 16, 7) of the NURBS through the via points (Eq. 16), weights (B, 16) checked
        (:meth:`check_weights`: not checked again here). Summed in a fixed order on both backends (the same
        bits): a row's control points do not depend on its batch."""
        return self.backend(weights).curve(self._scenes, weights)

    def poses_at(self, weights: Tensor, control_points: Tensor, rows: Tensor, u: Tensor) -> Tensor:
        """Poses (K, 7) of the curves ``rows`` (K,) at ``u`` (K,): xyz [m] + unit quaternion (w, x, y, z)."""
        return poses_at(self, weights, control_points, rows, u)

    def joint_path(self, weights: Tensor, control_points: Tensor) -> tuple[JointPath, Tensor]:
        """The joint path of each curve and the sample poses (B, n, 7).

        ``ik.method = "analytic"`` (default): the continuous IK solution refined where a joint moves
        more than :data:`~nurbs_env.joint_path.MAX_STEP` (:func:`~nurbs_env.joint_path.refined_joint_path`);
        the paper's iterative IK runs at the n samples from it and decides f_s; on the compiled backend as
        kernels (:func:`~nurbs_env.backend.joint_tables.compiled_joint_path`, the same results). ``"iterative"``:
        the paper's damped pseudo-inverse IK alone at the n samples and the via points between them
        (:attr:`sampled_grid`), chained point to point (not refined). A float32 problem tracks in float64 (:meth:`float64_twin`: the wrist's branch decisions need it).
        """
        return self.backend(weights, control_points).joint_path(self._scenes, weights, control_points)

    def timing(self, jp: JointPath) -> Timing:
        """The scenario's time law (:mod:`nurbs_env.time_law`) over the refined path: f_t (B,) [s]
        (``"speed"``: Eq. 18, the speed-limited minimum time; ``"topp"``: time-optimal under velocity,
        acceleration and torque limits) and its trajectory."""
        return self.backend(jp.refined.u, jp.refined.joints).timing(self._scenes, jp)

    def collisions(self, jp: JointPath, weights: Tensor, control_points: Tensor) -> tuple[Tensor, Tensor]:
        """Samples in collision (B,) int64 and the clearance (B,) [m] of the arm along the refined joint
        path: every configuration of it and the motion between neighbours, certified
        (:func:`~nurbs_env.backend.reference.collisions_along`). With ``ik.method = "analytic"`` that motion is
        the curve's own IK: each motion is refined in u (the IK solved at inserted points, :meth:`curve_solver`)
        until its straight joint-space chord decides it
        (:meth:`~nurbs_env.collision.ArmObstacleModel.curve_clearance`); the inserted points serve the verdicts
        and the clearance only (f_q, f_t are summed over ``jp.refined``). With ``"iterative"`` the motion is the
        straight chord between the samples. On the compiled backend the stage is one compiled call
        (:func:`~nurbs_env.backend.collision_tables.compiled_collisions`, the same results); without obstacles
        it does no work (counts 0, clearance +inf).

        Args:
            jp: :meth:`joint_path`'s result; weights (B, 16), control_points (B, 16, 7): its curves.
        """
        refined = jp.refined
        backend = self.backend(weights, control_points, refined.joints)
        collisions, clearance, _ = backend.collisions(self._scenes, jp, weights, control_points)
        return collisions, clearance

    def curve_solver(self, weights: Tensor, control_points: Tensor):
        """The IK of the curves at any u, ``(rows (K,), u (K,), near (K, 6)) -> (K, 6)`` [rad]: the closed
        form of the via points' branch at ``poses_at(rows, u)`` (reference joints interpolated from the via
        points, as :func:`~nurbs_env.joint_path.refined_joint_path` solves), the equivalent (wrist flip,
        2 pi turns) nearest ``near`` (a :data:`~nurbs_env.collision.CurveSolver`)."""
        return self.backend(weights, control_points).curve_solver(self._scenes, weights, control_points)

    def ik_feasible(self, jp: JointPath) -> Tensor:
        """(B,) bool: IK converged at every sample, the path fits the ranges and has no jump (f_s = 0)."""
        return ik_feasible(self, jp)

    def cost_terms(self, jp: JointPath, timing: Timing, collisions: Tensor) -> dict[str, Tensor]:
        """The paper's terms (Eq. 17), each (B,): f_t of the time law, f_q summed over the refined
        path, f_dis its Cartesian length, f_ob from the samples in collision, f_s from
        :meth:`ik_feasible`."""
        backend = self.backend(timing.duration, jp.refined.joints)
        return backend.cost_terms(self._scenes, jp, timing, collisions)[0]

    def details(self, jp: JointPath, poses: Tensor, timing: Timing, control_points: Tensor) -> dict:
        """The trajectory at the samples and on the refined path: the ``details=True`` fields of
        :class:`PathResult`."""
        backend = self.backend(jp.refined.joints, control_points)
        return backend.details(self._scenes, jp, poses, timing, control_points)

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


def refuse_nonfinite_costs(result: PathResult, name: str, torque_limited: bool) -> None:
    """:meth:`PathProblem.check_costs` of ``result`` (B rows) on scenario ``name``; ``torque_limited``: whether
    the time law is TOPP with torque limits (then +inf cost with +inf time is allowed)."""
    cost = result.cost  # (B,)
    if math.isfinite(float(cost.sum()) + float(result.fitness.sum())):
        return  # a sum is finite only where every term is: the common case in two reductions, not five ops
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
