"""IPOP- and BIPOP-CMA-ES: pycma's restart schedule as ask/tell optimisers (extra ``[cma]``).

The field's standard CMA-ES baselines restart pycma's ``CMAEvolutionStrategy`` whenever one of
pycma's own termination criteria fires (``tolfun``, ``tolx``, ``tolflatfitness``, ``tolstagnation``,
``maxiter``, ...):

- **IPOP** (Auger & Hansen 2005): every restart multiplies the population size by ``incpopsize``
  (2): ``lambda_k = P incpopsize^k`` for the ``k``-th run, ``P`` the optimiser's ``popsize``.
- **BIPOP** (Hansen 2009): runs alternate between that *large* regime and a *small* one, whichever
  has used fewer evaluations so far (small while ``sum(small) < bipop * max(1, sum(large))``). A
  small run draws ``u, v ~ U(0, 1)`` and starts with step ``sigma0 * 0.01^u``, population
  ``P * int(m^(v^2))`` with ``m = incpopsize^(large runs so far)``, and an iteration limit of
  ``min(maxiter0, 0.5 * sum(large) / lambda)``; the first run counts as small.

This is the schedule of ``cma.fmin2(..., restarts=..., incpopsize=..., bipop=...)`` (pycma 4.x,
``cma.evolution_strategy.fmin``), run over pycma's strategy in ask/tell form, because ``fmin2``
drives its own loop and calls the objective itself. Where it differs from ``fmin2``, and why:

- the evaluations are asked in batches of exactly ``P`` points, so a run's population size is a
  multiple of ``P``: IPOP's always is; BIPOP's small population is rounded down to one
  (``P int(m^(v^2))`` where ``fmin2`` has ``int(P m^(v^2))``);
- the random draws (each restart's uniform mean in the box, BIPOP's ``u`` and ``v``) come from the
  optimiser's generator, and run ``k`` has the pycma seed ``s + k`` (``fmin2``'s rule) with ``s``
  drawn once from it;
- no final mean is evaluated at the end of a run (``fmin2``'s ``eval_final_mean``), and the number
  of restarts is not limited (the evaluation budget ends the run; ``max_restarts`` limits it).

Both schedules begin with the same first run (population ``P``, step ``sigma0``, the same seed), so they
give the same points until pycma's criteria end that run. In 16 to 30 dimensions that takes more than
the 40 iterations of an 800-evaluation budget at ``P = 20`` (the runs of the suites stop on the budget):
there IPOP and BIPOP coincide, and the restarts tell them apart only at longer budgets.

With IPOP and those settings on both sides, the points asked are the points ``fmin2`` evaluates
(checked by the tests). Like :class:`optimizers.cma_es.CMAES`, pycma works in the box ``[0, 1]^D``
(``bounds=[0, 1]``) and seeds numpy's global generator: run one pycma optimiser at a time per process.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ._extras import require
from .base import Optimizer
from .cma_es import _QUIET, finite_values

__all__ = ["CMARestarts", "bipop", "ipop"]


class CMARestarts(Optimizer):
    """CMA-ES with IPOP or BIPOP restarts (see the module docstring), quiet and seeded from ``seed``.

    Args (besides :class:`optimizers.Optimizer`'s; ``popsize`` is ``P``, the points per ``ask`` and
    the first run's population size):
        sigma0: initial step size of a large run as a fraction of ``upper - lower`` (default 0.25).
        bipop: ``0`` for IPOP; ``> 0`` for BIPOP, the ratio of the small regime's evaluations to the
            large regime's that triggers a small run (pycma's ``bipop``; 1 for the standard BIPOP).
        incpopsize: population factor per large restart (default 2).
        max_restarts: ``None`` (default): restart as long as the budget lasts; else after that many
            restarts (small runs not counted, as in pycma) ``stop()`` reports ``{"restarts": n}``.
        cma_options: extra pycma options (not ``popsize``, ``bounds``, ``seed`` or ``maxfevals``),
            e.g. tighter termination criteria to restart sooner.

    ``info``: ``sigma`` (current step size, box units), ``restarts`` (runs started after the first),
    ``popsize`` (current population), ``regime`` (``"small"`` or ``"large"``) and ``evaluations_small``
    / ``evaluations_large``.
    """

    name = "cma-restarts"

    def __init__(self, dim: int, bounds: Any, popsize: int = 20, seed: Any = None,
                 nonfinite: str = "raise", sigma0: float = 0.25, bipop: float = 0.0,
                 incpopsize: int = 2, max_restarts: int | None = None,
                 cma_options: dict | None = None) -> None:
        super().__init__(dim, bounds, popsize, seed, nonfinite)
        self._cma = require("cma", "cma", f"the {type(self).name!r} optimiser")
        if not (np.isfinite(sigma0) and 0 < sigma0 <= 1):
            raise ValueError(f"sigma0 must be in (0, 1] (fraction of upper - lower); got {sigma0!r}")
        if not (np.isfinite(bipop) and bipop >= 0):
            raise ValueError(f"bipop must be a finite number >= 0 (0: IPOP); got {bipop!r}")
        if isinstance(incpopsize, bool) or not isinstance(incpopsize, (int, np.integer)) or incpopsize < 1:
            raise ValueError(f"incpopsize must be an integer >= 1; got {incpopsize!r}")
        if max_restarts is not None and (isinstance(max_restarts, bool) or not isinstance(max_restarts, int)
                                         or max_restarts < 0):
            raise ValueError(f"max_restarts must be None or an integer >= 0; got {max_restarts!r}")
        reserved = {"popsize", "bounds", "seed", "maxfevals"} & set(cma_options or {})
        if reserved:
            raise ValueError(f"cma_options may not set {sorted(reserved)}: the optimiser owns them")
        self.sigma0, self.bipop, self.incpopsize = float(sigma0), float(bipop), int(incpopsize)
        self.max_restarts = max_restarts
        self._options = {**_QUIET, **(cma_options or {}), "bounds": [0.0, 1.0]}
        self._seed0 = int(self.rng.integers(1, 2**31 - 2**20))
        self.runs = 0                    # runs started
        self.runs_small = 0              # small runs after the first (pycma's runs_with_small)
        self.evaluations_small: list[int] = []
        self.evaluations_large: list[int] = []
        self.regime = "small" if self.bipop else "large"
        self._maxiter0: float | None = None
        self._start(self._new_mean(), 1.0, self.popsize, None)

    # -- one run ------------------------------------------------------------------------------
    def _new_mean(self) -> np.ndarray:
        return self.rng.random(self.dim)                                        # (D,) in the box

    def _start(self, z0: np.ndarray, sigma_factor: float, lam: int, maxiter: float | None) -> None:
        opts = {**self._options, "popsize": int(lam), "seed": self._seed0 + self.runs}
        if maxiter is not None:
            opts["maxiter"] = maxiter
        self.es = self._cma.CMAEvolutionStrategy(z0, sigma_factor * self.sigma0, opts)
        if self._maxiter0 is None:
            self._maxiter0 = float(self.es.opts["maxiter"])
        self.runs += 1
        self._run_evals = 0
        self._gen_Z = np.empty((0, self.dim))   # (lambda, D) the generation being evaluated
        self._gen_values: list[np.ndarray] = []  # its told chunks, (P,) each
        self._gen_told_Z: list[np.ndarray] = []

    def _restart(self) -> None:
        """pycma's ``fmin`` restart step: account the ended run, choose the next one's regime."""
        (self.evaluations_small if self.regime == "small" else self.evaluations_large).append(self._run_evals)
        large_runs = self.runs - self.runs_small   # pycma's irun - runs_with_small for the next run
        sigma_factor, maxiter = 1.0, None
        if self.bipop and sum(self.evaluations_small) < self.bipop * max(1, sum(self.evaluations_large)):
            self.regime = "small"
            self.runs_small += 1
            u, v = self.rng.random(2)
            sigma_factor = 0.01 ** u
            multiplier = self.incpopsize ** (self.runs - self.runs_small)
            lam = self.popsize * max(1, int(multiplier ** (v * v)))
            maxiter = min(self._maxiter0, 0.5 * sum(self.evaluations_large) / lam)
        else:
            self.regime = "large"
            lam = self.popsize * self.incpopsize ** large_runs
        self._start(self._new_mean(), sigma_factor, lam, maxiter)

    @property
    def restarts(self) -> int:
        """Runs started after the first (small and large)."""
        return self.runs - 1

    # -- ask / tell ---------------------------------------------------------------------------
    def _ask(self) -> np.ndarray:
        if not self._gen_values and not len(self._gen_Z):
            self._gen_Z = np.asarray(self.es.ask(), dtype=np.float64)           # (lambda, D)
        k = len(self._gen_values) * self.popsize
        self._Z = self._gen_Z[k:k + self.popsize]                               # (P, D)
        self._X = np.clip(self.lower + (self.upper - self.lower) * self._Z, self.lower, self.upper)
        return self._X.copy()

    def _tell(self, X: np.ndarray, values: np.ndarray) -> None:
        values = finite_values(values)
        # pycma needs the genotypes it asked for; told X that differ are re-mapped into the box
        Z = self._Z if np.array_equal(X, self._X) else (X - self.lower) / (self.upper - self.lower)
        self._gen_told_Z.append(Z)
        self._gen_values.append(values)
        self._run_evals += self.popsize
        if len(self._gen_values) * self.popsize < len(self._gen_Z):
            return
        self.es.tell(list(np.concatenate(self._gen_told_Z)), np.concatenate(self._gen_values).tolist())
        self._gen_Z, self._gen_values, self._gen_told_Z = np.empty((0, self.dim)), [], []
        if self.es.stop() and not self._stop():
            self._restart()

    def _stop(self) -> dict[str, Any]:
        large_restarts = self.runs - 1 - self.runs_small
        if self.max_restarts is not None and large_restarts >= self.max_restarts and self.es.stop():
            return {"restarts": large_restarts}
        return {}

    @property
    def info(self) -> dict[str, Any]:
        return {"sigma": float(self.es.sigma), "restarts": self.restarts, "popsize": int(self.es.sp.popsize),
                "regime": self.regime, "evaluations_small": int(sum(self.evaluations_small)),
                "evaluations_large": int(sum(self.evaluations_large))}


def ipop(dim: int, bounds: Any, popsize: int = 20, seed: Any = None, **config: Any) -> CMARestarts:
    """IPOP-CMA-ES (``cma-ipop``): :class:`CMARestarts` with ``bipop=0``."""
    if "bipop" in config:
        raise ValueError("cma-ipop has no bipop option; use cma-bipop")
    opt = CMARestarts(dim, bounds, popsize, seed, bipop=0.0, **config)
    opt.name = "cma-ipop"
    return opt


def bipop(dim: int, bounds: Any, popsize: int = 20, seed: Any = None, **config: Any) -> CMARestarts:
    """BIPOP-CMA-ES (``cma-bipop``): :class:`CMARestarts` with ``bipop=1`` unless given."""
    opt = CMARestarts(dim, bounds, popsize, seed, **{"bipop": 1.0, **config})
    if opt.bipop == 0:
        raise ValueError("cma-bipop needs bipop > 0; use cma-ipop for bipop=0")
    opt.name = "cma-bipop"
    return opt
