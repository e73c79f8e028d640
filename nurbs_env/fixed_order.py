"""Arithmetic whose bits do not depend on the batch, the thread count or the CPU's code paths.

A matrix product, a ``linalg`` solve or a reduction lets the library choose the order of its sums: MKL by
the shape of the batch and the CPU's instruction set (``MKL_CBWR``), torch's vectorised kernels by the
vector width the CPU selects (``ATEN_CPU_CAPABILITY``), and both may fuse a multiply with an add. The
functions here use only operations that IEEE 754 rounds exactly once per element (``+ - * /`` and sqrt, each
its own torch op, so nothing is fused) in an order fixed by the code, and ``math``'s libm for the
trigonometry of the few values that set up a problem. On the CPU in float64 their results are the same bits
for a row whatever rows surround it and whatever x86-64 CPU computes them (libm's results: the same libm
build, which glibc chooses by the CPU's FMA support).

They serve the problem's constants (via poses, parameters, the control map) and the small per-row products
of the torch path; the compiled kernels (:mod:`nurbs_env.kernels`) follow the same rules by construction
(numba without fastmath: no reassociation, no fused multiply-add).
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

__all__ = ["cos_sin", "cumsum", "linspace", "matmul", "norm", "solve", "sum"]


def linspace(n: int, *, dtype: torch.dtype = torch.float64, device: str | torch.device = "cpu") -> Tensor:
    """(n,) the parameters i / (n - 1), i = 0..n-1: each one correctly rounded division, 0 and 1 exact.

    ``torch.linspace`` computes its points as start + i step from both ends, with vectorised and scalar code
    paths that round differently; this is the same grid to one ulp, identical on every CPU.
    """
    if n < 2:
        raise ValueError(f"n must be >= 2; got {n!r}")
    return torch.arange(n, dtype=torch.float64, device=device).div(n - 1).to(dtype)


def sum(x: Tensor, dim: int = -1) -> Tensor:  # noqa: A001 - the reduction it replaces
    """Sum over ``dim`` in index order (x_0 + x_1) + x_2 + ...: x (..., k, ...) -> (...)."""
    parts = x.unbind(dim)
    total = parts[0]
    for part in parts[1:]:
        total = total + part
    return total


def norm(x: Tensor, dim: int = -1) -> Tensor:
    """Euclidean norm over ``dim``: sqrt of the squares summed in index order."""
    return sum(x * x, dim).sqrt()


def cumsum(x: Tensor, dim: int = -1) -> Tensor:
    """Running sums over ``dim`` in index order: (..., k, ...) -> (..., k, ...)."""
    parts = list(x.unbind(dim))
    for i in range(1, len(parts)):
        parts[i] = parts[i - 1] + parts[i]
    return torch.stack(parts, dim)


def matmul(a: Tensor, b: Tensor) -> Tensor:
    """a (..., n, k) @ b (..., k, p) -> (..., n, p), the k products summed in index order (broadcast batch)."""
    total = a[..., :, 0, None] * b[..., 0, None, :]
    for i in range(1, a.shape[-1]):
        total = total + a[..., :, i, None] * b[..., i, None, :]
    return total


def solve(a: Tensor, b: Tensor) -> Tensor:
    """x with a x = b for one square system a (m, m) and right-hand sides b (m, r): Gaussian elimination
    with partial pivoting (LAPACK's ``getrf``/``getrs`` algorithm, unblocked) in a fixed order, then one step
    of iterative refinement against the residual.

    Raises:
        ValueError: a is not square, b does not match, or a is singular (a zero pivot).
    """
    m = a.shape[0]
    if a.ndim != 2 or a.shape[1] != m or b.ndim != 2 or b.shape[0] != m:
        raise ValueError(f"solve needs a (m, m) and b (m, r); got {tuple(a.shape)} and {tuple(b.shape)}")

    lu = a.clone()
    perm = list(range(m))
    for k in range(m):  # m pivots, each one row operation on the rows below (vectorised over the columns)
        p = k + int(lu[k:, k].abs().argmax())
        if float(lu[p, k]) == 0.0:
            raise ValueError(f"solve: the matrix is singular (no pivot in column {k})")
        if p != k:
            lu[[k, p]] = lu[[p, k]]
            perm[k], perm[p] = perm[p], perm[k]
        lu[k + 1:, k] = lu[k + 1:, k] / lu[k, k]
        lu[k + 1:, k + 1:] = lu[k + 1:, k + 1:] - lu[k + 1:, k, None] * lu[k, None, k + 1:]

    def substitute(rhs: Tensor) -> Tensor:
        y = rhs[perm].clone()
        for k in range(1, m):  # L y = P rhs (unit lower triangle)
            y[k] = y[k] - sum(lu[k, :k, None] * y[:k], 0)
        for k in range(m - 1, -1, -1):  # U x = y
            if k < m - 1:
                y[k] = y[k] - sum(lu[k, k + 1:, None] * y[k + 1:], 0)
            y[k] = y[k] / lu[k, k]
        return y

    x = substitute(b)
    return x + substitute(b - matmul(a, x))


def cos_sin(q: Tensor) -> tuple[Tensor, Tensor]:
    """(cos q, sin q) of a small tensor by ``math``'s libm, element by element (the vectorised torch kernels
    round differently from the scalar ones): for the few angles that set up a problem, not for batches."""
    values = q.detach().to("cpu", torch.float64).flatten().tolist()
    as_tensor = lambda v: torch.tensor(v, dtype=torch.float64).reshape(q.shape).to(q.device, q.dtype)  # noqa: E731
    return as_tensor([math.cos(v) for v in values]), as_tensor([math.sin(v) for v in values])
