"""TOPP-RA of whole joint paths, one compiled loop per path: the CPU path of :func:`nurbs_env.time_law.topp`.

Each path (``prange`` over the batch) runs what the torch code does for all paths at once, in the same order of
floating-point operations, so that the results are the torch reference's bit for bit where no torque limit is
given (the torque rows use the inverse dynamics of :func:`inverse_dynamics`, equal to the torch RNEA to round-off):

1. the natural cubic spline q(s) with breaks (the same parallel cyclic reduction as
   :func:`nurbs_env.time_law._solve_tridiagonal`);
2. the grid: the knots, the uniform stages and the midpoints between stops, merged in the order of torch's stable
   sort (knots, then uniform points, then midpoints on ties);
3. per round: the constraint rows of every stage, the per-stage bound on x = s'^2 (the largest x at which every
   row's interval of u = s'' still meets: the minimum over row pairs, computed exactly, see :func:`_stage_bounds`),
   the backward pass of controllable sets, the forward greedy pass, s'', the times, and the largest relative
   excess of a limit inside each stage, whose stages are then split as :func:`nurbs_env.time_law.topp` splits them.

Per path the grid has its own length; :func:`topp_paths` writes it into rows of a common width and fills each row
past its end as the torch code's padding reads (s at the path's end, x = s'' = 0, times the duration).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

__all__ = ["dynamics_constants", "inverse_dynamics", "spline_second", "topp_paths"]

#: |a| below this is treated as this (the torch code's ``_TINY_ROW``).
TINY_ROW = 1e-12
#: Filter margin of the pair minimum: a pair is divided out only when gap <= best * dk * (1 + PAIR_MARGIN), which
#: keeps every pair whose rounded quotient could be below the best so far (the minimum is then the torch one's).
PAIR_MARGIN = 1e-9


def dynamics_constants(robot) -> tuple[np.ndarray, ...]:
    """(rotations (dof, 3, 3), translations (dof, 3), masses (dof,), coms (dof, 3), inertias (dof, 3, 3),
    gravity (3,)) as contiguous float64 arrays, for :func:`inverse_dynamics` (joint axes +z, as the FK kernels)."""
    from .forward_kinematics import arm_constants

    rot, trans, _ = arm_constants(robot)  # checks the axes

    def arr(t):
        return np.ascontiguousarray(t.detach().to("cpu").double().numpy())

    return rot, trans, arr(robot.masses), arr(robot.coms), arr(robot.inertias), arr(robot.gravity)


@njit(cache=True, nogil=True, error_model="numpy")
def inverse_dynamics(rot, trans, mass, com, inertia, gravity, q, qd, qdd, use_gravity, tau):
    """Joint torques (dof,) [N m] by the recursive Newton-Euler algorithm (``Robot.rnea``'s recursion, in link
    frames; :mod:`nurbs_env.robots.dynamics`) into ``tau``; gravity is included when ``use_gravity``."""
    dof = q.shape[0]
    R = np.empty((dof, 3, 3))
    F = np.empty((dof, 3))
    N = np.empty((dof, 3))
    w = np.zeros(3)
    wd = np.zeros(3)
    vd = np.zeros(3)
    if use_gravity:
        for a in range(3):
            vd[a] = -gravity[a]
    t1 = np.empty(3)
    t2 = np.empty(3)
    for j in range(dof):
        c = math.cos(q[j])
        s = math.sin(q[j])
        for a in range(3):  # R_j = A_j RotZ(q_j)
            x = rot[j, a, 0]
            y = rot[j, a, 1]
            R[j, a, 0] = x * c + y * s
            R[j, a, 1] = -x * s + y * c
            R[j, a, 2] = rot[j, a, 2]
        p = trans[j]
        # t1 = vd + wd x p + w x (w x p), then vd = R^T t1
        cx = w[1] * p[2] - w[2] * p[1]
        cy = w[2] * p[0] - w[0] * p[2]
        cz = w[0] * p[1] - w[1] * p[0]
        t1[0] = vd[0] + (wd[1] * p[2] - wd[2] * p[1]) + (w[1] * cz - w[2] * cy)
        t1[1] = vd[1] + (wd[2] * p[0] - wd[0] * p[2]) + (w[2] * cx - w[0] * cz)
        t1[2] = vd[2] + (wd[0] * p[1] - wd[1] * p[0]) + (w[0] * cy - w[1] * cx)
        for a in range(3):
            vd[a] = R[j, 0, a] * t1[0] + R[j, 1, a] * t1[1] + R[j, 2, a] * t1[2]
            t2[a] = R[j, 0, a] * w[0] + R[j, 1, a] * w[1] + R[j, 2, a] * w[2]  # w_in
        for a in range(3):
            t1[a] = R[j, 0, a] * wd[0] + R[j, 1, a] * wd[1] + R[j, 2, a] * wd[2]
        # wd = R^T wd + w_in x (qd z) + qdd z;  w = w_in + qd z
        wd[0] = t1[0] + t2[1] * qd[j]
        wd[1] = t1[1] - t2[0] * qd[j]
        wd[2] = t1[2] + qdd[j]
        w[0] = t2[0]
        w[1] = t2[1]
        w[2] = t2[2] + qd[j]
        cc = com[j]
        cx = w[1] * cc[2] - w[2] * cc[1]
        cy = w[2] * cc[0] - w[0] * cc[2]
        cz = w[0] * cc[1] - w[1] * cc[0]
        F[j, 0] = mass[j] * (vd[0] + (wd[1] * cc[2] - wd[2] * cc[1]) + (w[1] * cz - w[2] * cy))
        F[j, 1] = mass[j] * (vd[1] + (wd[2] * cc[0] - wd[0] * cc[2]) + (w[2] * cx - w[0] * cz))
        F[j, 2] = mass[j] * (vd[2] + (wd[0] * cc[1] - wd[1] * cc[0]) + (w[0] * cy - w[1] * cx))
        I = inertia[j]  # noqa: E741
        for a in range(3):
            t1[a] = I[a, 0] * w[0] + I[a, 1] * w[1] + I[a, 2] * w[2]
        N[j, 0] = I[0, 0] * wd[0] + I[0, 1] * wd[1] + I[0, 2] * wd[2] + (w[1] * t1[2] - w[2] * t1[1])
        N[j, 1] = I[1, 0] * wd[0] + I[1, 1] * wd[1] + I[1, 2] * wd[2] + (w[2] * t1[0] - w[0] * t1[2])
        N[j, 2] = I[2, 0] * wd[0] + I[2, 1] * wd[1] + I[2, 2] * wd[2] + (w[0] * t1[1] - w[1] * t1[0])
    f = np.zeros(3)
    n = np.zeros(3)
    for j in range(dof - 1, -1, -1):
        if j + 1 < dof:
            for a in range(3):  # R_{j+1} f, R_{j+1} n
                t1[a] = R[j + 1, a, 0] * f[0] + R[j + 1, a, 1] * f[1] + R[j + 1, a, 2] * f[2]
                t2[a] = R[j + 1, a, 0] * n[0] + R[j + 1, a, 1] * n[1] + R[j + 1, a, 2] * n[2]
            p = trans[j + 1]
            px = p[1] * t1[2] - p[2] * t1[1]
            py = p[2] * t1[0] - p[0] * t1[2]
            pz = p[0] * t1[1] - p[1] * t1[0]
        else:
            for a in range(3):
                t1[a] = 0.0
                t2[a] = 0.0
            px = py = pz = 0.0
        cc = com[j]
        n[0] = N[j, 0] + t2[0] + (cc[1] * F[j, 2] - cc[2] * F[j, 1]) + px
        n[1] = N[j, 1] + t2[1] + (cc[2] * F[j, 0] - cc[0] * F[j, 2]) + py
        n[2] = N[j, 2] + t2[2] + (cc[0] * F[j, 1] - cc[1] * F[j, 0]) + pz
        for a in range(3):
            f[a] = t1[a] + F[j, a]
        tau[j] = n[2]


@njit(cache=True, nogil=True, error_model="numpy")
def spline_second(s, q, breaks, second):
    """q''(s) at the knots (m, dof) of the natural cubic spline through (s (m,), q (m, dof)) with ``breaks`` (m,)
    (the row ends always), into ``second``: :meth:`nurbs_env.time_law.JointSpline.through`, its parallel cyclic
    reduction included (same operations, same order)."""
    m, dof = q.shape
    a = np.empty(m)
    b = np.empty(m)
    c = np.empty(m)
    d = np.empty((m, dof))
    for k in range(m):
        brk = breaks[k] or k == 0 or k == m - 1
        h0 = s[k] - s[k - 1] if k > 0 else 0.0
        h1 = s[k + 1] - s[k] if k < m - 1 else 0.0
        a[k] = 0.0 if brk else h0
        c[k] = 0.0 if brk else h1
        b[k] = 1.0 if brk else 2.0 * (h0 + h1)
        for j in range(dof):
            after = 0.0
            before = 0.0
            if k < m - 1:
                after = (q[k + 1, j] - q[k, j]) / (h1 if h1 > 0 else 1.0)
            if k > 0:
                before = (q[k, j] - q[k - 1, j]) / (h0 if h0 > 0 else 1.0)
            d[k, j] = 0.0 if brk else 6.0 * (after - before)
    na = np.empty(m)
    nb = np.empty(m)
    nc = np.empty(m)
    nd = np.empty((m, dof))
    stride = 1
    while stride < m:
        for k in range(m):
            lo = k - stride
            hi = k + stride
            alpha = -a[k] / (b[lo] if lo >= 0 else 1.0)
            gamma = -c[k] / (b[hi] if hi < m else 1.0)
            nb[k] = b[k] + alpha * (c[lo] if lo >= 0 else 0.0) + gamma * (a[hi] if hi < m else 0.0)
            for j in range(dof):
                nd[k, j] = d[k, j] + alpha * (d[lo, j] if lo >= 0 else 0.0) + gamma * (d[hi, j] if hi < m else 0.0)
            na[k] = alpha * (a[lo] if lo >= 0 else 0.0)
            nc[k] = gamma * (c[hi] if hi < m else 0.0)
        a, na = na, a
        b, nb = nb, b
        c, nc = nc, c
        d, nd = nd, d
        stride *= 2
    for k in range(m):
        for j in range(dof):
            second[k, j] = d[k, j] / b[k]


@njit(cache=True, nogil=True, error_model="numpy")
def _coefficients(s, q, second):
    """(m-1, 4, dof): q, q', q''/2, q'''/6 at each interval's start (``JointSpline.coefficients``)."""
    m, dof = q.shape
    coef = np.empty((m - 1, 4, dof))
    for k in range(m - 1):
        h = s[k + 1] - s[k]
        safe = h if h > 0 else 1.0
        for j in range(dof):
            m0 = second[k, j]
            m1 = second[k + 1, j]
            q0 = q[k, j]
            coef[k, 0, j] = q0
            coef[k, 1, j] = (q[k + 1, j] - q0) / safe - (2 * m0 + m1) * h / 6 if h > 0 else 0.0
            coef[k, 2, j] = m0 / 2
            coef[k, 3, j] = (m1 - m0) / (6 * safe)
    return coef


@njit(cache=True, nogil=True, error_model="numpy")
def _count(knots, v, inclusive):
    """Number of knots < v (or <= v when ``inclusive``): torch.searchsorted on one row."""
    lo = 0
    hi = knots.shape[0]
    while lo < hi:
        mid = (lo + hi) // 2
        if knots[mid] < v or (inclusive and knots[mid] == v):
            lo = mid + 1
        else:
            hi = mid
    return lo


@njit(cache=True, nogil=True, error_model="numpy")
def _evaluate(knots, coef, v, right, q, dq, ddq):
    """q, q', q'' (dof,) at s = v on the piece leaving it (``right``) or arriving at it (``JointSpline.__call__``)."""
    m = knots.shape[0]
    if right:
        k = _count(knots, v, v < knots[m - 1]) - 1
    else:
        k = _count(knots, v, not (v > 0)) - 1
    k = min(max(k, 0), m - 2)
    t = v - knots[k]
    for j in range(coef.shape[2]):
        c0 = coef[k, 0, j]
        c1 = coef[k, 1, j]
        c2 = coef[k, 2, j]
        c3 = coef[k, 3, j]
        q[j] = c0 + t * (c1 + t * (c2 + t * c3))
        dq[j] = c1 + t * (2 * c2 + 3 * c3 * t)
        ddq[j] = 2 * c2 + 6 * c3 * t


@njit(cache=True, nogil=True, error_model="numpy")
def _initial_grid(knots, stops, fractions):
    """The grid (G,) and its stop flags: knots, uniform points ``total * fractions``, midpoints between stops,
    in torch's stable-sort order."""
    m = knots.shape[0]
    total = knots[m - 1]
    nb = 0
    for k in range(m):
        if stops[k] and knots[k] > 0 and knots[k] < total:
            nb += 1
    bounds = np.empty(nb + 2)
    bounds[0] = 0.0
    i = 1
    for k in range(m):
        if stops[k] and knots[k] > 0 and knots[k] < total:
            bounds[i] = knots[k]
            i += 1
    bounds[nb + 1] = total
    mids = np.empty(nb + 1)
    for i in range(nb + 1):
        mids[i] = 0.5 * (bounds[i + 1] + bounds[i])
    n_u = fractions.shape[0]
    uniform = np.empty(n_u)
    for i in range(n_u):
        uniform[i] = total * fractions[i]
    G = m + n_u + nb + 1
    s = np.empty(G)
    flag = np.zeros(G, dtype=np.bool_)
    ia = 0
    ib = 0
    ic = 0
    for g in range(G):  # three-way merge; ties go to the knots, then the uniform points
        va = knots[ia] if ia < m else np.inf
        vb = uniform[ib] if ib < n_u else np.inf
        vc = mids[ic] if ic < nb + 1 else np.inf
        if ia < m and va <= vb and va <= vc:
            s[g] = va
            flag[g] = stops[ia]
            ia += 1
        elif ib < n_u and vb <= vc:
            s[g] = vb
            ib += 1
        else:
            s[g] = vc
            ic += 1
    return s, flag, nb


@njit(cache=True, nogil=True, error_model="numpy")
def _minimum(best, v):
    """min that propagates NaN, as torch's amin."""
    if v < best or v != v:
        return v
    return best


@njit(cache=True, nogil=True, error_model="numpy")
def _maximum(best, v):
    """max that propagates NaN, as torch's amax."""
    if v > best or v != v:
        return v
    return best


@njit(cache=True, nogil=True, error_model="numpy")
def _stage_bounds(k, hi, lo, two_d):
    """(pair, brake) of one stage from its rows u in [lo_r - k_r x, hi_r - k_r x].

    pair: the largest x at which all rows' intervals still meet, min over pairs with k_p > k_q of
    max(hi_p - lo_q, 0) / (k_p - k_q) (the torch ``_pair_bound``); a pair is divided out only when it can beat the
    best so far (``PAIR_MARGIN``), so the minimum is the same rounded quotient. brake: the largest x from which
    x' >= 0 is still reachable, min over rows with 2 delta k - 1 > 0 of max(2 delta hi, 0) / (2 delta k - 1).
    """
    R = k.shape[0]
    pair = np.inf
    limit = np.inf  # pair * (1 + margin)
    for p in range(R):
        kp = k[p]
        hp = hi[p]
        for r in range(R):
            dk = kp - k[r]
            if dk > 0:
                gap = hp - lo[r]
                if gap < 0:
                    gap = 0.0
                if gap <= limit * dk:
                    v = gap / dk
                    if v < pair:
                        pair = v
                        limit = pair * (1.0 + PAIR_MARGIN)
            elif dk != dk:
                pair = np.nan
    brake = np.inf
    for r in range(R):
        slow = two_d * k[r] - 1.0
        if slow > 0:
            top = two_d * hi[r]
            brake = _minimum(brake, (top if top > 0 else 0.0) / slow)
    return pair, brake


@njit(cache=True, nogil=True, error_model="numpy")
def _peak(f0, fm, f1):
    """max |p| on [0, 1] of the quadratic through (0, f0), (1/2, fm), (1, f1) (``time_law._peak``)."""
    b = 4 * fm - 3 * f0 - f1
    c = 2 * (f0 + f1) - 4 * fm
    out = max(abs(f0), abs(f1))
    if c != 0:
        vertex = -b / (2 * c)
        vertex = min(max(vertex, 0.0), 1.0)
        inside = abs(f0 + b * vertex + c * (vertex * vertex))
        if inside > out or inside != inside:
            out = inside
    return out


@njit(cache=True, nogil=True, error_model="numpy")
def _solve_path(knots, coef, s, stop, vmax, amax, tmax, dyn, torque, tolerance, want_excess):
    """One TOPP-RA solve on the grid s (G,): x (G,), s'' (G-1,), times (G,), feasible, and (``want_excess``) the
    largest relative excess of a limit inside each stage (G-1,) (zero where infeasible or of zero length)."""
    rot, trans, mass, com, inertia, gravity = dyn
    G = s.shape[0]
    dof = coef.shape[2]
    R = 4 * dof if torque else 2 * dof
    # q, q', q'' leaving (0) and arriving (1) at each grid point; torque terms m, c, g per side
    Q = np.empty((2, G, dof))
    D = np.empty((2, G, dof))
    DD = np.empty((2, G, dof))
    for g in range(G):
        _evaluate(knots, coef, s[g], True, Q[0, g], D[0, g], DD[0, g])
        if stop[g]:
            _evaluate(knots, coef, s[g], False, Q[1, g], D[1, g], DD[1, g])
        else:
            for j in range(dof):
                Q[1, g, j] = Q[0, g, j]
                D[1, g, j] = D[0, g, j]
                DD[1, g, j] = DD[0, g, j]
    feasible = True
    Mt = np.empty((2, G if torque else 1, dof))
    Ct = np.empty_like(Mt)
    Gt = np.empty_like(Mt)
    if torque:
        zero = np.zeros(dof)
        for side in range(2):
            for g in range(G):
                if side == 1 and not stop[g]:
                    for j in range(dof):
                        Mt[1, g, j] = Mt[0, g, j]
                        Ct[1, g, j] = Ct[0, g, j]
                        Gt[1, g, j] = Gt[0, g, j]
                    continue
                inverse_dynamics(rot, trans, mass, com, inertia, gravity, Q[side, g], zero, D[side, g], False,
                                 Mt[side, g])
                inverse_dynamics(rot, trans, mass, com, inertia, gravity, Q[side, g], D[side, g], DD[side, g], False,
                                 Ct[side, g])
                inverse_dynamics(rot, trans, mass, com, inertia, gravity, Q[side, g], zero, zero, True, Gt[side, g])
                for j in range(dof):
                    if not abs(Gt[side, g, j]) <= tmax[j]:
                        feasible = False

    gain = np.empty((G - 1, R))
    offset = np.empty((G - 1, R))
    top = np.empty((G - 1, R))
    slope = np.empty((G - 1, R))
    xh = np.empty(G)
    kk = np.empty(R)
    hh = np.empty(R)
    ll = np.empty(R)
    tiny = np.finfo(np.float64).tiny
    for i in range(G):
        vel = np.inf
        for j in range(dof):
            sp = max(abs(D[0, i, j]), abs(D[1, i, j]))
            sp = max(sp, tiny)
            vel = _minimum(vel, (vmax[j] * vmax[j]) / (sp * sp))
        if i == G - 1:
            xh[i] = 0.0 if stop[i] else min(vel, 0.0)
            break
        delta = s[i + 1] - s[i]
        two_d = 2 * delta
        for r in range(R):
            j = r % dof
            kind = r // dof  # 0, 1: acceleration at the stage's start, end; 2, 3: torque
            if kind == 0:
                a = D[0, i, j]
                b = DD[0, i, j]
            elif kind == 1:
                a = D[1, i + 1, j] + 2 * delta * DD[1, i + 1, j]
                b = DD[1, i + 1, j]
            elif kind == 2:
                a = Mt[0, i, j]
                b = Ct[0, i, j]
            else:
                a = Mt[1, i + 1, j] + 2 * delta * Ct[1, i + 1, j]
                b = Ct[1, i + 1, j]
            if abs(a) < TINY_ROW:
                a = -TINY_ROW if a < 0 else TINY_ROW
            k = b / a
            if kind < 2:
                rho = amax[j] / abs(a)
                hi = rho
                lo = -rho
            else:
                o = (-(Gt[0, i, j] if kind == 2 else Gt[1, i + 1, j])) / a
                rho = tmax[j] / abs(a)
                hi = o + rho
                lo = o - rho
            kk[r] = k
            hh[r] = hi
            ll[r] = lo
            top[i, r] = two_d * hi
            grow = 1.0 - two_d * k
            if grow > 0:
                gain[i, r] = 1.0 / grow
                offset[i, r] = -two_d * lo * gain[i, r]
            else:
                gain[i, r] = 0.0
                offset[i, r] = np.inf
            slope[i, r] = -two_d * k + 1.0
        pair, brake = _stage_bounds(kk, hh, ll, two_d)
        xi = _minimum(vel, _minimum(pair, brake))
        xh[i] = 0.0 if stop[i] else xi

    xmax = np.empty(G)
    xmax[G - 1] = xh[G - 1]
    for i in range(G - 2, -1, -1):
        nxt = xmax[i + 1]
        best = np.inf
        for r in range(R):
            best = _minimum(best, offset[i, r] + gain[i, r] * nxt)
        xmax[i] = _minimum(best, xh[i] + 0.0 * nxt)
    x = np.empty(G)
    x[0] = 0.0
    for i in range(G - 1):
        cur = x[i]
        best = np.inf
        for r in range(R):
            best = _minimum(best, top[i, r] + slope[i, r] * cur)
        x[i + 1] = _minimum(best, xmax[i + 1] + 0.0 * cur)
    for i in range(G):
        if x[i] < 0:
            x[i] = 0.0

    sdd = np.empty(G - 1)
    times = np.empty(G)
    times[0] = 0.0
    for i in range(G - 1):
        delta = s[i + 1] - s[i]
        if delta > 0:
            sdd[i] = (x[i + 1] - x[i]) / (2 * delta)
            dt = 2 * delta / (math.sqrt(x[i + 1]) + math.sqrt(x[i]))
        else:
            sdd[i] = 0.0
            dt = 0.0
        if not feasible:
            dt = np.inf
        times[i + 1] = times[i] + dt
    if not feasible:
        x[:] = 0.0
        sdd[:] = 0.0

    excess = np.zeros(G - 1)
    if want_excess and feasible:
        qm = np.empty(dof)
        dm = np.empty(dof)
        ddm = np.empty(dof)
        v3 = np.empty((3, dof))
        a3 = np.empty((3, dof))
        t3 = np.empty((3, dof))
        for i in range(G - 1):
            if not s[i + 1] > s[i]:
                continue
            _evaluate(knots, coef, 0.5 * (s[i + 1] + s[i]), True, qm, dm, ddm)
            a = sdd[i]
            x0 = max(x[i], 0.0)
            xm = max(0.5 * (x[i + 1] + x[i]), 0.0)
            x1 = max(x[i + 1], 0.0)
            r0 = math.sqrt(x0)
            rm = math.sqrt(xm)
            r1 = math.sqrt(x1)
            for j in range(dof):
                v3[0, j] = D[0, i, j] * r0
                v3[1, j] = dm[j] * rm
                v3[2, j] = D[1, i + 1, j] * r1
                a3[0, j] = D[0, i, j] * a + DD[0, i, j] * x0
                a3[1, j] = dm[j] * a + ddm[j] * xm
                a3[2, j] = D[1, i + 1, j] * a + DD[1, i + 1, j] * x1
            if torque:
                inverse_dynamics(rot, trans, mass, com, inertia, gravity, Q[0, i], v3[0], a3[0], True, t3[0])
                inverse_dynamics(rot, trans, mass, com, inertia, gravity, qm, v3[1], a3[1], True, t3[1])
                inverse_dynamics(rot, trans, mass, com, inertia, gravity, Q[1, i + 1], v3[2], a3[2], True, t3[2])
            worst = -np.inf
            for j in range(dof):
                ratio = max(_peak(v3[0, j], v3[1, j], v3[2, j]) / vmax[j], _peak(a3[0, j], a3[1, j], a3[2, j]) / amax[j])
                if torque:
                    ratio = max(ratio, _peak(t3[0, j], t3[1, j], t3[2, j]) / tmax[j])
                worst = _maximum(worst, ratio)
            excess[i] = worst - 1.0
    return x, sdd, times, feasible, excess


@njit(cache=True, nogil=True, error_model="numpy")
def _subdivide(s, stop, split):
    """Split stage i of the grid into split[i] >= 1 equal stages (``time_law._subdivide`` on one row)."""
    G = s.shape[0]
    extra = 0
    for i in range(G - 1):
        extra += split[i] - 1
    out = np.empty(G + extra)
    flag = np.zeros(G + extra, dtype=np.bool_)
    g = 0
    for i in range(G):
        out[g] = s[i]
        flag[g] = stop[i]
        g += 1
        if i < G - 1:
            n = split[i]
            for rank in range(1, n):
                out[g] = s[i] + (s[i + 1] - s[i]) * rank / n
                g += 1
    return out, flag, extra


@njit(cache=True, parallel=True, error_model="numpy")
def topp_paths(knots, joints, stops, fractions, vmax, amax, tmax, rot, trans, mass, com, inertia, gravity, torque,
               tolerance, refinements, max_split, out_s, out_x, out_sdd, out_times, out_second, out_feasible, out_len,
               out_new):
    """TOPP-RA of B paths (:func:`nurbs_env.time_law.topp`), one path per ``prange`` iteration.

    Args:
        knots: (B, m) s of the joint points [s]. joints: (B, m, dof) [rad]. stops: (B, m) bool.
        fractions: (N-1,) the uniform stages' inner points as fractions of the path (torch's linspace).
        vmax, amax, tmax: (dof,) limits (tmax read only when ``torque``). rot .. gravity: the arm
            (:func:`dynamics_constants`). tolerance, refinements, max_split: as ``topp``'s.
        out_s, out_x, out_times: (B, W) grid, s'^2 and times; out_sdd (B, W-1); rows past their grid's end are the
            torch padding. out_second: (B, m, dof) the spline's q''. out_feasible: (B,) bool. out_len: (B,) the
            length of each path's grid (a row is left unwritten when it exceeds W). out_new: (B, refinements + 1)
            the points each round added (column 0: the initial grid's midpoints between stops, nb + 1).
    """
    B, m, dof = joints.shape
    W = out_s.shape[1]
    dyn = (rot, trans, mass, com, inertia, gravity)
    for b in prange(B):
        spline_second(knots[b], joints[b], stops[b], out_second[b])
        coef = _coefficients(knots[b], joints[b], out_second[b])
        s, stop, nb = _initial_grid(knots[b], stops[b], fractions)
        out_new[b, 0] = nb + 1
        for r in range(1, refinements + 1):
            out_new[b, r] = 0
        rnd = 0
        while True:
            last = rnd == refinements
            x, sdd, times, feasible, excess = _solve_path(knots[b], coef, s, stop, vmax, amax, tmax, dyn, torque,
                                                          tolerance, not last)
            if last:
                break
            worst = -np.inf
            for i in range(excess.shape[0]):
                worst = _maximum(worst, excess[i])
            if not worst > tolerance:
                break
            split = np.ones(excess.shape[0], dtype=np.int64)
            for i in range(excess.shape[0]):
                if excess[i] > tolerance / 2:
                    split[i] = min(math.ceil(math.sqrt(excess[i] / (tolerance / 4))), max_split)
            s, stop, extra = _subdivide(s, stop, split)
            rnd += 1
            out_new[b, rnd] = extra
        G = s.shape[0]
        out_len[b] = G
        out_feasible[b] = feasible
        if G > W:
            continue
        for g in range(W):
            if g < G:
                out_s[b, g] = s[g]
                out_x[b, g] = x[g]
                out_times[b, g] = times[g]
            else:
                out_s[b, g] = s[G - 1]
                out_x[b, g] = 0.0
                out_times[b, g] = times[G - 1]
            if g < W - 1:
                out_sdd[b, g] = sdd[g] if g < G - 1 else 0.0
