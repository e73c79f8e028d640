"""Nevergrad's optimisers as ``ng:<name>`` (extra ``[nevergrad]``): any key of
``nevergrad.optimizers.registry``, e.g. ``ng:NGOpt`` (its algorithm selector), ``ng:TwoPointsDE``,
``ng:PSO``, ``ng:TBPSA``, ``ng:CMA``.

The parametrisation is ``ng.p.Array(shape=(D,), lower=0, upper=1)`` (the unit box, mapped to the
bounds), its ``random_state`` a ``numpy.random.RandomState`` seeded from ``seed``; the optimiser
is built at the first ``ask`` with ``budget`` (the run's, from :func:`optimizers.minimize`;
None when not planned) and ``num_workers = popsize``, so a whole population is asked before any
value is told, as in a batched evaluation.

Two habits of Nevergrad 1.0 are kept away:

- parts of it (the metamodel's inner optimisers) draw their seeds from numpy's *global*
  generator: the adapter keeps its own ``RandomState`` state and swaps it in around each
  Nevergrad call, so a seed fixes the run and the caller's global state is left as it was;
- with numpy >= 2.4 its metamodel (which ``NGOpt`` uses in 16-D after ``D (D - 1) / 2 + 2 D + 1 =
  153`` evaluations) fails with ``TypeError: only 0-dimensional arrays can be converted to
  Python scalars`` (``float()`` of a length-1 prediction). The adapter turns exactly that error
  into Nevergrad's own ``MetaModelFailure``, after which Nevergrad asks the metamodel's base
  optimiser, as it does whenever a metamodel fails.
"""

from __future__ import annotations

import contextlib
import difflib
from typing import Any

import numpy as np

from .._extras import require
from .box import UnitBoxOptimizer, seed_int

__all__ = ["NevergradOptimizer", "make"]


@contextlib.contextmanager
def _metamodel_failure_on_numpy_scalar_error():
    """See the module docstring: numpy >= 2.4's scalar-conversion ``TypeError`` inside Nevergrad's
    metamodel becomes the ``MetaModelFailure`` Nevergrad already handles."""
    from nevergrad.optimization import optimizerlib

    learn = optimizerlib.learn_on_k_best

    def guarded(*args, **kwargs):
        try:
            return learn(*args, **kwargs)
        except TypeError as e:
            if "0-dimensional arrays can be converted to Python scalars" not in str(e):
                raise
            raise optimizerlib.MetaModelFailure(f"numpy scalar conversion: {e}") from e

    optimizerlib.learn_on_k_best = guarded
    try:
        yield
    finally:
        optimizerlib.learn_on_k_best = learn


class NevergradOptimizer(UnitBoxOptimizer):
    """One optimiser of Nevergrad's registry behind ask/tell.

    Args (besides :class:`optimizers.Optimizer`'s):
        optimizer: the registry key, e.g. ``"NGOpt"`` (case-sensitive; a typo raises
            ``ValueError`` with "Did you mean").
        budget: the evaluation budget Nevergrad is told; default the one :meth:`plan` receives.
    """

    def __init__(self, dim: int, bounds: Any, popsize: int = 20, seed: Any = None,
                 nonfinite: str = "raise", optimizer: str = "NGOpt", budget: int | None = None) -> None:
        super().__init__(dim, bounds, popsize, seed, nonfinite)
        ng = require("nevergrad", "nevergrad", f"the 'ng:{optimizer}' optimiser")
        registry = ng.optimizers.registry
        if optimizer not in registry:
            close = difflib.get_close_matches(optimizer, list(registry), n=3, cutoff=0.6)
            hint = f" Did you mean {' or '.join(map(repr, close))}?" if close else ""
            raise ValueError(f"unknown Nevergrad optimizer {optimizer!r}.{hint} "
                             f"(nevergrad.optimizers.registry has {len(registry)} names)")
        self.name = f"ng:{optimizer}"
        self._ng, self._factory, self.budget = ng, registry[optimizer], budget
        self._state = np.random.RandomState(seed_int(self.rng)).get_state()  # numpy's global, inside
        seed = seed_int(self.rng)
        with self._inside():
            self._param = ng.p.Array(shape=(self.dim,), lower=0.0, upper=1.0)
            self._param.random_state = np.random.RandomState(seed)
        self.optimizer = None  # the Nevergrad optimiser, built at the first ask
        self._candidates: list = []

    def plan(self, budget: int) -> None:
        if self.budget is None:
            self.budget = budget

    @contextlib.contextmanager
    def _inside(self):
        """numpy's global generator holds this optimiser's state inside, the caller's outside."""
        caller = np.random.get_state()
        np.random.set_state(self._state)
        try:
            with _metamodel_failure_on_numpy_scalar_error():
                yield
        finally:
            self._state = np.random.get_state()
            np.random.set_state(caller)

    def _ask_box(self) -> np.ndarray:
        with self._inside():
            if self.optimizer is None:
                self.optimizer = self._factory(parametrization=self._param, budget=self.budget,
                                               num_workers=self.popsize)
            try:
                self._candidates = [self.optimizer.ask() for _ in range(self.popsize)]
            except AssertionError:
                if self.budget is not None:
                    raise
                raise ValueError(f"{self.name} needs the evaluation budget before its first ask: pass "
                                 "budget= to optimizers.make, call plan(budget), or run it through "
                                 "optimizers.minimize") from None
        return np.stack([c.value for c in self._candidates])                     # (P, D)

    def _tell_box(self, Z: np.ndarray, values: np.ndarray, asked: np.ndarray) -> None:
        with self._inside():
            for c, z, v, same in zip(self._candidates, Z, values, asked):
                self.optimizer.tell(c if same else self._param.spawn_child(new_value=z), float(v))

    @property
    def info(self) -> dict[str, Any]:
        chosen = getattr(self.optimizer, "optim", None)  # NGOpt's selected optimiser
        return {"nevergrad": type(self.optimizer).__name__ if self.optimizer else None,
                **({"selected": type(chosen).__name__} if chosen is not None else {})}


def make(optimizer: str, **kwargs: Any) -> NevergradOptimizer:
    """Factory of the ``ng:<optimizer>`` family (see :data:`optimizers.registry.PATTERNS`)."""
    return NevergradOptimizer(optimizer=optimizer, **kwargs)
