"""The compiled backend: the stages of an evaluation as numba kernels, on the CPU in float64.

Each stage reads the per-scenario data from tables with a leading scenario axis S, built once per
:class:`~nurbs_env.backend.Scenes` (control maps (S, 16, 112), :class:`~nurbs_env.backend.joint_tables.ScenarioTables`,
:class:`~nurbs_env.backend.collision_tables.ObstacleTables` padded with a count per scenario, ...), and each kernel
reads row ``rows[b]`` of them inside its loop over paths, so one pass evaluates rows of different scenarios (with
``ik.method = "analytic"``; the iterative IK's joint path is the torch stage's, one scenario per pass).

The results are those of the torch backend (:mod:`nurbs_env.backend.reference`): counts and verdicts identical,
joints to 1e-12 rad, TOPP-RA to 1e-13..1e-9, the cost terms to rounding. Within this backend every output of a row
is the same bits whatever batch, chunk, row order or thread count evaluates it (no BLAS call, no vectorised
reduction or transcendental on the problem's data; sums in a fixed order).
"""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor

from .. import cost
from ..joint_path import Curves, JointPath
from ..kernels.structures import CostTables
from ..nurbs import DEGREE
from ..time_law import Timing
from . import reference
from .collision_tables import CurveTables, ObstacleTables, compiled_collisions
from .compiled_timing import inverse_dynamics, time_law, topp
from .joint_tables import ScenarioTables, compiled_curve_solver, tabled_curve_solver, tabled_joint_path

__all__ = ["COMPILED", "CompiledBackend", "control_points"]


def control_points(weights: Tensor, maps: np.ndarray, scenario: np.ndarray) -> Tensor:
    """(B, m, 7) control points of rows ``weights`` (B, m) (CPU float64) on the control maps ``maps`` (S, m, 7 m)
    of their scenarios ``scenario`` (B,) int64, by :func:`nurbs_env.kernels.curve_points.control_points` (the
    same bits as :meth:`nurbs_env.nurbs.NurbsPath.control_points`)."""
    from ..kernels.curve_points import control_points as kernel

    B, m = weights.shape
    out = np.empty((B, m, maps.shape[2] // m))
    kernel(np.ascontiguousarray(weights.detach().numpy()), maps, np.ascontiguousarray(scenario), out)
    return torch.from_numpy(out)


# ---------------------------------------------------------------- the tables of S scenarios, each built once


def _maps(problems) -> np.ndarray:  # (S, m, m D)
    return np.ascontiguousarray(torch.stack([p.nurbs.control_map for p in problems]).numpy())


def _joint_path(problems) -> ScenarioTables:
    return ScenarioTables.stack([p.nurbs.knots for p in problems], [p.grid for p in problems],
                                [p.u_via for p in problems], [p.via_joints for p in problems],
                                [p.branch for p in problems])


def _obstacles(problems) -> ObstacleTables:
    return ObstacleTables.build([p.collision_model for p in problems])


def _curves(problems) -> CurveTables:
    return CurveTables.build(problems[0].robot, [p.nurbs.knots for p in problems], DEGREE,
                             [p.u_via for p in problems], [p.via_joints for p in problems],
                             [p.branch for p in problems])


def _costs(problems) -> CostTables:
    """The compiled cost pass's inputs that depend on the (shared) settings alone, one row: ``jump_threshold``
    (1,) [rad], ``penalties`` (1, 2)."""
    first = problems[0]
    penalties = cost.penalty_weights(first.n_samples, first.ik.max_iterations)
    return CostTables(jump_threshold=np.array([float(first.ik.jump_threshold)]),
                      penalties=np.array([penalties], dtype=np.float64))


def _rows(rows, B: int) -> np.ndarray:
    return np.zeros(B, dtype=np.int64) if rows is None else rows


class CompiledBackend:
    """The stages as compiled kernels (see the module docstring); ``rows`` (B,) int64 numpy or None (all 0)."""

    name = "compiled"
    topp = staticmethod(topp)  # TOPP-RA of joint paths (the time law's solver), for tests and tools

    def per_row_scenarios(self, scenes) -> bool:
        return len(scenes) == 1 or scenes.first.ik.method == "analytic"

    def curve(self, scenes, weights: Tensor, rows=None) -> Tensor:
        return control_points(weights, scenes.tables("maps", _maps), _rows(rows, weights.shape[0]))

    def joint_path(self, scenes, weights: Tensor, control_points: Tensor, rows=None) -> tuple[JointPath, Tensor]:
        first = scenes.first
        ik = first.ik
        if ik.method != "analytic":  # the paper's iterative IK at the samples: the torch stage (one scenario)
            return reference.TORCH.joint_path(scenes, weights, control_points, rows)
        return tabled_joint_path(first.robot, control_points, weights, DEGREE, scenes.tables("joint path", _joint_path),
                                 _rows(rows, weights.shape[0]), max_iterations=ik.max_iterations, pos_tol=ik.pos_tol,
                                 rot_tol=ik.rot_tol, damping=ik.damping)

    def timing(self, scenes, jp: JointPath) -> Timing:
        return time_law(scenes.first.time_law, jp.refined.u, jp.refined.joints)

    def collisions(self, scenes, jp: JointPath, weights: Tensor, control_points: Tensor, rows=None):
        refined = jp.refined
        if len(scenes) == 1:
            if scenes.first.collision_model.obstacles.shape[0] == 0:  # nothing to check
                return reference.no_obstacles(jp)
            if refined.joints.shape[1] < 2:  # one configuration per path, no motion: the torch stage's verdicts
                return reference.TORCH.collisions(scenes, jp, weights, control_points, rows)
        obstacles = scenes.tables("obstacles", _obstacles)
        analytic = scenes.first.ik.method == "analytic"
        return compiled_collisions(
            obstacles, refined.joints, refined.sample_index, scenario=None if rows is None else torch.from_numpy(rows),
            u=refined.u, count=refined.count, curves=scenes.tables("curves", _curves) if analytic else None,
            control_points=control_points, weights=weights)

    def curve_solver(self, scenes, weights: Tensor, control_points: Tensor, rows=None):
        first = scenes.first
        if len(scenes) == 1 and rows is None:
            return compiled_curve_solver(first.robot, Curves(control_points, weights, first.nurbs.knots, DEGREE),
                                         first.u_via, first.via_joints, branch=first.branch)
        return tabled_curve_solver(first.robot, control_points, weights, DEGREE,
                                   scenes.tables("joint path", _joint_path), _rows(rows, weights.shape[0]))

    def cost_terms(self, scenes, jp: JointPath, timing: Timing, collisions: Tensor):
        from ..kernels.segment_costs import path_costs  # the torch backend's values (f_q, f_dis to rounding)

        refined = jp.refined
        values, feasible = path_costs(timing.duration, refined.joints, refined.positions, jp.converged,
                                      jp.within_limits, jp.max_jump, collisions, scenes.tables("costs", _costs))
        *values, total, fitness = values.unbind(0)  # (B,) each
        return dict(zip(cost.TERMS, values, strict=True)), total, fitness, feasible

    def details(self, scenes, jp: JointPath, poses: Tensor, timing: Timing, control_points: Tensor,
                rows=None) -> dict:
        first = scenes.first
        return reference.details(first, jp, poses, timing, control_points, inverse_dynamics(first.robot))


COMPILED = CompiledBackend()
