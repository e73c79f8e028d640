"""Points of a rational B-spline curve at one parameter, as a numba kernel.

The scalar counterpart of :meth:`nurbs_env.nurbs.NurbsPath.points_at` (the p + 1 basis functions that are
non-zero at u, Cox-de Boor on the knot span, The NURBS Book A2.2) followed by the quaternion normalisation of
:meth:`nurbs_env.problem.PathProblem.poses_at`, for the other kernels' loops over paths and points.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["curve_pose", "knot_span"]


@njit(cache=True, nogil=True, error_model="numpy", _nrt=False)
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


@njit(cache=True, nogil=True, error_model="numpy", _nrt=False)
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
    total = 0.0
    for d in range(D):
        out[d] = 0.0
    for j in range(degree + 1):
        wb = scratch[0, j] * weights[span - degree + j]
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
