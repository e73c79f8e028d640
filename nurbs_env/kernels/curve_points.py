"""Points of a rational B-spline curve at one parameter, as a numba kernel.

The scalar counterpart of :meth:`nurbs_env.nurbs.NurbsPath.points_at` (the p + 1 basis functions that are
non-zero at u, Cox-de Boor on the knot span, The NURBS Book A2.2) followed by the quaternion normalisation of
:meth:`nurbs_env.problem.PathProblem.poses_at`, for the other kernels' loops over paths and points.
"""

from __future__ import annotations

import math

from ._presets import scratch_kernel

__all__ = ["basis_functions", "basis_pose", "control_points", "curve_pose", "knot_span", "span_coefficients",
           "span_polynomials", "span_pose"]


@scratch_kernel
def knot_span(knots, u, degree, n_control):
    """The span s with knots[s] <= u < knots[s + 1], clamped to [degree, n_control - 1] (``searchsorted`` right)."""
    lo, hi = 0, knots.shape[0]
    while lo < hi:  # first index with knots[i] > u
        mid = (lo + hi) // 2
        if knots[mid] <= u:
            lo = mid + 1
        else:
            hi = mid
    return min(max(lo - 1, degree), n_control - 1)


@scratch_kernel
def curve_pose(control_points, weights, knots, degree, u, out, scratch):
    """out (D,): the curve C(u) of one path, its quaternion part (out[3:7]) normalised.

    Args:
        control_points: (m, D) of that path, D = 7 (xyz [m], quaternion w, x, y, z).
        weights: (m,) positive.
        knots: (m + degree + 1,) clamped knot vector.
        degree: p.
        u: parameter in [knots[p], knots[m]].
        out: (D,) out.
        scratch: (3, degree + 1) work space (or larger).
    """
    m, D = control_points.shape
    span = knot_span(knots, u, degree, m)
    basis_functions(knots, degree, span, u, scratch)
    basis_pose(control_points, weights, degree, span, scratch[0], out)


@scratch_kernel
def basis_functions(knots, degree, span, u, scratch):
    """scratch[0, :degree + 1] out: the basis functions N_{span-p..span} at u (Cox-de Boor on the knot span
    :func:`knot_span`, The NURBS Book A2.2); scratch (3, degree + 1) or larger, rows 1, 2 work space."""
    # rows of scratch: the basis functions, left and right (indexed in place: a view costs refcount atomics)
    scratch[0, 0] = 1.0
    for j in range(1, degree + 1):
        scratch[1, j] = u - knots[span + 1 - j]
        scratch[2, j] = knots[span + j] - u
        saved = 0.0
        for r in range(j):
            temp = scratch[0, r] / (scratch[2, r + 1] + scratch[1, j - r])
            scratch[0, r] = saved + scratch[2, r + 1] * temp
            saved = scratch[1, j - r] * temp
        scratch[0, j] = saved


@scratch_kernel
def basis_pose(control_points, weights, degree, span, basis, out):
    """out (D,): :func:`curve_pose` from the basis functions at u, ``basis`` (degree + 1,) on its knot span
    (:func:`basis_functions`): for parameters shared by all paths, whose basis is computed once. Pose curves
    (D = 7) keep their sums in registers (the same operations in the same order)."""
    D = control_points.shape[1]
    if D != 7:
        _basis_sum(control_points, weights, degree, span, basis, out)
        return
    o = span - degree
    total, a0, a1, a2, a3, a4, a5, a6 = 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    for j in range(degree + 1):
        wb = basis[j] * weights[o + j]
        total += wb
        a0 += wb * control_points[o + j, 0]
        a1 += wb * control_points[o + j, 1]
        a2 += wb * control_points[o + j, 2]
        a3 += wb * control_points[o + j, 3]
        a4 += wb * control_points[o + j, 4]
        a5 += wb * control_points[o + j, 5]
        a6 += wb * control_points[o + j, 6]
    a0, a1, a2, a3, a4, a5, a6 = a0 / total, a1 / total, a2 / total, a3 / total, a4 / total, a5 / total, a6 / total
    norm = max(math.sqrt(a3 * a3 + a4 * a4 + a5 * a5 + a6 * a6), 1e-12)
    out[0], out[1], out[2] = a0, a1, a2
    out[3], out[4], out[5], out[6] = a3 / norm, a4 / norm, a5 / norm, a6 / norm


@scratch_kernel
def _basis_sum(control_points, weights, degree, span, basis, out):
    """:func:`basis_pose` for any D (the sums through ``out``)."""
    D = control_points.shape[1]
    total = 0.0
    for d in range(D):
        out[d] = 0.0
    for j in range(degree + 1):
        wb = basis[j] * weights[span - degree + j]
        total += wb
        for d in range(D):
            out[d] += wb * control_points[span - degree + j, d]
    for d in range(D):
        out[d] /= total
    norm = 0.0
    for d in range(3, D):
        norm += out[d] * out[d]
    norm = max(math.sqrt(norm), 1e-12)
    for d in range(3, D):
        out[d] /= norm


@scratch_kernel
def span_polynomials(knots, degree, basis, centres):
    """The B-spline basis of each knot span as polynomials, once per knot vector (for :func:`span_coefficients`).

    On span i (``knots[i] <= u < knots[i + 1]``, i = degree..m - 1) the p + 1 basis functions N_{i-p+j}
    (j = 0..p) that are non-zero there are polynomials of degree p in the span's centred parameter
    x = (u - c_i) * r_i in [-1, 1], c_i its midpoint and r_i = 2 / its length (the power basis of [-1, 1] is
    well conditioned at low degree: the coefficients of (1 +- x)^p / 2^p sum to 1 in magnitude). Computed by the
    Cox-de Boor recursion on polynomials (The NURBS Book, eq. 2.5).

    Args:
        knots: (m + degree + 1,) clamped knot vector.
        basis: (m - degree, p + 1, p + 1) out: basis[i - p, k, j] the coefficient of x^k of N_{i-p+j} on span i
            (zeros on an empty span, which :func:`knot_span` never returns).
        centres: (m - degree, 2) out: (c_i, r_i) of span i (0, 0 where empty).
    """
    p = degree
    n_spans = basis.shape[0]
    for s in range(n_spans):
        i = s + p
        for k in range(p + 1):
            for j in range(p + 1):
                basis[s, k, j] = 0.0
        lo, hi = knots[i], knots[i + 1]
        if not hi > lo:
            centres[s, 0], centres[s, 1] = 0.0, 0.0
            continue
        mid, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
        centres[s, 0], centres[s, 1] = mid, 1.0 / half
        basis[s, 0, 0] = 1.0  # column j holds N_{i-r+j, r} at degree r (j = 0..r), starting from N_{i,0} = 1
        for r in range(1, p + 1):
            for j in range(r, -1, -1):  # in place: column j from the old columns j - 1 and j
                a = i - r + j
                # N_{a,r} = (u - t_a) / (t_{a+r} - t_a) N_{a,r-1} + (t_{a+r+1} - u) / (t_{a+r+1} - t_{a+1}) N_{a+1,r-1}
                # with u = mid + half x: each factor alpha + beta x
                if j > 0:
                    den = knots[a + r] - knots[a]
                    a0, a1 = (mid - knots[a]) / den, half / den
                else:
                    a0, a1 = 0.0, 0.0
                if j < r:
                    den = knots[a + r + 1] - knots[a + 1]
                    b0, b1 = (knots[a + r + 1] - mid) / den, -half / den
                else:
                    b0, b1 = 0.0, 0.0
                for k in range(r, -1, -1):
                    v = b0 * basis[s, k, j] + (a0 * basis[s, k, j - 1] if j > 0 else 0.0)
                    if k > 0:
                        v += b1 * basis[s, k - 1, j] + (a1 * basis[s, k - 1, j - 1] if j > 0 else 0.0)
                    basis[s, k, j] = v


@scratch_kernel
def span_coefficients(control_points, weights, basis, degree, coef):
    """coef (m - degree, p + 1, D + 1) out: the homogeneous curve [w C, w](x) of one path on each knot span as
    polynomial coefficients in the span's centred parameter (coef[s, k] that of x^k; :func:`span_polynomials`'
    basis (m - degree, p + 1, p + 1)): sum_j basis[s, k, j] w_{s+j} [P_{s+j}, 1]. For :func:`span_pose`."""
    m, D = control_points.shape
    for s in range(basis.shape[0]):
        for k in range(degree + 1):
            for d in range(D + 1):
                coef[s, k, d] = 0.0
            for j in range(degree + 1):
                b = basis[s, k, j] * weights[s + j]
                for d in range(D):
                    coef[s, k, d] += b * control_points[s + j, d]
                coef[s, k, D] += b


@scratch_kernel
def span_pose(coef, centres, knots, degree, u, out):
    """out (7,): :func:`curve_pose` at u of a pose curve (D = 7: xyz, quaternion) from the path's
    :func:`span_coefficients` coef (m - degree, p + 1, 8) and :func:`span_polynomials`' centres (m - degree, 2), by
    Horner's rule (equal to :func:`curve_pose` to a few ulps; the same span at a knot)."""
    n_spans = coef.shape[0]
    s = 0  # the interior knots <= u, counted without branches: the span is degree + s (knot_span)
    for i in range(degree + 1, degree + n_spans):
        s += 1 if knots[i] <= u else 0
    x = (u - centres[s, 0]) * centres[s, 1]
    # the eight coordinates in registers (through ``out`` each step would wait on a store)
    a0, a1, a2, a3 = coef[s, degree, 0], coef[s, degree, 1], coef[s, degree, 2], coef[s, degree, 3]
    a4, a5, a6, a7 = coef[s, degree, 4], coef[s, degree, 5], coef[s, degree, 6], coef[s, degree, 7]
    for k in range(degree - 1, -1, -1):
        a0, a1, a2, a3 = a0 * x + coef[s, k, 0], a1 * x + coef[s, k, 1], a2 * x + coef[s, k, 2], a3 * x + coef[s, k, 3]
        a4, a5, a6, a7 = a4 * x + coef[s, k, 4], a5 * x + coef[s, k, 5], a6 * x + coef[s, k, 6], a7 * x + coef[s, k, 7]
    inv = 1.0 / a7
    a3, a4, a5, a6 = a3 * inv, a4 * inv, a5 * inv, a6 * inv
    out[0], out[1], out[2] = a0 * inv, a1 * inv, a2 * inv
    inv = 1.0 / max(math.sqrt(a3 * a3 + a4 * a4 + a5 * a5 + a6 * a6), 1e-12)
    out[3], out[4], out[5], out[6] = a3 * inv, a4 * inv, a5 * inv, a6 * inv


@scratch_kernel
def control_points(weights, maps, scenario, out):
    """out (B, m, D): the control points P_j = (w @ G)_j / w_j of each row on its scenario's control map
    (:func:`nurbs_env.nurbs.homogeneous_control_map`), the m products summed in index order, so that a row's
    bits depend on nothing but the row (a matrix product's rounding changes with the batch and the CPU).

    Args:
        weights: (B, m) positive. maps: (S, m, m D) the control maps G of S scenarios. scenario: (B,) int64 row
            b's scenario in ``maps``. out: (B, m, D) out, D = 7.
    """
    B, m = weights.shape
    D = out.shape[2]
    for b in range(B):
        g = maps[scenario[b]]
        for i in range(m):
            for d in range(D):
                k = i * D + d
                acc = weights[b, 0] * g[0, k]
                for j in range(1, m):
                    acc += weights[b, j] * g[j, k]
                out[b, i, d] = acc / weights[b, i]
