"""nurbs_env.fixed_order against independent references (scipy, numpy, torch within rounding), and the
property it exists for: a row's result does not depend on the rows around it."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg
import torch

from nurbs_env import fixed_order

F64 = torch.float64


def test_solve_matches_scipy_and_refuses_a_singular_matrix():
    rng = np.random.default_rng(3)
    for m in (1, 4, 16):
        a = rng.normal(size=(m, m)) + m * np.eye(m)
        b = rng.normal(size=(m, 5))
        x = fixed_order.solve(torch.from_numpy(a), torch.from_numpy(b)).numpy()
        ref = scipy.linalg.solve(a, b)
        assert np.abs(x - ref).max() <= 1e-13 * np.abs(ref).max()
    with pytest.raises(ValueError, match="singular"):
        fixed_order.solve(torch.zeros(3, 3, dtype=F64), torch.ones(3, 1, dtype=F64))
    with pytest.raises(ValueError, match=r"a \(m, m\) and b \(m, r\)"):
        fixed_order.solve(torch.zeros(3, 2, dtype=F64), torch.ones(3, 1, dtype=F64))


def test_matmul_equals_torch_to_rounding_and_a_row_does_not_depend_on_its_batch():
    rng = np.random.default_rng(4)
    a = torch.from_numpy(rng.normal(size=(1100, 1, 16)))
    g = torch.from_numpy(rng.normal(size=(16, 112)))
    got = fixed_order.matmul(a, g)
    assert torch.allclose(got, a @ g, rtol=0, atol=1e-13)
    for rows in (slice(0, 1), slice(5, 12), slice(100, 616)):
        assert torch.equal(fixed_order.matmul(a[rows], g), got[rows])


def test_reductions_are_in_index_order():
    x = torch.tensor([1.0, 1e-16, 1e-16, -1.0], dtype=F64)
    # (((1 + 1e-16) + 1e-16) - 1) = 0 in index order; another order would give 2e-16
    assert float(fixed_order.sum(x)) == 0.0
    rng = np.random.default_rng(5)
    v = torch.from_numpy(rng.normal(size=(7, 3, 9)))
    assert torch.allclose(fixed_order.sum(v, 1), v.sum(1), rtol=0, atol=1e-14)
    assert torch.allclose(fixed_order.norm(v), torch.linalg.vector_norm(v, dim=-1), rtol=1e-15, atol=0)
    assert torch.allclose(fixed_order.cumsum(v, 2), torch.cumsum(v, 2), rtol=0, atol=1e-14)


def test_linspace_is_each_correctly_rounded_quotient():
    for n in (2, 3, 100, 1001):
        u = fixed_order.linspace(n)
        assert u[0] == 0.0 and u[-1] == 1.0
        assert u.tolist() == [i / (n - 1) for i in range(n)]
        assert (u - torch.linspace(0, 1, n, dtype=F64)).abs().max() <= 2 ** -52
    with pytest.raises(ValueError, match="n must be >= 2"):
        fixed_order.linspace(1)


def test_cos_sin_are_libm_values():
    q = torch.tensor([[0.0, 1.0, -2.5], [math.pi, 1e-9, 100.0]], dtype=F64)
    c, s = fixed_order.cos_sin(q)
    assert c.shape == q.shape and s.dtype == F64
    assert c.flatten().tolist() == [math.cos(v) for v in q.flatten().tolist()]
    assert s.flatten().tolist() == [math.sin(v) for v in q.flatten().tolist()]
