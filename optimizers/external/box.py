"""The unit box ``[0, 1]^D`` the outside optimisers search, and the one map to the real bounds."""

from __future__ import annotations

import abc
from typing import Any

import numpy as np

from ..base import Optimizer

__all__ = ["UnitBoxOptimizer", "ranked_finite", "seed_int"]


def seed_int(rng: np.random.Generator) -> int:
    """A seed for an outside library's generator, drawn from the optimiser's own generator."""
    return int(rng.integers(0, 2**31 - 1))


def ranked_finite(values: np.ndarray) -> np.ndarray:
    """``+inf`` values (``nonfinite="worst"``) replaced by a finite value above the worst finite
    one, so a library that refuses infinities keeps the ranking. values: (P,) -> (P,)."""
    finite = np.isfinite(values)
    if finite.all():
        return values
    worst = values[finite].max() if finite.any() else 0.0
    return np.where(finite, values, worst + 1.0 + abs(worst))


class UnitBoxOptimizer(Optimizer):
    """An :class:`~optimizers.Optimizer` whose library searches ``Z`` in ``[0, 1]^D``.

    Subclasses implement :meth:`_ask_box` and :meth:`_tell_box`; this class maps
    ``X = lower + (upper - lower) Z`` both ways and tells the library which told rows are the
    points it asked for (a caller may repair points before telling them).
    """

    def __init__(self, dim: int, bounds: Any, popsize: int = 20, seed: Any = None,
                 nonfinite: str = "raise") -> None:
        super().__init__(dim, bounds, popsize, seed, nonfinite)
        self._X = np.empty((0, self.dim))

    @abc.abstractmethod
    def _ask_box(self) -> np.ndarray:
        """The next population in the unit box, (P, D)."""

    @abc.abstractmethod
    def _tell_box(self, Z: np.ndarray, values: np.ndarray, asked: np.ndarray) -> None:
        """Z (P, D) in the box, finite values (P,), asked (P,) bool: row i is the asked point i."""

    def _ask(self) -> np.ndarray:
        Z = np.asarray(self._ask_box(), dtype=np.float64)                         # (P, D)
        self._X = np.clip(self.lower + (self.upper - self.lower) * Z, self.lower, self.upper)
        return self._X.copy()

    def _tell(self, X: np.ndarray, values: np.ndarray) -> None:
        asked = np.all(X == self._X, axis=1)                                      # (P,)
        Z = np.clip((X - self.lower) / (self.upper - self.lower), 0.0, 1.0)       # (P, D)
        self._tell_box(Z, ranked_finite(values), asked)
