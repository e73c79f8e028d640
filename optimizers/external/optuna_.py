"""Optuna's samplers as ``optuna:<sampler>`` (extra ``[optuna]``): ``tpe``
(``TPESampler``), ``cmaes`` (``CmaEsSampler`` with ``popsize`` = the population) and ``random``.

Each design variable is a ``FloatDistribution(0, 1)`` (the unit box, mapped to the bounds); the
study minimises and is kept in memory. A population is ``popsize`` trials asked before any is
told. Optuna's per-trial log lines are silenced while this adapter asks and tells (its verbosity
is restored afterwards).
"""

from __future__ import annotations

import contextlib
from typing import Any

import numpy as np

from .._extras import require
from .box import UnitBoxOptimizer, seed_int

__all__ = ["OptunaOptimizer", "SAMPLERS", "make"]

SAMPLERS = ("tpe", "cmaes", "random")


@contextlib.contextmanager
def _quiet(optuna):
    level = optuna.logging.get_verbosity()
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    try:
        yield
    finally:
        optuna.logging.set_verbosity(level)


class OptunaOptimizer(UnitBoxOptimizer):
    """An Optuna sampler behind ask/tell.

    Args (besides :class:`optimizers.Optimizer`'s):
        sampler: one of :data:`SAMPLERS`.
        sampler_options: keyword options of the sampler class (not ``seed``; for ``cmaes`` not
            ``popsize``), e.g. ``{"n_startup_trials": 20}`` for TPE.
    Told points that differ from the asked ones are added as new completed trials (the asked
    trial is marked failed), so the sampler learns from what was evaluated.
    """

    def __init__(self, dim: int, bounds: Any, popsize: int = 20, seed: Any = None,
                 nonfinite: str = "raise", sampler: str = "tpe",
                 sampler_options: dict | None = None) -> None:
        super().__init__(dim, bounds, popsize, seed, nonfinite)
        if sampler not in SAMPLERS:
            raise ValueError(f"unknown Optuna sampler {sampler!r}; known: {', '.join(SAMPLERS)}")
        optuna = require("optuna", "optuna", f"the 'optuna:{sampler}' optimiser")
        if sampler == "cmaes":
            require("cmaes", "optuna", "the 'optuna:cmaes' optimiser")
        self.name = f"optuna:{sampler}"
        opts = {**(sampler_options or {}), "seed": seed_int(self.rng)}
        cls = {"tpe": optuna.samplers.TPESampler, "cmaes": optuna.samplers.CmaEsSampler,
               "random": optuna.samplers.RandomSampler}[sampler]
        if sampler == "cmaes":
            opts["popsize"] = self.popsize
        self._optuna = optuna
        with _quiet(optuna):
            self.study = optuna.create_study(direction="minimize", sampler=cls(**opts))
        self._keys = [f"x{j}" for j in range(self.dim)]
        self._space = {k: optuna.distributions.FloatDistribution(0.0, 1.0) for k in self._keys}
        self._trials: list = []

    def _ask_box(self) -> np.ndarray:
        with _quiet(self._optuna):
            self._trials = [self.study.ask(self._space) for _ in range(self.popsize)]
        return np.array([[t.params[k] for k in self._keys] for t in self._trials])   # (P, D)

    def _tell_box(self, Z: np.ndarray, values: np.ndarray, asked: np.ndarray) -> None:
        optuna = self._optuna
        with _quiet(optuna):
            for trial, z, v, same in zip(self._trials, Z, values, asked):
                if same:
                    self.study.tell(trial, float(v))
                    continue
                self.study.tell(trial, state=optuna.trial.TrialState.FAIL)
                self.study.add_trial(optuna.trial.create_trial(
                    params=dict(zip(self._keys, z.tolist())), distributions=self._space, value=float(v)))


def make(sampler: str, **kwargs: Any) -> OptunaOptimizer:
    """Factory of the ``optuna:<sampler>`` family (see :data:`optimizers.registry.PATTERNS`)."""
    return OptunaOptimizer(sampler=sampler, **kwargs)
