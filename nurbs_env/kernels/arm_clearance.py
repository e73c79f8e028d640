"""The arm's certified clearance to vertical cylinders, as numba kernels (one compiled loop per path).

The compiled counterpart of :meth:`nurbs_env.collision.ArmObstacleModel.motion_clearance` and of
:func:`nurbs_env.collision.samples_in_collision`: the same closed-form segment distance with the same
bisection where it is not exact, the same pruning of far capsule-cylinder pairs, and the same
level-by-level Lipschitz bisection of each motion, with the same flags (the decisions of a level use the
path's least clearance found before it, as the batched torch code does). The joint origins are those of
:func:`~nurbs_env.kernels.forward_kinematics.frames` (the same operations; equal to ``Robot.joint_origins`` to
1e-13 m), so the results equal the torch path's to that order.

:func:`curve_collisions` is the whole collision stage of :meth:`nurbs_env.problem.PathProblem.collisions` in one
call: per path the motion clearance above, then the chord refinement of
:meth:`~nurbs_env.collision.ArmObstacleModel.curve_clearance` (the curve's closed-form IK solved in the loop by
:mod:`nurbs_env.kernels.joint_tracking`'s per-point functions, the rounds' decisions taken as the batched torch code
takes them), the per-sample verdicts, the count k and the clearance. Per-scenario data come as tables with a leading
scenario axis S (obstacles padded, with a count per scenario) and ``scenario (B,)``, so that a batch may mix
scenarios. Pair distances use the closed form where it is exact and the bisection elsewhere
(:func:`nurbs_env.collision.segment_cylinder_distance`), only where the pair could decide something; the
bisections a level (or the second pass) needs run together, their steps interleaved (:func:`_bisect_many`).

A random scenario's colliding path costs several times paper-obstacle's: its collisions are shallow and its
refined motions long, so most of the stretches the two certificates halve are halved for the path's minimum (the
depth search to :meth:`~nurbs_env.collision.ArmObstacleModel.accuracy`), not for its sign, and the curve
refinement inserts more IK solves. ``nurbs-env bench env --stages`` prints the stage's work per row
(configurations checked, colliding rows, their mean depth); per-part figures are in the documentation's page
``docs/benchmarks.md``, section "Kernel profiles".
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import prange

from ._presets import batch_kernel, helper, row_kernel, scratch_kernel
from .joint_tracking import Curve, CurveIK, _nearest_equivalent, _solve_at
from .structures import (
    ArmModel, Chord, ClosedForm, CollisionOutputs, CollisionPaths, Curves, CylinderTables, MotionOutputs,
    ReferenceTables,
)
from .wrist_ik import nearest_work

__all__ = ["curve_collisions", "motion_clearance", "samples_in_collision"]

_TINY = 2.2250738585072014e-308  # torch.finfo(float64).tiny: the clamp of the 2-norm
_DELTA = math.sqrt(_TINY)  # tie-break of the bisection's subgradient (collision._bisect)
_INF = math.inf
_FLAT = 1e-12  # collision._FLAT
_CHUNKS = 64  # chunks of paths of the parallel loops (at most), each with its work arrays allocated once


class Obstacles(NamedTuple):
    """One scenario's obstacles (a row of :class:`~nurbs_env.kernels.structures.CylinderTables`)."""

    cylinders: np.ndarray  #: (M, 5) [m] centred cylinders (x0, y0, zc, r, hz)
    radius: float  #: [m] the links' radius


class PathRow(NamedTuple):
    """One path of :func:`curve_collisions` (its clearances written in place)."""

    joints: np.ndarray  #: (m, 6) [rad] the refined joint path
    u: np.ndarray  #: (m,) its curve parameters
    count: int  #: points before the padding
    points: np.ndarray  #: (m,) [m] each configuration's clearance (the motion clearance's, read)
    segments: np.ndarray  #: (m - 1,) [m] each motion's lower bound (refined in place)


class BoundsWork(NamedTuple):
    """The work arrays of :func:`_bounds_many` for n configurations among L links and M obstacles
    (:func:`_bounds_work`)."""

    cm: np.ndarray  #: (2, n, M) [m] per configuration and obstacle: the lower, the upper bound
    pair: np.ndarray  #: (P, 10) per bisected pair: ax, ay, az, dx, dy, dz, r, hz, k0, k1 (P = max(1, n L M))
    where: np.ndarray  #: (P, 2) int64 its configuration and obstacle
    t: np.ndarray  #: (P,) the bisections' minimisers


class PathWork(NamedTuple):
    """The work arrays of :func:`_one_path` for paths of up to m configurations of k joints and ``cap`` open
    stretches (:func:`_workspace`; the stretches' arrays are grown locally when more are needed)."""

    origins: np.ndarray  #: (m, k + 1, 3) [m] each configuration's joint origins
    cfg: np.ndarray  #: (3, m) per configuration the upper bound, per motion the Lipschitz bound and least found
    fb: np.ndarray  #: (12, cap) the stretches (two generations of start and bounds at both ends; 10, 11: results)
    ib: np.ndarray  #: (2, cap) int64 each stretch's motion (two generations)
    qm: np.ndarray  #: (1, k) [rad] a stretch's midpoint
    mids: np.ndarray  #: (cap, k + 1, 3) [m] the stretches' midpoints' origins
    sel: np.ndarray  #: (max(m, cap),) int64 the configurations to bisect
    bw: BoundsWork  #: for max(m, cap) configurations


@helper
def _norm2(x, y):
    v = x * x + y * y
    return math.sqrt(v if v > _TINY else _TINY)


@helper
def _sdf(px, py, pz, r, hz):
    """Signed distance of a point relative to a cylinder's centre (collision._sdf)."""
    radial = _norm2(px, py) - r
    axial = abs(pz) - hz
    inside = max(radial, axial)
    if inside > 0.0:
        inside = 0.0
    return inside + _norm2(max(radial, 0.0), max(axial, 0.0))


@helper
def _closed_form(ax, ay, az, dx, dy, dz, r, hz):
    """(exact, upper, lower) of one segment and cylinder (collision._closed_form)."""
    k1 = dx * dx + dy * dy
    t = -((ax * dx + ay * dy) / k1)
    if t != t:
        t = 0.0
    t = min(max(t, 0.0), 1.0)
    radial = _norm2(ax + t * dx, ay + t * dy) - r
    bz = az + dz
    axial_min = max(min(az, bz), 0.0) - min(max(az, bz), 0.0) - hz
    vertical = k1 <= _FLAT * _FLAT
    axial = axial_min if vertical else abs(az + t * dz) - hz
    inside = max(radial, axial)
    if inside > 0.0:
        inside = 0.0
    upper = inside + _norm2(max(radial, 0.0), max(axial, 0.0))
    exact = ((axial <= 0.0) and (axial <= radial)) or vertical or (abs(dz) <= _FLAT)
    lower = upper if exact else max(radial, axial_min)
    return exact, upper, lower


@scratch_kernel
def _origins(rot, trans, configs, i, origins, slot):
    """The joint origins ``origins[slot]`` (k+1, 3) of configuration ``configs[i]`` (k,) [rad] (configs (n, k),
    origins (N, k+1, 3)): :func:`nurbs_env.kernels.forward_kinematics.frames`'s (the same operations in the same
    order, so the same bits), with the rotations kept in registers. Joint j's origin does not depend on q[j], so
    the last joint's rotation is not computed (its angle moves no origin). Rows are addressed by index, not
    passed as views: a view costs its caller two reference counts."""
    q, p = configs[i], origins[slot]
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0
    px, py, pz = 0.0, 0.0, 0.0
    p[0, 0], p[0, 1], p[0, 2] = 0.0, 0.0, 0.0
    n = q.shape[0]
    for j in range(n):
        t0, t1, t2 = trans[j, 0], trans[j, 1], trans[j, 2]
        px = px + r00 * t0 + r01 * t1 + r02 * t2
        py = py + r10 * t0 + r11 * t1 + r12 * t2
        pz = pz + r20 * t0 + r21 * t1 + r22 * t2
        p[j + 1, 0], p[j + 1, 1], p[j + 1, 2] = px, py, pz
        if j == n - 1:
            break
        c = np.cos(q[j])
        s = np.sin(q[j])
        f = rot[j]
        m00 = 0.0 + r00 * f[0, 0] + r01 * f[1, 0] + r02 * f[2, 0]
        m01 = 0.0 + r00 * f[0, 1] + r01 * f[1, 1] + r02 * f[2, 1]
        m02 = 0.0 + r00 * f[0, 2] + r01 * f[1, 2] + r02 * f[2, 2]
        m10 = 0.0 + r10 * f[0, 0] + r11 * f[1, 0] + r12 * f[2, 0]
        m11 = 0.0 + r10 * f[0, 1] + r11 * f[1, 1] + r12 * f[2, 1]
        m12 = 0.0 + r10 * f[0, 2] + r11 * f[1, 2] + r12 * f[2, 2]
        m20 = 0.0 + r20 * f[0, 0] + r21 * f[1, 0] + r22 * f[2, 0]
        m21 = 0.0 + r20 * f[0, 1] + r21 * f[1, 1] + r22 * f[2, 1]
        m22 = 0.0 + r20 * f[0, 2] + r21 * f[1, 2] + r22 * f[2, 2]
        r00, r01, r02 = c * m00 + s * m01, -s * m00 + c * m01, m02
        r10, r11, r12 = c * m10 + s * m11, -s * m10 + c * m11, m12
        r20, r21, r22 = c * m20 + s * m21, -s * m20 + c * m21, m22


@scratch_kernel
def _bounds(origins, j, model, obstacles):
    """(lower, upper, open) of a configuration's clearance by the closed form alone (ArmObstacleModel._bounds with
    nothing bisected, then the minimum over obstacles), joint origins ``origins[j]`` (k+1, 3): ``upper`` is the
    torch code's pruning threshold's term, ``open`` the least lower bound of a pair the closed form does not decide (+inf:
    none); model: :class:`~nurbs_env.kernels.structures.ArmModel`, obstacles: :class:`Obstacles`.
    :func:`_bounds_many` gives the bounds exact below a threshold."""
    links, end_point, obst, radius = model.links, model.end_point, obstacles.cylinders, obstacles.radius
    p = origins[j]
    L = links.shape[0]
    M = obst.shape[0]
    k = p.shape[0] - 1
    lo_all = _INF
    up_all = _INF
    open_lo = _INF
    for o in range(M):
        x0, y0, zc, r, hz = obst[o, 0], obst[o, 1], obst[o, 2], obst[o, 3], obst[o, 4]
        lo_o = _INF
        up_o = _INF
        if L > 0:
            for li in range(L):
                i = links[li]
                ax, ay, az = p[i, 0] - x0, p[i, 1] - y0, p[i, 2] - zc
                dx, dy, dz = p[i + 1, 0] - p[i, 0], p[i + 1, 1] - p[i, 1], p[i + 1, 2] - p[i, 2]
                exact, up, lo = _closed_form(ax, ay, az, dx, dy, dz, r, hz)
                open_lo = min(open_lo, _INF if exact else lo)
                lo_o = min(lo_o, lo)
                up_o = min(up_o, up)
            lo_o -= radius
            up_o -= radius
        if end_point or L == 0:
            e = _sdf(p[k, 0] - x0, p[k, 1] - y0, p[k, 2] - zc, r, hz)
            lo_o = min(lo_o, e)
            up_o = min(up_o, e)
        lo_all = min(lo_all, lo_o)
        up_all = min(up_all, up_o)
    return lo_all, up_all, open_lo


@scratch_kernel
def _bisect_many(pair, n, iterations, t):
    """Minimisers in [0, 1] of the signed distance along a + t d of n pairs (collision._bisect), t (>= n,) out;
    pair (>= n, 10): ax, ay, az, dx, dy, dz, r, hz, k0 = ax dx + ay dy, k1 = dx^2 + dy^2. Each pair takes the
    torch code's steps; the pairs' independent steps interleave, where one bisection alone waits on each step's
    square root."""
    for i in range(n):
        t[i] = 0.5
    h = 0.5
    for _ in range(iterations):
        h *= 0.5
        for i in range(n):
            ax, ay, az, dx, dy, dz, r, hz = (pair[i, 0], pair[i, 1], pair[i, 2], pair[i, 3], pair[i, 4], pair[i, 5],
                                             pair[i, 6], pair[i, 7])
            ti = t[i]
            qx = ax + ti * dx
            qy = ay + ti * dy
            z = az + ti * dz
            rho = math.sqrt(qx * qx + qy * qy)
            kk = pair[i, 8] + ti * pair[i, 9]
            radial = rho - r
            axial = abs(z) - hz
            g = (max(radial - min(axial, 0.0), 0.0) + _DELTA) * kk
            ca = max(axial - min(radial, 0.0), 0.0)
            if rho == 0.0:
                rho = 1.0
            g = np.sign(g + np.sign(z) * dz * rho * ca)
            t[i] = ti - h * g


@row_kernel
def _bounds_work(n, L, M):
    """The :class:`BoundsWork` of :func:`_bounds_many` for n configurations among L links and M obstacles."""
    P = max(1, n * L * M)
    return BoundsWork(np.empty((2, n, M)), np.empty((P, 10)), np.empty((P, 2), np.int64), np.empty(P))


@scratch_kernel
def _bounds_many(pts, sel, n, model, obstacles, below, lo_out, up_out, bw):
    """:func:`_bounds` (lower, upper; exact below ``below``) of the n configurations ``pts[sel[i]]`` (joint origins
    (k+1, 3) each) into lo_out[i], up_out[i], the bisections of all of them run together (:func:`_bisect_many`).
    The same values as n calls of :func:`_bounds`. ``bw``: :func:`_bounds_work` for at least n configurations."""
    links, end_point, iterations = model.links, model.end_point, model.iterations
    obst, radius = obstacles.cylinders, obstacles.radius
    L = links.shape[0]
    M = obst.shape[0]
    cm, pair, where, tb = bw.cm, bw.pair, bw.where, bw.t
    lo, up = cm[0], cm[1]
    cut = below + radius
    P = 0
    for i in range(n):
        p = pts[sel[i]]
        for o in range(M):
            x0, y0, zc, r, hz = obst[o, 0], obst[o, 1], obst[o, 2], obst[o, 3], obst[o, 4]
            lo_o = _INF
            up_o = _INF
            for li in range(L):
                j = links[li]
                ax, ay, az = p[j, 0] - x0, p[j, 1] - y0, p[j, 2] - zc
                dx, dy, dz = p[j + 1, 0] - p[j, 0], p[j + 1, 1] - p[j, 1], p[j + 1, 2] - p[j, 2]
                exact, u, l = _closed_form(ax, ay, az, dx, dy, dz, r, hz)
                if not exact and l < cut:
                    pair[P, 0], pair[P, 1], pair[P, 2], pair[P, 3] = ax, ay, az, dx
                    pair[P, 4], pair[P, 5], pair[P, 6], pair[P, 7] = dy, dz, r, hz
                    pair[P, 8], pair[P, 9] = ax * dx + ay * dy, dx * dx + dy * dy  # _bisect's k0, k1
                    where[P, 0], where[P, 1] = i, o
                    P += 1
                else:
                    lo_o = min(lo_o, l)
                    up_o = min(up_o, u)
            lo[i, o] = lo_o
            up[i, o] = up_o
    if P > 0:
        _bisect_many(pair, P, iterations, tb)
        for e in range(P):
            ax, ay, az, dx, dy, dz, r, hz = (pair[e, 0], pair[e, 1], pair[e, 2], pair[e, 3], pair[e, 4], pair[e, 5],
                                             pair[e, 6], pair[e, 7])
            t = tb[e]
            at = min(_sdf(ax + t * dx, ay + t * dy, az + t * dz, r, hz),
                     min(_sdf(ax, ay, az, r, hz), _sdf(ax + dx, ay + dy, az + dz, r, hz)))
            i, o = where[e, 0], where[e, 1]
            lo[i, o] = min(lo[i, o], at)
            up[i, o] = min(up[i, o], at)
    for i in range(n):
        p = pts[sel[i]]
        k = p.shape[0] - 1
        lo_all = _INF
        up_all = _INF
        for o in range(M):
            lo_o = lo[i, o]
            up_o = up[i, o]
            if L > 0:
                lo_o -= radius
                up_o -= radius
            if end_point or L == 0:
                e = _sdf(p[k, 0] - obst[o, 0], p[k, 1] - obst[o, 1], p[k, 2] - obst[o, 2], obst[o, 3], obst[o, 4])
                lo_o = min(lo_o, e)
                up_o = min(up_o, e)
            lo_all = min(lo_all, lo_o)
            up_all = min(up_all, up_o)
        lo_out[i] = lo_all
        up_out[i] = up_all


@scratch_kernel
def _repeats(q, j):
    """Whether configuration q[j] equals q[j - 1] (q (m, k); False for j = 0)."""
    if j == 0:
        return False
    for i in range(q.shape[1]):
        if q[j, i] != q[j - 1, i]:
            return False
    return True


@helper
def _tol(best, tol, rtol):
    """The accuracy [m] of a path's minimum whose least clearance found is ``best`` (ArmObstacleModel.accuracy):
    ``tol``, or ``rtol`` times the depth where that is larger."""
    return max(tol, best * -rtol)


@helper
def _flag(low, high, found_k, best, tol, graze):
    gap = high - low
    open_sign = (low < 0.0) and (found_k >= 0.0) and (gap > graze)
    open_min = (low < best - tol) and (gap > tol)
    return open_sign or open_min


@row_kernel
def _workspace(m, k, cap, L, M):
    """The :class:`PathWork` of :func:`_one_path` for paths of up to m configurations of k joints, ``cap`` open
    stretches, L links and M obstacles."""
    c = max(m, cap)
    return PathWork(origins=np.empty((m, k + 1, 3)), cfg=np.empty((3, m)), fb=np.empty((12, cap)),
                    ib=np.empty((2, cap), np.int64), qm=np.empty((1, k)), mids=np.empty((cap, k + 1, 3)),
                    sel=np.empty(c, np.int64), bw=_bounds_work(c, L, M))


@row_kernel
def _grow(fb, ib, need):
    cap = max(need, 2 * fb.shape[1])
    nf = np.empty((fb.shape[0], cap))
    nf[:, : fb.shape[1]] = fb
    ni = np.empty((ib.shape[0], cap), np.int64)
    ni[:, : ib.shape[1]] = ib
    return nf, ni


@row_kernel
def _one_path(model, obstacles, q, known, points, segments, work):
    """Certified clearance of one joint path q (m, k) among ``obstacles`` (:class:`Obstacles`) for the arm
    ``model`` (:class:`~nurbs_env.kernels.structures.ArmModel`): points (m,) and segments (m-1,) written, returns
    the configurations checked. ``work``: :func:`_workspace` for at least m configurations. ``known`` [m]: a
    clearance already attained elsewhere on a longer path q is part of (+inf: none); the minimum search
    starts from it, so motions that cannot go below it stop at a bound (the sign search is unchanged)."""
    rot, trans, links, reach, radius = model.rot, model.trans, model.links, model.reach, obstacles.radius
    tol, rtol, graze, max_depth = model.tol, model.rtol, model.graze, model.max_depth
    m, k = q.shape
    origins, cfg, fb, ib, qm, mids, sel, bw = work.origins, work.cfg, work.fb, work.ib, work.qm, work.mids, \
        work.sel, work.bw
    upper, lip, found = cfg[0], cfg[1], cfg[2]
    lower = points
    # the pruning threshold: the path's least closed-form upper bound, at least 0; a configuration equal to the
    # one before (the rows' padding, self-motions of the wrist) is copied
    thr = _INF
    for j in range(m):
        if _repeats(q, j):
            continue
        _origins(rot, trans, q, j, origins, j)
        lower[j], upper[j], found[j] = _bounds(origins, j, model, obstacles)
        thr = min(thr, upper[j])
    thr = max(thr, 0.0)
    cut = thr + radius
    n = 0
    for j in range(m):
        if not _repeats(q, j) and found[j] < cut:  # a pair the closed form leaves open lies
            sel[n] = j  # below the threshold: bisected
            n += 1
    if n > 0:
        _bounds_many(origins, sel, n, model, obstacles, thr, fb[10], fb[11], bw)
        for i in range(n):
            lower[sel[i]], upper[sel[i]] = fb[10, i], fb[11, i]
    for j in range(1, m):
        if _repeats(q, j):
            lower[j], upper[j] = lower[j - 1], upper[j - 1]
    count = m
    F = m - 1
    best = known
    for j in range(m):
        best = min(best, upper[j])
    if fb.shape[1] < F:
        fb, ib = _grow(fb, ib, F)
        mids = np.empty((fb.shape[1], k + 1, 3))
    cur, ic = 0, 0  # the stretches' generation: rows cur .. cur+4 (start, bounds at both ends), ib[ic] (motion)
    S = 0
    for f in range(F):
        acc = 0.0
        for j in range(k):
            acc += abs(q[f + 1, j] - q[f, j]) * reach[j]
        lip[f] = acc
        la, lb, ha, hb = lower[f], lower[f + 1], upper[f], upper[f + 1]
        found[f] = min(ha, hb)
        low = min((la + lb - acc) / 2, min(la, lb))
        high = min(ha, hb)
        if _flag(low, high, found[f], best, _tol(best, tol, rtol), graze):
            segments[f] = _INF
            ib[ic, S] = f
            fb[cur, S], fb[cur + 1, S], fb[cur + 2, S], fb[cur + 3, S], fb[cur + 4, S] = 0.0, la, lb, ha, hb
            S += 1
        else:
            segments[f] = low
    width = 1.0
    for depth in range(1, max_depth + 1):
        if S == 0:
            break
        width *= 0.5
        below = max(best, 0.0)  # the level's threshold: the least clearance found before it
        if fb.shape[1] < 2 * S:
            fb, ib = _grow(fb, ib, 2 * S)
            mids = np.empty((fb.shape[1], k + 1, 3))
        if sel.shape[0] < S:
            sel = np.empty(fb.shape[1], np.int64)
            bw = _bounds_work(fb.shape[1], links.shape[0], obstacles.cylinders.shape[0])
        for s in range(S):
            f = ib[ic, s]
            tm = fb[cur, s] + width
            for j in range(k):
                qm[0, j] = q[f, j] + tm * (q[f + 1, j] - q[f, j])
            _origins(rot, trans, qm, 0, mids, s)
        for s in range(S):
            sel[s] = s
        _bounds_many(mids, sel, S, model, obstacles, below, fb[10], fb[11], bw)
        for s in range(S):
            f = ib[ic, s]
            found[f] = min(found[f], fb[11, s])
            best = min(best, fb[11, s])
        count += S
        te = _tol(best, tol, rtol)
        nx, inx = 5 - cur, 1 - ic
        N = 0
        for s in range(S):
            f = ib[ic, s]
            w = lip[f] * width
            for side in range(2):
                if side == 0:
                    t0, la, lb, ha, hb = fb[cur, s], fb[cur + 1, s], fb[10, s], fb[cur + 3, s], fb[11, s]
                else:
                    t0, la, lb, ha, hb = fb[cur, s] + width, fb[10, s], fb[cur + 2, s], fb[11, s], fb[cur + 4, s]
                low = min((la + lb - w) / 2, min(la, lb))
                high = min(ha, hb)
                if depth < max_depth and _flag(low, high, found[f], best, te, graze):
                    ib[inx, N] = f
                    fb[nx, N], fb[nx + 1, N], fb[nx + 2, N], fb[nx + 3, N], fb[nx + 4, N] = t0, la, lb, ha, hb
                    N += 1
                else:
                    segments[f] = min(segments[f], low)
        cur, ic = nx, inx
        S = N
    return count


def motion_clearance(model, obstacles, joints, scenario, known, out):
    """ArmObstacleModel.motion_clearance of B paths, in place, each among its own scenario's obstacles.

    Args:
        model: the :class:`~nurbs_env.kernels.structures.ArmModel` (the chain, its capsules, the certificate's
            settings: tol [m] and rtol the accuracy of a path's minimum, :func:`_tol`).
        obstacles: the :class:`~nurbs_env.kernels.structures.CylinderTables` (a scenario table: S = 1 for one
            scenario).
        joints: (B, m, k) [rad] (the chain's joints only), m >= 2. scenario: (B,) int64 each path's table row.
        known: (B,) [m] a clearance already attained on each path's longer path (+inf: none), see _one_path.
        out: the :class:`~nurbs_env.kernels.structures.MotionOutputs` points (B, m), segments (B, m-1), counts
            (B,) int64.
    """
    return _motion_clearance(model[:], obstacles[:], joints, scenario, known, out[:])


@batch_kernel
def _motion_clearance(model_t, obstacles_t, joints, scenario, known, out_t):
    """:func:`motion_clearance`, its structures passed as plain tuples and rebuilt here by name: numba types a
    named tuple that Python passes in about 1.4 us, a plain tuple in its C dispatcher (a field costs nothing
    inside compiled code)."""
    model = ArmModel(*model_t)
    obstacles = CylinderTables(*obstacles_t)
    out = MotionOutputs(*out_t)
    B = joints.shape[0]
    m, k = joints.shape[1], joints.shape[2]
    obst, n_obst = obstacles.cylinders, obstacles.counts
    counts = out.counts  # a local array: numba's parallel loop drops a store into a field of a named tuple it captures
    C = min(B, _CHUNKS)
    for c in prange(C):
        work = _workspace(m, k, 2 * m, model.links.shape[0], obst.shape[1])  # the largest obstacle count: any path's
        for b in range(c * B // C, (c + 1) * B // C):
            s = scenario[b]
            ob = Obstacles(obst[s, : n_obst[s]], obstacles.radius[s])
            counts[b] = _one_path(model, ob, joints[b], known[b], out.points[b], out.segments[b], work)


@batch_kernel
def samples_in_collision(points, segments, sample_index, hit):
    """collision.samples_in_collision in place on hit (B, n) bool; returns the first bad row (-1: none).

    A row is bad when its sample_index does not increase strictly from 0 to at most m - 1.
    """
    B, m = points.shape
    n = sample_index.shape[1]
    bad = np.full(B, -1, np.int64)
    for b in prange(B):
        s = sample_index[b]
        ok = s[0] == 0 and s[n - 1] <= m - 1
        for i in range(1, n):
            if s[i] <= s[i - 1]:
                ok = False
        if not ok:
            bad[b] = b
            continue
        for i in range(n):
            start = s[i]
            stop = s[i + 1] if i + 1 < n else m - 1
            h = False
            for j in range(start, stop + 1):
                if points[b, j] < 0.0:
                    h = True
                    break
            if not h:
                for j in range(start, stop):
                    if segments[b, j] < 0.0:
                        h = True
                        break
            hit[b, i] = h
    for b in range(B):
        if bad[b] >= 0:
            return b
    return -1


@scratch_kernel
def _solve(curve, ik, u, near, pose, scratch, q, out):
    """out (6,): the curve's (:class:`~nurbs_env.kernels.joint_tracking.Curve`) closed-form IK
    (:class:`~nurbs_env.kernels.joint_tracking.CurveIK`) at u, the equivalent nearest ``near``
    (PathProblem.curve_solver); scratch (9, max(6, degree + 1)): the curve's basis (rows 0-2), the reference joints
    (row 3), the closed form's work (rows 4-8)."""
    _solve_at(curve, u, ik, pose, scratch[0:3], scratch[3, :6], q, nearest_work(scratch[4:9]))
    _nearest_equivalent(near, q, out)


@row_kernel
def _chord_refinement(model, chord, obstacles, curve, ik, row, work):
    """ArmObstacleModel.curve_clearance of one path (``row``: :class:`PathRow`) after its motion clearance: the
    flagged motions cut into ``chord.pieces`` in u round by round (:class:`~nurbs_env.kernels.structures.Chord`),
    in place on row.segments (m-1,); returns the configurations inserted. model: the
    :class:`~nurbs_env.kernels.structures.ArmModel`; obstacles: :class:`Obstacles`; curve, ik: the path's
    :class:`~nurbs_env.kernels.joint_tracking.Curve` and :class:`~nurbs_env.kernels.joint_tracking.CurveIK`;
    ``work``: :func:`_workspace` for ``pieces + 1`` configurations (the pieces' certificates).

    The decisions of a round use the path's least clearance found before it, as the batched torch code does
    (the pieces of a round are certified as their own short paths, their minimum search starting from that least,
    then the least is taken)."""
    q, u, count, points, segments = row.joints, row.u, row.count, row.points, row.segments
    reach, tol, rtol, graze = model.reach, model.tol, model.rtol, model.graze
    safety, pieces, max_rounds = chord.safety, chord.pieces, chord.max_rounds
    m, dof = q.shape
    k = reach.shape[0]
    P = pieces
    J = 2 * P - 1
    best = _INF
    for j in range(m):
        best = min(best, points[j])
    flagged = np.zeros(m - 1, np.bool_)
    te = _tol(best, tol, rtol)
    S = 0
    for f in range(min(count, m) - 1):
        if not u[f + 1] > u[f]:
            continue  # a self-motion at a via point or the padding: the chord is the motion
        length = 0.0
        for j in range(k):
            length += abs(q[f + 1, j] - q[f, j]) * reach[j]
        c = segments[f]
        hit = points[f] < 0.0 or points[f + 1] < 0.0
        if (abs(c) <= length and not hit) or (c - length < best - te):
            flagged[f] = True
            S += 1
    if S == 0:
        return 0
    pose = np.empty(7)
    scratch = np.empty((9, max(6, curve.degree + 1)))
    qs = np.empty(dof)
    middle = np.empty(dof)  # a point of the joint-space chord
    own = np.empty(S, np.int64)
    val = np.empty((S, 4))  # c, u0, u1, um of each open motion (or piece)
    hits = np.empty(S, np.bool_)
    Q = np.empty((S, 3, dof))  # q0, q1, q(um)
    s = 0
    for f in range(m - 1):
        if flagged[f]:
            u0, u1 = u[f], u[f + 1]
            um = 0.5 * (u0 + u1)
            own[s], val[s, 0], val[s, 1], val[s, 2], val[s, 3] = f, segments[f], u0, u1, um
            hits[s] = points[f] < 0.0 or points[f + 1] < 0.0
            for j in range(dof):
                Q[s, 0, j] = q[f, j]
                Q[s, 1, j] = q[f + 1, j]
                middle[j] = 0.5 * (q[f, j] + q[f + 1, j])
            _solve(curve, ik, um, middle, pose, scratch, qs, Q[s, 2])
            segments[f] = _INF  # rebuilt from the pieces
            s += 1
    inserted = 0
    ends = np.empty((P + 1, dof))
    u_ends = np.empty(P + 1)
    uj = np.empty(J)
    qj = np.empty((J, dof))
    p_pts = np.empty(P + 1)
    p_seg = np.empty(P)
    for depth in range(max_rounds + 1):
        split = np.zeros(S, np.bool_)
        n_split = 0
        te = _tol(best, tol, rtol)
        for s in range(S):
            dev = 0.0
            for j in range(k):
                dev += abs(Q[s, 2, j] - 0.5 * (Q[s, 0, j] + Q[s, 1, j])) * reach[j]
            dev = safety * dev
            c = val[s, 0]
            open_sign = abs(c) <= dev and not hits[s] and dev > graze
            open_min = c - dev < best - te and dev > te
            if (open_sign or open_min) and val[s, 3] > val[s, 1] and val[s, 3] < val[s, 2] and depth < max_rounds:
                split[s] = True
                n_split += 1
            else:
                segments[own[s]] = min(segments[own[s]], c)
        if n_split == 0:
            break
        N = P * n_split
        n_own = np.empty(N, np.int64)
        n_val = np.empty((N, 4))
        n_hits = np.empty(N, np.bool_)
        nQ = np.empty((N, 3, dof))
        best_round = best
        t = 0
        for s in range(S):
            if not split[s]:
                continue
            u0, u1 = val[s, 1], val[s, 2]
            for i in range(J):  # the curve at (i + 1) / 2P: odd i + 1 the pieces' midpoints, even their ends
                fr = (i + 1) / (2 * P)
                uj[i] = u0 + fr * (u1 - u0)
                if i == P - 1:
                    qj[i, :] = Q[s, 2]
                else:
                    for j in range(dof):
                        middle[j] = Q[s, 0, j] + fr * (Q[s, 1, j] - Q[s, 0, j])
                    _solve(curve, ik, uj[i], middle, pose, scratch, qs, qj[i])
            ends[0, :] = Q[s, 0]
            ends[P, :] = Q[s, 1]
            u_ends[0], u_ends[P] = u0, u1
            for p in range(1, P):
                ends[p, :] = qj[2 * p - 1]
                u_ends[p] = uj[2 * p - 1]
            inserted += _one_path(model, obstacles, ends[:, :k], best, p_pts, p_seg, work) - 2
            for p in range(P + 1):
                best_round = min(best_round, p_pts[p])
            for p in range(P):
                n_own[t] = own[s]
                n_val[t, 0], n_val[t, 1], n_val[t, 2], n_val[t, 3] = p_seg[p], u_ends[p], u_ends[p + 1], uj[2 * p]
                n_hits[t] = p_pts[p] < 0.0 or p_pts[p + 1] < 0.0
                nQ[t, 0, :] = ends[p]
                nQ[t, 1, :] = ends[p + 1]
                nQ[t, 2, :] = qj[2 * p]
                t += 1
        best = best_round
        own, val, hits, Q, S = n_own, n_val, n_hits, nQ, N
    return inserted


@scratch_kernel
def _index_ok(s, m):
    n = s.shape[0]
    if s[0] != 0 or s[n - 1] > m - 1:
        return False
    for i in range(1, n):
        if s[i] <= s[i - 1]:
            return False
    return True


@scratch_kernel
def _samples_hit(points, segments, s):
    """Samples in collision of one path (collision.samples_in_collision's rule), index s checked."""
    m = points.shape[0]
    n = s.shape[0]
    total = 0
    for i in range(n):
        start = s[i]
        stop = s[i + 1] if i + 1 < n else m - 1
        h = False
        for j in range(start, stop + 1):
            if points[j] < 0.0:
                h = True
                break
        if not h:
            for j in range(start, stop):
                if segments[j] < 0.0:
                    h = True
                    break
        if h:
            total += 1
    return total


def curve_collisions(model, chord, obstacles, scenario, curves, refs, ik, paths, out):
    """The collision stage of B paths in one call: PathProblem.collisions (motion clearance, chord refinement along
    the curves' IK, per-sample verdicts, clearance), in place; returns the first row whose sample_index is bad
    (-1: none; see :func:`samples_in_collision`).

    Args:
        model: the :class:`~nurbs_env.kernels.structures.ArmModel`, as :func:`motion_clearance`'s; shared by every
            scenario.
        chord: the :class:`~nurbs_env.kernels.structures.Chord` refinement (collision.CHORD_SAFETY,
            _CHORD_PIECES, _MAX_CHORD_ROUNDS); ``max_rounds < 0``: none (the motion is the straight chord).
        obstacles: the :class:`~nurbs_env.kernels.structures.CylinderTables` (S rows); scenario: (B,) int64 the
            scenario of each path.
        curves: the :class:`~nurbs_env.kernels.structures.Curves` (B, nc); refs: the
            :class:`~nurbs_env.kernels.structures.ReferenceTables` (S rows); ik: the
            :class:`~nurbs_env.kernels.structures.ClosedForm` (as
            :func:`nurbs_env.kernels.joint_tracking.solve_on_curves`).
        paths: the :class:`~nurbs_env.kernels.structures.CollisionPaths`: joints (B, m, 6) [rad] the refined joint
            paths, u (B, m), count (B,) int64 points before the padding, sample_index (B, n) int64.
        out: the :class:`~nurbs_env.kernels.structures.CollisionOutputs` points (B, m), segments (B, m-1), configs
            (B,) int64, hits (B,) int64, clearance (B,).
    """
    return _curve_collisions(model[:], chord[:], obstacles[:], scenario, curves[:], refs[:], ik[:], paths[:], out[:])


@batch_kernel
def _curve_collisions(model_t, chord_t, obstacles_t, scenario, curves_t, refs_t, ik_t, paths_t, out_t):
    """:func:`curve_collisions`, its structures passed as plain tuples and rebuilt here by name: numba types a
    named tuple that Python passes in about 1.4 us, a plain tuple in its C dispatcher (a field costs nothing
    inside compiled code)."""
    model = ArmModel(*model_t)
    chord = Chord(*chord_t)
    obstacles = CylinderTables(*obstacles_t)
    curves = Curves(*curves_t)
    refs = ReferenceTables(*refs_t)
    ik = ClosedForm(*ik_t)
    paths = CollisionPaths(*paths_t)
    out = CollisionOutputs(*out_t)
    joints, u, count, sample_index = paths.joints, paths.u, paths.count, paths.sample_index
    points, segments, configs, hits, clearance = out.points, out.segments, out.configs, out.hits, out.clearance
    obst, n_obst = obstacles.cylinders, obstacles.counts
    B, m = u.shape
    k = model.reach.shape[0]
    L, Mx = model.links.shape[0], obst.shape[1]
    bad = np.full(B, -1, np.int64)
    C = min(B, _CHUNKS)
    for ch in prange(C):
        work = _workspace(m, k, 2 * m, L, Mx)  # sized for the largest obstacle count: reused by the chunk's paths
        piece_work = _workspace(chord.pieces + 1, k, 64, L, Mx)
        for b in range(ch * B // C, (ch + 1) * B // C):
            if not _index_ok(sample_index[b], m):
                bad[b] = b
                continue
            sc = scenario[b]
            M = n_obst[sc]
            if M == 0:
                points[b, :] = _INF
                segments[b, :] = _INF
                configs[b] = m
                hits[b] = 0
                clearance[b] = _INF
                continue
            ob = Obstacles(obst[sc, :M], obstacles.radius[sc])
            configs[b] = _one_path(model, ob, joints[b, :, :k], _INF, points[b], segments[b], work)
            if chord.max_rounds >= 0:
                curve = Curve(curves.control_points[b], curves.weights[b], refs.knots[sc], curves.degree)
                path_ik = CurveIK(refs.u_via[sc], refs.via_joints[sc], ik.g, refs.branch[sc], ik.limits, ik.tol)
                row = PathRow(joints[b], u[b], count[b], points[b], segments[b])
                configs[b] += _chord_refinement(model, chord, ob, curve, path_ik, row, piece_work)
            hits[b] = _samples_hit(points[b], segments[b], sample_index[b])
            c = _INF
            for j in range(m):
                c = min(c, points[b, j])
            for j in range(m - 1):
                c = min(c, segments[b, j])
            clearance[b] = c
    for b in range(B):
        if bad[b] >= 0:
            return b
    return -1
