"""Batched test functions ``(B, D) -> (B,)`` with their usual domains (minimum 0 each).

Used by the tests and the benchmark. ``BENCHMARKS[name] = (function, (lower, upper), x_opt)``.
"""

from __future__ import annotations

import numpy as np

__all__ = ["BENCHMARKS", "ackley", "rastrigin", "rosenbrock", "sphere"]


def _check(X: np.ndarray) -> np.ndarray:
    X = np.asarray(X, dtype=np.float64)
    if X.ndim != 2:
        raise ValueError(f"X must have shape (B, D); got shape {X.shape}")
    return X


def sphere(X: np.ndarray) -> np.ndarray:
    """``sum x_j^2``; minimum 0 at 0."""
    X = _check(X)
    return np.einsum("bd,bd->b", X, X)                                   # (B,)


def rosenbrock(X: np.ndarray) -> np.ndarray:
    """``sum 100 (x_{j+1} - x_j^2)^2 + (1 - x_j)^2``; minimum 0 at 1."""
    X = _check(X)
    a, b = X[:, :-1], X[:, 1:]                                           # (B, D-1)
    return (100.0 * (b - a * a) ** 2 + (1.0 - a) ** 2).sum(axis=1)       # (B,)


def rastrigin(X: np.ndarray) -> np.ndarray:
    """``10 D + sum x_j^2 - 10 cos(2 pi x_j)``; minimum 0 at 0."""
    X = _check(X)
    return 10.0 * X.shape[1] + (X * X - 10.0 * np.cos(2.0 * np.pi * X)).sum(axis=1)  # (B,)


def ackley(X: np.ndarray) -> np.ndarray:
    """``-20 exp(-0.2 sqrt(mean x^2)) - exp(mean cos 2 pi x) + 20 + e``; minimum 0 at 0."""
    X = _check(X)
    r = np.sqrt(np.mean(X * X, axis=1))                                  # (B,)
    c = np.mean(np.cos(2.0 * np.pi * X), axis=1)                         # (B,)
    return -20.0 * np.exp(-0.2 * r) - np.exp(c) + 20.0 + np.e            # (B,)


BENCHMARKS = {
    "sphere": (sphere, (-5.12, 5.12), 0.0),
    "rosenbrock": (rosenbrock, (-5.0, 10.0), 1.0),
    "rastrigin": (rastrigin, (-5.12, 5.12), 0.0),
    "ackley": (ackley, (-32.768, 32.768), 0.0),
}
