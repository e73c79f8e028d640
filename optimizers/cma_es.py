"""CMA-ES baseline: a thin ask/tell wrapper of pycma's ``CMAEvolutionStrategy`` (extra ``[cma]``).

pycma works in the normalised box ``[0, 1]^D`` (``bounds=[0, 1]``, pycma's default
``BoundTransform``, so every asked point is feasible); :meth:`CMAES._to_box` /
:meth:`CMAES._from_box` are the one affine map to and from the real bounds. With equal ranges
this is the same as passing the real bounds and ``sigma0 = 0.25 (upper - lower)``.

``restart_below`` (off by default) restarts the search from a new uniform mean with ``sigma0``, the same
population size and a new seed from the generator, when the step size falls below that fraction of the range:
on ``paper-obstacle`` a run without restarts can converge onto a path with a few samples in collision (each
costs the same flat penalty, so only time and length rank such paths) with its step size collapsed from 0.24 to
3e-5-3e-4, and never leave it. ``restart_below=1e-3`` lets such a run start again elsewhere (the measured
effect on ``paper-obstacle`` is in the documentation's page ``docs/rl-baselines.md``).
A run is identical to one without restarts up to its first restart, so a restart never lowers the best found.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ._extras import require
from .base import Optimizer

__all__ = ["CMAES"]

# pycma's own termination criteria are switched off: an optimiser stops at the budget unless
# told otherwise (honor_cma_stop=True reports pycma's reasons through stop()).
_NO_TERMINATION = {
    "tolfun": 0, "tolfunhist": 0, "tolfunrel": 0, "tolx": 0, "tolstagnation": np.inf,
    "tolflatfitness": np.inf, "tolconditioncov": np.inf, "tolfacupx": np.inf,
    "tolupsigma": np.inf, "tolxstagnation": False, "maxiter": np.inf, "maxfevals": np.inf,
}
_QUIET = {"verbose": -9, "verb_log": 0, "verb_disp": 0, "verb_plot": 0, "verb_time": False}


def finite_values(values: np.ndarray) -> np.ndarray:
    """values (P,) with every non-finite one replaced by one worse than the worst finite value (pycma ranks
    what it is told and refuses NaN): an infeasible point ranks last."""
    finite = np.isfinite(values)
    if finite.all():
        return values
    worst = values[finite].max() if finite.any() else 0.0
    return np.where(finite, values, worst + 1.0 + abs(worst))


class CMAES(Optimizer):
    """CMA-ES (Hansen) via pycma, quiet (no prints, no files) and seeded from ``seed``.

    Args (besides :class:`optimizers.Optimizer`'s):
        sigma0: initial step size as a fraction of ``upper - lower`` (default 0.25).
        x0: initial mean (D,) in real units; default uniform in the bounds from the generator.
        honor_cma_stop: report pycma's termination reasons (tolfun, ...) through ``stop()``.
        restart_below: restart (new uniform mean, ``sigma0``, new seed) once pycma's step size falls below this
            fraction of ``upper - lower`` (None: never; the module docstring says when it matters).
        cma_options: extra pycma options (override the defaults above, not ``popsize``,
            ``bounds`` or ``seed``).
    ``tell`` hands pycma ``+inf`` values (``nonfinite="worst"``) as a finite value above the
    batch's worst finite one, so the ranking is kept.
    """

    name = "cma"

    def __init__(self, dim: int, bounds: Any, popsize: int = 20, seed: Any = None,
                 nonfinite: str = "raise", sigma0: float = 0.25, x0: Any = None,
                 honor_cma_stop: bool = False, cma_options: dict | None = None,
                 restart_below: float | None = None) -> None:
        super().__init__(dim, bounds, popsize, seed, nonfinite)
        cma = require("cma", "cma", "the 'cma' optimiser")
        if not (np.isfinite(sigma0) and 0 < sigma0 <= 1):
            raise ValueError(f"sigma0 must be in (0, 1] (fraction of upper - lower); got {sigma0!r}")
        if x0 is None:
            z0 = self.rng.random(self.dim)                                      # (D,)
        else:
            x0 = np.asarray(x0, dtype=np.float64)
            if x0.shape != (self.dim,) or np.any(x0 < self.lower) or np.any(x0 > self.upper):
                raise ValueError(f"x0 must have shape ({self.dim},) inside the bounds; got {x0!r}")
            z0 = self._to_box(x0)
        if restart_below is not None and not (np.isfinite(restart_below) and 0 < restart_below < sigma0):
            raise ValueError(f"restart_below must be None or in (0, sigma0 = {sigma0!r}); got {restart_below!r}")
        self._options = {**_NO_TERMINATION, **_QUIET, **(cma_options or {}),
                         "bounds": [0.0, 1.0], "popsize": self.popsize}
        self.honor_cma_stop = bool(honor_cma_stop)
        self.sigma0, self.restart_below, self.restarts = float(sigma0), restart_below, 0
        self._cma = cma
        self.es = self._strategy(z0)
        self._Z = self._X = np.empty((0, self.dim))

    def _strategy(self, z0: np.ndarray):
        """A pycma strategy from the box point z0 (D,) with ``sigma0`` and a seed from the generator."""
        opts = {**self._options, "seed": int(self.rng.integers(1, 2**31 - 1))}
        return self._cma.CMAEvolutionStrategy(z0, self.sigma0, opts)

    def _to_box(self, X: np.ndarray) -> np.ndarray:
        return (X - self.lower) / (self.upper - self.lower)                    # (..., D)

    def _from_box(self, Z: np.ndarray) -> np.ndarray:
        return self.lower + (self.upper - self.lower) * Z                      # (..., D)

    def _ask(self) -> np.ndarray:
        self._Z = np.asarray(self.es.ask(), dtype=np.float64)                  # (P, D)
        self._X = np.clip(self._from_box(self._Z), self.lower, self.upper)     # (P, D)
        return self._X.copy()

    def _tell(self, X: np.ndarray, values: np.ndarray) -> None:
        values = finite_values(values)
        # pycma needs the genotypes it asked for; told X that differ are re-mapped into the box
        Z = self._Z if np.array_equal(X, self._X) else self._to_box(X)
        self.es.tell(list(Z), values.tolist())
        if self.restart_below is not None and self.es.sigma < self.restart_below:
            self.restarts += 1
            self.es = self._strategy(self.rng.random(self.dim))

    def _stop(self) -> dict[str, Any]:
        return dict(self.es.stop()) if self.honor_cma_stop else {}

    @property
    def info(self) -> dict[str, Any]:
        return {"sigma": float(self.es.sigma), "restarts": self.restarts}
