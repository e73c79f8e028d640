"""The study's view of the objective: the population's fitness per iteration.

The optimisers minimise the cost f and their history keeps the population's mean and median
*cost*; the paper plots the mean *fitness* 1 / (1 + f) of the population (Figs. 4 and 18),
which is not 1 / (1 + mean f). :class:`PopulationLog` wraps a batched objective (the
:class:`~nurbs_env.envs.objective.PathObjective`), passes every call through unchanged and keeps
the mean and median fitness of each evaluated batch.
"""

from __future__ import annotations

from typing import Any

import numpy as np


class PopulationLog:
    """A batched objective ``X (B, D) -> cost (B,)`` that also logs each batch's fitness.

    Every attribute not defined here (``bounds``, ``dim``, ``problem``, the SB3 hook
    ``make_sb3_vec_env``) is the wrapped objective's, so optimisers see the same object.

    Attributes:
        batches: one ``(mean fitness, median fitness)`` pair per call, in call order.
    """

    def __init__(self, objective: Any):
        self.objective = objective
        self.batches: list[tuple[float, float]] = []

    def __call__(self, X: np.ndarray) -> np.ndarray:
        cost = np.asarray(self.objective(X), dtype=np.float64)  # (B,)
        fitness = 1.0 / (1.0 + cost)  # (B,)
        self.batches.append((float(fitness.mean()), float(np.median(fitness))))
        return cost

    def __getattr__(self, name: str) -> Any:
        if name == "objective":  # not set yet (unpickling): avoid infinite recursion
            raise AttributeError(name)
        return getattr(self.objective, name)

    def aligned(self, iterations: int) -> np.ndarray:
        """(iterations, 2) mean and median fitness per iteration, NaN when the calls do not match
        the iterations one to one (an optimiser that drives its own evaluations, e.g. SB3)."""
        if len(self.batches) == iterations:
            return np.asarray(self.batches, dtype=np.float64).reshape(iterations, 2)
        return np.full((iterations, 2), np.nan)
