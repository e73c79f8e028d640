"""Rational B-splines (NURBS) through via points: knots, basis, the m x m solve, sampling.

The paper's path (Sections 2.2 and 3, Eqs. 4-16): a degree-4 NURBS through K via points
X_k in D dimensions (paper: K = 7, D = 7 = xyz + quaternion) whose control points solve

    N(w) P = R                                                              (Eq. 16)

with one row per condition: the curve equals X_k at u_k (K rows, Eq. 13), its first
derivative equals the tangent t_k at u_k (K rows, Eq. 14) and its second derivative equals
the assigned curvature at u_0 and u_{K-1} (2 rows, Eq. 15); 2K + 2 = m equations in all
(16 for K = 7). The weights w (B, m) are the optimisation variables; the curve depends only
on their ratios (w and c w give the same curve), which is why the paper's bounds [1, 10]
are a normalisation, not a constraint of the geometry.

Everything here is a pure function of batched tensors (batch dimensions first) plus one
frozen dataclass, :class:`NurbsPath`, that holds the weight-independent parts (parameters,
knots, basis at the via points and at the samples) so that a batch of weight vectors costs
one rational-basis build, one batched solve and one evaluation. Nothing here knows about
robots: quaternion normalisation of the samples belongs to the path layer.

Conventions: the parameter u is dimensionless in [0, 1]; points, tangents (d/du) and
curvatures (d^2/du^2) carry the units of the via points. dtype and device follow the inputs;
all tensor arguments of one call must share them.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import NamedTuple

import torch

from . import fixed_order

__all__ = [
    "DEGREE",
    "CurveDerivatives",
    "NurbsPath",
    "NurbsSamples",
    "bspline_basis",
    "chord_length_parameters",
    "default_tangents",
    "evaluate",
    "homogeneous_control_map",
    "knot_vector",
    "rational_basis",
    "solve_control_points",
    "system_matrix",
]

DEGREE = 4
"""The paper's NURBS degree (Section 4). With the knot vector of :func:`knot_vector` it is the
only degree whose interpolation system (Eq. 16) is square: m = 2K + p - 2 = 2K + 2."""


class CurveDerivatives(NamedTuple):
    """A curve and its u-derivatives at n parameters, each (B, n, D)."""

    points: torch.Tensor  # (B, n, D)  C(u)
    first: torch.Tensor  # (B, n, D)  dC/du
    second: torch.Tensor  # (B, n, D)  d^2C/du^2


class NurbsSamples(NamedTuple):
    """What :meth:`NurbsPath.sample` returns for a batch of B weight vectors."""

    control_points: torch.Tensor  # (B, m, D)
    points: torch.Tensor  # (B, n, D)  C(u_i) at the n sample parameters
    first: torch.Tensor  # (B, n, D)  dC/du
    second: torch.Tensor  # (B, n, D)  d^2C/du^2


# --------------------------------------------------------------------------------------
# validation helpers (public boundaries only)
# --------------------------------------------------------------------------------------


def _tensor(name: str, x, ndim: int | None = None) -> torch.Tensor:
    if not isinstance(x, torch.Tensor):
        raise ValueError(f"{name} must be a torch.Tensor; got {type(x).__name__}")
    if not x.is_floating_point():
        raise ValueError(f"{name} must have a floating dtype (float32 or float64); got {x.dtype}")
    if ndim is not None and x.ndim != ndim:
        raise ValueError(f"{name} must have {ndim} dimensions; got shape {tuple(x.shape)}")
    if not bool(torch.isfinite(x).all()):
        raise ValueError(f"{name} must be finite; got {int((~torch.isfinite(x)).sum())} non-finite entries")
    return x


def _same_kind(ref_name: str, ref: torch.Tensor, **others: torch.Tensor) -> None:
    for name, x in others.items():
        if x.dtype != ref.dtype or x.device != ref.device:
            raise ValueError(
                f"{name} must have the dtype and device of {ref_name} ({ref.dtype}, {ref.device}); "
                f"got ({x.dtype}, {x.device})"
            )


def _check_parameters(u: torch.Tensor, name: str = "u") -> torch.Tensor:
    _tensor(name, u, ndim=1)
    if u.shape[0] < 2:
        raise ValueError(f"{name} must have at least 2 entries; got shape {tuple(u.shape)}")
    if float(u[0]) != 0.0 or float(u[-1]) != 1.0:
        raise ValueError(f"{name} must start at 0 and end at 1; got {float(u[0])} and {float(u[-1])}")
    if not bool((u[1:] > u[:-1]).all()):
        raise ValueError(f"{name} must be strictly increasing; got {u.tolist()}")
    return u


def _check_weights(weights, m: int, ref_name: str, ref: torch.Tensor) -> torch.Tensor:
    _tensor("weights", weights)
    if weights.ndim != 2 or weights.shape[1] != m:
        raise ValueError(f"weights must have shape (B, {m}); got shape {tuple(weights.shape)}")
    if not bool((weights > 0).all()):
        raise ValueError(
            f"weights must be positive; got minimum {float(weights.min())} "
            f"({int((weights <= 0).sum())} entries <= 0)"
        )
    _same_kind(ref_name, ref, weights=weights)
    return weights


# --------------------------------------------------------------------------------------
# parameters and knots
# --------------------------------------------------------------------------------------


def chord_length_parameters(points: torch.Tensor) -> torch.Tensor:
    """Chord-length parameters of via points over their first three coordinates (xyz).

    Args:
        points: (K, D) via points, K >= 2, D >= 3; only ``points[:, :3]`` is used [m].

    Returns:
        u: (K,) with u_0 = 0, u_{K-1} = 1 and u_k - u_{k-1} proportional to
        ||X_k[:3] - X_{k-1}[:3]|| (the paper's normalised parameters, Section 3).
    """
    _tensor("points", points, ndim=2)
    if points.shape[0] < 2 or points.shape[1] < 3:
        raise ValueError(f"points must have shape (K >= 2, D >= 3); got shape {tuple(points.shape)}")
    chords = fixed_order.norm(points[1:, :3] - points[:-1, :3])  # (K-1,)
    if not bool((chords > 0).all()):
        bad = torch.nonzero(chords <= 0).flatten().tolist()
        raise ValueError(f"points must have distinct consecutive xyz; segments {bad} have zero length")
    cum = torch.cat([chords.new_zeros(1), fixed_order.cumsum(chords, 0)])  # (K,)
    return cum / cum[-1]  # (K,), exactly 0 and 1 at the ends


def knot_vector(u: torch.Tensor, degree: int = DEGREE) -> torch.Tensor:
    """Clamped knot vector with every parameter and every chord midpoint as a knot.

    ``[0 x (p+1), (u_0+u_1)/2, u_1, (u_1+u_2)/2, u_2, ..., u_{K-2}, (u_{K-2}+u_{K-1})/2, 1 x (p+1)]``

    Args:
        u: (K,) strictly increasing parameters with u_0 = 0, u_{K-1} = 1.
        degree: p >= 1 (the paper: 4).

    Returns:
        knots: (2K + 2p - 1,) — 2K + 7 for p = 4 (21 knots for K = 7), which gives
        m = 2K + p - 2 basis functions (16 for K = 7, p = 4).
    """
    _check_parameters(u)
    if not isinstance(degree, int) or degree < 1:
        raise ValueError(f"degree must be an int >= 1; got {degree!r}")
    mids = 0.5 * (u[:-1] + u[1:])  # (K-1,)
    # interleave mid_0, u_1, mid_1, u_2, ..., u_{K-2}, mid_{K-2}
    inner = torch.stack([mids[:-1], u[1:-1]], dim=1).reshape(-1)  # (2(K-2),)
    inner = torch.cat([inner, mids[-1:]])  # (2K-3,)
    knots = torch.cat([u.new_zeros(degree + 1), inner, u.new_ones(degree + 1)])
    assert knots.shape[0] == 2 * u.shape[0] + 2 * degree - 1
    return knots


# --------------------------------------------------------------------------------------
# basis
# --------------------------------------------------------------------------------------


def _safe_inverse(d: torch.Tensor) -> torch.Tensor:
    """1/d with 1/0 := 0 (the 0/0 = 0 convention of Cox-de Boor for repeated knots)."""
    return torch.where(d > 0, 1.0 / torch.where(d > 0, d, torch.ones_like(d)), torch.zeros_like(d))


def bspline_basis(knots: torch.Tensor, u: torch.Tensor, degree: int = DEGREE, derivatives: int = 2) -> torch.Tensor:
    """B-spline basis functions B_j^p(u) and their u-derivatives (Cox-de Boor, Eqs. 5-6).

    Degree 0 uses half-open spans [t_j, t_{j+1}), except that the last non-empty span is
    closed, so u = t_end belongs to it (partition of unity holds on the whole [t_p, t_end]).
    Derivatives use d/du B_j^q = q (B_j^{q-1} / (t_{j+q} - t_j) - B_{j+1}^{q-1} / (t_{j+q+1} - t_{j+1}))
    applied r times to the degree p - r basis. Vectorised over u.

    Args:
        knots: (L,) non-decreasing knots, clamped (first and last p + 1 equal).
        u: (n,) parameters in [knots[p], knots[-p-1]].
        degree: p >= 0.
        derivatives: highest derivative order d >= 0.

    Returns:
        (d + 1, n, m) with m = L - p - 1: ``out[r, i, j]`` = d^r B_j^p / du^r at u_i.
    """
    _tensor("knots", knots, ndim=1)
    _tensor("u", u, ndim=1)
    _same_kind("knots", knots, u=u)
    if not isinstance(degree, int) or degree < 0:
        raise ValueError(f"degree must be an int >= 0; got {degree!r}")
    if not isinstance(derivatives, int) or derivatives < 0:
        raise ValueError(f"derivatives must be an int >= 0; got {derivatives!r}")
    L = knots.shape[0]
    if L < 2 * (degree + 1):
        raise ValueError(f"knots must have at least 2(degree+1) = {2 * (degree + 1)} entries; got {L}")
    if not bool((knots[1:] >= knots[:-1]).all()):
        raise ValueError(f"knots must be non-decreasing; got {knots.tolist()}")
    lo, hi = knots[degree], knots[L - degree - 1]
    if not bool(hi > lo):
        raise ValueError(f"knots must span a non-empty domain [knots[p], knots[-p-1]]; got [{float(lo)}, {float(hi)}]")
    if u.numel() and not bool(((u >= lo) & (u <= hi)).all()):
        raise ValueError(f"u must lie in [{float(lo)}, {float(hi)}]; got range [{float(u.min())}, {float(u.max())}]")

    t = knots
    left, right = t[:-1], t[1:]  # (L-1,)
    nonempty = right > left  # (L-1,)
    last = int(torch.nonzero(nonempty & (right <= hi)).max())  # the last non-empty span inside the domain
    ui = u[:, None]  # (n, 1)
    b = ((ui >= left) & (ui < right)).to(u.dtype)  # (n, L-1) degree 0, half-open
    at_end = (u == hi)[:, None]  # (n, 1)
    last_span = torch.arange(L - 1, device=u.device) == last  # (L-1,)
    b = torch.where(at_end, last_span.to(u.dtype), b)  # (n, L-1) u = hi closes the last non-empty span

    # bases[q]: (n, L-1-q) for degree q = 0..p
    bases = [b]
    for q in range(1, degree + 1):
        prev = bases[-1]  # (n, L-q)
        inv_a = _safe_inverse(t[q:-1] - t[: L - q - 1])  # (L-1-q,) 1/(t_{j+q} - t_j)
        inv_b = _safe_inverse(t[q + 1 :] - t[1 : L - q])  # (L-1-q,) 1/(t_{j+q+1} - t_{j+1})
        a = (ui - t[: L - q - 1]) * inv_a  # (n, L-1-q)
        c = (t[q + 1 :] - ui) * inv_b  # (n, L-1-q)
        bases.append(a * prev[:, :-1] + c * prev[:, 1:])  # (n, L-1-q)

    m = L - degree - 1
    out = []
    for r in range(derivatives + 1):
        if r > degree:
            out.append(u.new_zeros(u.shape[0], m))
            continue
        d = bases[degree - r]  # (n, L-1-(p-r))
        for q in range(degree - r + 1, degree + 1):
            inv_a = _safe_inverse(t[q:-1] - t[: L - q - 1])  # (L-1-q,)
            inv_b = _safe_inverse(t[q + 1 :] - t[1 : L - q])  # (L-1-q,)
            d = q * (d[:, :-1] * inv_a - d[:, 1:] * inv_b)  # (n, L-1-q)
        out.append(d)  # (n, m)
    return torch.stack(out)  # (d+1, n, m)


def rational_basis(basis: torch.Tensor, weights: torch.Tensor) -> torch.Tensor:
    """Rational basis R_j(u) = w_j B_j(u) / sum_k w_k B_k(u) and its u-derivatives.

    With A_j = w_j B_j and W = sum_k w_k B_k, the Leibniz rule on A = R W gives
    R^(r) = (A^(r) - sum_{i=1..r} C(r, i) W^(i) R^(r-i)) / W (the quotient rule, order by order).

    Args:
        basis: (d + 1, n, m) from :func:`bspline_basis`.
        weights: (B, m) positive weights.

    Returns:
        (B, d + 1, n, m): ``out[b, r, i, j]`` = d^r R_j / du^r at u_i for weight vector b
        (batch first, then derivative order).
    """
    _tensor("basis", basis, ndim=3)
    _check_weights(weights, basis.shape[2], "basis", basis)
    return _rational_basis(basis, weights)


def _rational_basis(basis: torch.Tensor, weights: torch.Tensor) -> torch.Tensor:
    a = basis[None] * weights[:, None, None, :]  # (B, d+1, n, m)
    w = a.sum(-1, keepdim=True)  # (B, d+1, n, 1)  W^(r)
    inv_w0 = 1.0 / w[:, 0]  # (B, n, 1)
    rs: list[torch.Tensor] = []
    for r in range(basis.shape[0]):
        acc = a[:, r]  # (B, n, m)
        binom = 1
        for i in range(1, r + 1):
            binom = binom * (r - i + 1) // i  # C(r, i)
            acc = acc - binom * w[:, i] * rs[r - i]
        rs.append(acc * inv_w0)  # (B, n, m)
    return torch.stack(rs, dim=1)  # (B, d+1, n, m)


# --------------------------------------------------------------------------------------
# the interpolation system (Eqs. 13-16)
# --------------------------------------------------------------------------------------


def default_tangents(points: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
    """Default tangents dC/du at the via points: central differences, one-sided at the ends.

    t_0 = (X_1 - X_0) / (u_1 - u_0), t_k = (X_{k+1} - X_{k-1}) / (u_{k+1} - u_{k-1}),
    t_{K-1} = (X_{K-1} - X_{K-2}) / (u_{K-1} - u_{K-2}).

    Args:
        points: (K, D) via points.
        u: (K,) their parameters.

    Returns:
        (K, D) tangents [units of points per unit u].
    """
    _tensor("points", points, ndim=2)
    _check_parameters(u)
    _same_kind("points", points, u=u)
    if points.shape[0] != u.shape[0]:
        raise ValueError(f"points and u must have the same length K; got {points.shape[0]} and {u.shape[0]}")
    nxt = torch.cat([points[1:], points[-1:]])  # (K, D) X_{min(k+1, K-1)}
    prv = torch.cat([points[:1], points[:-1]])  # (K, D) X_{max(k-1, 0)}
    un = torch.cat([u[1:], u[-1:]])  # (K,)
    up = torch.cat([u[:1], u[:-1]])  # (K,)
    return (nxt - prv) / (un - up)[:, None]  # (K, D)


def _conditions(points: torch.Tensor, tangents: torch.Tensor, end_curvatures: torch.Tensor) -> torch.Tensor:
    return torch.cat([points, tangents, end_curvatures])  # (2K+2, D) the right-hand side R


def _check_conditions(points, tangents, end_curvatures) -> None:
    _tensor("points", points, ndim=2)
    K, D = points.shape
    _tensor("tangents", tangents)
    _tensor("end_curvatures", end_curvatures)
    if tuple(tangents.shape) != (K, D):
        raise ValueError(f"tangents must have shape (K, D) = ({K}, {D}); got {tuple(tangents.shape)}")
    if tuple(end_curvatures.shape) != (2, D):
        raise ValueError(f"end_curvatures must have shape (2, D) = (2, {D}); got {tuple(end_curvatures.shape)}")
    _same_kind("points", points, tangents=tangents, end_curvatures=end_curvatures)


def _system_rows(rational_via: torch.Tensor) -> torch.Tensor:
    """N from the rational basis at the via parameters: (B, 3, K, m) -> (B, 2K+2, m)."""
    return torch.cat(
        [rational_via[:, 0], rational_via[:, 1], rational_via[:, 2, [0, -1]]], dim=1
    )  # (B, 2K+2, m): values at u_k, first derivatives at u_k, second at u_0 and u_{K-1}


def system_matrix(weights: torch.Tensor, basis_via: torch.Tensor, scaled: bool = True) -> torch.Tensor:
    """The matrix N of Eq. 16, optionally row-scaled as it is solved.

    Args:
        weights: (B, m) positive weights.
        basis_via: (3, K, m) B-spline basis and two derivatives at the via parameters.
        scaled: return the equilibrated matrix that :func:`solve_control_points` solves: each row
            divided by its largest absolute entry, then each column likewise.

    Returns:
        (B, m, m) with rows [R_j(u_k)]_k, [R'_j(u_k)]_k, R''_j(u_0), R''_j(u_{K-1}).
    """
    _tensor("basis_via", basis_via, ndim=3)
    if basis_via.shape[0] != 3:
        raise ValueError(f"basis_via must have shape (3, K, m); got {tuple(basis_via.shape)}")
    _check_weights(weights, basis_via.shape[2], "basis_via", basis_via)
    n_rows = 2 * basis_via.shape[1] + 2
    if n_rows != basis_via.shape[2]:
        raise ValueError(
            f"basis_via must have m = 2K + 2 = {n_rows} columns for a square system; got shape {tuple(basis_via.shape)}"
        )
    n = _system_rows(_rational_basis(basis_via, weights))  # (B, m, m)
    return _equilibrate(n)[0] if scaled else n


def _equilibrate(n: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Row then column max-abs scaling: n_s = diag(r) n diag(c), every row and column max 1."""
    r = 1.0 / n.abs().amax(-1, keepdim=True)  # (B, m, 1)
    n = n * r  # (B, m, m)
    c = 1.0 / n.abs().amax(-2, keepdim=True)  # (B, 1, m)
    return n * c, r, c


def _solve(weights, basis_via, rhs) -> torch.Tensor:
    n, r, c = _equilibrate(_system_rows(_rational_basis(basis_via, weights)))  # (B, m, m), (B, m, 1), (B, 1, m)
    y = torch.linalg.solve(n, rhs[None] * r)  # (B, m, D)  n_s y = diag(r) R
    return y * c.transpose(-1, -2)  # (B, m, D)  P = diag(c) y


def solve_control_points(
    weights: torch.Tensor,
    u_via: torch.Tensor,
    knots: torch.Tensor,
    points: torch.Tensor,
    tangents: torch.Tensor,
    end_curvatures: torch.Tensor,
    degree: int = DEGREE,
) -> torch.Tensor:
    """Control points P of the NURBS through the via points for a batch of weights (Eq. 16).

    Builds N(w) from the rational basis at u_via, equilibrates it (each row, and the matching
    row of R, divided by its largest absolute entry; then each column, undone on the solution)
    and solves all B systems in one ``torch.linalg.solve``. On 7 random 7-D via points and
    weights in [1, 10] this took the 2-norm condition number from up to ~2.5e6 to at most ~3e2
    (row scaling alone: ~1.5e3, worst at alternating 1/10 weights).

    Args:
        weights: (B, m) positive weights (only their ratios matter).
        u_via: (K,) via-point parameters (see :func:`chord_length_parameters`).
        knots: (2K + 2p - 1,) from :func:`knot_vector`; m = 2K + 2 requires p = 4.
        points: (K, D) via points X_k.
        tangents: (K, D) dC/du at u_k (see :func:`default_tangents`).
        end_curvatures: (2, D) d^2C/du^2 at u_0 and u_{K-1}.
        degree: p.

    Returns:
        control_points: (B, m, D).
    """
    _check_parameters(u_via, "u_via")
    _check_conditions(points, tangents, end_curvatures)
    if points.shape[0] != u_via.shape[0]:
        raise ValueError(f"points and u_via must have the same length K; got {points.shape[0]} and {u_via.shape[0]}")
    _tensor("knots", knots, ndim=1)
    _same_kind("points", points, u_via=u_via, knots=knots)
    K = u_via.shape[0]
    m = knots.shape[0] - degree - 1
    if m != 2 * K + 2:
        raise ValueError(
            f"knots must give m = 2K + 2 = {2 * K + 2} basis functions for degree {degree} "
            f"(length {2 * K + degree + 3}); got length {knots.shape[0]} (m = {m})"
        )
    _check_weights(weights, m, "points", points)
    basis_via = bspline_basis(knots, u_via, degree, derivatives=2)  # (3, K, m)
    return _solve(weights, basis_via, _conditions(points, tangents, end_curvatures))


def homogeneous_control_map(basis_via: torch.Tensor, points: torch.Tensor, tangents: torch.Tensor,
                            end_curvatures: torch.Tensor) -> torch.Tensor:
    """The weight-independent linear map G with ``w_j P_j = (w @ G).reshape(m, D)_j`` (Eq. 16).

    In homogeneous form (A = sum_j B_j w_j P_j, W = sum_j B_j w_j, C = A / W) the conditions of
    Eq. 16 are linear in Q_j = w_j P_j with a constant matrix and a right-hand side linear in w:

        A(u_k) = X_k W(u_k)                                            (values)
        A'(u_k) = t_k W(u_k) + X_k W'(u_k)                             (first derivatives)
        A''(u_e) = c_e W(u_e) + 2 t_e W'(u_e) + X_e W''(u_e)           (second, at both ends)

    i.e. M Q = S w with M = [B(u_k); B'(u_k); B''(u_0); B''(u_{K-1})], the B-spline (not rational)
    collocation matrix, so Q = (M^-1 S) w and every batch of weights costs one matrix product
    instead of m x m solves. M is invertible exactly when N(w) is (N(w) = L(w) M diag(w) with L
    triangular, W > 0); on the paper's via points cond(M) ~ 1e4, and the control points agree with
    an exact (40-digit) solve to ~1e-15 relative (the row-scaled solve of N(w): ~1e-14).

    Args:
        basis_via: (3, K, m) B-spline basis and two derivatives at the via parameters.
        points, tangents: (K, D). end_curvatures: (2, D).

    Returns:
        (m, m D): ``G[j, i D + d]`` = dQ_id / dw_j.
    """
    dtype = basis_via.dtype
    wide = torch.float64 if basis_via.device.type != "mps" else dtype  # solved in float64, then cast
    b0, b1, b2 = basis_via.to(wide)  # each (K, m)
    ends = [0, -1]
    X, t, c = (x.to(wide)[:, :, None] for x in (points, tangents, end_curvatures))  # (K, D, 1), (K, D, 1), (2, D, 1)
    collocation = torch.cat([b0, b1, b2[ends]])  # (m, m) M
    rhs = torch.cat([X * b0[:, None], t * b0[:, None] + X * b1[:, None],
                     c * b0[ends, None] + 2.0 * t[ends] * b1[ends, None] + X[ends] * b2[ends, None]])  # (m, D, m) S
    m, D = rhs.shape[0], rhs.shape[1]
    if collocation.device.type == "cpu" and wide == torch.float64:  # the same bits on every CPU
        G = fixed_order.solve(collocation, rhs.reshape(m, D * m)).reshape(m, D, m)  # (m, D, m)  [i, d, j]
    else:
        G = torch.linalg.solve(collocation, rhs.reshape(m, D * m)).reshape(m, D, m)
    return G.permute(2, 0, 1).reshape(m, m * D).to(dtype).contiguous()  # (m, m D)  [j, (i, d)]


# --------------------------------------------------------------------------------------
# evaluation
# --------------------------------------------------------------------------------------


def evaluate(control_points: torch.Tensor, weights: torch.Tensor, basis: torch.Tensor) -> CurveDerivatives:
    """The NURBS C(u) = sum_j R_j(u) P_j (Eq. 4) and its first two u-derivatives.

    Computed in homogeneous form: A^(r) = sum_j B_j^(r) w_j P_j and W^(r) = sum_j B_j^(r) w_j,
    then C = A / W, C' = (A' - W' C) / W, C'' = (A'' - 2 W' C' - W'' C) / W — the same curve as
    the rational basis times P, without forming the (B, 3, n, m) rational basis.

    Args:
        control_points: (B, m, D).
        weights: (B, m) positive weights.
        basis: (d + 1, n, m), d >= 2, from :func:`bspline_basis` at the evaluation parameters.

    Returns:
        :class:`CurveDerivatives` of three (B, n, D) tensors.
    """
    _tensor("basis", basis, ndim=3)
    if basis.shape[0] < 3:
        raise ValueError(f"basis must hold derivatives up to order 2, shape (>=3, n, m); got {tuple(basis.shape)}")
    m = basis.shape[2]
    _tensor("control_points", control_points, ndim=3)
    _check_weights(weights, m, "basis", basis)
    if control_points.shape[:2] != weights.shape:
        raise ValueError(
            f"control_points must have shape (B, m, D) = ({weights.shape[0]}, {m}, D); got {tuple(control_points.shape)}"
        )
    _same_kind("basis", basis, control_points=control_points)
    return _evaluate(control_points, weights, basis)


def _evaluate(control_points, weights, basis) -> CurveDerivatives:
    a = torch.einsum("rnm,bmd->rbnd", basis[:3], control_points * weights[..., None])  # (3, B, n, D)  A^(r)
    w = torch.einsum("rnm,bm->rbn", basis[:3], weights)[..., None]  # (3, B, n, 1)  W^(r)
    inv = w[0].reciprocal()  # (B, n, 1)
    # in place on the fresh buffer a; each line is one of the quotient-rule formulas above
    c0 = a[0].mul_(inv)  # (B, n, D)
    c1 = a[1].addcmul_(w[1], c0, value=-1.0).mul_(inv)  # (B, n, D)
    c2 = a[2].addcmul_(w[1], c1, value=-2.0).addcmul_(w[2], c0, value=-1.0).mul_(inv)  # (B, n, D)
    return CurveDerivatives(c0, c1, c2)


# --------------------------------------------------------------------------------------
# the weight-independent parts, precomputed once
# --------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False, repr=False)
class NurbsPath:
    """A NURBS through fixed via points whose weights vary: the parts that do not depend on them.

    Build with :meth:`build`; then :meth:`control_points` and :meth:`sample` take a batch of
    weight vectors (B, m) of this path's dtype and device. The curve depends only on the
    ratios of the weights (w and c w give the same curve).

    Fields (K via points in D dimensions, m = 2K + 2 control points, n samples):
        points: (K, D) via points X_k.
        tangents: (K, D) dC/du at u_k.
        end_curvatures: (2, D) d^2C/du^2 at u_0 and u_{K-1}.
        u_via: (K,) chord-length parameters.
        knots: (2K + 7,) knot vector (21 for K = 7).
        basis_via: (3, K, m) B-spline basis and two derivatives at u_via.
        u: (n,) sample parameters, uniform in [0, 1].
        basis: (3, n, m) B-spline basis and two derivatives at u.
        control_map: (m, m D) the linear map from weights to homogeneous control points,
            ``(w @ control_map).reshape(B, m, D) = w_j P_j`` (:func:`homogeneous_control_map`).
    """

    points: torch.Tensor
    tangents: torch.Tensor
    end_curvatures: torch.Tensor
    u_via: torch.Tensor
    knots: torch.Tensor
    basis_via: torch.Tensor
    u: torch.Tensor
    basis: torch.Tensor
    control_map: torch.Tensor

    @classmethod
    def build(
        cls,
        points: torch.Tensor,
        tangents: torch.Tensor | None = None,
        end_curvatures: torch.Tensor | None = None,
        n_samples: int = 100,
    ) -> "NurbsPath":
        """Precompute parameters, knots and basis for via points ``points`` (K, D), K >= 2, D >= 3.

        ``tangents`` (K, D) default to :func:`default_tangents`; ``end_curvatures`` (2, D)
        default to zero; ``n_samples`` >= 2 sample parameters are u_i = i / (n_samples - 1).
        """
        if not isinstance(n_samples, int) or n_samples < 2:
            raise ValueError(f"n_samples must be an int >= 2; got {n_samples!r}")
        u_via = chord_length_parameters(points)  # (K,)
        if tangents is None:
            tangents = default_tangents(points, u_via)  # (K, D)
        if end_curvatures is None:
            end_curvatures = points.new_zeros(2, points.shape[1])  # (2, D)
        _check_conditions(points, tangents, end_curvatures)
        knots = knot_vector(u_via, DEGREE)  # (2K+7,)
        u = fixed_order.linspace(n_samples, dtype=points.dtype, device=points.device)  # (n,) i / (n - 1)
        basis_via = bspline_basis(knots, u_via, DEGREE, 2)  # (3, K, m)
        return cls(
            points=points,
            tangents=tangents,
            end_curvatures=end_curvatures,
            u_via=u_via,
            knots=knots,
            basis_via=basis_via,
            u=u,
            basis=bspline_basis(knots, u, DEGREE, 2),  # (3, n, m)
            control_map=homogeneous_control_map(basis_via, points, tangents, end_curvatures),  # (m, m D)
        )

    def __repr__(self) -> str:
        K, D = self.points.shape
        return (
            f"NurbsPath(K={K}, D={D}, degree={DEGREE}, control_points={self.n_control_points}, "
            f"n_samples={self.n_samples}, dtype={self.points.dtype}, device={self.points.device})"
        )

    @property
    def degree(self) -> int:
        return DEGREE

    @property
    def n_control_points(self) -> int:
        """m = 2K + 2."""
        return self.basis.shape[2]

    @property
    def n_samples(self) -> int:
        return self.u.shape[0]

    @property
    def conditions(self) -> torch.Tensor:
        """The right-hand side R of Eq. 16: (m, D) = [points; tangents; end_curvatures]."""
        return _conditions(self.points, self.tangents, self.end_curvatures)

    def to(self, device=None, dtype=None) -> "NurbsPath":
        """A copy with every tensor field moved to ``device`` and/or cast to ``dtype``.

        Built in float64 and cast, the basis keeps float64 accuracy up to the cast.
        """
        return type(self)(**{f.name: getattr(self, f.name).to(device=device, dtype=dtype) for f in fields(self)})

    def control_points(self, weights: torch.Tensor, *, check: bool = True) -> torch.Tensor:
        """Control points (B, m, D) for weights (B, m) (Eq. 16), ``P_j = (w @ control_map)_j / w_j``.

        The product with the control map (:func:`homogeneous_control_map`) summed over the m weights in
        index order (:func:`nurbs_env.fixed_order.matmul`), so a row's control points are the same bits in
        any batch (as :func:`nurbs_env.kernels.curve_points.control_points`'s), then one division; equal to
        :func:`solve_control_points` to rounding (both within ~1e-14 of an exact solve, this one
        closer). ``check=False`` skips the checks of ``weights`` (positive, finite, shape) for
        callers that made them already.
        """
        m = self.n_control_points
        if check:
            _check_weights(weights, m, "the path", self.basis)
        homogeneous = fixed_order.matmul(weights[:, None, :], self.control_map).view(weights.shape[0], m, -1)
        return homogeneous / weights[..., None]  # (B, m, D)

    def sample(self, weights: torch.Tensor) -> NurbsSamples:
        """Control points (B, m, D) and the curve with its first two u-derivatives (B, n, D) at ``u``."""
        cp = self.control_points(weights)  # (B, m, D)
        return NurbsSamples(cp, *_evaluate(cp, weights, self.basis))

    def points_at(self, control_points: torch.Tensor, weights: torch.Tensor, rows: torch.Tensor,
                  u: torch.Tensor) -> torch.Tensor:
        """The curve C(u) of path ``rows[k]`` at ``u[k]``: parameters that differ from path to path.

        Only the p + 1 = 5 basis functions that are non-zero at u are computed (the Cox-de Boor
        triangle of The NURBS Book, A2.2, on the knot span of each u).

        Args:
            control_points: (B, m, D) from :meth:`control_points`. weights: (B, m).
            rows: (K,) int64 path index of each point. u: (K,) parameters in [0, 1].

        Returns:
            (K, D) points, equal to :meth:`sample`'s where ``u`` is a sample parameter.
        """
        t, p, m = self.knots, DEGREE, self.n_control_points
        span = (torch.searchsorted(t, u, right=True) - 1).clamp(p, m - 1)  # (K,) t[span] <= u < t[span+1]
        basis = [torch.ones_like(u)]  # N_{span-j+r}, r = 0..j, at degree j
        left, right = [None], [None]
        for j in range(1, p + 1):
            left.append(u - t[span + 1 - j])
            right.append(t[span + j] - u)
            saved = torch.zeros_like(u)
            nxt = []
            for r in range(j):
                temp = basis[r] / (right[r + 1] + left[j - r])
                nxt.append(saved + right[r + 1] * temp)
                saved = left[j - r] * temp
            basis = nxt + [saved]
        index = span[:, None] - p + torch.arange(p + 1, device=u.device)  # (K, p+1) active control points
        wb = torch.stack(basis, -1) * weights[rows[:, None], index]  # (K, p+1)  w_j N_j(u)
        cp = control_points[rows[:, None], index]  # (K, p+1, D)
        return fixed_order.sum(wb[..., None] * cp, 1) / fixed_order.sum(wb, -1)[:, None]  # (K, D)

    def points_on(self, control_points: torch.Tensor, weights: torch.Tensor, basis: torch.Tensor) -> torch.Tensor:
        """C(u) (B, n, D) at parameters shared by all paths whose basis (n, m) is precomputed
        (``bspline_basis(knots, u, derivatives=0)[0]``).

        In homogeneous form, [A, W] = sum_j B_j w_j [P_j, 1], summed over j in index order
        (:func:`nurbs_env.fixed_order.matmul`: a path's result does not depend on the batch it is in), then
        C = A / W.
        """
        B, m, D = control_points.shape
        homogeneous = torch.cat([control_points * weights[..., None], weights[..., None]], -1)  # (B, m, D+1)
        h = fixed_order.matmul(basis, homogeneous)  # (B, n, D+1)  [A, W] at the n parameters
        return h[..., :D] / h[..., D:]  # (B, n, D)
