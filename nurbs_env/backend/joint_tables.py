"""The compiled joint-path stage: the tracking kernel's scenario tables and the glue around the kernels.

:func:`compiled_joint_path` is :func:`nurbs_env.joint_path.refined_joint_path` of B curves as one compiled loop per
path (:mod:`nurbs_env.kernels.joint_tracking`), for CPU float64 tensors: the same points and verdicts, the joints
equal to rounding (joints 4 and 6 to the closed form's conditioning eps / |sin q5| near the pole).
:func:`tabled_joint_path` is the same over rows on different scenarios (:class:`ScenarioTables`), and
:func:`compiled_curve_solver` the IK of the curves at any u (what the collision stage refines with).
:func:`closed_form` is :func:`nurbs_env.joint_path.closed_form` by the kernel
:func:`nurbs_env.kernels.wrist_ik.closed_form_batch`.
"""

from __future__ import annotations

import functools
import sys
import threading
import weakref
from collections.abc import Callable
from typing import NamedTuple

import numpy as np
import torch
from torch import Tensor

from ..joint_path import (
    MAX_ROUNDS, MAX_STEP, SELF_MOTION_TOL, Curves, JointPath, RefinedPath, TrackingGrid, robot_mdh,
)
from ..kernels import MIN_ITEMS_CLOSED_FORM, MIN_ITEMS_JOINT_PATH, match_torch_threads
from ..kernels.structures import ClosedForm, Curves as KernelCurves, GridTables, ReferenceTables, TrackBuffers, \
    TrackSettings
from ..robots.analytic_ik import mdh_geometry, wrist_singular_tol

__all__ = ["KERNEL_IK_FALLBACK", "ScenarioTables", "arm_tables", "closed_form", "compiled_curve_solver",
           "compiled_joint_path", "tabled_curve_solver", "tabled_joint_path"]


def closed_form(mdh, joint_limits: Tensor, branch: int | None) -> Callable[[Tensor, Tensor], Tensor]:
    """:func:`nurbs_env.joint_path.closed_form` by the compiled kernel: (poses (..., 7), q_ref (..., 6)) CPU
    float64 -> (..., 6) [rad], the same solution to rounding."""
    constants = _constants(mdh_geometry(mdh))
    limits = np.ascontiguousarray(joint_limits.detach().to("cpu", torch.float64).numpy())

    def solve(poses: Tensor, q_ref: Tensor) -> Tensor:
        from ..kernels.wrist_ik import closed_form_batch

        if poses.shape[-1] != 7 or q_ref.shape != (*poses.shape[:-1], 6):
            raise ValueError(f"poses must have shape (..., 7) and q_ref (..., 6) with the same leading shape; got "
                             f"{tuple(poses.shape)} and {tuple(q_ref.shape)}")
        shape = poses.shape[:-1]
        match_torch_threads(shape.numel(), MIN_ITEMS_CLOSED_FORM)
        q = closed_form_batch(np.ascontiguousarray(poses.detach().reshape(-1, 7).numpy()),
                              np.ascontiguousarray(q_ref.detach().reshape(-1, 6).numpy()), constants,
                              -1 if branch is None else branch, limits, wrist_singular_tol(torch.float64))
        return torch.from_numpy(q).reshape(*shape, 6)

    return solve


class ScenarioTables(NamedTuple):
    """The joint-path kernels' per-scenario data on a leading scenario axis S (float64 / int64 numpy arrays),
    the "scenario tables" of :mod:`nurbs_env.kernels`: a batch row b reads row ``scenario[b]``.

    Attributes:
        references: the :class:`~nurbs_env.kernels.structures.ReferenceTables`: knots (S, m + p + 1), u_via
            (S, K), via_joints (S, K, dof) [rad], branch (S,) int64 closed-form branch, -1 for none.
        grids: the :class:`~nurbs_env.kernels.structures.GridTables`: u, side (int64), sample (bool) (S, G) the
            tracking grids (:class:`TrackingGrid`), row s padded after ``count[s]`` points; count (S,) int64.
        longest_grid: the most grid points of a scenario, ``max(count)``.
        samples: the samples n of every scenario's grid.
    """

    references: ReferenceTables
    grids: GridTables
    longest_grid: int
    samples: int

    @classmethod
    def stack(cls, knots: list[Tensor], grids: list[TrackingGrid], u_via: list[Tensor], via_joints: list[Tensor],
              branches: list[int | None]) -> "ScenarioTables":
        """The tables of S scenarios from their knots (m + p + 1,), grids, u_via (K,), via_joints (K, dof) and
        branches (equal K, equal knot counts and the same number of samples in every grid: ``ValueError``)."""
        S = len(grids)
        if not (len(knots) == len(u_via) == len(via_joints) == len(branches) == S) or S == 0:
            raise ValueError(f"the tables need the same number >= 1 of knots, grids, u_via, via_joints and branches; "
                             f"got {len(knots)}, {S}, {len(u_via)}, {len(via_joints)}, {len(branches)}")
        for name, items in (("knots", knots), ("u_via", u_via), ("via_joints", via_joints)):
            shapes = {tuple(x.shape) for x in items}
            if len(shapes) != 1:
                raise ValueError(f"{name} must have one shape across the scenarios; got {sorted(shapes)}")
        samples = {int(g.is_sample.sum()) for g in grids}
        if len(samples) != 1:
            raise ValueError(f"every scenario must have the same number of samples; got {sorted(samples)}")
        (n,) = samples
        count = np.array([g.u.shape[0] for g in grids], dtype=np.int64)
        G = int(count.max())
        grid_u, grid_side, grid_sample = np.zeros((S, G)), np.zeros((S, G), np.int64), np.zeros((S, G), np.bool_)
        for i, g in enumerate(grids):  # S scenarios, each built once
            n0 = g.u.shape[0]
            grid_u[i, :n0], grid_side[i, :n0], grid_sample[i, :n0] = g.u.numpy(), g.side.numpy(), g.is_sample.numpy()
        as64 = lambda xs: np.ascontiguousarray(torch.stack([x.detach().cpu() for x in xs]).to(torch.float64).numpy())  # noqa: E731
        branch = np.array([-1 if b is None else int(b) for b in branches], dtype=np.int64)
        return cls(ReferenceTables(as64(knots), as64(u_via), as64(via_joints), branch),
                   GridTables(grid_u, grid_side, grid_sample, count), G, n)


def compiled_joint_path(
    robot,
    curves: Curves,
    grid: TrackingGrid,
    u_via: Tensor,
    via_joints: Tensor,
    *,
    branch: int | None,
    max_iterations: int = 100,
    pos_tol: float = 1e-5,
    rot_tol: float = 1e-4,
    damping: float = 1e-4,
    max_step: float = MAX_STEP,
    capacity: int | None = None,
) -> tuple[JointPath, Tensor]:
    """:func:`~nurbs_env.joint_path.refined_joint_path` of B curves as one compiled loop per path (:mod:`nurbs_env.kernels.joint_tracking`),
    for CPU float64 tensors; the same results (joints to rounding, identical counts and verdicts).

    The curve points are evaluated inside the kernel (``curves`` instead of ``pose_at``/``grid_poses``). The
    iterative IK's check at the samples is decided in the kernel where the tracked joints reproduce the pose
    within half its tolerances (it then stops at iteration 0); the other samples go through the same iteration as
    ``robot.ik``, compiled (:data:`KERNEL_IK_FALLBACK`).

    Args:
        robot: the arm (KR15 MDH layout). curves: the B curves. grid, u_via, via_joints, branch, max_iterations,
            pos_tol, rot_tol, damping, max_step: as in :func:`~nurbs_env.joint_path.refined_joint_path`.
        capacity: points per row tried first (default 4 n0 + 64); a batch with a longer row runs again with
            4x the room.

    Returns:
        :class:`JointPath` and the sample poses (B, n, 7).
    """
    tables = _single_tables(curves.knots, grid, u_via, via_joints, branch)
    scenario = np.zeros(curves.weights.shape[0], dtype=np.int64)
    return tabled_joint_path(robot, curves.control_points, curves.weights, int(curves.degree), tables, scenario,
                             max_iterations=max_iterations, pos_tol=pos_tol, rot_tol=rot_tol, damping=damping,
                             max_step=max_step, capacity=capacity)


_SINGLE: dict[int, tuple] = {}  # id(grid) -> (weakref(grid), (knots, u_via, via_joints, branch), tables)


def _single_tables(knots: Tensor, grid: TrackingGrid, u_via: Tensor, via_joints: Tensor,
                   branch: int | None) -> ScenarioTables:
    """The S = 1 tables of one scenario, built once per grid (a problem passes the same tensors at every call;
    stacking them anew costs ~0.1 ms, a fifth of a small evaluation)."""
    hit = _SINGLE.get(id(grid))
    if hit is not None and hit[0]() is grid and all(a is b for a, b in zip(hit[1][:3], (knots, u_via, via_joints))) \
            and hit[1][3] == branch:
        return hit[2]
    tables = ScenarioTables.stack([knots], [grid], [u_via], [via_joints], [branch])
    for key in [k for k, v in _SINGLE.items() if v[0]() is None]:  # the entries of grids that are gone
        del _SINGLE[key]
    _SINGLE[id(grid)] = (weakref.ref(grid), (knots, u_via, via_joints, branch), tables)
    return tables


def tabled_joint_path(robot, control_points: Tensor, weights: Tensor, degree: int, tables: ScenarioTables,
                      scenario: np.ndarray, *, max_iterations: int = 100, pos_tol: float = 1e-5,
                      rot_tol: float = 1e-4, damping: float = 1e-4, max_step: float = MAX_STEP,
                      capacity: int | None = None) -> tuple[JointPath, Tensor]:
    """:func:`compiled_joint_path` of B curves on several scenarios: curve b is tracked on the scenario
    ``scenario[b]`` ((B,) int64) of ``tables`` (:class:`ScenarioTables`); control_points (B, m, 7) and weights
    (B, m) CPU float64. Row b equals :func:`compiled_joint_path` of that scenario alone."""
    from ..kernels.damped_ik import damped_ik
    from ..kernels.joint_tracking import output_sizes, scratch_sizes, track_paths

    arm = arm_tables(robot)
    curves = KernelCurves(np.ascontiguousarray(control_points.detach().numpy()),
                          np.ascontiguousarray(weights.detach().numpy()), int(degree))
    scenario = np.ascontiguousarray(scenario, dtype=np.int64)
    grids, n0, n = tables.grids, tables.longest_grid, tables.samples
    settings = _settings(float(max_step), float(pos_tol), float(rot_tol))
    B, dof = curves.weights.shape[0], arm["arm"].rot.shape[0]
    tasks = min(match_torch_threads(B, MIN_ITEMS_JOINT_PATH), B)
    cap = 4 * n0 + 64 if capacity is None else max(int(capacity), n0)
    while True:
        fbuf, ibuf = _scratch(*scratch_sizes(B, cap, curves.degree, MAX_ROUNDS, dof, tasks,
                                             curves.weights.shape[1]))
        buffers = TrackBuffers(fbuf, ibuf, *_recycled_outputs(*output_sizes(B, n, cap, dof)))
        u, q, x, sm, count, sample_index, within, max_jump, poses, passed, at_samples = track_paths(
            curves, tables.references, grids, arm["closed_form"], settings, arm["arm"], cap, scenario, tasks,
            buffers)
        del buffers  # the output buffers are recycled once no view of them is held (_recycled_outputs)
        if count.min() >= 0:
            break
        cap *= 4  # some row needs more room: the whole batch again (rows are independent, results the same)
    converged, iterations = torch.from_numpy(passed), torch.zeros(passed.shape, dtype=torch.int64)
    at_samples, poses = torch.from_numpy(at_samples), torch.from_numpy(poses)
    if not passed.all():
        rest = torch.from_numpy(~passed)
        solve = functools.partial(damped_ik, robot) if KERNEL_IK_FALLBACK else robot.ik
        ik = solve(poses[rest], at_samples[rest], max_iterations=max_iterations, pos_tol=pos_tol, rot_tol=rot_tol,
                   damping=damping)
        converged[rest], iterations[rest] = ik.converged, ik.iterations
    refined = RefinedPath(torch.from_numpy(u), torch.from_numpy(q), torch.from_numpy(x), torch.from_numpy(count),
                          torch.from_numpy(sample_index), torch.from_numpy(sm))
    return JointPath(at_samples, converged, torch.from_numpy(within), torch.from_numpy(max_jump), iterations,
                     refined), poses


@functools.lru_cache(maxsize=64)
def _settings(max_step: float, pos_tol: float, rot_tol: float) -> TrackSettings:
    """The tracking kernel's :class:`~nurbs_env.kernels.structures.TrackSettings` (the refinement's bounds as
    :func:`~nurbs_env.joint_path.refined_joint_path`'s, the continuous extremes' search, the tolerances), built
    once per set of arguments."""
    eps = float(np.finfo(np.float64).eps)
    return TrackSettings(max_step=max_step, max_rounds=MAX_ROUNDS, min_du=64.0 * eps, margin=0.05,
                         golden_iterations=40, self_motion_tol=float(SELF_MOTION_TOL), pos_tol=pos_tol,
                         rot_tol=rot_tol)


KERNEL_IK_FALLBACK = True
"""Whether :func:`tabled_joint_path` runs the iterative IK of the samples its kernel does not pass through the
compiled :func:`nurbs_env.kernels.damped_ik.damped_ik` (the same iteration as ``robot.ik``, without torch's per-op
overhead: ~1 ms per iteration there); False takes ``robot.ik`` (the reference, for comparisons)."""

_SCRATCH = threading.local()


def _scratch(floats: int, ints: int) -> tuple[np.ndarray, np.ndarray]:
    """The calling thread's scratch buffers for :func:`~nurbs_env.kernels.joint_tracking.track_paths`, at least
    ``floats`` float64 and ``ints`` int64 long: kept from call to call (grown when short), since fresh memory for the
    rows cost page faults worth a third of the kernel's time."""
    f, i = getattr(_SCRATCH, "f", None), getattr(_SCRATCH, "i", None)
    if f is None or f.shape[0] < floats:
        f = _SCRATCH.f = np.empty(floats)
    if i is None or i.shape[0] < ints:
        i = _SCRATCH.i = np.empty(ints, dtype=np.int64)
    return f, i


def _recycled_outputs(floats: int, ints: int, bools: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Output buffers for :func:`~nurbs_env.kernels.joint_tracking.track_paths` (float64, int64, bool; at least
    ``floats``, ``ints``, ``bools`` long): the calling thread's from an earlier call where nothing holds a view of
    them any more (their results are gone), else new ones, kept for the next call. Fresh memory for the outputs
    cost page faults worth a tenth of the kernel's time."""
    kept = getattr(_SCRATCH, "out", None)
    if kept is not None:
        f, i, b = kept
        del kept
        free = _unshared_count()  # a free buffer is held only by the kept tuple and the name here
        if (sys.getrefcount(f) == sys.getrefcount(i) == sys.getrefcount(b) == free
                and f.shape[0] >= floats and i.shape[0] >= ints and b.shape[0] >= bools):
            return f, i, b
    out = _SCRATCH.out = (np.empty(floats), np.empty(ints, dtype=np.int64), np.empty(bools, dtype=np.bool_))
    return out


def _unshared_count() -> int:
    """``sys.getrefcount`` of an object held, as :func:`_recycled_outputs` holds a kept buffer, by one tuple and one
    local name: measured rather than assumed (3 on CPython 3.10-3.13), since interpreters differ in which
    references the count includes."""
    holder = (object(),)
    x = holder[0]
    return sys.getrefcount(x)


_ARMS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def compiled_curve_solver(robot, curves: Curves, u_via: Tensor, via_joints: Tensor, *,
                          branch: int | None) -> Callable[[Tensor, Tensor, Tensor], Tensor]:
    """The IK of the curves at any u as one compiled call, ``(rows (K,), u (K,), near (K, dof)) -> (K, dof)``
    [rad]: the closed form at the pose ``(rows, u)`` with the via joints interpolated in u as reference, the
    equivalent (wrist flip, 2 pi turns) nearest ``near``. CPU float64 only;
    the torch counterpart is :func:`nurbs_env.backend.reference.curve_solver`."""
    tables = _solver_tables(curves.knots, u_via, via_joints, branch)
    return tabled_curve_solver(robot, curves.control_points, curves.weights, int(curves.degree), tables,
                               np.zeros(curves.weights.shape[0], dtype=np.int64))


def _solver_tables(knots: Tensor, u_via: Tensor, via_joints: Tensor, branch: int | None) -> ScenarioTables:
    """S = 1 tables of what the curve solver reads (no grid)."""
    none = np.zeros((1, 0))
    as64 = lambda x: np.ascontiguousarray(x.detach().numpy()[None])  # noqa: E731
    references = ReferenceTables(as64(knots), as64(u_via), as64(via_joints),
                                 np.array([-1 if branch is None else int(branch)], np.int64))
    return ScenarioTables(references, GridTables(none, none.astype(np.int64), none.astype(np.bool_),
                                                 np.zeros(1, np.int64)))


def tabled_curve_solver(robot, control_points: Tensor, weights: Tensor, degree: int, tables: ScenarioTables,
                        scenario: np.ndarray) -> Callable[[Tensor, Tensor, Tensor], Tensor]:
    """:func:`compiled_curve_solver` of B curves on several scenarios: curve b on the scenario ``scenario[b]``
    ((B,) int64) of ``tables`` (its knots, u_via, via_joints, branch; the grids are not read)."""
    from ..kernels.joint_tracking import solve_on_curves

    ik = arm_tables(robot)["closed_form"]
    curves = KernelCurves(np.ascontiguousarray(control_points.detach().numpy()),
                          np.ascontiguousarray(weights.detach().numpy()), int(degree))
    scenario = np.ascontiguousarray(scenario, dtype=np.int64)

    def at(rows: Tensor, u: Tensor, near: Tensor) -> Tensor:
        match_torch_threads(rows.shape[0], MIN_ITEMS_CLOSED_FORM)
        q = solve_on_curves(curves, tables.references, ik, scenario,
                            np.ascontiguousarray(rows.numpy().astype(np.int64)), np.ascontiguousarray(u.numpy()),
                            np.ascontiguousarray(near.detach().numpy()))
        return torch.from_numpy(q)

    return at


def arm_tables(robot) -> dict:
    """The kernels' float64 constants of a robot, computed once per robot: ``geometry`` (the closed form's
    constants), ``limits`` (2, 6) [rad], ``rot``, ``trans``, ``flange`` (FK), and the same as the kernels'
    structures: ``arm`` (:class:`~nurbs_env.kernels.structures.Arm`) and ``closed_form``
    (:class:`~nurbs_env.kernels.structures.ClosedForm`, with the float64 singular band)."""
    arm = _ARMS.get(robot)
    if arm is None:
        from ..kernels.forward_kinematics import arm_constants

        chain = arm_constants(robot)
        limits = np.ascontiguousarray(robot.joint_limits.detach().to("cpu", torch.float64).numpy())
        geometry = _constants(robot_mdh(robot))
        arm = dict(geometry=geometry, limits=limits, rot=chain.rot, trans=chain.trans, flange=chain.flange,
                   arm=chain, closed_form=ClosedForm(geometry, limits, float(wrist_singular_tol(torch.float64))))
        _ARMS[robot] = arm
    return arm


@functools.cache
def _constants(mdh) -> np.ndarray:
    """The closed form's kernel constants of an MDH geometry."""
    from ..kernels.wrist_ik import geometry_constants

    return geometry_constants(mdh)
