"""The continuous joint path of B curves (the refined IK tracking), one compiled loop per path.

The kernel counterpart of :func:`nurbs_env.joint_path.refined_joint_path` on the CPU in float64: per path, the
tracking grid solved by the closed form (:mod:`nurbs_env.kernels.wrist_ik`) at curve points evaluated here
(:mod:`nurbs_env.kernels.curve_points`), every segment whose chained step exceeds ``max_step`` (or that passes
beside the wrist pole) refined by the same even splits as the torch work list, depth first, so that a row holds
the same points in the same order; then the chain (singular wrists split by their side, wrist flips and 2 pi
turns), the continuous extremes (golden-section searches), the wrap into the joint ranges, the self-motions, the
largest step, and the iteration-0 test of the iterative IK at the samples. Paths run in parallel (``prange``).

:func:`track_paths` writes rows of a fixed capacity; a path that needs more points reports -1 and the caller
runs again with more room (:func:`nurbs_env.backend.joint_tables.compiled_joint_path`); else the rows are cut to the widest
one, each padded with its last point.

Results: the torch path's refinement, chain and tests, operation for operation, on curve points and closed-form
solutions that differ from torch's by a few ulps (the closed form's cheaper trigonometry,
:mod:`nurbs_env.kernels.wrist_ik`; the refinement's curve points by span polynomials, equal to the Cox-de Boor
sum to ~2e-15 of the control net's scale, the grid's by that sum bit for bit), so the rows' points, counts,
self-motions and verdicts are identical and joints 1-3 and 5 equal to 1e-12 rad. Joints 4 and 6 differ by up to
about eps / |sin q5| near the wrist pole (ulps of the pose and of libm's against torch's atan2, amplified by the
closed form's conditioning there: q4 and q6 are ill-determined one by one as |sin q5| -> 0, the wrist rotation
they give is not): |dq4| |sin q5| and |dq6| |sin q5| stay at 2e-15, and the flange poses by FK at the two paths'
joints agree to 1e-14 (tests/test_kernels_joint_path.py). The exact thresholds (a chained step against
``max_step``, the pole test, the singular band ``|sin q5| < tol``) see values a few ulps from torch's, so they can
decide otherwise only where a value lies within ulps of its threshold: a set of measure zero, with the same
conditioning on the torch path (whose own rounding is no closer to the exact value); the counts, rows and
verdicts are identical on the paper scenarios and on random ones of every difficulty and several seeds.

Speed: inside a path nothing allocates and no numba reference count is kept (the per-path functions are
:func:`~nurbs_env.kernels._presets.scratch_kernel` s, compiled without numba's runtime, and take their work arrays
from :func:`_workspace`, a :class:`TrackWork`): numba's reference counts are atomic operations on the arrays'
shared headers, which cost 7-13 % of the stage's time on one thread (measured) and make the threads contend on
the shared inputs. The rows and work arrays live in scratch buffers the caller keeps between calls
(fresh memory costs page faults on every call), and so do the outputs, recycled once no result holds them
(:func:`nurbs_env.backend.joint_tables.tabled_joint_path`). Each point's wrist trigonometry is computed once, with its
solution, for the segments' tests, from the closed form's own quantities (no libm sin/cos or hypot per point:
:mod:`~nurbs_env.kernels.wrist_ik`; :func:`~nurbs_env.kernels.wrist_ik.branch_solve_wrist`, the full set only at
the samples). The FK test at the samples takes each joint's (cos, sin) from the closed form
(:func:`~nurbs_env.kernels.wrist_ik.branch_solve_trig`, a few ulps from libm's, which the test's 1e-12 margin
covers) and keeps the frames in registers (:func:`~nurbs_env.kernels.forward_kinematics.flange_pose_trig`),
except where the chain resplit a singular wrist or no branch is shared. The grid's basis functions are computed
once per scenario (they depend on the knots and u only, :func:`~nurbs_env.kernels.curve_points.basis_pose`) and
the refinement's curve points come from per-path span polynomials
(:func:`~nurbs_env.kernels.curve_points.span_pose`, Horner in each span's centred parameter); the segments' test
runs on joints in registers and takes whole turns without a division where |d| <= pi (bit for bit the same). No
``fastmath``. Where the time goes per refined point: the documentation's page ``docs/benchmarks.md``, section
"Kernel profiles".
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import prange

from ._presets import batch_kernel, helper, row_kernel, scratch_kernel

from .curve_points import (basis_functions, basis_pose, curve_pose, knot_span, span_coefficients, span_polynomials,
                           span_pose)
from .forward_kinematics import flange_pose, flange_pose_trig, frames
from .structures import Arm, ClosedForm, Curves, GridTables, ReferenceTables, TrackBuffers, TrackSettings
from .wrist_ik import (G_SIZE, NearestWork, branch_solve_trig, branch_solve_wrist, nearest_solve, nearest_work,
                       quaternion_matrix, solve_pose)

__all__ = ["output_sizes", "scratch_sizes", "solve_on_curves", "track_paths"]

TWO_PI = 2.0 * math.pi
INV_PHI = (math.sqrt(5.0) - 1.0) / 2.0
TINY = float(np.finfo(np.float64).tiny)
AUTO, ARRIVAL, DEPARTURE = 0, 1, 2  # as nurbs_env.joint_path
A, B5, C = 3, 4, 5  # the wrist joints (0-based)
MAX_PIECES = 16  # new points per split at most (steps of 0.6 max_step, clamped as the torch work list)
POSE = 7  # a curve point: xyz [m] and a unit quaternion
SWING_RATIO = 0.5  # nurbs_env.joint_path.SWING_RATIO


class Curve(NamedTuple):
    """One path's curve, evaluated by Cox-de Boor (:func:`~nurbs_env.kernels.curve_points.curve_pose`)."""

    cp: np.ndarray  #: (m, 7) control points: xyz [m] and a quaternion (w, x, y, z)
    w: np.ndarray  #: (m,) weights, positive
    knots: np.ndarray  #: (m + degree + 1,) its scenario's clamped knot vector
    degree: int  #: p


class Spans(NamedTuple):
    """A knot vector's basis as polynomials on each span (:func:`~nurbs_env.kernels.curve_points.span_polynomials`),
    shared by the paths of a scenario."""

    basis: np.ndarray  #: (m - p, p + 1, p + 1) basis[i - p, k, j]: the coefficient of x^k of N_{i-p+j} on span i
    centres: np.ndarray  #: (m - p, 2) (c_i, r_i) of span i: x = (u - c_i) r_i


class SpanCurve(NamedTuple):
    """One path's curve by its span polynomials (:func:`~nurbs_env.kernels.curve_points.span_pose`)."""

    coef: np.ndarray  #: (m - p, p + 1, 8) the homogeneous curve's coefficients (:func:`span_coefficients`)
    centres: np.ndarray  #: (m - p, 2) the spans' centres and scales (:class:`Spans`)
    knots: np.ndarray  #: (m + p + 1,) the knot vector
    degree: int  #: p


class CurveIK(NamedTuple):
    """The closed form along one scenario's curves: its references and the robot's closed form
    (:class:`~nurbs_env.kernels.structures.ClosedForm`)."""

    u_via: np.ndarray  #: (K,) the via points' curve parameters
    via_joints: np.ndarray  #: (K, 6) [rad] the via joints, interpolated linearly in u as the reference
    g: np.ndarray  #: (17,) the geometry's constants (:func:`~nurbs_env.kernels.wrist_ik.geometry_constants`)
    branch: int  #: the branch 0..7, or -1: the solution nearest the reference within ``limits``
    limits: np.ndarray  #: (2, 6) [rad] the joint ranges
    tol: float  #: the band |sin q5| < tol of the wrist singularity


class Grid(NamedTuple):
    """One scenario's tracking grid of n0 points and its basis functions (the same for every path)."""

    u: np.ndarray  #: (n0,) the curve parameters
    side: np.ndarray  #: (n0,) int64 AUTO, ARRIVAL or DEPARTURE
    sample: np.ndarray  #: (n0,) bool whether a point is a sample
    basis: np.ndarray  #: (n0, p + 1) the basis functions non-zero at each u
    span: np.ndarray  #: (n0,) int64 each u's knot span


class Rows(NamedTuple):
    """B rows of tracked points: the rows before padding (``cap`` points, self_motion int64 0 / 1) or the cut
    and padded ones (``width`` points, self_motion bool)."""

    u: np.ndarray  #: (B, W) the points' curve parameters
    q: np.ndarray  #: (B, W, dof) [rad] the joints
    x: np.ndarray  #: (B, W, 3) [m] the curve's positions
    self_motion: np.ndarray  #: (B, W - 1) or (B, cap): the step from point k to k + 1 is a self-motion


class TrackOutputs(NamedTuple):
    """The per-path and per-sample outputs of :func:`track_paths` (views of its output buffers)."""

    count: np.ndarray  #: (B,) int64 points per row, -1: the row needs more than ``cap``
    sample_index: np.ndarray  #: (B, n) int64 the samples' positions in the rows
    within: np.ndarray  #: (B,) bool the path wraps into the joint ranges
    max_jump: np.ndarray  #: (B,) [rad] the largest step outside the self-motions
    sample_poses: np.ndarray  #: (B, n, 7) the curve's poses at the samples
    passed: np.ndarray  #: (B, n) bool the iterative IK stops at iteration 0 at the sample
    at_samples: np.ndarray  #: (B, n, dof) [rad] the joints at the samples


class TrackedPaths(NamedTuple):
    """What :func:`track_paths` returns: the cut rows (:class:`Rows`) and the :class:`TrackOutputs`."""

    u: np.ndarray
    q: np.ndarray
    x: np.ndarray
    self_motion: np.ndarray
    count: np.ndarray
    sample_index: np.ndarray
    within: np.ndarray
    max_jump: np.ndarray
    sample_poses: np.ndarray
    passed: np.ndarray
    at_samples: np.ndarray


class Golden(NamedTuple):
    """The work rows of a golden-section search's closed-form solves (:func:`_solve_near`)."""

    pose: np.ndarray  #: (7,) the curve's pose
    q_ref: np.ndarray  #: (6,) [rad] the reference, then the neighbour to take the nearest equivalent to
    sol: np.ndarray  #: (6,) [rad] the closed form's solution
    eq: np.ndarray  #: (6,) [rad] its nearest equivalent


class TrackWork(NamedTuple):
    """The work arrays of one task of :func:`track_paths` (views of the scratch buffers, :func:`_workspace`), for
    rows of up to ``cap`` points. The points of a row are numbered in the order they were made (the grid's
    first, then the refinement's), ``order`` puts them in u order."""

    pu: np.ndarray  #: (cap,) each point's u
    praw: np.ndarray  #: (cap, 6) [rad] its closed-form solution
    px: np.ndarray  #: (cap, 3) [m] its position
    pside: np.ndarray  #: (cap,) int64 its side (AUTO, ARRIVAL, DEPARTURE)
    psample: np.ndarray  #: (cap,) int64 1 at a sample
    trig: np.ndarray  #: (cap, 4) its wrist's S5, C5, VX, VY
    order: np.ndarray  #: (cap,) int64 the row's points in u order
    split: np.ndarray  #: (cap, 6) [rad] the row's joints after the singular splits (:func:`_chain`)
    st_int: np.ndarray  #: (depth, 5) int64 the refinement's stack: i0, i1, depth, the points before i0, after i1
    st_step: np.ndarray  #: (depth,) [rad] each stacked segment's chained step
    st_flag: np.ndarray  #: (depth,) int64 whether it needs refining
    basis: np.ndarray  #: (3, p + 1) the Cox-de Boor work rows
    nearest: NearestWork  #: the nearest solution's work rows
    chain_vec: np.ndarray  #: (3, 6) the chain's turns and flips
    R: np.ndarray  #: (dof + 1, 3, 3) joint frames' rotations (the FK test)
    p: np.ndarray  #: (dof + 1, 3) [m] their origins
    T: np.ndarray  #: (4, 4) the flange pose
    Rt: np.ndarray  #: (3, 3) the sample's rotation
    strig: np.ndarray  #: (cap, 6, 2) each point's joints' (cos, sin) (a branch's closed form)
    coef: np.ndarray  #: (m - p, p + 1, 8) the path's span polynomials (:class:`SpanCurve`)
    side_row: np.ndarray  #: (cap,) int64 the row's sides in u order
    sample_row: np.ndarray  #: (cap,) int64 the row's sample flags in u order
    q_ref: np.ndarray  #: (6,) [rad] a point's reference joints
    q: np.ndarray  #: (6,) [rad] a point's solution
    qk: np.ndarray  #: (dof,) [rad] a sample's joints (the same memory as q_ref)
    lo: np.ndarray  #: (6,) [rad] the path's lowest joints, negated (:func:`_extremes`)
    hi: np.ndarray  #: (6,) [rad] its highest joints
    pose: np.ndarray  #: (7,) a curve pose
    golden: Golden  #: the continuous extremes' solves


@helper
def _via_segment(u, u_via):
    """(k, t): u lies at fraction t (clamped to [0, 1]) of the via interval (u_via[k - 1], u_via[k])."""
    K = u_via.shape[0]
    lo, hi = 0, K
    while lo < hi:  # searchsorted right
        mid = (lo + hi) // 2
        if u_via[mid] <= u:
            lo = mid + 1
        else:
            hi = mid
    k = min(max(lo, 1), K - 1)
    u0, u1 = u_via[k - 1], u_via[k]
    return k, min(max((u - u0) / (u1 - u0), 0.0), 1.0)


@helper
def _reference(u, u_via, via_joints, out):
    """out (dof,): the via joints interpolated linearly in u (:func:`nurbs_env.path.interpolate_joints`)."""
    k, t = _via_segment(u, u_via)
    for j in range(out.shape[0]):
        out[j] = via_joints[k - 1, j] * (1.0 - t) + via_joints[k, j] * t


@helper
def _reference_free(u, u_via, via_joints):
    """(q1, q4) of :func:`_reference` (the closed form's free angles on a branch), the same values."""
    k, t = _via_segment(u, u_via)
    return (via_joints[k - 1, 0] * (1.0 - t) + via_joints[k, 0] * t,
            via_joints[k - 1, A] * (1.0 - t) + via_joints[k, A] * t)


@helper
def _solve_at(curve, u, ik, pose, basis, q_ref, q, work):
    """The curve pose (7,) at u and its closed-form solution q (6,) (curve: :class:`Curve`, ik: :class:`CurveIK`;
    basis: (3, degree + 1) or larger, q_ref (6,), work: :class:`~nurbs_env.kernels.wrist_ik.NearestWork`: work
    space)."""
    curve_pose(curve.cp, curve.w, curve.knots, curve.degree, u, pose, basis)
    _reference(u, ik.u_via, ik.via_joints, q_ref)
    solve_pose(pose, q_ref, ik.g, ik.branch, ik.limits, ik.tol, q, work)


@helper
def _solve_span(span, u, ik, pose, q_ref, q, work):
    """:func:`_solve_at` with the curve point from the path's span polynomials (:class:`SpanCurve`,
    :func:`~nurbs_env.kernels.curve_points.span_pose`)."""
    span_pose(span.coef, span.centres, span.knots, span.degree, u, pose)
    _reference(u, ik.u_via, ik.via_joints, q_ref)
    solve_pose(pose, q_ref, ik.g, ik.branch, ik.limits, ik.tol, q, work)


@helper
def _nearest_equivalent(q0, q1, out):
    """out (6,): the equivalent of q1 (wrist flip, 2 pi turns) nearest q0 in L1 (as the torch chaining)."""
    cost_same = 0.0
    cost_flip = 0.0
    for j in range(6):
        d, df = _differences(q0[j], q1[j], j)
        cost_same += abs(d)
        cost_flip += abs(df)
    flip = cost_flip < cost_same
    for j in range(6):
        d, df = _differences(q0[j], q1[j], j)
        out[j] = q0[j] + (df if flip else d)


@helper
def _differences(a, b, j):
    """Joint j's change from a to b and to b's wrist flip, less their nearest whole turns (none on joint 5)."""
    d = b - a
    df = (-b if j == B5 else (b + math.pi if (j == A or j == C) else b + 0.0)) - a
    if j != B5:
        d = _less_turns(d)
        df = _less_turns(df)
    return d, df


@helper
def _turns(d):
    """np.rint(d / 2 pi): the whole turns nearest d, without the division where |d| <= pi (then exactly 0: |d / 2 pi|
    rounds to at most 0.5, which rint takes to 0; the sign of that zero changes no sum or difference here)."""
    return np.rint(d / TWO_PI) if abs(d) > math.pi else 0.0


@helper
def _less_turns(d):
    """d less its nearest whole turns (the same as d - 2 pi rint(d / 2 pi))."""
    return d - TWO_PI * np.rint(d / TWO_PI) * 1.0 if abs(d) > math.pi else d


# Per point of a row, its wrist's trigonometry (computed once, read by every segment the point bounds):
S5, C5, VX, VY = 0, 1, 2, 3  # sin q5, cos q5, and the wrist axis' projection sin q5 (cos q4, sin q4)


@helper
def _wrist_trig(raw, i, trig):
    """trig[i] (4,): :data:`S5`, :data:`C5`, :data:`VX`, :data:`VY` of the solution raw[i]."""
    s5 = math.sin(raw[i, B5])
    trig[i, S5] = s5
    trig[i, C5] = math.cos(raw[i, B5])
    trig[i, VX] = s5 * math.cos(raw[i, A])
    trig[i, VY] = s5 * math.sin(raw[i, A])


@helper
def _split_singular(raw, i, trig, q4_neighbour, tol):
    """(q4, q6) of raw[i] with a singular wrist (|sin q5| < tol) split by the neighbour's q4
    (resplit_singular_wrists; the other joints stay); trig: :func:`_wrist_trig` of the rows."""
    q4, q6 = raw[i, A], raw[i, C]
    if abs(trig[i, S5]) < tol:
        keep = q4_neighbour - q4 if trig[i, C5] < 0 else q4 - q4_neighbour
        return q4_neighbour, q6 + keep
    return q4, q6


@helper
def _passes_pole(trig, i0, i1):
    """The wrist pole lies beside the segment (i0, i1), nearer than its length
    (joint_path._passes_near_wrist_pole)."""
    v0x, v0y = trig[i0, VX], trig[i0, VY]
    dx, dy = trig[i1, VX] - v0x, trig[i1, VY] - v0y
    length_sq = dx * dx + dy * dy
    t = -(v0x * dx + v0y * dy) / max(length_sq, TINY)
    ex, ey = v0x + t * dx, v0y + t * dy
    return t > 0 and t < 1 and ex * ex + ey * ey < length_sq


@helper
def _departs(trig, end, start, before, du, h, lim_sq):
    """v at ``end`` departs from the straight continuation of (before, start), h apart, over du by more than
    sqrt(lim_sq) (joint_path._swings_near_wrist_pole's ``departs``); before < 0: no neighbour."""
    if before < 0 or not h > 0:
        return False
    r = du / h
    ex = trig[end, VX] - (trig[start, VX] + (trig[start, VX] - trig[before, VX]) * r)
    ey = trig[end, VY] - (trig[start, VY] + (trig[start, VY] - trig[before, VY]) * r)
    return ex * ex + ey * ey > lim_sq


@helper
def _swings(pu, trig, ip, i0, i1, inx):
    """The wrist axis may swing about the pole inside the segment (i0, i1) (joint_path._swings_near_wrist_pole);
    ip, inx: the points before i0 and after i1 (-1: none)."""
    v0x, v0y, v1x, v1y = trig[i0, VX], trig[i0, VY], trig[i1, VX], trig[i1, VY]
    near = min(math.sqrt(v0x * v0x + v0y * v0y), math.sqrt(v1x * v1x + v1y * v1y))
    dx, dy = v1x - v0x, v1y - v0y
    if not near >= SWING_RATIO * math.sqrt(dx * dx + dy * dy):
        return False
    lim = SWING_RATIO * near
    lim_sq = lim * lim
    du = pu[i1] - pu[i0]
    left = ip >= 0 and _departs(trig, i1, i0, ip, du, pu[i0] - pu[ip], lim_sq)
    return left or (inx >= 0 and _departs(trig, i0, i1, inx, du, pu[inx] - pu[i1], lim_sq))


@helper
def _ambiguous(work, settings, tol, i0, i1, ip, inx):
    """(flag, step): the segment between points i0 and i1 of a row (``work``: :class:`TrackWork`) needs refining
    (``settings``: :class:`~nurbs_env.kernels.structures.TrackSettings`, its max_step and min_du; tol: the
    singular band); its chained step [rad] (the step of the nearest equivalent after the singular splits; the
    joints in registers). ip, inx: the points before i0 and after i1 (-1: none), for the swing test
    (:func:`_swings`)."""
    pu, praw, pside, trig = work.pu, work.praw, work.pside, work.trig
    max_step = settings.max_step
    a4, a6 = _split_singular(praw, i0, trig, praw[i1, A], tol)
    b4, b6 = _split_singular(praw, i1, trig, praw[i1, A] if pside[i1] == DEPARTURE else praw[i0, A], tol)
    cost_same = 0.0  # _nearest_equivalent, each joint's differences computed once
    cost_flip = 0.0
    step_same = 0.0
    step_flip = 0.0
    for j in range(6):
        a = a4 if j == A else (a6 if j == C else praw[i0, j])
        b = b4 if j == A else (b6 if j == C else praw[i1, j])
        d, df = _differences(a, b, j)
        cost_same += abs(d)
        cost_flip += abs(df)
        step_same = max(step_same, abs((a + d) - a))
        step_flip = max(step_flip, abs((a + df) - a))
    step = step_flip if cost_flip < cost_same else step_same
    pole = step <= max_step and pside[i0] == AUTO and pside[i1] == AUTO and (
        _passes_pole(trig, i0, i1) or _swings(pu, trig, ip, i0, i1, inx))
    return (step > max_step or pole) and (pu[i1] - pu[i0] > settings.min_du), step


@scratch_kernel
def _chain(praw, trig, order, side, count, tol, split, vec, out):
    """out (count, 6): the chained joints of the row's closed-form solutions ``praw[order[:count]]``
    (continuous_joint_path after resplit_singular_wrists); split (>= count, 6), vec (3, 6): work space."""
    for r in range(count):
        if r == 0:
            nb = praw[order[1], A] if count > 1 else praw[order[0], A]
        elif side[r] == DEPARTURE:
            nb = praw[order[r + 1], A] if r + 1 < count else praw[order[r], A]
        else:
            nb = praw[order[r - 1], A]
        i = order[r]
        for j in range(6):
            split[r, j] = praw[i, j]
        if abs(trig[i, S5]) < tol:
            keep = nb - praw[i, A] if trig[i, C5] < 0 else praw[i, A] - nb
            split[r, A] = nb
            split[r, C] = praw[i, C] + keep
    flips = 0
    shifts, k_same, k_flip = vec[0], vec[1], vec[2]
    for j in range(6):
        shifts[j] = 0.0
        out[0, j] = split[0, j]
    for i in range(1, count):
        cost_same = 0.0
        cost_flip = 0.0
        for j in range(6):
            cur = split[i, j]
            fcur = -cur if j == B5 else (cur + math.pi if (j == A or j == C) else cur)
            d = cur - split[i - 1, j]
            df = fcur - split[i - 1, j]
            ks = 0.0 if j == B5 else _turns(d)
            kf = 0.0 if j == B5 else _turns(df)
            k_same[j], k_flip[j] = ks, kf
            cost_same += abs(d - TWO_PI * ks)
            cost_flip += abs(df - TWO_PI * kf)
        flip = cost_flip < cost_same
        if flip:
            flips += 1
        parity = flips % 2 == 1
        for j in range(6):
            k = k_flip[j] if flip else k_same[j]
            if flip and not parity and (j == A or j == C):
                k = k - 1.0
            shifts[j] += k
            cur = split[i, j]
            if parity:
                cur = -cur if j == B5 else (cur + math.pi if (j == A or j == C) else cur)
            out[i, j] = cur - TWO_PI * shifts[j]


@scratch_kernel
def _remainder(a, b):
    """torch.remainder for floats (the sign of b)."""
    r = np.fmod(a, b)
    if r != 0 and ((b < 0) != (r < 0)):
        r += b
    return r


@helper
def _solve_near(span, ik, x, q, k, j, sign, golden, work):
    """sign * joint j of the closed form at x, as the equivalent nearest q[k] (a golden-section search's value);
    golden: :class:`Golden`, work: :class:`~nurbs_env.kernels.wrist_ik.NearestWork`."""
    q_ref, sol, eq = golden.q_ref, golden.sol, golden.eq
    _solve_span(span, x, ik, golden.pose, q_ref, sol, work)
    for i in range(6):
        q_ref[i] = q[k, i]
    _nearest_equivalent(q_ref, sol, eq)
    return sign * eq[j]


@scratch_kernel
def _extremes(q, u, count, span, ik, settings, lo, hi, golden, work):
    """lo, hi (6,) out: each joint's extremes along the continuous path q (count, 6) at u (count,)
    (joint_path.continuous_extremes); span: the path's :class:`SpanCurve`, ik: :class:`CurveIK` (its ranges
    too), settings: :class:`~nurbs_env.kernels.structures.TrackSettings` (margin, golden_iterations); golden
    (:class:`Golden`), work (:class:`~nurbs_env.kernels.wrist_ik.NearestWork`): work space."""
    limits, margin, iterations = ik.limits, settings.margin, settings.golden_iterations
    for j in range(6):  # the joints' highest and (negated) lowest values, in one pass
        hi[j], lo[j] = -math.inf, -math.inf
    for k in range(count):
        for j in range(6):
            hi[j] = max(hi[j], q[k, j])
            lo[j] = max(lo[j], -q[k, j])
    for s in range(2):
        sign = 1.0 if s == 0 else -1.0
        for j in range(6):
            limit = limits[1, j] if s == 0 else -limits[0, j]
            best = hi[j] if s == 0 else lo[j]
            gap = _remainder(limit - best, TWO_PI)
            top = best
            if min(gap, TWO_PI - gap) < margin:
                for k in range(1, count - 1):
                    y = sign * q[k, j]
                    if not (y >= sign * q[k - 1, j] and y >= sign * q[k + 1, j] and y >= best - margin
                            and u[k - 1] < u[k + 1] and abs(math.sin(q[k, B5])) > 0.01):
                        continue
                    a, b = u[k - 1], u[k + 1]
                    c, d = b - INV_PHI * (b - a), a + INV_PHI * (b - a)
                    fc = _solve_near(span, ik, c, q, k, j, sign, golden, work)
                    fd = _solve_near(span, ik, d, q, k, j, sign, golden, work)
                    peak = max(fc, fd)
                    for _ in range(iterations):
                        right = fd > fc
                        if right:
                            a = c
                            c_new = d
                            d_new = a + INV_PHI * (b - a)
                            x = d_new
                        else:
                            b = d
                            c_new = b - INV_PHI * (b - a)
                            d_new = c
                            x = c_new
                        fx = _solve_near(span, ik, x, q, k, j, sign, golden, work)
                        if right:
                            fc, fd = fd, fx
                        else:
                            fd, fc = fc, fx
                        c, d = c_new, d_new
                        peak = max(peak, fx)
                    top = max(top, peak)
            if s == 0:
                hi[j] = top
            else:
                lo[j] = -top


@row_kernel
def scratch_sizes(Bn, cap, degree, max_rounds, dof, tasks, n_control):
    """(floats, ints): the lengths of the scratch buffers :func:`track_paths` takes for B = ``Bn`` rows of ``cap``
    points on ``tasks`` threads, curves of ``n_control`` control points (the rows before padding, and one
    :func:`_workspace` per task)."""
    depth = (max_rounds + 1) * (MAX_PIECES + 1) + 1
    floats = cap * 32 + depth + 56 + 3 * (degree + 1) + 30 + 18 + 12 * (dof + 1) + 16 + 9 + 28
    floats += (n_control - degree) * (degree + 1) * (POSE + 1)
    ints = cap * 6 + depth * 6
    return Bn * cap * (4 + dof) + tasks * floats, Bn * cap + tasks * ints


@row_kernel
def _workspace(fbuf, ibuf, fat, iat, cap, degree, max_rounds, dof, n_control):
    """The :class:`TrackWork` of :func:`_path` for rows of ``cap`` points, views of the scratch buffers from
    offsets ``fat``, ``iat`` (:func:`scratch_sizes`). No function of a path allocates: a function that can fail to
    allocate makes its callers keep reference counts on their arrays (atomic operations, contended between threads
    on the shared inputs, that cost more than the maths), and fresh memory costs page faults on every call."""
    depth = (max_rounds + 1) * (MAX_PIECES + 1) + 1
    f = fbuf[fat:]
    i = ibuf[iat:]
    o = 0
    pu = f[o:o + cap]
    o += cap
    praw = f[o:o + cap * 6].reshape((cap, 6))
    o += cap * 6
    px = f[o:o + cap * 3].reshape((cap, 3))
    o += cap * 3
    trig = f[o:o + cap * 4].reshape((cap, 4))
    o += cap * 4
    split = f[o:o + cap * 6].reshape((cap, 6))
    o += cap * 6
    st_step = f[o:o + depth]
    o += depth
    vec = f[o:o + 56].reshape((8, 7))
    o += 56
    basis = f[o:o + 3 * (degree + 1)].reshape((3, degree + 1))
    o += 3 * (degree + 1)
    nearest = nearest_work(f[o:o + 30].reshape((5, 6)))
    o += 30
    chain_vec = f[o:o + 18].reshape((3, 6))
    o += 18
    R = f[o:o + 9 * (dof + 1)].reshape((dof + 1, 3, 3))
    o += 9 * (dof + 1)
    p = f[o:o + 3 * (dof + 1)].reshape((dof + 1, 3))
    o += 3 * (dof + 1)
    T = f[o:o + 16].reshape((4, 4))
    o += 16
    Rt = f[o:o + 9].reshape((3, 3))
    o += 9
    golden_rows = f[o:o + 28].reshape((4, 7))
    o += 28
    strig = f[o:o + cap * 12].reshape((cap, 6, 2))
    o += cap * 12
    n_coef = (n_control - degree) * (degree + 1) * (POSE + 1)
    coef = f[o:o + n_coef].reshape((n_control - degree, degree + 1, POSE + 1))
    o += n_coef
    n = 0
    pside = i[n:n + cap]
    n += cap
    psample = i[n:n + cap]
    n += cap
    order = i[n:n + cap]
    n += cap
    st_int = i[n:n + depth * 5].reshape((depth, 5))  # i0, i1, depth, the points before i0 and after i1
    n += depth * 5
    st_flag = i[n:n + depth]
    n += depth
    side_row = i[n:n + cap]
    n += cap
    sample_row = i[n:n + cap]
    n += cap
    return TrackWork(pu=pu, praw=praw, px=px, pside=pside, psample=psample, trig=trig, order=order, split=split,
                     st_int=st_int, st_step=st_step, st_flag=st_flag, basis=basis, nearest=nearest,
                     chain_vec=chain_vec, R=R, p=p, T=T, Rt=Rt, strig=strig, coef=coef, side_row=side_row,
                     sample_row=sample_row, q_ref=vec[0, :6], q=vec[1, :6], qk=vec[0, :dof], lo=vec[5, :6],
                     hi=vec[6, :6], pose=vec[7],
                     golden=Golden(golden_rows[0], golden_rows[1, :6], golden_rows[2, :6], golden_rows[3, :6]))


@helper
def _new_point(ik, work, u, i, side, sample):
    """Point i of a row (``work``: :class:`TrackWork`): the closed form (``ik``: :class:`CurveIK`) at the curve's
    pose work.pose (7,) at u, its position, side and wrist trigonometry (work.q_ref, work.q, work.nearest: work);
    for a branch >= 0 also work.strig[i] (6, 2), each joint's (cos, sin), from which the wrist's comes (only its
    rows 3 and 4 unless ``sample``: the FK test reads the rest)."""
    pose, pu, praw, px, pside, trig, strig = work.pose, work.pu, work.praw, work.px, work.pside, work.trig, \
        work.strig
    q_ref, q = work.q_ref, work.q
    branch = ik.branch
    if branch >= 0:
        ref1, ref4 = _reference_free(u, ik.u_via, ik.via_joints)
        shoulder, elbow = -1.0 if branch // 4 else 1.0, -1.0 if (branch // 2) % 2 else 1.0
        if sample:
            branch_solve_trig(pose, ik.g, shoulder, elbow, branch % 2, ref1, ref4, ik.tol, q, strig[i])
        else:
            branch_solve_wrist(pose, ik.g, shoulder, elbow, branch % 2, ref1, ref4, ik.tol, q, strig[i])
        s5 = strig[i, B5, 1]
        trig[i, S5], trig[i, C5] = s5, strig[i, B5, 0]
        trig[i, VX], trig[i, VY] = s5 * strig[i, A, 0], s5 * strig[i, A, 1]
    else:
        _reference(u, ik.u_via, ik.via_joints, q_ref)
        nearest_solve(pose, q_ref, ik.g, ik.limits, ik.tol, q, work.nearest)
    for j in range(6):
        praw[i, j] = q[j]
    pu[i] = u
    px[i, 0], px[i, 1], px[i, 2] = pose[0], pose[1], pose[2]
    pside[i] = side
    if branch < 0:
        _wrist_trig(praw, i, trig)


@scratch_kernel
def _track_row(curve, spans, grid, ik, settings, U, Q, X, sample_poses, work):
    """The refined row of one path (before the chain) into U (cap,), Q (cap, 6), X (cap, 3) and its samples'
    poses into sample_poses (n, 7); returns its point count, or -1 past ``cap`` points. curve: the path's
    :class:`Curve`; spans: its knots' :class:`Spans`; grid: its scenario's :class:`Grid`; ik: :class:`CurveIK`;
    settings: :class:`~nurbs_env.kernels.structures.TrackSettings`; work: :class:`TrackWork`, its coef the
    path's span polynomials on return. The grid's curve points come from its basis (parameters shared by every
    path), the refinement's from the span polynomials."""
    pu, praw, px, pside, psample, trig, order = work.pu, work.praw, work.px, work.pside, work.psample, work.trig, \
        work.order
    st_int, st_step, st_flag, pose = work.st_int, work.st_step, work.st_flag, work.pose
    side_row, sample_row = work.side_row, work.sample_row
    cp, w, knots, degree = curve.cp, curve.w, curve.knots, curve.degree
    grid_u, grid_side, grid_sample = grid.u, grid.side, grid.sample
    max_step, max_rounds, tol = settings.max_step, settings.max_rounds, ik.tol
    cap = U.shape[0]
    coef, centres = work.coef, spans.centres
    span_coefficients(cp, w, spans.basis, degree, coef)
    n0 = grid_u.shape[0]
    s = 0
    for i in range(n0):
        basis_pose(cp, w, degree, grid.span[i], grid.basis[i], pose)
        _new_point(ik, work, grid_u[i], i, grid_side[i], grid_sample[i])
        psample[i] = 1 if grid_sample[i] else 0
        if grid_sample[i]:
            for j in range(7):
                sample_poses[s, j] = pose[j]
            s += 1
    P = n0
    order[0] = 0
    count = 1
    for k in range(n0 - 1):
        kp = k - 1 if k > 0 else -1
        kn = k + 2 if k + 2 < n0 else -1
        flag, _ = _ambiguous(work, settings, tol, k, k + 1, kp, kn)
        step = 0.0  # a grid segment's pieces come from its unchained step (as the torch work list's)
        for j in range(6):
            step = max(step, abs(praw[k + 1, j] - praw[k, j]))
        st_int[0, 0], st_int[0, 1], st_int[0, 2], st_int[0, 3], st_int[0, 4] = k, k + 1, 0, kp, kn
        st_step[0], st_flag[0] = step, flag
        top = 1
        while top > 0:  # depth first, left to right: the right ends come out in order of u
            top -= 1
            i0, i1, depth, step, flag = st_int[top, 0], st_int[top, 1], st_int[top, 2], st_step[top], st_flag[top]
            ip, inx = st_int[top, 3], st_int[top, 4]
            if not flag or depth >= max_rounds:
                order[count] = i1
                count += 1
                continue
            pieces = int(min(max(math.ceil(step / (0.6 * max_step)), 2.0), 17.0)) - 1
            if P + pieces > cap:
                return -1
            u0, u1 = pu[i0], pu[i1]
            for j in range(pieces):
                um = u0 + (u1 - u0) * ((j + 1.0) / (pieces + 1.0))
                span_pose(coef, centres, knots, degree, um, pose)
                _new_point(ik, work, um, P + j, AUTO, False)
                psample[P + j] = 0
            first = P
            P += pieces
            for j in range(pieces, -1, -1):  # sub-intervals, pushed last first
                a = i0 if j == 0 else first + j - 1
                b = i1 if j == pieces else first + j
                ap = ip if j == 0 else (i0 if j == 1 else first + j - 2)  # the point before a
                bn = inx if j == pieces else (i1 if j == pieces - 1 else first + j + 1)  # the point after b
                f, st = _ambiguous(work, settings, tol, a, b, ap, bn)
                st_int[top, 0], st_int[top, 1], st_int[top, 2], st_int[top, 3], st_int[top, 4] = a, b, depth + 1, ap, bn
                st_step[top], st_flag[top] = st, f
                top += 1
    for r in range(count):
        i = order[r]
        U[r] = pu[i]
        X[r, 0], X[r, 1], X[r, 2] = px[i, 0], px[i, 1], px[i, 2]
        side_row[r] = pside[i]
        sample_row[r] = psample[i]
    _chain(praw, trig, order, side_row, count, tol, work.split, work.chain_vec, Q)
    return count


@scratch_kernel
def _path(b, curve, spans, grid, ik, settings, arm, rows, out, work):
    """Path b of :func:`track_paths`: its :class:`Curve`, its knots' :class:`Spans`, its scenario's :class:`Grid`
    and :class:`CurveIK`, the :class:`~nurbs_env.kernels.structures.TrackSettings` and
    :class:`~nurbs_env.kernels.structures.Arm`; into row b of ``rows`` (:class:`Rows`, the rows before padding,
    self_motion (B, cap) int64 0 / 1) and of ``out`` (:class:`TrackOutputs`); ``work``: :class:`TrackWork`."""
    rot, trans, flange = arm.rot, arm.trans, arm.flange
    branch, tol = ik.branch, ik.tol
    dof = rot.shape[0]
    Ub, Qb = rows.u[b], rows.q[b]
    sample_row = work.sample_row
    c = _track_row(curve, spans, grid, ik, settings, Ub, Qb, rows.x[b], out.sample_poses[b], work)
    out.count[b] = c
    if c < 0:
        return
    q = Qb
    SMb = rows.self_motion[b]
    for k in range(c - 1):  # self-motions, on the chained joints
        wrist = 0.0
        for j in range(6):
            wrist = max(wrist, abs(q[k + 1, j] - q[k, j]))
        SMb[k] = 1 if (Ub[k + 1] - Ub[k] == 0 and wrist > settings.self_motion_tol) else 0
    R, p, T, Rt = work.R, work.p, work.T, work.Rt
    lo, hi = work.lo, work.hi
    span = SpanCurve(work.coef, spans.centres, curve.knots, curve.degree)
    _extremes(q, Ub, c, span, ik, settings, lo, hi, work.golden, work.nearest)
    limits = ik.limits
    ok = True
    for j in range(6):  # path.wrap_into_limits
        lowest = math.ceil((limits[0, j] - 1e-9 - lo[j]) / TWO_PI)
        highest = math.floor((limits[1, j] + 1e-9 - hi[j]) / TWO_PI)
        shift = min(max(0.0, lowest), max(highest, lowest))
        ok = ok and lowest <= highest
        for k in range(c):
            q[k, j] = q[k, j] + TWO_PI * shift
    out.within[b] = ok
    jump = 0.0
    for k in range(c - 1):
        if SMb[k]:
            continue
        for j in range(6):
            jump = max(jump, abs(q[k + 1, j] - q[k, j]))
    out.max_jump[b] = jump
    qk = work.qk
    poses, ok_b, index, joints = out.sample_poses[b], out.passed[b], out.sample_index[b], out.at_samples[b]
    order, trig, strig = work.order, work.trig, work.strig
    # clear of the tolerances by far more than the two FKs' rounding: |p_t - p| <= pos_lim and, as
    # |R_t - R|_F = 2 sqrt(2) sin(theta / 2), |R_t - R|_F <= rot_lim for theta <= 0.5 rot_tol - 1e-12
    pos_lim = 0.5 * settings.pos_tol - 1e-12
    half = 0.5 * settings.rot_tol - 1e-12
    rot_lim = -1.0 if half < 0.0 else (math.inf if half >= math.pi else 2.0 * math.sqrt(2.0) * math.sin(0.5 * half))
    s = 0
    for k in range(c):
        if not sample_row[k]:
            continue
        index[s] = k
        for j in range(dof):
            qk[j] = q[k, j]
            joints[s, j] = q[k, j]
        i = order[k]
        if branch >= 0 and not abs(trig[i, S5]) < tol:
            # the tracked joints are the closed form's (wrist flips and whole turns aside): its trigonometry
            flange_pose_trig(rot, trans, flange, strig[i], T)
        else:  # a singular wrist resplit by the chain, or the nearest solution
            frames(rot, trans, qk, R, p)
            flange_pose(R, p, flange, T)
        quaternion_matrix(poses[s, 3], poses[s, 4], poses[s, 5], poses[s, 6], Rt)
        pe = 0.0
        for a in range(3):
            pe += (poses[s, a] - T[a, 3]) ** 2
        fro = 0.0
        for a in range(3):
            for e in range(3):
                fro += (Rt[a, e] - T[a, e]) ** 2
        ok_b[s] = pos_lim >= 0.0 and pe <= pos_lim * pos_lim and rot_lim >= 0.0 and fro <= rot_lim * rot_lim
        s += 1


@row_kernel
def output_sizes(Bn, n, cap, dof):
    """(floats, ints, bools): the lengths of the output buffers :func:`track_paths` takes for B = ``Bn`` rows of at
    most ``cap`` points and n samples."""
    return Bn * (1 + n * (7 + dof) + cap * (4 + dof)), Bn * (1 + n), Bn * (1 + n + cap)


@row_kernel
def _outputs(out_f, out_i, out_b, Bn, n, dof):
    """The :class:`TrackOutputs` (per path and per sample) of :func:`track_paths`, views of the output buffers (the
    rows follow them, :func:`_rows_out`)."""
    max_jump = out_f[:Bn]
    sample_poses = out_f[Bn:Bn * (1 + 7 * n)].reshape((Bn, n, 7))
    at_samples = out_f[Bn * (1 + 7 * n):Bn * (1 + (7 + dof) * n)].reshape((Bn, n, dof))
    count = out_i[:Bn]
    sample_index = out_i[Bn:Bn * (1 + n)].reshape((Bn, n))
    within = out_b[:Bn]
    passed = out_b[Bn:Bn * (1 + n)].reshape((Bn, n))
    return TrackOutputs(count=count, sample_index=sample_index, within=within, max_jump=max_jump,
                        sample_poses=sample_poses, passed=passed, at_samples=at_samples)


@row_kernel
def _rows_out(out_f, out_b, Bn, n, dof, width):
    """The rows' outputs of :func:`track_paths` cut to ``width`` points, views of the output buffers after
    :func:`_outputs`: :class:`Rows` u (B, width), q (B, width, dof), x (B, width, 3), self_motion (B, width - 1)
    bool."""
    o = Bn * (1 + (7 + dof) * n)
    u = out_f[o:o + Bn * width].reshape((Bn, width))
    o += Bn * width
    q = out_f[o:o + Bn * width * dof].reshape((Bn, width, dof))
    o += Bn * width * dof
    x = out_f[o:o + Bn * width * 3].reshape((Bn, width, 3))
    o = Bn * (1 + n)
    sm = out_b[o:o + Bn * max(width - 1, 0)].reshape((Bn, max(width - 1, 0)))
    return Rows(u, q, x, sm)


def track_paths(curves, refs, grids, ik, settings, arm, cap, scenario, tasks, buffers):
    """The refined joint paths of B curves, rows cut to the longest (at most ``cap`` points), each on its own
    scenario.

    The per-scenario data are tables with a leading scenario axis S (the "scenario tables" convention):
    row b uses table row ``scenario[b]``; a single-scenario call passes S = 1 and zeros.

    Args:
        curves: the :class:`~nurbs_env.kernels.structures.Curves`: control_points (B, m, 7), weights (B, m),
            degree p.
        refs: the :class:`~nurbs_env.kernels.structures.ReferenceTables`: knots (S, m + p + 1), u_via (S, K),
            via_joints (S, K, 6) [rad] (the references of the closed form's free angles), branch (S,) int64 0..7
            or -1 (the solution nearest the reference within the joint ranges).
        grids: the :class:`~nurbs_env.kernels.structures.GridTables` (S, G): the tracking grids
            (:class:`~nurbs_env.joint_path.TrackingGrid`), row s valid up to ``grids.count[s]``; every scenario
            has the same number n of samples.
        ik: the :class:`~nurbs_env.kernels.structures.ClosedForm`: the geometry (17,)
            (:func:`~nurbs_env.kernels.wrist_ik.geometry_constants`), the joint ranges (2, 6) [rad], the
            singular band.
        settings: the :class:`~nurbs_env.kernels.structures.TrackSettings`: the refinement's bounds, the
            continuous extremes' search, the self-motions' and the iterative IK's tolerances.
        arm: the :class:`~nurbs_env.kernels.structures.Arm`
            (:func:`~nurbs_env.kernels.forward_kinematics.arm_constants`).
        cap: points per row at most. scenario: (B,) int64 the table row of each path.
        tasks: shares of the batch (one per thread).
        buffers: the :class:`~nurbs_env.kernels.structures.TrackBuffers`: scratch_f (float64), scratch_i (int64)
            at least :func:`scratch_sizes` long (kept by the caller from call to call: fresh memory costs page
            faults); out_f (float64), out_i (int64), out_b (bool) at least :func:`output_sizes` long, the outputs
            being views of them (a caller may recycle them once it holds no view of an earlier call's).

    Returns:
        :class:`TrackedPaths`: u (B, W), q (B, W, 6) wrapped into the ranges, x (B, W, 3), self_motion (B, W - 1)
        bool, each row padded with its last point to the longest row's W points; count (B,) (-1: the row needs
        more than ``cap``; the batch is then to be run again with more room), sample_index (B, n), within (B,)
        bool, max_jump (B,), sample_poses (B, n, 7), passed (B, n) bool: the samples' error at the tracked joints
        is within half the IK's tolerances (less 1e-12), so the iterative IK stops at iteration 0 there whatever
        the rounding; at_samples (B, n, 6): the joints at the samples.
    """
    return TrackedPaths(*_track_paths(curves[:], refs[:], grids[:], ik[:], settings[:], arm[:], cap, scenario, tasks,
                                      buffers[:]))


@batch_kernel
def _track_paths(curves_t, refs_t, grids_t, ik_t, settings_t, arm_t, cap, scenario, tasks, buffers_t):
    """:func:`track_paths`, its structures passed as plain tuples and rebuilt here by name: numba types a
    named tuple that Python passes in about 1.4 us, a plain tuple in its C dispatcher (a field costs nothing
    inside compiled code)."""
    curves = Curves(*curves_t)
    refs = ReferenceTables(*refs_t)
    grids = GridTables(*grids_t)
    ik = ClosedForm(*ik_t)
    settings = TrackSettings(*settings_t)
    arm = Arm(*arm_t)
    buffers = TrackBuffers(*buffers_t)
    cps, ws, degree = curves.control_points, curves.weights, curves.degree
    knots, grid_u, grid_count = refs.knots, grids.u, grids.count
    fbuf, ibuf = buffers.scratch_f, buffers.scratch_i
    max_rounds = settings.max_rounds
    Bn = cps.shape[0]
    dof = arm.rot.shape[0]
    n = 0
    for i in range(grid_count[0]):
        n += 1 if grids.sample[0, i] else 0
    m = cps.shape[1]
    if cps.shape[2] != POSE:
        raise ValueError("track_paths: cps must be (B, m, 7) poses")
    f_rows, i_rows = scratch_sizes(Bn, cap, degree, max_rounds, dof, tasks, m)
    if fbuf.shape[0] < f_rows or ibuf.shape[0] < i_rows:
        raise ValueError("track_paths: scratch buffers shorter than scratch_sizes()")
    if ik.g.shape[0] != G_SIZE:
        raise ValueError("track_paths: g must be wrist_ik.geometry_constants()")
    f_out, i_out, b_out = output_sizes(Bn, n, cap, dof)
    if buffers.out_f.shape[0] < f_out or buffers.out_i.shape[0] < i_out or buffers.out_b.shape[0] < b_out:
        raise ValueError("track_paths: output buffers shorter than output_sizes()")
    # (built by its own constructor: numba's parallel loop rebuilds a named tuple it captures from the call that
    # made it, which must be the class)
    out = TrackOutputs(*_outputs(buffers.out_f, buffers.out_i, buffers.out_b, Bn, n, dof))
    out.passed[:] = False
    rows = Rows(fbuf[:Bn * cap].reshape((Bn, cap)), fbuf[Bn * cap:Bn * cap * (1 + dof)].reshape((Bn, cap, dof)),
                fbuf[Bn * cap * (1 + dof):Bn * cap * (4 + dof)].reshape((Bn, cap, 3)),
                ibuf[:Bn * cap].reshape((Bn, cap)))
    f_task = (f_rows - Bn * cap * (4 + dof)) // tasks
    i_task = (i_rows - Bn * cap) // tasks
    S = knots.shape[0]
    sbasis = np.empty((S, m - degree, degree + 1, degree + 1))
    centres = np.empty((S, m - degree, 2))
    G = grid_u.shape[1]
    gbasis = np.empty((S, G, degree + 1))  # the grids' basis functions (the same for every path of a scenario)
    gspan = np.empty((S, G), dtype=np.int64)
    scratch = np.empty((3, degree + 1))
    for s in range(S):
        span_polynomials(knots[s], degree, sbasis[s], centres[s])
        for i in range(grid_count[s]):
            gspan[s, i] = knot_span(knots[s], grid_u[s, i], degree, m)
            basis_functions(knots[s], degree, gspan[s, i], grid_u[s, i], scratch)
            for j in range(degree + 1):
                gbasis[s, i, j] = scratch[0, j]
    for t in prange(tasks):  # one share of the batch per thread (static, as prange's own schedule)
        work = _workspace(fbuf, ibuf, Bn * cap * (4 + dof) + t * f_task, Bn * cap + t * i_task, cap, degree,
                          max_rounds, dof, m)
        for b in range(t * Bn // tasks, (t + 1) * Bn // tasks):
            s = scenario[b]
            n0 = grid_count[s]
            curve = Curve(cps[b], ws[b], knots[s], degree)
            grid = Grid(grid_u[s, :n0], grids.side[s, :n0], grids.sample[s, :n0], gbasis[s, :n0], gspan[s, :n0])
            path_ik = CurveIK(refs.u_via[s], refs.via_joints[s], ik.g, refs.branch[s], ik.limits, ik.tol)
            _path(b, curve, Spans(sbasis[s], centres[s]), grid, path_ik, settings, arm, rows, out, work)
    width = 1
    for b in range(Bn):
        width = max(width, out.count[b])
    cut = _rows_out(buffers.out_f, buffers.out_b, Bn, n, dof, width)
    _padded(rows, out.count, cut)
    # a plain tuple, made a TrackedPaths in Python: numba boxes a named tuple by unpickling its class, Python code
    # where a pending signal raises, and then calls the NULL it got (a segfault on Ctrl-C)
    return (cut.u, cut.q, cut.x, cut.self_motion, out.count, out.sample_index, out.within, out.max_jump,
            out.sample_poses, out.passed, out.at_samples)


@batch_kernel
def _padded(rows, count, cut):
    """``cut`` (:class:`Rows`: u (B, width), q (B, width, dof), x (B, width, 3), self_motion (B, width - 1) bool)
    out: the rows ``rows`` (:class:`Rows` of ``cap`` points, self_motion int64) cut to ``width`` points, each
    padded with its last point."""
    U, Q, X, SM = rows.u, rows.q, rows.x, rows.self_motion
    u, q, x, sm = cut.u, cut.q, cut.x, cut.self_motion
    Bn, dof, width = U.shape[0], Q.shape[2], u.shape[1]
    for b in prange(Bn):
        c = max(count[b], 1)  # (a row past the capacity: any values, the caller runs again)
        n = min(c, width)
        # the rows' points as contiguous blocks, then the padding (a loop of plain copies: a third of the time of
        # one that picks each point's source)
        ub, Ub = u[b], U[b]
        qb, Qb = q[b].reshape(width * dof), Q[b].reshape(Q.shape[1] * dof)
        xb, Xb = x[b].reshape(width * 3), X[b].reshape(X.shape[1] * 3)
        for k in range(n):
            ub[k] = Ub[k]
        for k in range(n * dof):
            qb[k] = Qb[k]
        for k in range(n * 3):
            xb[k] = Xb[k]
        for k in range(n, width):
            ub[k] = Ub[c - 1]
            for j in range(dof):
                qb[k * dof + j] = Qb[(c - 1) * dof + j]
            for j in range(3):
                xb[k * 3 + j] = Xb[(c - 1) * 3 + j]
        smb, SMb = sm[b], SM[b]
        for k in range(min(c - 1, width - 1)):
            smb[k] = SMb[k] != 0
        for k in range(max(c - 1, 0), width - 1):
            smb[k] = False


def solve_on_curves(curves, refs, ik, scenario, rows, u, near):
    """(K, 6) [rad]: the closed form at the curves' poses ``(rows[k], u[k])``, each the equivalent (wrist flip,
    2 pi turns) nearest ``near[k]``: :meth:`nurbs_env.problem.PathProblem.curve_solver` as one kernel.

    Args:
        curves: the :class:`~nurbs_env.kernels.structures.Curves` (B of them); refs: the
            :class:`~nurbs_env.kernels.structures.ReferenceTables` (S rows); ik: the
            :class:`~nurbs_env.kernels.structures.ClosedForm` (as :func:`track_paths`).
        scenario: (B,) int64 the table row of each curve (S = 1 and zeros for one scenario).
        rows: (K,) int64, u: (K,), near: (K, 6) [rad].
    """
    return _solve_on_curves(curves[:], refs[:], ik[:], scenario, rows, u, near)


@batch_kernel
def _solve_on_curves(curves_t, refs_t, ik_t, scenario, rows, u, near):
    """:func:`solve_on_curves`, its structures passed as plain tuples and rebuilt here by name: numba types a
    named tuple that Python passes in about 1.4 us, a plain tuple in its C dispatcher (a field costs nothing
    inside compiled code)."""
    curves = Curves(*curves_t)
    refs = ReferenceTables(*refs_t)
    ik = ClosedForm(*ik_t)
    K = rows.shape[0]
    degree = curves.degree
    out = np.empty((K, 6))
    for k in prange(K):
        pose = np.empty(7)
        basis = np.empty((3, degree + 1))
        q_ref = np.empty(6)
        q = np.empty(6)
        work = nearest_work(np.empty((5, 6)))
        r = rows[k]
        s = scenario[r]
        curve = Curve(curves.control_points[r], curves.weights[r], refs.knots[s], degree)
        path_ik = CurveIK(refs.u_via[s], refs.via_joints[s], ik.g, refs.branch[s], ik.limits, ik.tol)
        _solve_at(curve, u[k], path_ik, pose, basis, q_ref, q, work)
        _nearest_equivalent(near[k], q, out[k])
    return out
