"""nurbs_env.nurbs against outside truth: scipy's BSpline and geomdl's rational B-spline curves."""

from __future__ import annotations

import re

import numpy as np
import pytest
import torch
from geomdl import NURBS
from scipy.interpolate import BSpline

from nurbs_env import nurbs as nb

F64 = torch.float64


def _via_points(K: int, D: int, seed: int) -> torch.Tensor:
    """K via points in D dims: xyz a random walk with 0.3-1.0 m steps, the rest a sign-continuous unit quaternion
    (D = 7) or random values."""
    g = torch.Generator().manual_seed(seed)
    steps = torch.randn(K - 1, 3, generator=g, dtype=F64)
    steps = steps / steps.norm(dim=1, keepdim=True) * (0.3 + 0.7 * torch.rand(K - 1, 1, generator=g, dtype=F64))
    xyz = torch.cat([torch.zeros(1, 3, dtype=F64), torch.cumsum(steps, 0)]) + torch.tensor([1.0, 0.0, 0.5], dtype=F64)
    rest = torch.randn(K, D - 3, generator=g, dtype=F64)
    if D == 7:
        rest = rest / rest.norm(dim=1, keepdim=True)
        for k in range(1, K):
            if float(rest[k] @ rest[k - 1]) < 0:
                rest[k] = -rest[k]
    return torch.cat([xyz, rest], 1)  # (K, D)


VIA_SETS = {"K7-D7": (7, 7, 0), "K4-D3": (4, 3, 1), "K9-D5": (9, 5, 2)}


def _corners(m: int) -> torch.Tensor:
    alt = torch.tensor([1.0, 10.0] * (m // 2), dtype=F64)
    return torch.stack([torch.ones(m, dtype=F64), 10 * torch.ones(m, dtype=F64), alt, alt.flip(0)])  # (4, m)


def _weights(B: int, m: int, seed: int, corners: bool = True) -> torch.Tensor:
    w = 1 + 9 * torch.rand(B, m, generator=torch.Generator().manual_seed(seed), dtype=F64)
    return torch.cat([w, _corners(m)]) if corners else w  # (B [+4], m)


@pytest.fixture(params=list(VIA_SETS))
def path(request) -> nb.NurbsPath:
    K, D, seed = VIA_SETS[request.param]
    return nb.NurbsPath.build(_via_points(K, D, seed))


@pytest.fixture
def paper_path() -> nb.NurbsPath:
    return nb.NurbsPath.build(_via_points(7, 7, 0))


def _rel(err: torch.Tensor, ref: torch.Tensor) -> float:
    return float(err.abs().max() / ref.abs().max().clamp_min(1e-300))


# ---------------------------------------------------------------- parameters and knots


def test_chord_length_parameters_use_xyz_only():
    X = _via_points(7, 7, 0)
    d = np.linalg.norm(np.diff(X[:, :3].numpy(), axis=0), axis=1)
    expected = np.concatenate([[0.0], np.cumsum(d)]) / d.sum()
    u = nb.chord_length_parameters(X)
    np.testing.assert_allclose(u.numpy(), expected, rtol=0, atol=1e-15)
    assert float(u[0]) == 0.0 and float(u[-1]) == 1.0
    Y = X.clone()
    Y[:, 3:] = 100 * torch.randn(7, 4, generator=torch.Generator().manual_seed(5), dtype=F64)
    assert torch.equal(nb.chord_length_parameters(Y), u)


@pytest.mark.parametrize("K", [2, 3, 7, 10])
def test_knot_vector_layout(K):
    u = nb.chord_length_parameters(_via_points(K, 3, K))
    t = nb.knot_vector(u)
    assert t.shape == (2 * K + 7,)
    expected = [0.0] * 5
    for k in range(K - 1):
        expected.append(0.5 * float(u[k] + u[k + 1]))
        if k < K - 2:
            expected.append(float(u[k + 1]))
    expected += [1.0] * 5
    np.testing.assert_allclose(t.numpy(), expected, rtol=0, atol=1e-15)
    assert bool((t[1:] >= t[:-1]).all())
    if K == 7:
        assert t.shape == (21,) and t.shape[0] - 5 == 16  # the paper: 21 knots, 16 control points


# ---------------------------------------------------------------- basis vs scipy


def _scipy_basis(knots: np.ndarray, u: np.ndarray, nu: int, p: int = 4) -> np.ndarray:
    m = len(knots) - p - 1
    return BSpline(knots, np.eye(m), p)(u, nu=nu)  # (n, m)


def test_basis_matches_scipy(path):
    t = path.knots.numpy()
    rng = np.random.default_rng(0)
    u = np.unique(np.concatenate([[0.0, 1.0], t, path.u_via.numpy(), np.linspace(0, 1, 257), rng.random(300)]))
    ours = nb.bspline_basis(path.knots, torch.tensor(u), 4, 2).numpy()  # (3, n, m)
    m = len(t) - 5
    assert ours.shape == (3, len(u), m)
    design = BSpline.design_matrix(u, t, 4).toarray()
    np.testing.assert_allclose(ours[0], design, rtol=0, atol=1e-14)
    for r in range(3):
        ref = _scipy_basis(t, u, r)
        assert np.abs(ours[r] - ref).max() <= 1e-12 * max(1.0, np.abs(ref).max()), r
    np.testing.assert_allclose(ours[0].sum(1), 1.0, rtol=0, atol=1e-14)  # partition of unity
    np.testing.assert_allclose(ours[1:].sum(2), 0.0, rtol=0, atol=1e-10 * np.abs(ours[2]).max())
    assert (ours[0] >= 0).all()
    assert abs(ours[0][0, 0] - 1) < 1e-14 and abs(ours[0][-1, -1] - 1) < 1e-14  # clamped; last span closed at u = 1


def test_basis_other_degrees_match_scipy():
    rng = np.random.default_rng(3)
    for p in (1, 2, 3, 5):
        t = np.concatenate([np.zeros(p + 1), np.sort(rng.random(6)), np.ones(p + 1)])
        u = np.concatenate([[0.0, 1.0], rng.random(50)])
        ours = nb.bspline_basis(torch.tensor(t), torch.tensor(u), p, 3).numpy()
        for r in range(4):
            ref = _scipy_basis(t, u, r, p) if r <= p else np.zeros_like(ours[r])
            assert np.abs(ours[r] - ref).max() <= 1e-11 * max(1.0, np.abs(ref).max()), (p, r)


def test_rational_basis_quotient_rule_vs_scipy(paper_path):
    t = paper_path.knots.numpy()
    u = np.linspace(0, 1, 101)
    w = _weights(3, 16, 7)
    R = nb.rational_basis(nb.bspline_basis(paper_path.knots, torch.tensor(u)), w).numpy()  # (B, 3, n, m)
    assert R.shape == (7, 3, 101, 16)
    B0, B1, B2 = (_scipy_basis(t, u, r) for r in range(3))
    for b, wb in enumerate(w.numpy()):
        W0, W1, W2 = B0 @ wb, B1 @ wb, B2 @ wb  # (n,)
        R0 = B0 * wb / W0[:, None]
        R1 = (B1 * wb - R0 * W1[:, None]) / W0[:, None]
        R2 = (B2 * wb - 2 * R1 * W1[:, None] - R0 * W2[:, None]) / W0[:, None]
        for r, ref in enumerate((R0, R1, R2)):
            assert np.abs(R[b, r] - ref).max() <= 1e-12 * max(1.0, np.abs(ref).max())
    np.testing.assert_allclose(R[:, 0].sum(-1), 1.0, atol=1e-14)
    np.testing.assert_allclose(R[:, 1:].sum(-1), 0.0, atol=1e-9)


# ---------------------------------------------------------------- interpolation conditions


@pytest.mark.parametrize("custom", [False, True], ids=["default-conditions", "custom-conditions"])
def test_curve_meets_every_condition(custom):
    X = _via_points(7, 7, 0)
    g = torch.Generator().manual_seed(11)
    tangents = torch.randn(7, 7, generator=g, dtype=F64) * 3 if custom else None
    curv = torch.randn(2, 7, generator=g, dtype=F64) * 10 if custom else None
    path = nb.NurbsPath.build(X, tangents, curv)
    w = _weights(64, 16, 1)
    cp = path.control_points(w)  # (B, 16, 7)
    at_via = nb.evaluate(cp, w, path.basis_via)  # each (B, 7, 7)
    t_ref = tangents if custom else nb.default_tangents(X, path.u_via)
    c_ref = curv if custom else torch.zeros(2, 7, dtype=F64)
    assert _rel(at_via.points - X, X) <= 1e-8
    assert _rel(at_via.first - t_ref, t_ref) <= 1e-8
    c_err = at_via.second[:, [0, -1]] - c_ref
    assert float(c_err.abs().max()) <= 1e-8 * max(1.0, float(c_ref.abs().max()))
    # the residual of the unscaled Eq. 16 (entries of N up to ~1e6: the second-derivative rows)
    N = nb.system_matrix(w, path.basis_via, scaled=False)
    assert _rel(N @ cp - path.conditions, path.conditions) <= 1e-9


def _exact_control_points(path: nb.NurbsPath, w: torch.Tensor) -> np.ndarray:
    """Eq. 16 solved in exact rational arithmetic on the float64 basis, conditions and weights (m, D):
    Gauss-Jordan on N(w) = [R(u_k); R'(u_k); R''(u_0); R''(u_{K-1})] built from the quotient rule."""
    from fractions import Fraction as Q

    b = [[[Q(x) for x in row] for row in r] for r in path.basis_via.tolist()]  # (3, K, m)
    wq = [Q(x) for x in w.tolist()]
    K, m = len(b[0]), len(wq)

    def rational(k: int) -> list[list[Q]]:  # R, R', R'' at u_k, each (m,)
        W = [sum(b[r][k][j] * wq[j] for j in range(m)) for r in range(3)]
        r0 = [b[0][k][j] * wq[j] / W[0] for j in range(m)]
        r1 = [(b[1][k][j] * wq[j] - W[1] * r0[j]) / W[0] for j in range(m)]
        r2 = [(b[2][k][j] * wq[j] - 2 * W[1] * r1[j] - W[2] * r0[j]) / W[0] for j in range(m)]
        return [r0, r1, r2]

    R = [rational(k) for k in range(K)]
    N = [R[k][0] for k in range(K)] + [R[k][1] for k in range(K)] + [R[0][2], R[K - 1][2]]
    A = [row + [Q(x) for x in rhs] for row, rhs in zip(N, path.conditions.tolist())]  # (m, m + D)
    for c in range(m):
        p = next(i for i in range(c, m) if A[i][c] != 0)
        A[c], A[p] = A[p], A[c]
        A[c] = [x / A[c][c] for x in A[c]]
        for i in range(m):
            if i != c and A[i][c] != 0:
                f = A[i][c]
                A[i] = [x - f * y for x, y in zip(A[i], A[c])]
    return np.array([[float(x) for x in row[m:]] for row in A])


def test_control_points_equal_an_exact_solve():
    """The homogeneous map (one product per batch) against Eq. 16 solved exactly, and beside the
    row-scaled LU solve of :func:`nurbs.solve_control_points`: both to rounding, the map closer."""
    path = nb.NurbsPath.build(_via_points(7, 7, 0))
    w = torch.cat([_weights(2, 16, 7, corners=False), _corners(16)[2:]])  # random, alternating 1/10
    ours = path.control_points(w)
    lu = nb.solve_control_points(w, path.u_via, path.knots, path.points, path.tangents, path.end_curvatures)
    for b in range(w.shape[0]):
        exact = torch.from_numpy(_exact_control_points(path, w[b]))
        assert _rel(ours[b] - exact, exact) <= 5e-15, b
        assert _rel(lu[b] - exact, exact) <= 1e-13, b


def test_default_tangents_formula():
    X = _via_points(7, 7, 0)
    u = nb.chord_length_parameters(X)
    t = nb.default_tangents(X, u)
    for k, expected in ((0, (X[1] - X[0]) / (u[1] - u[0])), (3, (X[4] - X[2]) / (u[4] - u[2])), (6, (X[6] - X[5]) / (u[6] - u[5]))):
        assert _rel(t[k] - expected, expected) <= 1e-14, k


# ---------------------------------------------------------------- independent evaluations


def _geomdl(cp: np.ndarray, w: np.ndarray, knots: np.ndarray, u: np.ndarray) -> np.ndarray:
    curve = NURBS.Curve()
    curve.degree = 4
    curve.ctrlptsw = [list(p * wi) + [wi] for p, wi in zip(cp, w)]
    curve.knotvector = list(knots)
    return np.array([curve.derivatives(float(x), order=2) for x in u])  # (n, 3, D)


def test_samples_match_geomdl(path):
    w = torch.cat([_weights(2, path.n_control_points, 2, corners=False), _corners(path.n_control_points)[2:]])
    s = path.sample(w)
    for b in range(w.shape[0]):
        ref = _geomdl(s.control_points[b].numpy(), w[b].numpy(), path.knots.numpy(), path.u.numpy())
        for r, ours in enumerate((s.points, s.first, s.second)):
            assert _rel(ours[b] - torch.from_numpy(ref[:, r]), torch.from_numpy(ref[:, r])) <= 1e-10, (b, r)
        # the solved control points, evaluated by geomdl alone, meet Eq. 16's conditions
        at_via = torch.from_numpy(_geomdl(s.control_points[b].numpy(), w[b].numpy(), path.knots.numpy(), path.u_via.numpy()))
        assert _rel(at_via[:, 0] - path.points, path.points) <= 1e-8
        assert _rel(at_via[:, 1] - path.tangents, path.tangents) <= 1e-8
        assert float(at_via[[0, -1], 2].abs().max()) <= 1e-8 * float(at_via[:, 2].abs().max())


def test_samples_match_scipy_quotient_rule(path):
    w = _weights(8, path.n_control_points, 3)
    s = path.sample(w)
    u = path.u.numpy()
    for b in range(w.shape[0]):
        wb = w[b].numpy()
        hom = BSpline(path.knots.numpy(), np.c_[s.control_points[b].numpy() * wb[:, None], wb], 4)
        h0, h1, h2 = hom(u), hom(u, nu=1), hom(u, nu=2)  # (n, D+1)
        c0 = h0[:, :-1] / h0[:, -1:]
        c1 = (h1[:, :-1] - h1[:, -1:] * c0) / h0[:, -1:]
        c2 = (h2[:, :-1] - 2 * h1[:, -1:] * c1 - h2[:, -1:] * c0) / h0[:, -1:]
        for ours, ref in zip((s.points, s.first, s.second), (c0, c1, c2)):
            assert _rel(ours[b] - torch.from_numpy(ref), torch.from_numpy(ref)) <= 1e-10


def test_evaluate_equals_rational_basis_times_control_points(paper_path):
    w = _weights(5, 16, 4)
    s = paper_path.sample(w)
    R = nb.rational_basis(paper_path.basis, w)  # (B, 3, n, m)
    direct = torch.einsum("brnm,bmd->brnd", R, s.control_points)
    for r, ours in enumerate((s.points, s.first, s.second)):
        assert _rel(ours - direct[:, r], direct[:, r]) <= 1e-11


@pytest.mark.parametrize("name", ["paper", *VIA_SETS])
def test_control_points_of_a_row_do_not_depend_on_its_batch(name, paper_path):
    """Bit-equal whatever batch a weight vector is evaluated in (so chunked evaluations equal one call)."""
    path = paper_path if name == "paper" else nb.NurbsPath.build(_via_points(*VIA_SETS[name]))
    w = _weights(1100, path.n_control_points, 8, corners=False)
    whole = path.control_points(w)
    for size in (1, 7, 23, 516):
        assert torch.equal(torch.cat([path.control_points(c) for c in w[:1100 // size * size].split(size)]),
                           whole[:1100 // size * size]), size


def test_points_on_a_shared_grid_equal_the_samples_and_do_not_depend_on_the_batch(path):
    """``points_on`` (one product over the homogeneous coordinates) against :meth:`NurbsPath.sample` and
    geomdl, and bit-equal whatever batch a row is in."""
    w = torch.cat([_weights(40, path.n_control_points, 9, corners=False), _corners(path.n_control_points)])
    cp = path.control_points(w)
    basis = nb.bspline_basis(path.knots, path.u, nb.DEGREE, 0)[0]  # (n, m)
    ours = path.points_on(cp, w, basis)  # (B, n, D)
    assert _rel(ours - path.sample(w).points, path.sample(w).points) <= 1e-14
    ref = torch.from_numpy(_geomdl(cp[-1].numpy(), w[-1].numpy(), path.knots.numpy(), path.u.numpy())[:, 0])
    assert _rel(ours[-1] - ref, ref) <= 1e-12
    assert torch.equal(torch.cat([path.points_on(c, x, basis) for c, x in zip(cp.split(7), w.split(7))]), ours)
    assert torch.equal(path.points_on(cp[:1], w[:1], basis), ours[:1])


def test_function_api_equals_path_object(paper_path):
    p = paper_path
    w = _weights(6, 16, 5)
    cp = nb.solve_control_points(w, p.u_via, p.knots, p.points, p.tangents, p.end_curvatures)
    assert _rel(p.control_points(w) - cp, cp) <= 1e-13  # the object uses the homogeneous map, the function LU
    assert torch.equal(p.control_points(w, check=False), p.control_points(w))
    # the samples i / (n - 1), each a correctly rounded quotient (torch.linspace rounds by its code path)
    assert torch.equal(p.u, torch.from_numpy(np.array([i / 99 for i in range(100)])))
    assert (p.u - torch.linspace(0, 1, 100, dtype=F64)).abs().max() <= 2 ** -52


# ---------------------------------------------------------------- invariances, batching, determinism


def test_scale_invariance(paper_path):
    w = _weights(32, 16, 6)
    a, b = paper_path.sample(w), paper_path.sample(3.7 * w)
    for x, y in zip(a, b):
        assert _rel(x - y, x) <= 1e-10


def test_batch_equals_loop_and_is_deterministic(paper_path):
    w = _weights(12, 16, 8)
    batched = paper_path.sample(w)
    looped = [paper_path.sample(w[i : i + 1]) for i in range(w.shape[0])]
    for field, x in zip(batched._fields, batched):
        y = torch.cat([getattr(s, field) for s in looped])
        assert _rel(x - y, y) <= 1e-12, field  # equal up to summation order in the batched kernels
    again = paper_path.sample(w.clone())
    for x, y in zip(batched, again):
        assert torch.equal(x, y)


def test_conditioning_and_no_nan(paper_path):
    w = _weights(10_000, 16, 9)  # 10,000 random + the 4 corners
    some = torch.cat([w[:2000], w[-4:]])  # condition numbers of 2,000 random and the corners
    raw = torch.linalg.cond(nb.system_matrix(some, paper_path.basis_via, scaled=False))
    scaled = torch.linalg.cond(nb.system_matrix(some, paper_path.basis_via))
    assert float(raw.max()) > 1e5  # the scaling matters
    assert float(scaled.max()) < 1e3  # measured max ~5.8e2 (alternating 1/10) on these via points
    s = paper_path.sample(w)
    for x in s:
        assert bool(torch.isfinite(x).all())


# ---------------------------------------------------------------- dtype and device


def test_float32_follows_and_agrees():
    X = _via_points(7, 7, 0)
    p64 = nb.NurbsPath.build(X)
    w = _weights(16, 16, 10)
    ref = p64.sample(w)
    for p32 in (nb.NurbsPath.build(X.float()), p64.to(dtype=torch.float32)):
        s = p32.sample(w.float())
        for x, y in zip(s, ref):
            assert x.dtype == torch.float32
            assert _rel(x.double() - y, y) <= 2e-4
    with pytest.raises(ValueError, match="weights"):
        p64.sample(w.float())


@pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device on this machine")
def test_cuda_follows_input():
    p = nb.NurbsPath.build(_via_points(7, 7, 0))
    w = _weights(16, 16, 10)
    s = p.to(device="cuda").sample(w.cuda())
    ref = p.sample(w)
    for x, y in zip(s, ref):
        assert x.device.type == "cuda"
        assert _rel(x.cpu() - y, y) <= 1e-10


# ---------------------------------------------------------------- validation


def test_bad_weights_are_refused(paper_path):
    good = _weights(2, 16, 0, corners=False)
    bad = {
        "shape (B, 16)": good[:, :15],
        "shape (B, 16) ": good[0],
        "positive": torch.cat([good[:1], -good[1:]]),
        "positive ": good * 0,
        "finite": good.clone().index_put_((torch.tensor([0]), torch.tensor([3])), torch.tensor(float("nan"), dtype=F64)),
        "finite ": good.clone().index_put_((torch.tensor([1]), torch.tensor([0])), torch.tensor(float("inf"), dtype=F64)),
        "floating": torch.ones(2, 16, dtype=torch.int64),
        "torch.Tensor": good.numpy(),
    }
    for expected, w in bad.items():
        with pytest.raises(ValueError, match="weights.*" + re.escape(expected.strip())):
            paper_path.sample(w)
        with pytest.raises(ValueError, match="weights"):
            nb.rational_basis(paper_path.basis, w)


def test_bad_points_parameters_and_knots_are_refused():
    X = _via_points(7, 7, 0)
    u = nb.chord_length_parameters(X)
    with pytest.raises(ValueError, match=r"points must have shape \(K >= 2, D >= 3\)"):
        nb.chord_length_parameters(X[:, :2])
    with pytest.raises(ValueError, match="points must have 2 dimensions"):
        nb.NurbsPath.build(X[None])
    with pytest.raises(ValueError, match="distinct consecutive xyz"):
        nb.chord_length_parameters(torch.cat([X[:2], X[1:]]))
    with pytest.raises(ValueError, match="points must be finite"):
        nb.NurbsPath.build(X.clone().fill_(float("nan")))
    with pytest.raises(ValueError, match="u must be strictly increasing"):
        nb.knot_vector(u[[0, 2, 1, 3, 4, 5, 6]])
    with pytest.raises(ValueError, match="u must start at 0 and end at 1"):
        nb.knot_vector(u * 0.5)
    with pytest.raises(ValueError, match="tangents must have shape"):
        nb.NurbsPath.build(X, tangents=torch.zeros(6, 7, dtype=F64))
    with pytest.raises(ValueError, match="end_curvatures must have shape"):
        nb.NurbsPath.build(X, end_curvatures=torch.zeros(7, dtype=F64))
    with pytest.raises(ValueError, match="tangents must have the dtype"):
        nb.NurbsPath.build(X, tangents=torch.zeros(7, 7))
    with pytest.raises(ValueError, match="n_samples"):
        nb.NurbsPath.build(X, n_samples=1)
    knots = nb.knot_vector(u)
    with pytest.raises(ValueError, match="u must lie in"):
        nb.bspline_basis(knots, torch.tensor([0.5, 1.0 + 1e-9], dtype=F64))
    with pytest.raises(ValueError, match="knots must be non-decreasing"):
        nb.bspline_basis(knots.flip(0), u)
    w = _weights(1, 16, 0, corners=False)
    with pytest.raises(ValueError, match="knots must give m = 2K \\+ 2 = 16"):
        nb.solve_control_points(w, u, nb.knot_vector(u, 3), X, nb.default_tangents(X, u), torch.zeros(2, 7, dtype=F64))
    p = nb.NurbsPath.build(X)
    with pytest.raises(ValueError, match="control_points must have shape"):
        nb.evaluate(torch.zeros(1, 15, 7, dtype=F64), w, p.basis)
    with pytest.raises(ValueError, match="basis must hold derivatives up to order 2"):
        nb.evaluate(torch.zeros(1, 16, 7, dtype=F64), w, p.basis[:2])
