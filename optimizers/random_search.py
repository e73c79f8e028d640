"""Uniform random search: the baseline every optimiser has to beat."""

from __future__ import annotations

import numpy as np

from .base import Optimizer

__all__ = ["RandomSearch"]


class RandomSearch(Optimizer):
    """Each ``ask`` draws ``popsize`` points uniformly in the bounds; ``tell`` only records.

    Args: those of :class:`optimizers.Optimizer`; no options of its own.
    """

    name = "random"

    def _ask(self) -> np.ndarray:
        u = self.rng.random((self.popsize, self.dim))            # (P, D) in [0, 1)
        return self.lower + (self.upper - self.lower) * u        # (P, D)

    def _tell(self, X: np.ndarray, values: np.ndarray) -> None:
        pass
