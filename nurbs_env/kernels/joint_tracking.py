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

Speed: inside a path nothing allocates and no numba reference count is kept (the per-path functions are compiled
with ``_nrt=False`` and take their work arrays from :func:`_workspace`): numba's reference counts are atomic
operations on the arrays' shared headers, which would cost a third of the time on one thread and make the threads
contend on the shared inputs. The rows and work arrays live in scratch buffers the caller keeps between calls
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

import numpy as np
from numba import njit, prange

from .curve_points import (basis_functions, basis_pose, curve_pose, knot_span, span_coefficients, span_polynomials,
                           span_pose)
from .forward_kinematics import flange_pose, flange_pose_trig, frames
from .wrist_ik import G_SIZE, branch_solve_trig, branch_solve_wrist, nearest_solve, quaternion_matrix, solve_pose

from . import _require_cache_dir

_require_cache_dir()  # numba picks each function's cache folder as its decorator runs: a vetted one

__all__ = ["output_sizes", "scratch_sizes", "solve_on_curves", "track_paths"]

TWO_PI = 2.0 * math.pi
INV_PHI = (math.sqrt(5.0) - 1.0) / 2.0
TINY = float(np.finfo(np.float64).tiny)
AUTO, ARRIVAL, DEPARTURE = 0, 1, 2  # as nurbs_env.joint_path
A, B5, C = 3, 4, 5  # the wrist joints (0-based)
MAX_PIECES = 16  # new points per split at most (steps of 0.6 max_step, clamped as the torch work list)
POSE = 7  # a curve point: xyz [m] and a unit quaternion
SWING_RATIO = 0.5  # nurbs_env.joint_path.SWING_RATIO


@njit(cache=True, nogil=True, error_model="numpy", inline="always", _nrt=False)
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


@njit(cache=True, nogil=True, error_model="numpy", inline="always", _nrt=False)
def _reference(u, u_via, via_joints, out):
    """out (dof,): the via joints interpolated linearly in u (:func:`nurbs_env.path.interpolate_joints`)."""
    k, t = _via_segment(u, u_via)
    for j in range(out.shape[0]):
        out[j] = via_joints[k - 1, j] * (1.0 - t) + via_joints[k, j] * t


@njit(cache=True, nogil=True, error_model="numpy", inline="always", _nrt=False)
def _reference_free(u, u_via, via_joints):
    """(q1, q4) of :func:`_reference` (the closed form's free angles on a branch), the same values."""
    k, t = _via_segment(u, u_via)
    return (via_joints[k - 1, 0] * (1.0 - t) + via_joints[k, 0] * t,
            via_joints[k - 1, A] * (1.0 - t) + via_joints[k, A] * t)


@njit(cache=True, nogil=True, error_model="numpy", inline="always", _nrt=False)
def _solve_at(cp, w, knots, degree, u, u_via, via_joints, g, branch, limits, tol, pose, basis, q_ref, q, work):
    """The curve pose (7,) at u and its closed-form solution q (6,) (basis: (3, degree + 1) or larger, q_ref (6,),
    work (5, 6): work space)."""
    curve_pose(cp, w, knots, degree, u, pose, basis)
    _reference(u, u_via, via_joints, q_ref)
    solve_pose(pose, q_ref, g, branch, limits, tol, q, work)


@njit(cache=True, nogil=True, error_model="numpy", inline="always", _nrt=False)
def _solve_span(coef, centres, knots, degree, u, u_via, via_joints, g, branch, limits, tol, pose, q_ref, q, work):
    """:func:`_solve_at` with the curve point from the path's span polynomials
    (:func:`~nurbs_env.kernels.curve_points.span_pose`)."""
    span_pose(coef, centres, knots, degree, u, pose)
    _reference(u, u_via, via_joints, q_ref)
    solve_pose(pose, q_ref, g, branch, limits, tol, q, work)


@njit(cache=True, nogil=True, error_model="numpy", inline="always", _nrt=False)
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


@njit(cache=True, nogil=True, error_model="numpy", inline="always", _nrt=False)
def _differences(a, b, j):
    """Joint j's change from a to b and to b's wrist flip, less their nearest whole turns (none on joint 5)."""
    d = b - a
    df = (-b if j == B5 else (b + math.pi if (j == A or j == C) else b + 0.0)) - a
    if j != B5:
        d = _less_turns(d)
        df = _less_turns(df)
    return d, df


@njit(cache=True, nogil=True, error_model="numpy", inline="always", _nrt=False)
def _turns(d):
    """np.rint(d / 2 pi): the whole turns nearest d, without the division where |d| <= pi (then exactly 0: |d / 2 pi|
    rounds to at most 0.5, which rint takes to 0; the sign of that zero changes no sum or difference here)."""
    return np.rint(d / TWO_PI) if abs(d) > math.pi else 0.0


@njit(cache=True, nogil=True, error_model="numpy", inline="always", _nrt=False)
def _less_turns(d):
    """d less its nearest whole turns (the same as d - 2 pi rint(d / 2 pi))."""
    return d - TWO_PI * np.rint(d / TWO_PI) * 1.0 if abs(d) > math.pi else d


# Per point of a row, its wrist's trigonometry (computed once, read by every segment the point bounds):
S5, C5, VX, VY = 0, 1, 2, 3  # sin q5, cos q5, and the wrist axis' projection sin q5 (cos q4, sin q4)


@njit(cache=True, nogil=True, error_model="numpy", inline="always", _nrt=False)
def _wrist_trig(raw, i, trig):
    """trig[i] (4,): :data:`S5`, :data:`C5`, :data:`VX`, :data:`VY` of the solution raw[i]."""
    s5 = math.sin(raw[i, B5])
    trig[i, S5] = s5
    trig[i, C5] = math.cos(raw[i, B5])
    trig[i, VX] = s5 * math.cos(raw[i, A])
    trig[i, VY] = s5 * math.sin(raw[i, A])


@njit(cache=True, nogil=True, error_model="numpy", inline="always", _nrt=False)
def _split_singular(raw, i, trig, q4_neighbour, tol):
    """(q4, q6) of raw[i] with a singular wrist (|sin q5| < tol) split by the neighbour's q4
    (resplit_singular_wrists; the other joints stay); trig: :func:`_wrist_trig` of the rows."""
    q4, q6 = raw[i, A], raw[i, C]
    if abs(trig[i, S5]) < tol:
        keep = q4_neighbour - q4 if trig[i, C5] < 0 else q4 - q4_neighbour
        return q4_neighbour, q6 + keep
    return q4, q6


@njit(cache=True, nogil=True, error_model="numpy", inline="always", _nrt=False)
def _passes_pole(trig, i0, i1):
    """The wrist pole lies beside the segment (i0, i1), nearer than its length
    (joint_path._passes_near_wrist_pole)."""
    v0x, v0y = trig[i0, VX], trig[i0, VY]
    dx, dy = trig[i1, VX] - v0x, trig[i1, VY] - v0y
    length_sq = dx * dx + dy * dy
    t = -(v0x * dx + v0y * dy) / max(length_sq, TINY)
    ex, ey = v0x + t * dx, v0y + t * dy
    return t > 0 and t < 1 and ex * ex + ey * ey < length_sq


@njit(cache=True, nogil=True, error_model="numpy", inline="always", _nrt=False)
def _departs(trig, end, start, before, du, h, lim_sq):
    """v at ``end`` departs from the straight continuation of (before, start), h apart, over du by more than
    sqrt(lim_sq) (joint_path._swings_near_wrist_pole's ``departs``); before < 0: no neighbour."""
    if before < 0 or not h > 0:
        return False
    r = du / h
    ex = trig[end, VX] - (trig[start, VX] + (trig[start, VX] - trig[before, VX]) * r)
    ey = trig[end, VY] - (trig[start, VY] + (trig[start, VY] - trig[before, VY]) * r)
    return ex * ex + ey * ey > lim_sq


@njit(cache=True, nogil=True, error_model="numpy", inline="always", _nrt=False)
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


@njit(cache=True, nogil=True, error_model="numpy", inline="always", _nrt=False)
def _ambiguous(pu, praw, pside, trig, i0, i1, max_step, tol, min_du, ip, inx):
    """(flag, step): the segment between points i0 and i1 of a row needs refining; its chained step [rad] (the
    step of the nearest equivalent after the singular splits; the joints in registers). ip, inx: the points
    before i0 and after i1 (-1: none), for the swing test (:func:`_swings`)."""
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
    return (step > max_step or pole) and (pu[i1] - pu[i0] > min_du), step


@njit(cache=True, nogil=True, error_model="numpy", _nrt=False)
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


@njit(cache=True, nogil=True, error_model="numpy", _nrt=False)
def _remainder(a, b):
    """torch.remainder for floats (the sign of b)."""
    r = np.fmod(a, b)
    if r != 0 and ((b < 0) != (r < 0)):
        r += b
    return r


@njit(cache=True, nogil=True, error_model="numpy", inline="always", _nrt=False)
def _solve_near(coef, centres, knots, degree, x, u_via, via_joints, g, branch, limits, tol, q, k, j, sign, pose,
                q_ref, sol, eq, solver):
    """sign * joint j of the closed form at x, as the equivalent nearest q[k] (a golden-section search's value)."""
    _solve_span(coef, centres, knots, degree, x, u_via, via_joints, g, branch, limits, tol, pose, q_ref, sol, solver)
    for i in range(6):
        q_ref[i] = q[k, i]
    _nearest_equivalent(q_ref, sol, eq)
    return sign * eq[j]


@njit(cache=True, nogil=True, error_model="numpy", _nrt=False)
def _extremes(q, u, count, coef, centres, knots, degree, u_via, via_joints, g, branch, limits, tol, margin, iterations,
              lo, hi, vec, solver):
    """lo, hi (6,) out: each joint's extremes along the continuous path (joint_path.continuous_extremes); coef,
    centres: the path's span polynomials (:func:`~nurbs_env.kernels.curve_points.span_pose`); vec (>= 4, 7),
    solver (5, 6): work space."""
    pose, q_ref, sol, eq = vec[0], vec[1], vec[2], vec[3]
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
                    fc = _solve_near(coef, centres, knots, degree, c, u_via, via_joints, g, branch, limits, tol, q, k,
                                     j, sign, pose, q_ref, sol, eq, solver)
                    fd = _solve_near(coef, centres, knots, degree, d, u_via, via_joints, g, branch, limits, tol, q, k,
                                     j, sign, pose, q_ref, sol, eq, solver)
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
                        fx = _solve_near(coef, centres, knots, degree, x, u_via, via_joints, g, branch, limits, tol, q,
                                         k, j, sign, pose, q_ref, sol, eq, solver)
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


@njit(cache=True, nogil=True, error_model="numpy")
def scratch_sizes(Bn, cap, degree, max_rounds, dof, tasks, n_control):
    """(floats, ints): the lengths of the scratch buffers :func:`track_paths` takes for B = ``Bn`` rows of ``cap``
    points on ``tasks`` threads, curves of ``n_control`` control points (the rows before padding, and one
    :func:`_workspace` per task)."""
    depth = (max_rounds + 1) * (MAX_PIECES + 1) + 1
    floats = cap * 32 + depth + 56 + 3 * (degree + 1) + 30 + 18 + 12 * (dof + 1) + 16 + 9 + 28
    floats += (n_control - degree) * (degree + 1) * (POSE + 1)
    ints = cap * 6 + depth * 6
    return Bn * cap * (4 + dof) + tasks * floats, Bn * cap + tasks * ints


@njit(cache=True, nogil=True, error_model="numpy")
def _workspace(fbuf, ibuf, fat, iat, cap, degree, max_rounds, dof, n_control):
    """The work arrays of :func:`_path` for rows of ``cap`` points, views of the scratch buffers from offsets
    ``fat``, ``iat`` (:func:`scratch_sizes`). No function of a path allocates: a function that can fail to allocate
    makes its callers keep reference counts on their arrays (atomic operations, contended between threads on the
    shared inputs, that cost more than the maths), and fresh memory costs page faults on every call."""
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
    solver = f[o:o + 30].reshape((5, 6))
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
    vec2 = f[o:o + 28].reshape((4, 7))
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
    work = (pu, praw, px, pside, psample, trig, order, split, st_int, st_step, st_flag, vec, basis, solver, chain_vec,
            R, p, T, Rt, vec2, strig, coef)
    return work, side_row, sample_row, fat + o, iat + n


@njit(cache=True, nogil=True, error_model="numpy", inline="always", _nrt=False)
def _new_point(pose, u, u_via, via_joints, g, branch, limits, tol, pu, praw, px, pside, trig, i, side, q_ref, q, solver,
               strig, sample):
    """Point i of a row: the closed form at the curve's pose (7,) at u, its position, side and wrist trigonometry
    (q_ref, q (6,), solver (5, 6): work); for a branch >= 0 also strig[i] (6, 2), each joint's (cos, sin), from
    which the wrist's comes (only its rows 3 and 4 unless ``sample``: the FK test reads the rest)."""
    if branch >= 0:
        ref1, ref4 = _reference_free(u, u_via, via_joints)
        shoulder, elbow = -1.0 if branch // 4 else 1.0, -1.0 if (branch // 2) % 2 else 1.0
        if sample:
            branch_solve_trig(pose, g, shoulder, elbow, branch % 2, ref1, ref4, tol, q, strig[i])
        else:
            branch_solve_wrist(pose, g, shoulder, elbow, branch % 2, ref1, ref4, tol, q, strig[i])
        s5 = strig[i, B5, 1]
        trig[i, S5], trig[i, C5] = s5, strig[i, B5, 0]
        trig[i, VX], trig[i, VY] = s5 * strig[i, A, 0], s5 * strig[i, A, 1]
    else:
        _reference(u, u_via, via_joints, q_ref)
        nearest_solve(pose, q_ref, g, limits, tol, q, solver)
    for j in range(6):
        praw[i, j] = q[j]
    pu[i] = u
    px[i, 0], px[i, 1], px[i, 2] = pose[0], pose[1], pose[2]
    pside[i] = side
    if branch < 0:
        _wrist_trig(praw, i, trig)


@njit(cache=True, nogil=True, error_model="numpy", _nrt=False)
def _track_row(cp, w, knots, sbasis, centres, gbasis, gspan, degree, grid_u, grid_side, grid_sample, u_via,
               via_joints, g, branch, limits, tol, max_step, max_rounds, min_du, cap, U, Q, X, side_row, sample_row,
               sample_poses, work):
    """The refined row of one path (before the chain); returns its point count, or -1 past ``cap`` points
    (sbasis, centres: the knots' :func:`~nurbs_env.kernels.curve_points.span_polynomials`; gbasis (n0, degree + 1),
    gspan (n0,): the grid's basis functions and knot spans; work: :func:`_workspace`, its coef the path's span
    polynomials on return). The grid's curve points come from its basis (parameters shared by every path), the
    refinement's from the span polynomials."""
    pu, praw, px, pside, psample, trig, order, split = work[0], work[1], work[2], work[3], work[4], work[5], work[6], work[7]
    st_int, st_step, st_flag, vec, solver, chain_vec = work[8], work[9], work[10], work[11], work[13], work[14]
    strig, coef = work[20], work[21]
    span_coefficients(cp, w, sbasis, degree, coef)
    n0 = grid_u.shape[0]
    pose = vec[7]
    q_ref, q = vec[0, :6], vec[1, :6]
    s = 0
    for i in range(n0):
        basis_pose(cp, w, degree, gspan[i], gbasis[i], pose)
        _new_point(pose, grid_u[i], u_via, via_joints, g, branch, limits, tol, pu, praw, px, pside, trig, i,
                   grid_side[i], q_ref, q, solver, strig, grid_sample[i])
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
        flag, _ = _ambiguous(pu, praw, pside, trig, k, k + 1, max_step, tol, min_du, kp, kn)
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
                _new_point(pose, um, u_via, via_joints, g, branch, limits, tol, pu, praw, px, pside, trig, P + j, AUTO,
                           q_ref, q, solver, strig, False)
                psample[P + j] = 0
            first = P
            P += pieces
            for j in range(pieces, -1, -1):  # sub-intervals, pushed last first
                a = i0 if j == 0 else first + j - 1
                b = i1 if j == pieces else first + j
                ap = ip if j == 0 else (i0 if j == 1 else first + j - 2)  # the point before a
                bn = inx if j == pieces else (i1 if j == pieces - 1 else first + j + 1)  # the point after b
                f, st = _ambiguous(pu, praw, pside, trig, a, b, max_step, tol, min_du, ap, bn)
                st_int[top, 0], st_int[top, 1], st_int[top, 2], st_int[top, 3], st_int[top, 4] = a, b, depth + 1, ap, bn
                st_step[top], st_flag[top] = st, f
                top += 1
    for r in range(count):
        i = order[r]
        U[r] = pu[i]
        X[r, 0], X[r, 1], X[r, 2] = px[i, 0], px[i, 1], px[i, 2]
        side_row[r] = pside[i]
        sample_row[r] = psample[i]
    _chain(praw, trig, order, side_row, count, tol, split, chain_vec, Q)
    return count


@njit(cache=True, nogil=True, error_model="numpy", _nrt=False)
def _path(b, cps, ws, knots, sbasis, centres, gbasis, gspan, degree, grid_u, grid_side, grid_sample, u_via,
          via_joints, g, branch, limits, tol, max_step, max_rounds, min_du, margin, golden_iterations,
          self_motion_tol, rot, trans, flange, pos_tol, rot_tol, cap, U, Q, X, SM, count, sample_index, within,
          max_jump, sample_poses, passed, at_samples, work, side_row, sample_row):
    """Path b of :func:`track_paths` (arguments and outputs as there, SM (B, cap) int64 0 / 1; sbasis, centres: the
    knots' :func:`~nurbs_env.kernels.curve_points.span_polynomials`; gbasis, gspan: the grid's basis; work,
    side_row, sample_row (cap,) int64: work space, :func:`_workspace`)."""
    dof = rot.shape[0]
    Ub, Qb = U[b], Q[b]
    c = _track_row(cps[b], ws[b], knots, sbasis, centres, gbasis, gspan, degree, grid_u, grid_side, grid_sample,
                   u_via, via_joints, g, branch, limits, tol, max_step, max_rounds, min_du, cap, Ub, Qb, X[b],
                   side_row, sample_row, sample_poses[b], work)
    count[b] = c
    if c < 0:
        return
    q = Qb
    SMb = SM[b]
    for k in range(c - 1):  # self-motions, on the chained joints
        wrist = 0.0
        for j in range(6):
            wrist = max(wrist, abs(q[k + 1, j] - q[k, j]))
        SMb[k] = 1 if (Ub[k + 1] - Ub[k] == 0 and wrist > self_motion_tol) else 0
    vec, solver, R, p, T, Rt = work[11], work[13], work[15], work[16], work[17], work[18]
    lo, hi = vec[5, :6], vec[6, :6]
    _extremes(q, Ub, c, work[21], centres, knots, degree, u_via, via_joints, g, branch, limits, tol, margin,
              golden_iterations, lo, hi, work[19], solver)
    ok = True
    for j in range(6):  # path.wrap_into_limits
        lowest = math.ceil((limits[0, j] - 1e-9 - lo[j]) / TWO_PI)
        highest = math.floor((limits[1, j] + 1e-9 - hi[j]) / TWO_PI)
        shift = min(max(0.0, lowest), max(highest, lowest))
        ok = ok and lowest <= highest
        for k in range(c):
            q[k, j] = q[k, j] + TWO_PI * shift
    within[b] = ok
    jump = 0.0
    for k in range(c - 1):
        if SMb[k]:
            continue
        for j in range(6):
            jump = max(jump, abs(q[k + 1, j] - q[k, j]))
    max_jump[b] = jump
    qk = vec[0, :dof]
    poses, ok_b, index, joints = sample_poses[b], passed[b], sample_index[b], at_samples[b]
    order, trig, strig = work[6], work[5], work[20]
    # clear of the tolerances by far more than the two FKs' rounding: |p_t - p| <= pos_lim and, as
    # |R_t - R|_F = 2 sqrt(2) sin(theta / 2), |R_t - R|_F <= rot_lim for theta <= 0.5 rot_tol - 1e-12
    pos_lim = 0.5 * pos_tol - 1e-12
    half = 0.5 * rot_tol - 1e-12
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


@njit(cache=True, nogil=True, error_model="numpy")
def output_sizes(Bn, n, cap, dof):
    """(floats, ints, bools): the lengths of the output buffers :func:`track_paths` takes for B = ``Bn`` rows of at
    most ``cap`` points and n samples."""
    return Bn * (1 + n * (7 + dof) + cap * (4 + dof)), Bn * (1 + n), Bn * (1 + n + cap)


@njit(cache=True, nogil=True, error_model="numpy")
def _outputs(out_f, out_i, out_b, Bn, n, dof):
    """The per-path and per-sample outputs of :func:`track_paths`, views of the output buffers (the rows follow
    them, :func:`_rows_out`)."""
    max_jump = out_f[:Bn]
    sample_poses = out_f[Bn:Bn * (1 + 7 * n)].reshape((Bn, n, 7))
    at_samples = out_f[Bn * (1 + 7 * n):Bn * (1 + (7 + dof) * n)].reshape((Bn, n, dof))
    count = out_i[:Bn]
    sample_index = out_i[Bn:Bn * (1 + n)].reshape((Bn, n))
    within = out_b[:Bn]
    passed = out_b[Bn:Bn * (1 + n)].reshape((Bn, n))
    return count, sample_index, within, max_jump, sample_poses, passed, at_samples


@njit(cache=True, nogil=True, error_model="numpy")
def _rows_out(out_f, out_b, Bn, n, dof, width):
    """The rows' outputs of :func:`track_paths` cut to ``width`` points, views of the output buffers after
    :func:`_outputs`: u (B, width), q (B, width, dof), x (B, width, 3), self_motion (B, width - 1)."""
    o = Bn * (1 + (7 + dof) * n)
    u = out_f[o:o + Bn * width].reshape((Bn, width))
    o += Bn * width
    q = out_f[o:o + Bn * width * dof].reshape((Bn, width, dof))
    o += Bn * width * dof
    x = out_f[o:o + Bn * width * 3].reshape((Bn, width, 3))
    o = Bn * (1 + n)
    sm = out_b[o:o + Bn * max(width - 1, 0)].reshape((Bn, max(width - 1, 0)))
    return u, q, x, sm


@njit(cache=True, parallel=True, error_model="numpy")
def track_paths(cps, ws, knots, degree, grid_u, grid_side, grid_sample, grid_count, u_via, via_joints, g, branch,
                limits, tol, max_step, max_rounds, min_du, margin, golden_iterations, self_motion_tol, rot, trans,
                flange, pos_tol, rot_tol, cap, scenario, tasks, fbuf, ibuf, out_f, out_i, out_b):
    """The refined joint paths of B curves, rows cut to the longest (at most ``cap`` points), each on its own
    scenario.

    The per-scenario data are tables with a leading scenario axis S (the "scenario tables" convention):
    row b uses table row ``scenario[b]``; a single-scenario call passes S = 1 and zeros.

    Args:
        cps: (B, m, 7) control points; ws: (B, m) weights; knots: (S, m + degree + 1); degree: p.
        grid_u, grid_side (int64), grid_sample (bool): (S, G) the tracking grids
            (:class:`~nurbs_env.joint_path.TrackingGrid`), row s valid up to ``grid_count[s]`` (S,) int64;
            every scenario has the same number n of samples.
        u_via: (S, K), via_joints: (S, K, 6) [rad]: the references of the closed form's free angles.
        g: (17,) closed-form geometry (:func:`~nurbs_env.kernels.wrist_ik.geometry_constants`); branch: (S,) int64 0..7 or -1 (nearest within ``limits`` (2, 6) [rad]).
        tol: the singular band; max_step [rad], max_rounds, min_du: the refinement's bounds.
        margin, golden_iterations: of the continuous extremes; self_motion_tol [rad].
        rot, trans, flange: the arm (:func:`~nurbs_env.kernels.forward_kinematics.arm_constants`).
        pos_tol [m], rot_tol [rad]: of the iterative IK's test at iteration 0.
        cap: points per row at most. scenario: (B,) int64 the table row of each path.
        tasks: shares of the batch (one per thread); fbuf (float64), ibuf (int64): 1-D scratch buffers at least
            :func:`scratch_sizes` long (kept by the caller from call to call: fresh memory costs page faults).
        out_f (float64), out_i (int64), out_b (bool): 1-D output buffers at least :func:`output_sizes` long; the
            outputs are views of them (a caller may recycle them once it holds no view of an earlier call's).

    Returns:
        U (B, W), Q (B, W, 6) wrapped into the ranges, X (B, W, 3), self_motion (B, W - 1) bool, each row padded
        with its last point to the longest row's W points; count (B,) (-1: the row needs more than ``cap``; the
        batch is then to be run again with more room), sample_index (B, n), within (B,) bool, max_jump (B,),
        sample_poses (B, n, 7), passed (B, n) bool: the samples' error at the tracked joints is within half the
        IK's tolerances (less 1e-12), so the iterative IK stops at iteration 0 there whatever the rounding;
        at_samples (B, n, 6): the joints at the samples.
    """
    Bn = cps.shape[0]
    dof = rot.shape[0]
    n = 0
    for i in range(grid_count[0]):
        n += 1 if grid_sample[0, i] else 0
    m = cps.shape[1]
    if cps.shape[2] != POSE:
        raise ValueError("track_paths: cps must be (B, m, 7) poses")
    f_rows, i_rows = scratch_sizes(Bn, cap, degree, max_rounds, dof, tasks, m)
    if fbuf.shape[0] < f_rows or ibuf.shape[0] < i_rows:
        raise ValueError("track_paths: scratch buffers shorter than scratch_sizes()")
    if g.shape[0] != G_SIZE:
        raise ValueError("track_paths: g must be wrist_ik.geometry_constants()")
    f_out, i_out, b_out = output_sizes(Bn, n, cap, dof)
    if out_f.shape[0] < f_out or out_i.shape[0] < i_out or out_b.shape[0] < b_out:
        raise ValueError("track_paths: output buffers shorter than output_sizes()")
    count, sample_index, within, max_jump, sample_poses, passed, at_samples = _outputs(out_f, out_i, out_b, Bn, n, dof)
    passed[:] = False
    U = fbuf[:Bn * cap].reshape((Bn, cap))
    Q = fbuf[Bn * cap:Bn * cap * (1 + dof)].reshape((Bn, cap, dof))
    X = fbuf[Bn * cap * (1 + dof):Bn * cap * (4 + dof)].reshape((Bn, cap, 3))
    SM = ibuf[:Bn * cap].reshape((Bn, cap))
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
        work, side_row, sample_row, _, _ = _workspace(fbuf, ibuf, Bn * cap * (4 + dof) + t * f_task,
                                                      Bn * cap + t * i_task, cap, degree, max_rounds, dof, m)
        for b in range(t * Bn // tasks, (t + 1) * Bn // tasks):
            s = scenario[b]
            n0 = grid_count[s]
            _path(b, cps, ws, knots[s], sbasis[s], centres[s], gbasis[s, :n0], gspan[s, :n0], degree, grid_u[s, :n0],
                  grid_side[s, :n0], grid_sample[s, :n0], u_via[s], via_joints[s], g, branch[s], limits, tol,
                  max_step, max_rounds, min_du, margin, golden_iterations, self_motion_tol, rot, trans, flange,
                  pos_tol, rot_tol, cap, U, Q, X, SM, count, sample_index, within, max_jump, sample_poses, passed,
                  at_samples, work, side_row, sample_row)
    width = 1
    for b in range(Bn):
        width = max(width, count[b])
    u, q, x, sm = _rows_out(out_f, out_b, Bn, n, dof, width)
    _padded(U, Q, X, SM, count, u, q, x, sm)
    return u, q, x, sm, count, sample_index, within, max_jump, sample_poses, passed, at_samples


@njit(cache=True, parallel=True, error_model="numpy")
def _padded(U, Q, X, SM, count, u, q, x, sm):
    """u (B, width), q (B, width, dof), x (B, width, 3), sm (B, width - 1) out: the rows U, Q, X, SM cut to ``width``
    points, each padded with its last point."""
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


@njit(cache=True, parallel=True, error_model="numpy")
def solve_on_curves(cps, ws, knots, degree, rows, u, near, u_via, via_joints, g, branch, limits, tol, scenario):
    """(K, 6) [rad]: the closed form at the curves' poses ``(rows[k], u[k])``, each the equivalent (wrist flip,
    2 pi turns) nearest ``near[k]``: :meth:`nurbs_env.problem.PathProblem.curve_solver` as one kernel.

    Args:
        cps: (B, m, 7), ws: (B, m), knots (S, m + degree + 1), degree: the curves. rows: (K,) int64, u: (K,),
            near: (K, 6).
        u_via (S, K), via_joints (S, K, 6), g, branch (S,), limits, tol: as :func:`track_paths`.
        scenario: (B,) int64 the table row of each curve (S = 1 and zeros for one scenario).
    """
    K = rows.shape[0]
    out = np.empty((K, 6))
    for k in prange(K):
        pose = np.empty(7)
        basis = np.empty((3, degree + 1))
        q_ref = np.empty(6)
        q = np.empty(6)
        solver = np.empty((5, 6))
        r = rows[k]
        s = scenario[r]
        _solve_at(cps[r], ws[r], knots[s], degree, u[k], u_via[s], via_joints[s], g, branch[s], limits, tol, pose,
                  basis, q_ref, q, solver)
        _nearest_equivalent(near[k], q, out[k])
    return out
