"""The compiled collision stage: the obstacles of S scenarios as tables, and the glue around the clearance kernels.

:func:`compiled_collisions` checks B joint paths in one call of
:func:`nurbs_env.kernels.arm_clearance.curve_collisions` (the motion clearance, the curve refinement with the
curve's IK solved inside the kernel, the verdicts and the clearance; paths in parallel), with the same results as
the torch functions of :mod:`nurbs_env.collision` (the reference). Its obstacles come as scenario tables
(:class:`ObstacleTables`, :class:`CurveTables`) so that one batch may mix scenarios. :func:`motion_clearance` and
:func:`samples_in_collision` are the kernels of the torch functions of those names, one by one.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor

from ..collision import (
    _CHORD_PIECES, _MAX_CHORD_ROUNDS, _MAX_DEPTH, CHORD_SAFETY, ArmObstacleModel, MotionClearance, _centred,
)
from ..collision import samples_in_collision as torch_samples_in_collision
from ..kernels import MIN_ITEMS_COLLISIONS, PARALLEL_MIN_ITEMS, match_torch_threads
from ..kernels.structures import (
    ArmModel, Chord, ClosedForm, CollisionOutputs, CollisionPaths, Curves, CylinderTables, MotionOutputs,
    ReferenceTables,
)
from .joint_tables import arm_tables

__all__ = ["CurveTables", "ObstacleTables", "compiled_collisions", "model_arrays", "motion_clearance",
           "samples_in_collision"]


def model_arrays(model: ArmObstacleModel) -> tuple:
    """The model as the plain arrays of :mod:`nurbs_env.kernels.arm_clearance` (built once per model): the
    chain, and the obstacles as a one-scenario table (1, M, 5) with its count (1,)."""
    cached = model.__dict__.get("_kernel_arrays")
    if cached is None:
        from ..kernels.forward_kinematics import arm_constants

        rot, trans, _ = arm_constants(model.chain)
        centred = torch.stack(_centred(model.obstacles), dim=-1)  # (M, 5): x0, y0, zc, r, hz
        cached = (rot, trans, model.links.numpy().astype(np.int64), model.reach.numpy().copy(),
                  np.ascontiguousarray(centred.numpy()[None]), np.array([centred.shape[0]], dtype=np.int64))
        object.__setattr__(model, "_kernel_arrays", cached)  # a cache on the frozen model: no result depends on it
    return cached


def model_tables(model: ArmObstacleModel) -> tuple[ArmModel, CylinderTables]:
    """The model as the structures of :mod:`nurbs_env.kernels.arm_clearance` (built once per model): the arm
    and the certificate's settings (:class:`~nurbs_env.kernels.structures.ArmModel`), and its obstacles as a
    one-scenario table (:class:`~nurbs_env.kernels.structures.CylinderTables`)."""
    cached = model.__dict__.get("_kernel_tables")
    if cached is None:
        rot, trans, links, reach, obst, obst_count = model_arrays(model)
        arm = ArmModel(rot=rot, trans=trans, links=links, reach=reach, end_point=bool(model.end_point),
                       tol=float(model.tolerance), rtol=float(model.relative_tolerance), graze=float(model.graze),
                       iterations=int(model.iterations), max_depth=_MAX_DEPTH)
        cached = (arm, CylinderTables(obst, obst_count, np.array([model.link_radius], dtype=np.float64)))
        object.__setattr__(model, "_kernel_tables", cached)  # a cache on the frozen model: no result depends on it
    return cached


def motion_clearance(model: ArmObstacleModel, joints: Tensor, *, known: Tensor | None = None,
                     scenario: np.ndarray | None = None) -> MotionClearance:
    """:meth:`nurbs_env.collision.ArmObstacleModel.motion_clearance` by the compiled kernel (CPU float64, m >= 2):
    the same points, segments and counts. ``scenario`` (B,) int64 the obstacle-table row of each path (default:
    all 0, this model's obstacles); ``known`` (B,) as there. Bad input, one configuration per path and a model
    without obstacles go to the torch method (its checks; nothing to certify)."""
    from ..kernels import arm_clearance

    if not isinstance(joints, Tensor) or joints.ndim != 3 or joints.shape[1] < 2 or model.obstacles.shape[0] == 0 \
            or (known is not None and (not isinstance(known, Tensor) or tuple(known.shape) != (joints.shape[0],))):
        return model.motion_clearance(joints, known=known)

    B, m, _ = joints.shape
    q = np.ascontiguousarray(joints[..., : len(model.reach)].detach().numpy())  # (B, m, k)
    points, segments = np.empty((B, m)), np.empty((B, m - 1))
    counts = np.empty(B, dtype=np.int64)
    if scenario is None:
        scenario = np.zeros(B, dtype=np.int64)
    match_torch_threads(B, MIN_ITEMS_COLLISIONS)
    arm, own = model_tables(model)
    arm_clearance.motion_clearance(arm, own, q, np.ascontiguousarray(scenario, dtype=np.int64),
                                   np.full(B, np.inf) if known is None else np.ascontiguousarray(known.numpy()),
                                   MotionOutputs(points, segments, counts))
    return MotionClearance(points=torch.from_numpy(points), segments=torch.from_numpy(segments),
                           configurations=torch.from_numpy(counts))


@dataclass(frozen=True, eq=False)
class ObstacleTables:
    """The obstacles of S scenarios as the compiled collision stage takes them (:func:`compiled_collisions`).

    Build it with :meth:`build` from one :class:`ArmObstacleModel` per scenario; the models share the arm (its
    chain, capsules, reach and end point) and the certificate's settings (tolerance, graze, iterations, relative
    tolerance), and
    may differ in their obstacles and link radius.

    Fields:
        model: the first model (the arm and the settings).
        cylinders: (S, M, 5) float64 rows ``(x0, y0, zc, r, hz)`` [m] (centre height, half height), each
            scenario's first ``counts[s]``, zero-padded to the largest M (at least 1).
        counts: (S,) int64 obstacles per scenario.
        radius: (S,) float64 link radius [m] per scenario.
        arm: the first model's :class:`~nurbs_env.kernels.structures.ArmModel` (:func:`model_tables`).
        tables: ``cylinders``, ``counts`` and ``radius`` as the kernels'
            :class:`~nurbs_env.kernels.structures.CylinderTables`.
    """

    model: ArmObstacleModel
    cylinders: np.ndarray
    counts: np.ndarray
    radius: np.ndarray
    arm: ArmModel
    tables: CylinderTables

    @classmethod
    def build(cls, models) -> ObstacleTables:
        """The tables of ``models`` (an :class:`ArmObstacleModel` or a sequence of S >= 1 of them, CPU)."""
        models = [models] if isinstance(models, ArmObstacleModel) else list(models)
        if not models or not all(isinstance(m, ArmObstacleModel) for m in models):
            raise ValueError(f"models must be an ArmObstacleModel or a non-empty sequence of them; got {models!r}")
        first = models[0]
        rot, trans, links, reach, _, _ = model_arrays(first)
        for i, m in enumerate(models[1:], 1):
            r2, t2, l2, re2, _, _ = model_arrays(m)
            same = (m.dof == first.dof and m.end_point == first.end_point and np.array_equal(l2, links)
                    and np.array_equal(re2, reach) and np.array_equal(r2, rot) and np.array_equal(t2, trans)
                    and (m.tolerance, m.graze, m.iterations, m.relative_tolerance)
                    == (first.tolerance, first.graze, first.iterations, first.relative_tolerance))
            if not same:
                raise ValueError(f"models[{i}] must share models[0]'s arm (chain, links, reach, end point) and "
                                 f"tolerance, graze, iterations and relative_tolerance; it differs")
        counts = np.array([m.obstacles.shape[0] for m in models], dtype=np.int64)
        cylinders = np.zeros((len(models), max(1, int(counts.max())), 5))
        for i, m in enumerate(models):
            cylinders[i, : counts[i]] = model_arrays(m)[4][0]
        radius = np.array([m.link_radius for m in models], dtype=np.float64)
        return cls(model=first, cylinders=cylinders, counts=counts, radius=radius, arm=model_tables(first)[0],
                   tables=CylinderTables(cylinders, counts, radius))


@dataclass(frozen=True, eq=False)
class CurveTables:
    """The curves' closed-form IK of S scenarios for :func:`compiled_collisions` (float64 numpy tables).

    Fields:
        knots: (S, nk) each scenario's knot vector; degree: the curves' degree.
        u_via: (S, K) the via points' parameters; via_joints: (S, K, 6) [rad] (the IK's reference joints are
            interpolated between them); branch: (S,) int64 the closed form's branch (-1: the nearest solution).
        geometry, limits, tol: the closed form's constants (``kernels.wrist_ik.geometry_constants``), the joint
            ranges (2, 6) [rad] and its tolerance, of the robot all scenarios share.
        references, closed_form: the same as the kernels' structures
            (:class:`~nurbs_env.kernels.structures.ReferenceTables`, :class:`~nurbs_env.kernels.structures.ClosedForm`).
    """

    knots: np.ndarray
    degree: int
    u_via: np.ndarray
    via_joints: np.ndarray
    branch: np.ndarray
    geometry: np.ndarray
    limits: np.ndarray
    tol: float
    references: ReferenceTables
    closed_form: ClosedForm

    @classmethod
    def build(cls, robot, knots, degree: int, u_via, via_joints, branch) -> CurveTables:
        """From per-scenario sequences (each of S entries: knots (nk,), u_via (K,), via_joints (K, 6), branch
        int or None) of scenarios that share ``robot``."""
        
        def stack(xs) -> np.ndarray:  # (S, ...) float64
            return np.ascontiguousarray(np.stack([np.asarray(torch.as_tensor(x).detach().cpu(), np.float64) for x in xs]))

        knots, u_via, via_joints = stack(knots), stack(u_via), stack(via_joints)
        S = knots.shape[0]
        branch = np.array([-1 if b is None else int(b) for b in branch], dtype=np.int64)
        if not (u_via.shape[0] == via_joints.shape[0] == branch.shape[0] == S) or via_joints.shape[-1] != 6:
            raise ValueError(f"knots, u_via, via_joints (K, 6) and branch need one entry per scenario; got "
                             f"{knots.shape[0]}, {u_via.shape[0]}, {via_joints.shape} and {branch.shape[0]}")
        arm = arm_tables(robot)
        ik = arm["closed_form"]
        return cls(knots=knots, degree=int(degree), u_via=u_via, via_joints=via_joints, branch=branch,
                   geometry=ik.g, limits=ik.limits, tol=ik.tol,
                   references=ReferenceTables(knots, u_via, via_joints, branch), closed_form=ik)


def compiled_collisions(obstacles: ObstacleTables, joints: Tensor, sample_index: Tensor, *,
                        scenario: Tensor | None = None, u: Tensor | None = None, count: Tensor | None = None,
                        curves: CurveTables | None = None, control_points: Tensor | None = None,
                        weights: Tensor | None = None) -> tuple[Tensor, Tensor, MotionClearance]:
    """The collision stage of B joint paths as one compiled call (CPU float64): :meth:`ArmObstacleModel.motion_clearance`, with ``curves`` also
    :meth:`ArmObstacleModel.curve_clearance` (the curve's IK solved inside the kernel), then
    :func:`samples_in_collision` and the clearance; the same results as those torch functions.

    Args:
        obstacles: the scenarios' obstacles (:meth:`ObstacleTables.build`).
        joints: (B, m, 6) [rad], m >= 2, the (refined) joint paths, rows padded with their last point.
        sample_index: (B, n) int64 the samples' positions in the rows.
        scenario: (B,) int64 each row's scenario (default: all 0).
        u: (B, m) the curve parameter, count: (B,) int64 points before the padding, curves, control_points
            (B, nc, 7) and weights (B, nc): the curves (all or none of them); without them the motion is the
            straight joint-space chord.

    Returns:
        collisions (B,) int64 samples in collision, clearance (B,) [m], and the :class:`MotionClearance`.
    """
    from ..kernels import arm_clearance

    model = obstacles.model
    model._check_joints(joints, min_ndim=3, shape="(B, m, dof)")
    B, m = joints.shape[:2]
    if joints.ndim != 3 or m < 2:
        raise ValueError(f"joints must have shape (B, m, {model.dof}) with m >= 2 [rad]; got {tuple(joints.shape)}")
    S = obstacles.counts.shape[0]
    if scenario is None:
        scenario_np = np.zeros(B, dtype=np.int64)
    else:
        scenario_np = np.ascontiguousarray(scenario.numpy().astype(np.int64, copy=False))
        if scenario_np.shape != (B,) or (B and (scenario_np.min() < 0 or scenario_np.max() >= S)):
            raise ValueError(f"scenario must be int64 of shape (B,) = ({B},) with entries in [0, {S}); got "
                             f"shape {scenario_np.shape}")
    if curves is None:  # never read: no chord refinement
        kernel_curves = Curves(np.zeros((B, 1, 7)), np.ones((B, 1)), 0)
        references = ReferenceTables(np.zeros((S, 1)), np.zeros((S, 1)), np.zeros((S, 1, 6)), np.full(S, -1, np.int64))
        closed_form, chord = ClosedForm(np.zeros(15), np.zeros((2, 6)), 0.0), _NO_CHORDS
        u_np, count_np = np.zeros((B, m)), np.full(B, m, dtype=np.int64)
    else:
        if u is None or count is None or control_points is None or weights is None:
            raise ValueError("with curves, u (B, m), count (B,), control_points and weights are needed")
        if curves.knots.shape[0] != S:
            raise ValueError(f"curves must have one row per scenario ({S}); got {curves.knots.shape[0]}")
        kernel_curves = Curves(np.ascontiguousarray(control_points.detach().numpy()),
                               np.ascontiguousarray(weights.detach().numpy()), curves.degree)
        references, closed_form, chord = curves.references, curves.closed_form, _CHORDS
        u_np = np.ascontiguousarray(u.detach().numpy())
        count_np = np.ascontiguousarray(count.numpy().astype(np.int64, copy=False))
    paths = CollisionPaths(np.ascontiguousarray(joints.detach().numpy()), u_np, count_np,
                           np.ascontiguousarray(sample_index.numpy()))
    out = CollisionOutputs(np.empty((B, m)), np.empty((B, m - 1)), np.empty(B, np.int64), np.empty(B, np.int64),
                           np.empty(B))
    match_torch_threads(B, MIN_ITEMS_COLLISIONS)
    bad = arm_clearance.curve_collisions(obstacles.arm, chord, obstacles.tables, scenario_np, kernel_curves, references,
                                         closed_form, paths, out)
    points, segments, configs, hits, clearance = out
    points, segments = torch.from_numpy(points), torch.from_numpy(segments)
    if bad >= 0:
        torch_samples_in_collision(points, segments, sample_index)  # raises, naming the index
    motion = MotionClearance(points=points, segments=segments, configurations=torch.from_numpy(configs))
    return torch.from_numpy(hits), torch.from_numpy(clearance), motion


_CHORDS = Chord(safety=float(CHORD_SAFETY), pieces=_CHORD_PIECES, max_rounds=_MAX_CHORD_ROUNDS)  # along the curve
_NO_CHORDS = Chord(safety=float(CHORD_SAFETY), pieces=_CHORD_PIECES, max_rounds=-1)  # the straight chord


def samples_in_collision(points: Tensor, segments: Tensor, sample_index: Tensor) -> Tensor:
    """:func:`nurbs_env.collision.samples_in_collision` by the compiled kernel (CPU float64 points (B, m),
    segments (B, m-1), int64 sample_index (B, n) -> (B, n) bool); the torch function checks and raises where
    the kernel finds the input malformed."""
    from ..kernels import arm_clearance

    s = sample_index
    if isinstance(points, Tensor) and isinstance(segments, Tensor) and isinstance(s, Tensor) and s.ndim == 2 \
            and points.ndim == 2 and s.dtype == torch.int64 and tuple(segments.shape) == (points.shape[0],
                                                                                          points.shape[1] - 1):
        hit = np.empty(tuple(s.shape), dtype=np.bool_)
        match_torch_threads(s.shape[0], PARALLEL_MIN_ITEMS)
        bad = arm_clearance.samples_in_collision(np.ascontiguousarray(points.detach().numpy()),
                                                 np.ascontiguousarray(segments.detach().numpy()),
                                                 np.ascontiguousarray(s.numpy()), hit)
        if bad < 0:
            return torch.from_numpy(hit)
    return torch_samples_in_collision(points, segments, s)
