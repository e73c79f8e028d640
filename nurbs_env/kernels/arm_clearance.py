"""The arm's certified clearance to vertical cylinders, as numba kernels (one compiled loop per path).

The compiled counterpart of :meth:`nurbs_env.collision.ArmObstacleModel.motion_clearance` and of
:func:`nurbs_env.collision.samples_in_collision`: the same closed-form segment distance with the same
bisection where it is not exact, the same pruning of far capsule-cylinder pairs, and the same
level-by-level Lipschitz bisection of each motion, with the same flags (the decisions of a level use the
path's least clearance found before it, as the batched torch code does). The joint origins come from
:func:`~nurbs_env.kernels.forward_kinematics.frames` (equal to ``Robot.joint_origins`` to 1e-13 m), so the
results equal the torch path's to that order.

Obstacles are passed centred: rows ``(x0, y0, zc, r, hz)`` with ``zc = (z_min + z_max) / 2`` and
``hz = (z_max - z_min) / 2`` [m], computed as the torch code computes them.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from .forward_kinematics import frames

__all__ = ["motion_clearance", "samples_in_collision"]

_TINY = 2.2250738585072014e-308  # torch.finfo(float64).tiny: the clamp of the 2-norm
_DELTA = math.sqrt(_TINY)  # tie-break of the bisection's subgradient (collision._bisect)
_INF = math.inf
_FLAT = 1e-12  # collision._FLAT


@njit(cache=True, nogil=True, error_model="numpy")
def _norm2(x, y):
    v = x * x + y * y
    return math.sqrt(v if v > _TINY else _TINY)


@njit(cache=True, nogil=True, error_model="numpy")
def _sdf(px, py, pz, r, hz):
    """Signed distance of a point relative to a cylinder's centre (collision._sdf)."""
    radial = _norm2(px, py) - r
    axial = abs(pz) - hz
    inside = max(radial, axial)
    if inside > 0.0:
        inside = 0.0
    return inside + _norm2(max(radial, 0.0), max(axial, 0.0))


@njit(cache=True, nogil=True, error_model="numpy")
def _bisect(ax, ay, az, dx, dy, dz, r, hz, iterations):
    """Minimiser in [0, 1] of the signed distance along a + t d (collision._bisect, one pair)."""
    k0 = ax * dx + ay * dy
    k1 = dx * dx + dy * dy
    t = 0.5
    h = 0.5
    for _ in range(iterations):
        qx = ax + t * dx
        qy = ay + t * dy
        z = az + t * dz
        rho = math.sqrt(qx * qx + qy * qy)
        kk = k0 + t * k1
        radial = rho - r
        axial = abs(z) - hz
        g = (max(radial - min(axial, 0.0), 0.0) + _DELTA) * kk
        ca = max(axial - min(radial, 0.0), 0.0)
        if rho == 0.0:
            rho = 1.0
        g = np.sign(g + np.sign(z) * dz * rho * ca)
        h *= 0.5
        t = t - h * g
    return t


@njit(cache=True, nogil=True, error_model="numpy")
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


@njit(cache=True, nogil=True, error_model="numpy")
def _origins(rot, trans, q, R, p):
    frames(rot, trans, q, R, p)


@njit(cache=True, nogil=True, error_model="numpy")
def _reach(p, links, obst, radius, end_point):
    """Least upper bound over obstacles of a configuration's clearance from the closed form alone (the
    torch code's pruning threshold), joint origins p (k+1, 3)."""
    L = links.shape[0]
    M = obst.shape[0]
    k = p.shape[0] - 1
    best = _INF
    for o in range(M):
        x0, y0, zc, r, hz = obst[o, 0], obst[o, 1], obst[o, 2], obst[o, 3], obst[o, 4]
        if L > 0:
            up = _INF
            for li in range(L):
                i = links[li]
                ax, ay, az = p[i, 0] - x0, p[i, 1] - y0, p[i, 2] - zc
                dx, dy, dz = p[i + 1, 0] - p[i, 0], p[i + 1, 1] - p[i, 1], p[i + 1, 2] - p[i, 2]
                _, u, _ = _closed_form(ax, ay, az, dx, dy, dz, r, hz)
                up = min(up, u)
            best = min(best, up - radius)
        if end_point or L == 0:
            best = min(best, _sdf(p[k, 0] - x0, p[k, 1] - y0, p[k, 2] - zc, r, hz))
    return best


@njit(cache=True, nogil=True, error_model="numpy")
def _bounds(p, links, obst, radius, end_point, iterations, below):
    """(lower, upper) of a configuration's clearance, exact where the lower bound is below ``below``
    (ArmObstacleModel._bounds then the minimum over obstacles), joint origins p (k+1, 3)."""
    L = links.shape[0]
    M = obst.shape[0]
    k = p.shape[0] - 1
    lo_all = _INF
    up_all = _INF
    cut = below + radius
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
                if not exact and lo < cut:
                    tb = _bisect(ax, ay, az, dx, dy, dz, r, hz, iterations)
                    at = min(_sdf(ax + tb * dx, ay + tb * dy, az + tb * dz, r, hz),
                             min(_sdf(ax, ay, az, r, hz), _sdf(ax + dx, ay + dy, az + dz, r, hz)))
                    lo = at
                    up = at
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
    return lo_all, up_all


@njit(cache=True, nogil=True, error_model="numpy")
def _flag(low, high, found_k, best, tol, graze):
    gap = high - low
    open_sign = (low < 0.0) and (found_k >= 0.0) and (gap > graze)
    open_min = (low < best - tol) and (gap > tol)
    return open_sign or open_min


@njit(cache=True, nogil=True, error_model="numpy")
def _one_path(rot, trans, links, reach, obst, radius, end_point, tol, graze, iterations, max_depth,
              q, points, segments):
    """Certified clearance of one joint path q (m, k): points (m,) and segments (m-1,) written, returns the
    configurations checked."""
    m, k = q.shape
    R = np.empty((k + 1, 3, 3))
    p = np.empty((k + 1, 3))
    origins = np.empty((m, k + 1, 3))
    upper = np.empty(m)
    lower = points
    # the pruning threshold: the path's least closed-form upper bound, at least 0
    thr = _INF
    for j in range(m):
        _origins(rot, trans, q[j], R, origins[j])
        thr = min(thr, _reach(origins[j], links, obst, radius, end_point))
    thr = max(thr, 0.0)
    for j in range(m):
        lower[j], upper[j] = _bounds(origins[j], links, obst, radius, end_point, iterations, thr)
    count = m
    F = m - 1
    lip = np.empty(F)
    found = np.empty(F)
    best = _INF
    for j in range(m):
        best = min(best, upper[j])
    # the open stretches: motion, start, bounds at both ends
    cap = max(F, 16)
    s_k = np.empty(cap, np.int64)
    s_t = np.empty(cap)
    s_la = np.empty(cap)
    s_lb = np.empty(cap)
    s_ha = np.empty(cap)
    s_hb = np.empty(cap)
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
        if _flag(low, high, found[f], best, tol, graze):
            segments[f] = _INF
            s_k[S], s_t[S], s_la[S], s_lb[S], s_ha[S], s_hb[S] = f, 0.0, la, lb, ha, hb
            S += 1
        else:
            segments[f] = low
    width = 1.0
    qm = np.empty(k)
    for depth in range(1, max_depth + 1):
        if S == 0:
            break
        width *= 0.5
        below = max(best, 0.0)  # the level's threshold: the least clearance found before it
        lo_m = np.empty(S)
        hi_m = np.empty(S)
        for s in range(S):
            f = s_k[s]
            tm = s_t[s] + width
            for j in range(k):
                qm[j] = q[f, j] + tm * (q[f + 1, j] - q[f, j])
            _origins(rot, trans, qm, R, p)
            lo_m[s], hi_m[s] = _bounds(p, links, obst, radius, end_point, iterations, below)
        for s in range(S):
            f = s_k[s]
            found[f] = min(found[f], hi_m[s])
            best = min(best, hi_m[s])
        count += S
        n_k = np.empty(2 * S, np.int64)
        n_t = np.empty(2 * S)
        n_la = np.empty(2 * S)
        n_lb = np.empty(2 * S)
        n_ha = np.empty(2 * S)
        n_hb = np.empty(2 * S)
        N = 0
        for s in range(S):
            f = s_k[s]
            w = lip[f] * width
            for side in range(2):
                if side == 0:
                    t0, la, lb, ha, hb = s_t[s], s_la[s], lo_m[s], s_ha[s], hi_m[s]
                else:
                    t0, la, lb, ha, hb = s_t[s] + width, lo_m[s], s_lb[s], hi_m[s], s_hb[s]
                low = min((la + lb - w) / 2, min(la, lb))
                high = min(ha, hb)
                if depth < max_depth and _flag(low, high, found[f], best, tol, graze):
                    n_k[N], n_t[N], n_la[N], n_lb[N], n_ha[N], n_hb[N] = f, t0, la, lb, ha, hb
                    N += 1
                else:
                    segments[f] = min(segments[f], low)
        s_k, s_t, s_la, s_lb, s_ha, s_hb = n_k, n_t, n_la, n_lb, n_ha, n_hb
        S = N
    return count


@njit(cache=True, parallel=True, error_model="numpy")
def motion_clearance(rot, trans, links, reach, obst, obst_count, radius, end_point, tol, graze, iterations, max_depth,
                     joints, scenario, points, segments, counts):
    """ArmObstacleModel.motion_clearance of B paths, in place, each among its own scenario's obstacles.

    Args:
        rot (k, 3, 3), trans (k, 3): the chain's fixed parts (``arm_constants``); links (L,) int64; reach (k,)
        [m]; obst (S, M, 5) centred cylinders per scenario, row s valid up to ``obst_count[s]`` (S,) int64 (a
        scenario table: S = 1 for one scenario); radius [m]; end_point bool; tol, graze [m]; iterations, max_depth.
        joints: (B, m, k) [rad] (the chain's joints only), m >= 2. scenario: (B,) int64 each path's table row.
        points (B, m), segments (B, m-1), counts (B,) int64: out.
    """
    B = joints.shape[0]
    for b in prange(B):
        s = scenario[b]
        counts[b] = _one_path(rot, trans, links, reach, obst[s, : obst_count[s]], radius, end_point, tol, graze,
                              iterations, max_depth, joints[b], points[b], segments[b])


@njit(cache=True, parallel=True, error_model="numpy")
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
