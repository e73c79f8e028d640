"""The continuous joint path of B curves (the refined IK tracking), one compiled loop per path.

The kernel counterpart of :func:`nurbs_env.joint_path.refined_joint_path` on the CPU in float64: per path, the
tracking grid solved by the closed form (:mod:`nurbs_env.kernels.wrist_ik`) at curve points evaluated here
(:mod:`nurbs_env.kernels.curve_points`), every segment whose chained step exceeds ``max_step`` (or that passes
beside the wrist pole) refined by the same even splits as the torch work list, depth first, so that a row holds
the same points in the same order; then the chain (singular wrists split by their side, wrist flips and 2 pi
turns), the continuous extremes (golden-section searches), the wrap into the joint ranges, the self-motions, the
largest step, and the iteration-0 test of the iterative IK at the samples. Paths run in parallel (``prange``).

:func:`track_paths` writes rows of a fixed capacity; a path that needs more points reports -1 and the caller
runs again with more room (:func:`nurbs_env.joint_path.compiled_joint_path`). :func:`pad_rows` then cuts the
rows to the widest one and pads each with its last point.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from .curve_points import curve_pose
from .forward_kinematics import flange_pose, frames
from .wrist_ik import quaternion_matrix, solve_pose

__all__ = ["pad_rows", "solve_on_curves", "track_paths"]

TWO_PI = 2.0 * math.pi
INV_PHI = (math.sqrt(5.0) - 1.0) / 2.0
TINY = float(np.finfo(np.float64).tiny)
AUTO, ARRIVAL, DEPARTURE = 0, 1, 2  # as nurbs_env.joint_path
A, B5, C = 3, 4, 5  # the wrist joints (0-based)
MAX_PIECES = 16  # new points per split at most (steps of 0.6 max_step, clamped as the torch work list)


@njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _reference(u, u_via, via_joints, out):
    """out (dof,): the via joints interpolated linearly in u (:func:`nurbs_env.path.interpolate_joints`)."""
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
    t = min(max((u - u0) / (u1 - u0), 0.0), 1.0)
    for j in range(out.shape[0]):
        out[j] = via_joints[k - 1, j] * (1.0 - t) + via_joints[k, j] * t


@njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _solve_at(cp, w, knots, degree, u, u_via, via_joints, g, branch, limits, tol, pose, scratch, q):
    """The curve pose (7,) at u and its closed-form solution q (6,) (scratch: (4, max(6, degree + 1)))."""
    curve_pose(cp, w, knots, degree, u, pose, scratch[1:, : degree + 1])
    q_ref = scratch[0, :6]
    _reference(u, u_via, via_joints, q_ref)
    solve_pose(pose, q_ref, g, branch, limits, tol, q)


@njit(cache=True, nogil=True, error_model="numpy", inline="always")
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


@njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _differences(a, b, j):
    """Joint j's change from a to b and to b's wrist flip, less their nearest whole turns (none on joint 5)."""
    d = b - a
    df = (-b if j == B5 else (b + math.pi if (j == A or j == C) else b + 0.0)) - a
    if j != B5:
        d = d - TWO_PI * np.rint(d / TWO_PI) * 1.0
        df = df - TWO_PI * np.rint(df / TWO_PI) * 1.0
    return d, df


@njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _split_singular(q, q4_neighbour, tol, out):
    """out (6,): q with a singular wrist (|sin q5| < tol) split by the neighbour's q4 (resplit_singular_wrists)."""
    for j in range(6):
        out[j] = q[j]
    if abs(math.sin(q[B5])) < tol:
        keep = q4_neighbour - q[A] if math.cos(q[B5]) < 0 else q[A] - q4_neighbour
        out[A] = q4_neighbour
        out[C] = q[C] + keep


@njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _passes_pole(raw0, raw1):
    """The wrist pole lies beside the segment, nearer than its length (joint_path._passes_near_wrist_pole)."""
    s0, s1 = math.sin(raw0[B5]), math.sin(raw1[B5])
    v0x, v0y = s0 * math.cos(raw0[A]), s0 * math.sin(raw0[A])
    dx, dy = s1 * math.cos(raw1[A]) - v0x, s1 * math.sin(raw1[A]) - v0y
    length_sq = dx * dx + dy * dy
    t = -(v0x * dx + v0y * dy) / max(length_sq, TINY)
    ex, ey = v0x + t * dx, v0y + t * dy
    return t > 0 and t < 1 and ex * ex + ey * ey < length_sq


@njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _ambiguous(u0, u1, raw0, raw1, side0, side1, max_step, tol, min_du, p0, p1, eq):
    """(flag, step): the segment needs refining; its chained step [rad] (p0, p1, eq (6,) scratch)."""
    _split_singular(raw0, raw1[A], tol, p0)
    _split_singular(raw1, raw1[A] if side1 == DEPARTURE else raw0[A], tol, p1)
    _nearest_equivalent(p0, p1, eq)
    step = 0.0
    for j in range(6):
        step = max(step, abs(eq[j] - p0[j]))
    pole = side0 == AUTO and side1 == AUTO and _passes_pole(raw0, raw1)
    return (step > max_step or pole) and (u1 - u0 > min_du), step


@njit(cache=True, nogil=True, error_model="numpy")
def _chain(raw, side, count, tol, out):
    """out (count, 6): the chained joints of a row of closed-form solutions (continuous_joint_path after
    resplit_singular_wrists)."""
    split = np.empty((count, 6))
    for i in range(count):
        if i == 0:
            nb = raw[1, A] if count > 1 else raw[0, A]
        elif side[i] == DEPARTURE:
            nb = raw[i + 1, A] if i + 1 < count else raw[i, A]
        else:
            nb = raw[i - 1, A]
        _split_singular(raw[i], nb, tol, split[i])
    flips = 0
    shifts = np.zeros(6)
    k_same = np.empty(6)
    k_flip = np.empty(6)
    out[0, :] = split[0]
    for i in range(1, count):
        cost_same = 0.0
        cost_flip = 0.0
        for j in range(6):
            cur = split[i, j]
            fcur = -cur if j == B5 else (cur + math.pi if (j == A or j == C) else cur)
            d = cur - split[i - 1, j]
            df = fcur - split[i - 1, j]
            ks = 0.0 if j == B5 else np.rint(d / TWO_PI)
            kf = 0.0 if j == B5 else np.rint(df / TWO_PI)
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


@njit(cache=True, nogil=True, error_model="numpy")
def _remainder(a, b):
    """torch.remainder for floats (the sign of b)."""
    r = np.fmod(a, b)
    if r != 0 and ((b < 0) != (r < 0)):
        r += b
    return r


@njit(cache=True, nogil=True, error_model="numpy")
def _extremes(q, u, count, cp, w, knots, degree, u_via, via_joints, g, branch, limits, tol, margin, iterations,
              lo, hi):
    """lo, hi (6,) out: each joint's extremes along the continuous path (joint_path.continuous_extremes)."""
    pose = np.empty(7)
    scratch = np.empty((4, max(6, degree + 1)))
    sol = np.empty(6)
    eq = np.empty(6)
    for s in range(2):
        sign = 1.0 if s == 0 else -1.0
        for j in range(6):
            limit = limits[1, j] if s == 0 else -limits[0, j]
            best = -math.inf
            for k in range(count):
                best = max(best, sign * q[k, j])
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
                    _solve_at(cp, w, knots, degree, c, u_via, via_joints, g, branch, limits, tol, pose, scratch, sol)
                    _nearest_equivalent(q[k], sol, eq)
                    fc = sign * eq[j]
                    _solve_at(cp, w, knots, degree, d, u_via, via_joints, g, branch, limits, tol, pose, scratch, sol)
                    _nearest_equivalent(q[k], sol, eq)
                    fd = sign * eq[j]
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
                        _solve_at(cp, w, knots, degree, x, u_via, via_joints, g, branch, limits, tol, pose, scratch,
                                  sol)
                        _nearest_equivalent(q[k], sol, eq)
                        fx = sign * eq[j]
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
def _track_row(cp, w, knots, degree, grid_u, grid_side, grid_sample, u_via, via_joints, g, branch, limits, tol,
               max_step, max_rounds, min_du, cap, U, Q, X, side_row, sample_row, sample_poses):
    """The refined row of one path (before the chain); returns its point count, or -1 past ``cap`` points."""
    n0 = grid_u.shape[0]
    pu = np.empty(cap)
    praw = np.empty((cap, 6))
    px = np.empty((cap, 3))
    pside = np.empty(cap, dtype=np.int64)
    psample = np.zeros(cap, dtype=np.bool_)
    pose = np.empty(7)
    scratch = np.empty((4, max(6, degree + 1)))
    s = 0
    for i in range(n0):
        _solve_at(cp, w, knots, degree, grid_u[i], u_via, via_joints, g, branch, limits, tol, pose, scratch, praw[i])
        pu[i] = grid_u[i]
        px[i, 0], px[i, 1], px[i, 2] = pose[0], pose[1], pose[2]
        pside[i] = grid_side[i]
        psample[i] = grid_sample[i]
        if grid_sample[i]:
            sample_poses[s, :] = pose
            s += 1
    P = n0
    order = np.empty(cap, dtype=np.int64)
    order[0] = 0
    count = 1
    depth_cap = (max_rounds + 1) * (MAX_PIECES + 1) + 1
    st_i0 = np.empty(depth_cap, dtype=np.int64)
    st_i1 = np.empty(depth_cap, dtype=np.int64)
    st_depth = np.empty(depth_cap, dtype=np.int64)
    st_step = np.empty(depth_cap)
    st_flag = np.empty(depth_cap, dtype=np.bool_)
    p0, p1, eq = np.empty(6), np.empty(6), np.empty(6)
    for k in range(n0 - 1):
        flag, _ = _ambiguous(pu[k], pu[k + 1], praw[k], praw[k + 1], pside[k], pside[k + 1], max_step, tol,
                             min_du, p0, p1, eq)
        step = 0.0  # a grid segment's pieces come from its unchained step (as the torch work list's)
        for j in range(6):
            step = max(step, abs(praw[k + 1, j] - praw[k, j]))
        st_i0[0], st_i1[0], st_depth[0], st_step[0], st_flag[0] = k, k + 1, 0, step, flag
        top = 1
        while top > 0:  # depth first, left to right: the right ends come out in order of u
            top -= 1
            i0, i1, depth, step, flag = st_i0[top], st_i1[top], st_depth[top], st_step[top], st_flag[top]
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
                _solve_at(cp, w, knots, degree, um, u_via, via_joints, g, branch, limits, tol, pose, scratch,
                          praw[P + j])
                pu[P + j] = um
                px[P + j, 0], px[P + j, 1], px[P + j, 2] = pose[0], pose[1], pose[2]
                pside[P + j] = AUTO
            first = P
            P += pieces
            for j in range(pieces, -1, -1):  # sub-intervals, pushed last first
                a = i0 if j == 0 else first + j - 1
                b = i1 if j == pieces else first + j
                f, st = _ambiguous(pu[a], pu[b], praw[a], praw[b], pside[a], pside[b], max_step, tol, min_du,
                                   p0, p1, eq)
                st_i0[top], st_i1[top], st_depth[top], st_step[top], st_flag[top] = a, b, depth + 1, st, f
                top += 1
    raw = np.empty((count, 6))
    for r in range(count):
        i = order[r]
        U[r] = pu[i]
        raw[r] = praw[i]
        X[r] = px[i]
        side_row[r] = pside[i]
        sample_row[r] = psample[i]
    _chain(raw, side_row, count, tol, Q)
    return count


@njit(cache=True, nogil=True, error_model="numpy")
def _path(b, cps, ws, knots, degree, grid_u, grid_side, grid_sample, u_via, via_joints, g, branch, limits, tol,
          max_step, max_rounds, min_du, margin, golden_iterations, self_motion_tol, rot, trans, flange, pos_tol,
          rot_tol, cap, U, Q, X, SM, count, sample_index, within, max_jump, sample_poses, passed):
    """Path b of :func:`track_paths` (arguments and outputs as there)."""
    dof = rot.shape[0]
    side_row = np.empty(cap, dtype=np.int64)
    sample_row = np.empty(cap, dtype=np.bool_)
    c = _track_row(cps[b], ws[b], knots, degree, grid_u, grid_side, grid_sample, u_via, via_joints, g, branch,
                   limits, tol, max_step, max_rounds, min_du, cap, U[b], Q[b], X[b], side_row, sample_row,
                   sample_poses[b])
    count[b] = c
    if c < 0:
        return
    q = Q[b]
    for k in range(c - 1):  # self-motions, on the chained joints
        wrist = 0.0
        for j in range(6):
            wrist = max(wrist, abs(q[k + 1, j] - q[k, j]))
        SM[b, k] = U[b, k + 1] - U[b, k] == 0 and wrist > self_motion_tol
    lo, hi = np.empty(6), np.empty(6)
    _extremes(q, U[b], c, cps[b], ws[b], knots, degree, u_via, via_joints, g, branch, limits, tol, margin,
              golden_iterations, lo, hi)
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
        if SM[b, k]:
            continue
        for j in range(6):
            jump = max(jump, abs(q[k + 1, j] - q[k, j]))
    max_jump[b] = jump
    R = np.empty((dof + 1, 3, 3))
    p = np.empty((dof + 1, 3))
    T = np.empty((4, 4))
    Rt = np.empty((3, 3))
    s = 0
    for k in range(c):
        if not sample_row[k]:
            continue
        sample_index[b, s] = k
        frames(rot, trans, q[k], R, p)
        flange_pose(R, p, flange, T)
        pose = sample_poses[b, s]
        quaternion_matrix(pose[3], pose[4], pose[5], pose[6], Rt)
        pe = 0.0
        for a in range(3):
            pe += (pose[a] - T[a, 3]) ** 2
        fro = 0.0
        for a in range(3):
            for e in range(3):
                fro += (Rt[a, e] - T[a, e]) ** 2
        # |R_t - R|_F = 2 sqrt(2) sin(theta / 2)
        angle = 2.0 * math.asin(min(math.sqrt(fro) / (2.0 * math.sqrt(2.0)), 1.0))
        # clear of the tolerances by far more than the two FKs' rounding
        passed[b, s] = math.sqrt(pe) <= 0.5 * pos_tol - 1e-12 and angle <= 0.5 * rot_tol - 1e-12
        s += 1


@njit(cache=True, nogil=True, error_model="numpy")
def _outputs(Bn, grid_sample, cap):
    """The output arrays of :func:`track_paths`."""
    n = 0
    for i in range(grid_sample.shape[0]):
        n += 1 if grid_sample[i] else 0
    return (np.empty((Bn, cap)), np.empty((Bn, cap, 6)), np.empty((Bn, cap, 3)),
            np.zeros((Bn, max(cap - 1, 0)), dtype=np.bool_), np.empty(Bn, dtype=np.int64),
            np.empty((Bn, n), dtype=np.int64), np.empty(Bn, dtype=np.bool_), np.empty(Bn), np.empty((Bn, n, 7)),
            np.zeros((Bn, n), dtype=np.bool_))


@njit(cache=True, parallel=True, error_model="numpy")
def track_paths(cps, ws, knots, degree, grid_u, grid_side, grid_sample, u_via, via_joints, g, branch, limits, tol,
                max_step, max_rounds, min_du, margin, golden_iterations, self_motion_tol, rot, trans, flange,
                pos_tol, rot_tol, cap):
    """The refined joint paths of B curves, rows of capacity ``cap``.

    Args:
        cps: (B, m, 7) control points; ws: (B, m) weights; knots: (m + degree + 1,); degree: p.
        grid_u, grid_side (int64), grid_sample (bool): (n0,) the tracking grid
            (:class:`~nurbs_env.joint_path.TrackingGrid`).
        u_via: (K,), via_joints: (K, 6) [rad]: the references of the closed form's free angles.
        g: (15,) closed-form geometry; branch: 0..7 or -1 (nearest within ``limits`` (2, 6) [rad]).
        tol: the singular band; max_step [rad], max_rounds, min_du: the refinement's bounds.
        margin, golden_iterations: of the continuous extremes; self_motion_tol [rad].
        rot, trans, flange: the arm (:func:`~nurbs_env.kernels.forward_kinematics.arm_constants`).
        pos_tol [m], rot_tol [rad]: of the iterative IK's test at iteration 0.
        cap: points per row at most.

    Returns:
        U (B, cap), Q (B, cap, 6) wrapped into the ranges, X (B, cap, 3), self_motion (B, cap - 1) bool,
        count (B,) (-1: the row needs more than ``cap``), sample_index (B, n), within (B,) bool, max_jump (B,),
        sample_poses (B, n, 7), passed (B, n) bool: the samples' error at the tracked joints is within half the
        IK's tolerances (less 1e-12), so the iterative IK stops at iteration 0 there whatever the rounding.
    """
    Bn = cps.shape[0]
    U, Q, X, SM, count, sample_index, within, max_jump, sample_poses, passed = _outputs(Bn, grid_sample, cap)
    for b in prange(Bn):
        _path(b, cps, ws, knots, degree, grid_u, grid_side, grid_sample, u_via, via_joints, g, branch, limits, tol,
              max_step, max_rounds, min_du, margin, golden_iterations, self_motion_tol, rot, trans, flange, pos_tol,
              rot_tol, cap, U, Q, X, SM, count, sample_index, within, max_jump, sample_poses, passed)
    return U, Q, X, SM, count, sample_index, within, max_jump, sample_poses, passed


@njit(cache=True, error_model="numpy")
def pad_rows(U, Q, X, SM, count, width):
    """The rows cut to ``width`` points, each padded with its last point: U (B, width), Q (B, width, 6),
    X (B, width, 3), self_motion (B, width - 1)."""
    Bn = U.shape[0]
    u = np.empty((Bn, width))
    q = np.empty((Bn, width, Q.shape[2]))
    x = np.empty((Bn, width, 3))
    sm = np.zeros((Bn, width - 1), dtype=np.bool_)
    for b in range(Bn):
        c = count[b]
        for k in range(width):
            src = min(k, c - 1)
            u[b, k] = U[b, src]
            q[b, k] = Q[b, src]
            x[b, k] = X[b, src]
            if k < c - 1:
                sm[b, k] = SM[b, k]
    return u, q, x, sm


@njit(cache=True, parallel=True, error_model="numpy")
def solve_on_curves(cps, ws, knots, degree, rows, u, near, u_via, via_joints, g, branch, limits, tol):
    """(K, 6) [rad]: the closed form at the curves' poses ``(rows[k], u[k])``, each the equivalent (wrist flip,
    2 pi turns) nearest ``near[k]``: :meth:`nurbs_env.problem.PathProblem.curve_solver` as one kernel.

    Args:
        cps: (B, m, 7), ws: (B, m), knots, degree: the curves. rows: (K,) int64, u: (K,), near: (K, 6).
        u_via, via_joints, g, branch, limits, tol: as :func:`track_paths`.
    """
    K = rows.shape[0]
    out = np.empty((K, 6))
    for k in prange(K):
        pose = np.empty(7)
        scratch = np.empty((4, max(6, degree + 1)))
        q = np.empty(6)
        r = rows[k]
        _solve_at(cps[r], ws[r], knots, degree, u[k], u_via, via_joints, g, branch, limits, tol, pose, scratch, q)
        _nearest_equivalent(near[k], q, out[k])
    return out
