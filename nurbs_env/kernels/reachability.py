"""TOPP-RA of whole joint paths, one compiled loop per path: the CPU path of :func:`nurbs_env.time_law.topp`.

Each path (``prange`` over the batch) runs what the torch code does for all paths at once, in the same order of
floating-point operations, so that the results are the torch reference's bit for bit where no torque limit is
given (the torque rows use the inverse dynamics of :func:`inverse_dynamics`, equal to the torch RNEA to round-off):

1. the natural cubic spline q(s) with breaks (the same parallel cyclic reduction as
   :func:`nurbs_env.time_law._solve_tridiagonal`);
2. the grid: the knots, the uniform stages and the midpoints between stops, merged in the order of torch's stable
   sort (knots, then uniform points, then midpoints on ties);
3. per round: the constraint rows of every new stage, the per-stage bound on x = s'^2 (the largest x at which
   every row's interval of u = s'' still meets: the minimum over row pairs, see :func:`pair_bound`), the backward
   pass of controllable sets, the forward greedy pass, s'', the times, and the largest relative excess of a limit
   inside each stage, whose stages are then split as :func:`nurbs_env.time_law.topp` splits them.

What is not recomputed (each shortcut gives the same floats as the full computation):

- the refinement keeps every point and stage in pools indexed in the order they were made (the grid is an order
  over them): a round computes the inserted points and the stages next to them only, and copies nothing;
- a stage's pair bound is computed only where the backward pass could use it: where it is certified >= min(best,
  vel, brake) (:func:`pair_at_least`, from the rows at that x with a margin over round-off) the step's result is
  the same without it;
- the passes and the excess of a round start warm: a stage that was not split, entered with the same floats as in
  the previous round, keeps its outputs (backward: xmax; forward: x, s'', its time; its excess);
- the work arrays are allocated once per chunk of paths, and each point keeps its spline piece (the next point's
  search starts there; an inserted point starts at its stage's, which lies in one piece);
- the spline's cyclic reduction skips the rows it has closed (:func:`spline_second`).

How it is written: the points and the stages of a round are each one loop (:func:`_points`, :func:`_stages`) with
the helpers they call inlined one level deep. numba reference-counts the arrays handed through nested
``inline="always"`` functions at every call (atomic increments, ~18 per point), which cost ~4x the arithmetic
when a point and a stage were each such a function.

Where the time goes (per part of a path, CPU time on one thread): the documentation's page
``docs/benchmarks.md``, section "Kernel profiles"; ``nurbs-env bench problem --set time_law=topp`` measures the
whole stage.

Per path the grid has its own length; :func:`topp_paths` writes it into rows of a common width and fills each row
past its end as the torch code's padding reads (s at the path's end, x = s'' = 0, times the duration).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import prange, types
from numba.extending import intrinsic

from ._presets import batch_kernel, helper, row_kernel
from .structures import Dynamics, ToppLimits, ToppOutputs, ToppPaths, ToppSettings

__all__ = ["dynamics_constants", "inverse_dynamics", "pair_at_least", "pair_bound", "pair_enumeration", "spline_second",
           "topp_paths"]

#: The smallest normal float64 (torch.finfo(float64).tiny: the torch code's floor on |q'|).
TINY = 2.2250738585072014e-308
#: |a| below this is treated as this (the torch code's ``_TINY_ROW``).
TINY_ROW = 1e-12


@intrinsic
def _fma(typingctx, a, b, c):
    """a * b + c rounded once (LLVM's fma): what torch's ``addcmul`` computes on CPUs with FMA."""
    sig = types.float64(types.float64, types.float64, types.float64)

    def codegen(context, builder, signature, args):
        return builder.fma(*args)

    return sig, codegen


def dynamics_constants(robot) -> Dynamics:
    """The :class:`~nurbs_env.kernels.structures.Dynamics` of a robot (rotations (dof, 3, 3), translations (dof, 3),
    masses (dof,), coms (dof, 3), inertias (dof, 3, 3), gravity (3,)) as contiguous float64 arrays, for
    :func:`inverse_dynamics` (joint axes +z, as the FK kernels)."""
    from .forward_kinematics import arm_constants

    rot, trans, _ = arm_constants(robot)  # checks the axes

    def arr(t):
        return np.ascontiguousarray(t.detach().to("cpu").double().numpy())

    return Dynamics(rot, trans, arr(robot.masses), arr(robot.coms), arr(robot.inertias), arr(robot.gravity))


@row_kernel
def inverse_dynamics(dyn, q, qd, qdd, use_gravity, tau):
    """Joint torques (dof,) [N m] of the arm ``dyn`` (:class:`~nurbs_env.kernels.structures.Dynamics`) at q, qd, qdd
    (dof,) each, by the recursive Newton-Euler algorithm (``Robot.rnea``'s recursion, in link frames;
    :mod:`nurbs_env.robots.dynamics`) into ``tau``; gravity is included when ``use_gravity``."""
    rot, trans, mass, com, inertia, gravity = dyn.rot, dyn.trans, dyn.mass, dyn.com, dyn.inertia, dyn.gravity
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


@row_kernel
def inverse_dynamics_many(dyn, q, qd, qdd, tau):
    """:func:`inverse_dynamics` (gravity included) of every configuration: q, qd, qdd (C, dof) -> tau (C, dof)
    [N m] out, each row by the same fixed-order recursion (``PathResult.torques`` on the compiled path)."""
    for c in range(q.shape[0]):
        inverse_dynamics(dyn, q[c], qd[c], qdd[c], True, tau[c])


@row_kernel
def spline_second(s, q, breaks, second):
    """q''(s) at the knots (m, dof) of the natural cubic spline through (s (m,), q (m, dof)) with ``breaks`` (m,)
    (the row ends always), into ``second``: :meth:`nurbs_env.time_law.JointSpline.through`, its parallel cyclic
    reduction included (same operations, same order).

    A row whose off-diagonal entries are 0 (a break, the padding, or a row of a block between breaks that the
    reduction has closed) keeps its diagonal and right-hand side through every later level: they gain only signed
    zeros, which change neither a nonzero value nor a +0 (the right-hand sides start +0 or nonzero and no sum of
    them makes a -0). Such a row is copied into both buffers once and then skipped, and the reduction ends when
    every row is closed. That holds where every entry is finite and the diagonal positive with room against
    overflow (the system is diagonally dominant, so the reduction keeps it so): checked first, else every row is
    updated at every level."""
    m, dof = q.shape
    a = np.empty(m)
    b = np.empty(m)
    c = np.empty(m)
    d = np.empty((m, dof))
    safe = True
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
    big = 0.0  # NaN if any entry is
    for k in range(m):
        big = _maximum(big, _maximum(_maximum(abs(a[k]), abs(c[k])), abs(b[k])))
        if not b[k] > 0:
            safe = False
        for j in range(dof):
            big = _maximum(big, abs(d[k, j]))
    safe = safe and big < 1e300
    rows = np.empty(m, dtype=np.int64)  # the open rows
    n_open = 0
    for k in range(m):
        if not (safe and a[k] == 0 and c[k] == 0):
            rows[n_open] = k
            n_open += 1
    na = a.copy()  # the closed rows' entries in both buffers
    nb = b.copy()
    nc = c.copy()
    nd = d.copy()
    stride = 1
    while stride < m and n_open > 0:
        for t in range(n_open):
            k = rows[t]
            lo = k - stride
            hi = k + stride
            alpha = -a[k] / (b[lo] if lo >= 0 else 1.0)
            gamma = -c[k] / (b[hi] if hi < m else 1.0)
            nb[k] = b[k] + alpha * (c[lo] if lo >= 0 else 0.0) + gamma * (a[hi] if hi < m else 0.0)
            for j in range(dof):
                nd[k, j] = d[k, j] + alpha * (d[lo, j] if lo >= 0 else 0.0) + gamma * (d[hi, j] if hi < m else 0.0)
            na[k] = alpha * (a[lo] if lo >= 0 else 0.0)
            nc[k] = gamma * (c[hi] if hi < m else 0.0)
        kept = 0
        for t in range(n_open):
            k = rows[t]
            if safe and na[k] == 0 and nc[k] == 0:  # closed: its entries into the other buffer too
                a[k] = na[k]
                b[k] = nb[k]
                c[k] = nc[k]
                for j in range(dof):
                    d[k, j] = nd[k, j]
            else:
                rows[kept] = k
                kept += 1
        n_open = kept
        a, na = na, a
        b, nb = nb, b
        c, nc = nc, c
        d, nd = nd, d
        stride *= 2
    for k in range(m):
        for j in range(dof):
            second[k, j] = d[k, j] / b[k]


@row_kernel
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


@helper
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


@helper
def _evaluate(knots, coef, v, right, hint, q, dq, ddq, g, side):
    """q, q', q'' at s = v on the piece leaving it (``right``) or arriving at it (``JointSpline.__call__``), into
    q[g, side], dq[g, side], ddq[g, side] (each (dof,)); returns the piece's index. ``hint``: a guess at the piece
    leaving v (its own and the next one are tried before the search)."""
    m = knots.shape[0]
    if right and 0 <= hint and hint + 1 < m and knots[hint] <= v and v < knots[hint + 1]:
        k = hint  # the piece the search finds: knots[k] <= v < knots[k + 1]
    elif right and 0 <= hint and hint + 2 < m and knots[hint + 1] <= v and v < knots[hint + 2]:
        k = hint + 1
    elif right:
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
        q[g, side, j] = c0 + t * (c1 + t * (c2 + t * c3))
        dq[g, side, j] = c1 + t * (2 * c2 + 3 * c3 * t)
        ddq[g, side, j] = 2 * c2 + 6 * c3 * t
    return k


@row_kernel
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


@helper
def _minimum(best, v):
    """min that propagates NaN, as torch's amin."""
    if v < best or v != v:
        return v
    return best


@helper
def _maximum(best, v):
    """max that propagates NaN, as torch's amax."""
    if v > best or v != v:
        return v
    return best


@row_kernel
def _stacked(k, hi, lo):
    """(1, 3, R): the rows k, hi, lo (R,) as one stage's K[0] (:func:`_stages`)."""
    K = np.empty((1, 3, k.shape[0]))
    K[0, 0] = k
    K[0, 1] = hi
    K[0, 2] = lo
    return K


@row_kernel
def pair_enumeration(k, hi, lo):
    """The largest x at which all rows' u-intervals [lo_r - k_r x, hi_r - k_r x] still meet: the minimum over row
    pairs with k_p > k_q of max(hi_p - lo_q, 0) / (k_p - k_q), every pair divided out (the torch ``_pair_bound``)."""
    return _pair_enumeration(_stacked(k, hi, lo), 0)


@row_kernel
def _pair_enumeration(K, i):
    """:func:`pair_enumeration` of the rows K[i] = (k, hi, lo) (R,) each."""
    R = K.shape[2]
    pair = np.inf
    for p in range(R):
        for r in range(R):
            dk = K[i, 0, p] - K[i, 0, r]
            if dk > 0:
                gap = K[i, 1, p] - K[i, 2, r]
                pair = _minimum(pair, (gap if gap > 0 else 0.0) / dk)
            elif dk != dk:
                pair = np.nan
    return pair




@row_kernel
def pair_bound(k, hi, lo):
    """:func:`pair_enumeration`'s value, found by Newton's method on the concave f(x) = U(x) - L(x), U = min_r
    (hi_r - k_r x), L = max_r (lo_r - k_r x).

    Where every interval holds 0 at x = 0 (hi_r >= 0 >= lo_r: always for the acceleration rows, and for the torque
    rows where gravity fits the limits), the bound is the root x* of f, and the minimising pair is the one active
    there. Starting from x = inf (the rows of the largest and the smallest k), each step goes to the root of the
    tangent of f, from the right and in a finite number of steps (f is piecewise linear). A pair whose rounded
    quotient could tie the minimum has both rows active at x* to within round-off, so the result is the minimum
    of the quotients over the pairs of nearly active rows: the enumeration's, whose quotients are the same
    expressions. Elsewhere (or on NaN) the rows are enumerated.
    """
    return _pair_bound(_stacked(k, hi, lo), 0)


@row_kernel
def _pair_bound(K, i):
    """:func:`pair_bound` of the rows K[i] = (k, hi, lo) (R,) each."""
    R = K.shape[2]
    kmax = -np.inf
    kmin = np.inf
    for r in range(R):
        if not (K[i, 1, r] >= 0 and K[i, 2, r] <= 0 and K[i, 0, r] == K[i, 0, r]):
            return _pair_enumeration(K, i)
        kmax = max(kmax, K[i, 0, r])
        kmin = min(kmin, K[i, 0, r])
    if not kmax > kmin:
        return np.inf
    p = -1
    q = -1
    for r in range(R):  # U and L at x = inf
        if K[i, 0, r] == kmax and (p < 0 or K[i, 1, r] < K[i, 1, p]):
            p = r
        if K[i, 0, r] == kmin and (q < 0 or K[i, 2, r] > K[i, 2, q]):
            q = r
    x = (K[i, 1, p] - K[i, 2, q]) / (K[i, 0, p] - K[i, 0, q])
    for _ in range(2 * R):
        pn = 0
        qn = 0
        un = K[i, 1, 0] - K[i, 0, 0] * x
        ln = K[i, 2, 0] - K[i, 0, 0] * x
        for r in range(1, R):
            ur = K[i, 1, r] - K[i, 0, r] * x
            lr = K[i, 2, r] - K[i, 0, r] * x
            if ur < un:
                un = ur
                pn = r
            if lr > ln:
                ln = lr
                qn = r
        if un >= ln or not K[i, 0, pn] > K[i, 0, qn]:
            break
        xn = (K[i, 1, pn] - K[i, 2, qn]) / (K[i, 0, pn] - K[i, 0, qn])
        if not xn < x:
            break
        x = xn
    scale = 0.0
    un = np.inf
    ln = -np.inf
    for r in range(R):
        kx = K[i, 0, r] * x
        scale = max(scale, max(K[i, 1, r], -K[i, 2, r]) + abs(kx))
        un = min(un, K[i, 1, r] - kx)
        ln = max(ln, K[i, 2, r] - kx)
    eps = 1e-10 * scale
    pair = x
    for a in range(R):
        if K[i, 1, a] - K[i, 0, a] * x <= un + eps:
            for b in range(R):
                dk = K[i, 0, a] - K[i, 0, b]
                if dk > 0 and K[i, 2, b] - K[i, 0, b] * x >= ln - eps:
                    gap = K[i, 1, a] - K[i, 2, b]
                    pair = min(pair, (gap if gap > 0 else 0.0) / dk)
    return pair


@row_kernel
def pair_at_least(k, hi, lo, c):
    """Whether :func:`pair_bound` (k, hi, lo), as computed, is >= c (c not NaN); False where it cannot tell.

    True when c <= 0 (the bound is >= 0 where no k is NaN), or when the rows' intervals at x = c still meet with a
    margin above the round-off of the pairs' quotients: U(c) - L(c) > 1e-12 max_r (|hi_r|, |lo_r|) + |k_r c|
    (every pair then has hi_p - lo_q - (k_p - k_q) c > 4 eps (|gap| + |dk c|), so each rounded quotient is >= c).
    NaN or inf rows give False.
    """
    return _pair_at_least(_stacked(k, hi, lo), 0, c)


@helper
def _pair_at_least(K, i, c):
    """:func:`pair_at_least` of the rows K[i] = (k, hi, lo) (R,) each (one pass: without NaN the plain minima and
    maxima are the NaN-propagating ones, and a NaN anywhere gives False)."""
    R = K.shape[2]
    if c <= 0:
        for r in range(R):
            if K[i, 0, r] != K[i, 0, r]:
                return False
        return True
    un = np.inf
    ln = -np.inf
    scale = 0.0
    bad = False
    for r in range(R):
        kc = K[i, 0, r] * c
        u = K[i, 1, r] - kc
        lo = K[i, 2, r] - kc
        bad |= (u != u) | (lo != lo)  # a NaN k, hi or lo makes one of them NaN
        un = u if u < un else un
        ln = lo if lo > ln else ln
        sc = max(abs(K[i, 1, r]), abs(K[i, 2, r])) + abs(kc)
        scale = sc if sc > scale else scale
    return not bad and un - ln > 1e-12 * scale


@helper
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


@row_kernel
def _points(spline, work, first, last, chained, limits, dyn):
    """The data of the pool points first .. last - 1 (into ``work``, :class:`ToppWork`): q, q', q'' leaving (side 0)
    and arriving (side 1; the same off the stops) of the :class:`Spline`, the torque terms m, c, g per side
    (T[g, 3 side + 0..2]), the velocity bound on x and the index of the spline piece leaving the point (piece[g]; a
    guess at it on entry, or the previous point's where ``chained``); returns whether gravity alone fits the torque
    limits (:class:`~nurbs_env.kernels.structures.ToppLimits`) at all of them.

    One loop over the points with the helpers it calls inlined one level deep: arrays handed through nested inlined
    functions are reference-counted per call, which cost ~4x the work here."""
    knots, coef = spline.knots, spline.coef
    s, stop, piece, Q, D, DD, T, vel = work.s, work.stop, work.piece, work.Q, work.D, work.DD, work.T, work.vel
    torque, tmax, vmax = limits.torque, limits.tmax, limits.vmax
    dof = coef.shape[2]
    zero = np.zeros(dof)
    ok = True
    for g in range(first, last):
        hint = piece[g - 1] if chained and g > first else piece[g]
        piece[g] = _evaluate(knots, coef, s[g], True, hint, Q, D, DD, g, 0)
        if stop[g]:
            _evaluate(knots, coef, s[g], False, -1, Q, D, DD, g, 1)
        else:
            for j in range(dof):
                Q[g, 1, j] = Q[g, 0, j]
                D[g, 1, j] = D[g, 0, j]
                DD[g, 1, j] = DD[g, 0, j]
        if torque:
            ok = _torque_terms(dyn, tmax, Q, D, DD, T, g, stop[g], zero) and ok
        v = np.inf
        for j in range(dof):
            sp = max(max(abs(D[g, 0, j]), abs(D[g, 1, j])), TINY)
            v = _minimum(v, (vmax[j] * vmax[j]) / (sp * sp))
        vel[g] = v
    return ok


@row_kernel
def _torque_terms(dyn, tmax, Q, D, DD, T, g, at_stop, zero):
    """The torque terms of point g (:func:`_points`); whether gravity alone fits the torque limits there."""
    dof = Q.shape[2]
    for side in range(2 if at_stop else 1):
        inverse_dynamics(dyn, Q[g, side], zero, D[g, side], False, T[g, 3 * side])
        inverse_dynamics(dyn, Q[g, side], D[g, side], DD[g, side], False, T[g, 3 * side + 1])
        inverse_dynamics(dyn, Q[g, side], zero, zero, True, T[g, 3 * side + 2])
    if not at_stop:
        for t in range(3):
            for j in range(dof):
                T[g, 3 + t, j] = T[g, t, j]
    ok = True
    for side in range(2):
        for j in range(dof):
            if not abs(T[g, 3 * side + 2, j]) <= tmax[j]:
                ok = False
    return ok


@row_kernel
def _stages(spline, work, ids, G, made, limits):
    """The data of the stages of the grid ids[:G] that start or end at a point made at or after pool index
    ``made`` (the stage from point i to point n is stored at i; into ``work``, :class:`ToppWork`): per row r its
    backward line (gain, offset:
    L[i, 0:2, r]), its greedy line (top, slope: L[i, 2:4, r]) and the row itself (k, hi, lo: K[i, 0:3, r]; its pair
    bound is found when the backward pass needs it: ``known[i]`` False, ``pair[i]`` a lower bound), the brake bound
    on x at its start, and the spline at its midpoint (for the excess); marks it ``fresh``. The rows: the
    acceleration at the stage's start, at its end, then (with K.shape[2] = 4 dof) the torque at both."""
    knots, coef = spline.knots, spline.coef
    s, piece, D, DD, T, L, K = work.s, work.piece, work.D, work.DD, work.T, work.L, work.K
    brake, pair, known, fresh, MQ, MD, MDD = work.brake, work.pair, work.known, work.fresh, work.MQ, work.MD, work.MDD
    amax, tmax = limits.amax, limits.tmax
    dof = coef.shape[2]
    R = L.shape[2]
    for g in range(G - 1):
        i = ids[g]
        n = ids[g + 1]
        if i < made and n < made:
            continue
        delta = s[n] - s[i]
        two_d = 2 * delta
        for kind in range(R // dof):  # 0, 1: acceleration at the stage's start, end; 2, 3: torque
            for j in range(dof):
                if kind == 0:
                    a = D[i, 0, j]
                    b = DD[i, 0, j]
                elif kind == 1:
                    a = D[n, 1, j] + 2 * delta * DD[n, 1, j]
                    b = DD[n, 1, j]
                elif kind == 2:
                    a = T[i, 0, j]
                    b = T[i, 1, j]
                else:
                    a = T[n, 3, j] + 2 * delta * T[n, 4, j]
                    b = T[n, 4, j]
                if abs(a) < TINY_ROW:
                    a = -TINY_ROW if a < 0 else TINY_ROW
                r = kind * dof + j
                K[i, 0, r] = b / a
                if kind < 2:  # centre 0: o = 0 / a and o +- rho are +-rho exactly
                    rho = amax[j] / abs(a)
                    K[i, 1, r] = rho
                    K[i, 2, r] = -rho
                else:
                    o = (-(T[i, 2, j] if kind == 2 else T[n, 5, j])) / a
                    rho = tmax[j] / abs(a)
                    K[i, 1, r] = o + rho
                    K[i, 2, r] = o - rho
        bound = np.inf  # the brake bound: min over rows with 2 delta k - 1 > 0 of max(2 delta hi, 0) / (2 delta k - 1)
        for r in range(R):
            k = K[i, 0, r]
            grow = 1.0 - two_d * k
            if grow > 0:
                gain = 1.0 / grow
                L[i, 0, r] = gain
                L[i, 1, r] = -two_d * K[i, 2, r] * gain
            else:
                L[i, 0, r] = 0.0
                L[i, 1, r] = np.inf
            L[i, 2, r] = two_d * K[i, 1, r]
            L[i, 3, r] = -two_d * k + 1.0
            slow = two_d * k - 1.0
            if slow > 0:
                top = two_d * K[i, 1, r]
                bound = _minimum(bound, (top if top > 0 else 0.0) / slow)
        brake[i] = bound
        known[i] = False
        pair[i] = -np.inf
        fresh[i] = True
        if delta > 0:
            _evaluate(knots, coef, 0.5 * (s[n] + s[i]), True, piece[i], MQ, MD, MDD, i, 0)


@helper
def _line_min(L, i, slope, offset, v):
    """min over rows r of fma(L[i, slope, r], v, L[i, offset, r]), NaN if any is NaN (torch's amin of addcmul), in
    four independent running minima (the order of a min does not change its value)."""
    R = L.shape[2]
    b0 = np.inf
    b1 = np.inf
    b2 = np.inf
    b3 = np.inf
    r = 0
    while r + 4 <= R:
        b0 = _minimum(b0, _fma(L[i, slope, r], v, L[i, offset, r]))
        b1 = _minimum(b1, _fma(L[i, slope, r + 1], v, L[i, offset, r + 1]))
        b2 = _minimum(b2, _fma(L[i, slope, r + 2], v, L[i, offset, r + 2]))
        b3 = _minimum(b3, _fma(L[i, slope, r + 3], v, L[i, offset, r + 3]))
        r += 4
    while r < R:
        b0 = _minimum(b0, _fma(L[i, slope, r], v, L[i, offset, r]))
        r += 1
    return _minimum(_minimum(b0, b1), _minimum(b2, b3))


@helper
def _same(a, b):
    """a and b are the same float64 (zeros of either sign told apart; NaN is never the same)."""
    return a == b and (a != 0 or math.copysign(1.0, a) == math.copysign(1.0, b))


@row_kernel
def _passes(work, ids, G, feasible):
    """Backward pass of controllable sets, forward greedy pass, s'' and times on the grid of the G points ids[:G]
    (point and stage data by pool index in ``work``, :class:`ToppWork`; the stage of a point the one leaving it):
    into x (G,), s'' (G-1,) and times (G,) (the torch ``_solve`` after its rows).

    A stage's pair bound (:func:`pair_bound`, into ``pair[p]``, ``known[p]``) is computed only where it could
    change x: the backward step takes min(best, min(vel, min(pair, brake))), which is the same with the pair bound
    replaced by inf wherever it is >= min(best, vel, brake) (:func:`pair_at_least`; ``pair[p]`` keeps the largest
    such value seen while ``known[p]`` is False).

    Warm start: XM, X, DT, SDD (by pool index) hold the previous pass's xmax, x (before the clamp at 0), time and
    s'' of each point and stage; a stage not made since (``fresh`` False) whose inputs are the same floats
    (:func:`_same`) has the same outputs, which are copied. ``same[i]`` (grid index) says that stage i's x at both
    ends and data are the previous pass's (its excess too, :func:`_excess`). Clears ``fresh``.
    """
    s, stop, vel, L, K, brake, pair, known, fresh = work.s, work.stop, work.vel, work.L, work.K, work.brake, \
        work.pair, work.known, work.fresh
    XM, X, DT, SDD, same = work.XM, work.X, work.DT, work.SDD, work.same
    xmax, x, sdd, times = work.xmax, work.x, work.sdd, work.times
    last = ids[G - 1]
    xmax[G - 1] = 0.0 if stop[last] else min(vel[last], 0.0)
    for i in range(G - 2, -1, -1):
        p = ids[i]
        nxt = xmax[i + 1]
        if not fresh[p] and _same(nxt, XM[ids[i + 1]]):
            xmax[i] = XM[p]
            continue
        best = _line_min(L, p, 0, 1, nxt)
        if stop[p]:
            xh = 0.0
        else:
            c = min(best, min(vel[p], brake[p]))
            if known[p]:
                pb = pair[p]
            elif best == best and vel[p] == vel[p] and brake[p] == brake[p] and (
                    c <= pair[p] or _pair_at_least(K, p, c)):
                pb = np.inf
                pair[p] = max(pair[p], c)
            else:
                pb = _pair_bound(K, p)
                pair[p] = pb
                known[p] = True
            xh = _minimum(vel[p], _minimum(pb, brake[p]))
        xmax[i] = _minimum(best, _fma(0.0, nxt, xh))
    x[0] = 0.0
    for i in range(G - 1):
        p = ids[i]
        n = ids[i + 1]
        cur = x[i]
        if not fresh[p] and _same(cur, X[p]) and _same(xmax[i + 1], XM[n]):
            x[i + 1] = X[n]
            same[i] = True
            continue
        same[i] = False
        best = _line_min(L, p, 3, 2, cur)
        x[i + 1] = _minimum(best, _fma(0.0, cur, xmax[i + 1]))
    for i in range(G):
        p = ids[i]
        XM[p] = xmax[i]
        X[p] = x[i]
        if x[i] < 0:
            x[i] = 0.0
    times[0] = 0.0
    for i in range(G - 1):
        p = ids[i]
        if same[i]:
            sdd[i] = SDD[p]
            dt = DT[p]
        else:
            delta = s[ids[i + 1]] - s[p]
            if delta > 0:
                sdd[i] = (x[i + 1] - x[i]) / (2 * delta)
                dt = 2 * delta / (math.sqrt(x[i + 1]) + math.sqrt(x[i]))
            else:
                sdd[i] = 0.0
                dt = 0.0
            SDD[p] = sdd[i]
            DT[p] = dt
        fresh[p] = False
        if not feasible:
            dt = np.inf
        times[i + 1] = times[i] + dt
    if not feasible:
        x[:G] = 0.0
        sdd[:G - 1] = 0.0


@row_kernel
def _excess(work, ids, G, limits, dyn):
    """The largest relative excess of a limit inside each stage of the grid ids[:G] (G-1,) (the torch ``_excess``),
    0 on stages of zero length, into work.excess; work.EXC (by pool index) keeps each stage's, reused where
    work.same (:func:`_passes`)."""
    s, x, sdd, Q, D, DD = work.s, work.x, work.sdd, work.Q, work.D, work.DD
    MQ, MD, MDD, same, EXC, excess = work.MQ, work.MD, work.MDD, work.same, work.EXC, work.excess
    vmax, amax, tmax, torque = limits.vmax, limits.amax, limits.tmax, limits.torque
    dof = D.shape[2]
    v3 = np.empty((3, dof))
    a3 = np.empty((3, dof))
    t3 = np.empty((3, dof))
    for i in range(G - 1):
        p = ids[i]
        n = ids[i + 1]
        if same[i]:
            excess[i] = EXC[p]
            continue
        if not s[n] > s[p]:
            excess[i] = 0.0
            EXC[p] = 0.0
            continue
        a = sdd[i]
        x0 = max(x[i], 0.0)
        xm = max(0.5 * (x[i + 1] + x[i]), 0.0)
        x1 = max(x[i + 1], 0.0)
        r0 = math.sqrt(x0)
        rm = math.sqrt(xm)
        r1 = math.sqrt(x1)
        for j in range(dof):
            v3[0, j] = D[p, 0, j] * r0
            v3[1, j] = MD[p, 0, j] * rm
            v3[2, j] = D[n, 1, j] * r1
            a3[0, j] = D[p, 0, j] * a + DD[p, 0, j] * x0
            a3[1, j] = MD[p, 0, j] * a + MDD[p, 0, j] * xm
            a3[2, j] = D[n, 1, j] * a + DD[n, 1, j] * x1
        if torque:
            inverse_dynamics(dyn, Q[p, 0], v3[0], a3[0], True, t3[0])
            inverse_dynamics(dyn, MQ[p, 0], v3[1], a3[1], True, t3[1])
            inverse_dynamics(dyn, Q[n, 1], v3[2], a3[2], True, t3[2])
        worst = -np.inf
        for j in range(dof):
            ratio = _maximum(_peak(v3[0, j], v3[1, j], v3[2, j]) / vmax[j], _peak(a3[0, j], a3[1, j], a3[2, j]) / amax[j])
            if torque:
                ratio = _maximum(ratio, _peak(t3[0, j], t3[1, j], t3[2, j]) / tmax[j])
            worst = _maximum(worst, ratio)
        excess[i] = worst - 1.0
        EXC[p] = excess[i]


class Spline(NamedTuple):
    """One path's natural cubic spline q(s) (``JointSpline``)."""

    knots: np.ndarray  #: (m,) s of the joint points [s]
    coef: np.ndarray  #: (m - 1, 4, dof) q, q', q''/2, q'''/6 at each interval's start (:func:`_coefficients`)


class ToppWork(NamedTuple):
    """The work arrays of one path's grid for up to C points (:func:`_work`), reused by the paths of a chunk.

    Per point (pool index p, in the order the points were made; the stage of a point is the one leaving it):
    ``s``, ``stop``, ``Q``, ``D``, ``DD``, ``T``, ``vel``, ``L``, ``K``, ``brake``, ``pair``, ``known``, ``MQ``,
    ``MD``, ``MDD``, ``piece``, ``XM``, ``X``, ``EXC``, ``DT``, ``SDD``, ``fresh``. Per grid index (the grid's
    points in s order): ``ids``, ``ids2``, ``xmax``, ``x``, ``sdd``, ``times``, ``excess``, ``split``, ``same``.
    """

    s: np.ndarray  #: (C,) [s] the point's s
    stop: np.ndarray  #: (C,) bool the path stops there
    Q: np.ndarray  #: (C, 2, dof) [rad] q leaving (0) and arriving (1)
    D: np.ndarray  #: (C, 2, dof) q'
    DD: np.ndarray  #: (C, 2, dof) q''
    T: np.ndarray  #: (C, nt, dof) [N m] the torque terms m, c, g per side (nt = 6 with torque limits, else 1)
    vel: np.ndarray  #: (C,) the velocity bound on x
    L: np.ndarray  #: (C, 4, R) per row: the stage's backward gain and offset, greedy top and slope
    K: np.ndarray  #: (C, 3, R) per row: the stage's k, hi, lo
    brake: np.ndarray  #: (C,) the brake bound on x at the stage's start
    pair: np.ndarray  #: (C,) the stage's pair bound (a lower bound of it while not ``known``)
    known: np.ndarray  #: (C,) bool
    MQ: np.ndarray  #: (C, 1, dof) [rad] q at the stage's midpoint
    MD: np.ndarray  #: (C, 1, dof) q' there
    MDD: np.ndarray  #: (C, 1, dof) q'' there
    ids: np.ndarray  #: (C,) int64 the grid: pool indices in s order
    ids2: np.ndarray  #: (C,) int64 the refined grid being built
    xmax: np.ndarray  #: (C,) the backward pass's bound on x
    x: np.ndarray  #: (C,) [1/s^2] s'^2
    sdd: np.ndarray  #: (C,) [1/s^2] s''
    times: np.ndarray  #: (C,) [s]
    excess: np.ndarray  #: (C,) each stage's largest relative excess of a limit
    split: np.ndarray  #: (C,) int64 the pieces each stage is split into
    piece: np.ndarray  #: (C,) int64 the spline piece leaving the point
    XM: np.ndarray  #: (C,) the previous pass's xmax (warm start)
    X: np.ndarray  #: (C,) the previous pass's x before the clamp at 0
    EXC: np.ndarray  #: (C,) the previous excess of the stage
    DT: np.ndarray  #: (C,) [s] the previous time of the stage
    SDD: np.ndarray  #: (C,) the previous s'' of the stage
    fresh: np.ndarray  #: (C,) bool the stage was made since the previous pass
    same: np.ndarray  #: (C,) bool (by grid index) the stage's inputs are the previous pass's


@row_kernel
def _work(C, nt, dof, R):
    """The :class:`ToppWork` for up to C points, nt torque terms per point, dof joints and R constraint rows."""
    return ToppWork(s=np.empty(C), stop=np.zeros(C, dtype=np.bool_), Q=np.empty((C, 2, dof)),
                    D=np.empty((C, 2, dof)), DD=np.empty((C, 2, dof)), T=np.empty((C, nt, dof)), vel=np.empty(C),
                    L=np.empty((C, 4, R)), K=np.empty((C, 3, R)), brake=np.empty(C), pair=np.empty(C),
                    known=np.zeros(C, dtype=np.bool_), MQ=np.empty((C, 1, dof)), MD=np.empty((C, 1, dof)),
                    MDD=np.empty((C, 1, dof)), ids=np.empty(C, dtype=np.int64), ids2=np.empty(C, dtype=np.int64),
                    xmax=np.empty(C), x=np.empty(C), sdd=np.empty(C), times=np.empty(C), excess=np.empty(C),
                    split=np.empty(C, dtype=np.int64), piece=np.empty(C, dtype=np.int64), XM=np.empty(C),
                    X=np.empty(C), EXC=np.empty(C), DT=np.empty(C), SDD=np.empty(C),
                    fresh=np.zeros(C, dtype=np.bool_), same=np.zeros(C, dtype=np.bool_))


@row_kernel
def _grown(work, C, used):
    """``work`` with room for C points, its first ``used`` points' data kept (the per-point fields; the per-grid
    ones are the caller's to copy)."""
    new = _work(C, work.T.shape[1], work.Q.shape[2], work.L.shape[2])
    new.s[:used] = work.s[:used]
    new.stop[:used] = work.stop[:used]
    new.Q[:used] = work.Q[:used]
    new.D[:used] = work.D[:used]
    new.DD[:used] = work.DD[:used]
    new.T[:used] = work.T[:used]
    new.vel[:used] = work.vel[:used]
    new.L[:used] = work.L[:used]
    new.K[:used] = work.K[:used]
    new.brake[:used] = work.brake[:used]
    new.pair[:used] = work.pair[:used]
    new.known[:used] = work.known[:used]
    new.MQ[:used] = work.MQ[:used]
    new.MD[:used] = work.MD[:used]
    new.MDD[:used] = work.MDD[:used]
    new.piece[:used] = work.piece[:used]
    new.XM[:used] = work.XM[:used]
    new.X[:used] = work.X[:used]
    new.EXC[:used] = work.EXC[:used]
    new.DT[:used] = work.DT[:used]
    new.SDD[:used] = work.SDD[:used]
    new.fresh[:used] = work.fresh[:used]
    return new


@row_kernel
def _one_path(knots, joints, stops, limits, dyn, settings, second, new, work):
    """TOPP-RA of one path (knots (m,), joints (m, dof), stops (m,)) into ``work`` (:class:`ToppWork`, grown when
    the grid outgrows it): returns (work, G, feasible), the grid being work.s[work.ids[:G]] with x, s'', times in
    work.x[:G], work.sdd[:G - 1], work.times[:G]. Point and stage data are kept across the refinement rounds (a
    stage that is not split has the same rows): each round computes the inserted points and the stages next to
    them only; ``new`` gets the points each round added, ``second`` (m, dof) the spline's q''."""
    fractions, tolerance, refinements, max_split = settings.fractions, settings.tolerance, settings.refinements, \
        settings.max_split
    spline_second(knots, joints, stops, second)
    spline = Spline(knots, _coefficients(knots, joints, second))
    s0, stop0, nb = _initial_grid(knots, stops, fractions)
    new[0] = nb + 1
    for r in range(1, new.shape[0]):
        new[r] = 0
    G = s0.shape[0]
    if G > work.s.shape[0]:
        work = _grown(work, G + G // 2, 0)
    s, stop, piece, ids, ids2, excess, split = work.s, work.stop, work.piece, work.ids, work.ids2, work.excess, \
        work.split
    feasible = True
    for g in range(G):
        s[g] = s0[g]
        stop[g] = stop0[g]
        ids[g] = g
    piece[0] = 0
    feasible = _points(spline, work, 0, G, True, limits, dyn)
    _stages(spline, work, ids, G, 0, limits)
    rnd = 0
    flipped = False  # ids is work.ids2
    while True:
        _passes(work, ids, G, feasible)
        if rnd == refinements or not feasible:
            break
        _excess(work, ids, G, limits, dyn)
        worst = -np.inf
        for i in range(G - 1):
            worst = _maximum(worst, excess[i])
        if not worst > tolerance:
            break
        extra = 0
        for i in range(G - 1):
            split[i] = 1
            if excess[i] > tolerance / 2:
                split[i] = min(math.ceil(math.sqrt(excess[i] / (tolerance / 4))), max_split)
                extra += split[i] - 1
        G2 = G + extra
        if G2 > s.shape[0]:
            work = _grown(work, G2 + G2 // 2, G)
            work.ids[:G] = ids[:G]
            work.split[:G - 1] = split[:G - 1]
            s, stop, piece, ids, ids2, excess, split = work.s, work.stop, work.piece, work.ids, work.ids2, \
                work.excess, work.split
            flipped = False
        # the refined grid: the inserted points go to the end of the pools (indices G .. G2 - 1)
        g = 0
        made = G
        for i in range(G):
            ids2[g] = ids[i]
            g += 1
            if i < G - 1 and split[i] > 1:
                n = split[i]
                a = s[ids[i]]
                b = s[ids[i + 1]]
                for rank in range(1, n):
                    s[made] = a + (b - a) * rank / n
                    stop[made] = False
                    piece[made] = piece[ids[i]]  # a stage lies in one spline piece
                    ids2[g] = made
                    g += 1
                    made += 1
        if not _points(spline, work, G, G2, False, limits, dyn):
            feasible = False
        _stages(spline, work, ids2, G2, G, limits)
        ids, ids2 = ids2, ids
        flipped = not flipped
        G = G2
        rnd += 1
        new[rnd] = extra
    if flipped:  # the grid order in work.ids
        work.ids[:G] = ids[:G]
    return work, G, feasible


def topp_paths(paths, limits, dyn, settings, out):
    """TOPP-RA of B paths (:func:`nurbs_env.time_law.topp`), in chunks of paths per ``prange`` iteration that
    share their work arrays.

    Args:
        paths: the :class:`~nurbs_env.kernels.structures.ToppPaths`: knots (B, m) s of the joint points [s],
            joints (B, m, dof) [rad], stops (B, m) bool.
        limits: the :class:`~nurbs_env.kernels.structures.ToppLimits`, (dof,) each (tmax read only where
            ``torque``).
        dyn: the arm's :class:`~nurbs_env.kernels.structures.Dynamics` (:func:`dynamics_constants`; read only
            where ``limits.torque``).
        settings: the :class:`~nurbs_env.kernels.structures.ToppSettings`: fractions (N-1,) the uniform stages'
            inner points as fractions of the path (torch's linspace); tolerance, refinements, max_split as
            ``topp``'s.
        out: the :class:`~nurbs_env.kernels.structures.ToppOutputs`: s, x, times (B, W) grid, s'^2 and times,
            sdd (B, W-1), rows past their grid's end the torch padding; second (B, m, dof) the spline's q'';
            feasible (B,) bool; length (B,) the length of each path's grid (a row is left unwritten when it
            exceeds W); new (B, refinements + 1) the points each round added (column 0: the initial grid's
            midpoints between stops, nb + 1).
    """
    return _topp_paths(paths[:], limits[:], dyn[:], settings[:], out[:])


@batch_kernel
def _topp_paths(paths_t, limits_t, dyn_t, settings_t, out_t):
    """:func:`topp_paths`, its structures passed as plain tuples and rebuilt here by name: numba types a
    named tuple that Python passes in about 1.4 us, a plain tuple in its C dispatcher (a field costs nothing
    inside compiled code)."""
    paths = ToppPaths(*paths_t)
    limits = ToppLimits(*limits_t)
    dyn = Dynamics(*dyn_t)
    settings = ToppSettings(*settings_t)
    out = ToppOutputs(*out_t)
    B, m, dof = paths.joints.shape
    # the outputs as local arrays: numba's parallel loop drops a store into a field of a named tuple it captures
    out_s, out_x, out_sdd, out_times, out_length, out_feasible = out.s, out.x, out.sdd, out.times, out.length, \
        out.feasible
    W = out_s.shape[1]
    torque = limits.torque
    R = 4 * dof if torque else 2 * dof
    size = max(1, min(8, B // 16))  # paths per chunk
    chunks = (B + size - 1) // size
    for c in prange(chunks):
        work = _work(W, 6 if torque else 1, dof, R)
        for b in range(c * size, min(B, (c + 1) * size)):
            work, G, feasible = _one_path(paths.knots[b], paths.joints[b], paths.stops[b], limits, dyn, settings,
                                          out.second[b], out.new[b], work)
            s, ids, x, sdd, times = work.s, work.ids, work.x, work.sdd, work.times
            out_length[b] = G
            out_feasible[b] = feasible
            if G > W:
                continue
            last = s[ids[G - 1]]
            for g in range(W):
                if g < G:
                    out_s[b, g] = s[ids[g]]
                    out_x[b, g] = x[g]
                    out_times[b, g] = times[g]
                else:
                    out_s[b, g] = last
                    out_x[b, g] = 0.0
                    out_times[b, g] = times[G - 1]
                if g < W - 1:
                    out_sdd[b, g] = sdd[g] if g < G - 1 else 0.0
