"""The ask/tell contract, the named results and the one loop that drives any optimiser.

An optimiser *minimises* a batched objective ``f(X: (B, D)) -> (B,)``:

>>> import optimizers
>>> from optimizers.functions import sphere
>>> opt = optimizers.make("pso-c", dim=4, bounds=(-5.12, 5.12), popsize=10, seed=0)
>>> X = opt.ask()                      # (10, 4) float64 inside the bounds
>>> opt.tell(X, sphere(X))             # values (10,)
>>> opt.result.evaluations
10
>>> res = optimizers.minimize(sphere, optimizers.make("pso-c", dim=4, bounds=(-5.12, 5.12),
...                                                   popsize=10, seed=0), budget=200)
>>> len(res.history), int(res.history.evaluations[-1])
(20, 200)

Nothing here prints or writes files; progress attaches as a callback (:mod:`optimizers.callbacks`).
"""

from __future__ import annotations

import abc
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np

__all__ = [
    "Callback",
    "History",
    "MAX_BUDGET",
    "MAX_POPSIZE",
    "NONFINITE_POLICIES",
    "Optimizer",
    "Result",
    "Status",
    "minimize",
]

NONFINITE_POLICIES = ("raise", "worst")
"""Policies of :meth:`Optimizer.tell` for NaN / +-inf objective values (see there)."""


# --------------------------------------------------------------------------------------------
# Named records
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class History:
    """Per-iteration record of a run; row ``k`` is the state after the ``k+1``-th ``tell``.

    Attributes:
        evaluations: (T,) int64, objective evaluations so far (cumulative).
        f_best: (T,) float64, best-so-far value (non-increasing).
        f_mean: (T,) float64, mean of this iteration's population values (``inf`` where a value
            was non-finite under ``nonfinite="worst"``).
        f_median: (T,) float64, median of this iteration's population values.
        wall_time: (T,) float64, seconds since the run started (includes objective time).
        events: name -> 1-based iteration (row number) at which the event happened, e.g.
            ``{"switch": 7}``: PSO-WC evaluated its 7th population, the trigger fired, and the
            update that produced population 8 was the first one with the inertia rule.
    """

    evaluations: np.ndarray
    f_best: np.ndarray
    f_mean: np.ndarray
    f_median: np.ndarray
    wall_time: np.ndarray
    events: Mapping[str, int] = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.evaluations.shape[0])

    def as_dict(self) -> dict[str, Any]:
        """Plain lists and ints (JSON-serialisable)."""
        return {
            "evaluations": self.evaluations.tolist(),
            "f_best": self.f_best.tolist(),
            "f_mean": self.f_mean.tolist(),
            "f_median": self.f_median.tolist(),
            "wall_time": self.wall_time.tolist(),
            "events": dict(self.events),
        }


@dataclass(frozen=True)
class Result:
    """Outcome of an optimiser (``opt.result``) or of a run (:func:`minimize`).

    Attributes:
        x_best: (D,) float64, best point evaluated so far (``None`` before the first ``tell``).
        f_best: best value so far (``inf`` before the first ``tell``).
        evaluations: objective evaluations told so far.
        iterations: ``tell`` calls so far (populations evaluated).
        history: per-iteration :class:`History` (only from :func:`minimize` / a ``run``).
        stop: why the run ended, e.g. ``{"budget": 8000}`` (only from :func:`minimize`).
        info: optimiser-specific state, e.g. PSO's ``rule``, ``w``, ``switch_iteration``.
    """

    x_best: np.ndarray | None
    f_best: float
    evaluations: int
    iterations: int
    history: History | None = None
    stop: Mapping[str, Any] = field(default_factory=dict)
    info: Mapping[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class Status:
    """What a callback sees after each iteration (each ``tell``, or each ``popsize`` SB3 steps).

    ``x_best`` is a read-only view: copy it to keep it.
    """

    iteration: int
    evaluations: int
    budget: int
    f_best: float
    x_best: np.ndarray
    f_mean: float
    f_median: float
    wall_time: float
    info: Mapping[str, Any]


@runtime_checkable
class Callback(Protocol):
    """``callback(status) -> bool | None``; returning ``True`` asks the loop to stop.

    An object with a ``close()`` method has it called once when the run ends (also on error).
    """

    def __call__(self, status: Status) -> bool | None: ...


# --------------------------------------------------------------------------------------------
# Input validation shared by every optimiser
# --------------------------------------------------------------------------------------------
MAX_POPSIZE = 10_000
"""Most points per iteration. The population arrays are popsize x dim float64 (PSO and CMA-ES hold a few
of them; 10,000 x 202, the path problem's largest dimension, is 16 MB each); the paper uses 20 and
CMA-ES's own default is 4 + 3 ln(dim), 19 at dim 202."""
MAX_BUDGET = 100_000_000
"""Most objective evaluations of one run. The path problem evaluates about 4,000 weight vectors/s on one
core (paper scenarios, n = 100), so 1e8 is about 7 core-hours; a run's record keeps one row per
iteration (budget / popsize rows)."""


def _check_int(name: str, value: Any, minimum: int, maximum: int | None = None, why: str = "") -> int:
    expect = f">= {minimum}" if maximum is None else f"in [{minimum}, {maximum:,}]"
    if why:
        expect += f" ({why})"
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise ValueError(f"{name} must be an integer {expect}; got {value!r}")
    if value < minimum or (maximum is not None and value > maximum):
        raise ValueError(f"{name} must be an integer {expect}; got {int(value)!r}")
    return int(value)


def check_popsize(popsize: Any, minimum: int = 2) -> int:
    """``popsize`` as an int in [minimum, :data:`MAX_POPSIZE`], checked before anything is allocated."""
    return _check_int("popsize", popsize, minimum, MAX_POPSIZE, "popsize x dim arrays per iteration")


def check_bounds(bounds: Any, dim: int) -> tuple[np.ndarray, np.ndarray]:
    """``bounds=(lower, upper)``, each a scalar or shape ``(dim,)`` -> two (dim,) float64 arrays.

    Raises ``ValueError`` for a wrong structure or shape, non-finite bounds, or lower >= upper.
    """
    if not isinstance(bounds, (tuple, list)) or len(bounds) != 2:
        raise ValueError(f"bounds must be a pair (lower, upper); got {bounds!r}")
    out = []
    for label, b in zip(("lower", "upper"), bounds):
        a = np.asarray(b, dtype=np.float64)
        if a.ndim == 0:
            a = np.full(dim, float(a))
        elif a.shape != (dim,):
            raise ValueError(
                f"bounds {label} must be a scalar or have shape ({dim},); got shape {a.shape}"
            )
        if not np.all(np.isfinite(a)):
            raise ValueError(f"bounds {label} must be finite; got {a}")
        out.append(a.copy())
    lower, upper = out
    bad = np.flatnonzero(lower >= upper)
    if bad.size:
        i = int(bad[0])
        raise ValueError(
            f"bounds need lower < upper in every coordinate; got lower[{i}]={lower[i]} >= "
            f"upper[{i}]={upper[i]} ({bad.size} coordinate(s))"
        )
    lower.setflags(write=False)
    upper.setflags(write=False)
    return lower, upper


def from_unit_box(a: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """The affine map of ``[-1, 1]^D`` onto ``[lower, upper]``: ``lower + (a + 1) / 2 (upper - lower)``.

    The one place the action scaling is written: the SB3 adapter's environments and the path envs'
    ``"normalized"`` action space both use it. ``a`` (..., D), not clipped here; returns (..., D) float64.
    """
    return lower + (np.asarray(a, dtype=np.float64) + 1.0) * 0.5 * (upper - lower)


def check_problem(dim: Any, bounds: Any, popsize: Any) -> tuple[int, np.ndarray, np.ndarray, int]:
    """Validate the arguments every factory shares; see :func:`check_bounds`."""
    dim = _check_int("dim", dim, 1)
    lower, upper = check_bounds(bounds, dim)
    popsize = check_popsize(popsize)
    return dim, lower, upper, popsize


def make_rng(seed: Any) -> np.random.Generator:
    """The one generator of an optimiser: from an int seed, ``None`` (fresh entropy) or a
    ``numpy.random.Generator`` (used as given)."""
    if isinstance(seed, np.random.Generator):
        return seed
    if seed is None or (isinstance(seed, (int, np.integer)) and not isinstance(seed, bool)):
        return np.random.default_rng(seed)
    raise ValueError(f"seed must be an int, None or a numpy Generator; got {seed!r}")


def check_values(values: Any, popsize: int, nonfinite: str) -> np.ndarray:
    """Objective output -> (popsize,) float64, applying the non-finite ``policy``.

    Accepts numpy arrays, sequences and (CPU or CUDA) torch tensors.
    """
    if hasattr(values, "detach"):  # a torch tensor, without importing torch
        values = values.detach().cpu().numpy()
    v = np.asarray(values, dtype=np.float64)
    if v.shape != (popsize,):
        raise ValueError(f"values must have shape ({popsize},); got shape {v.shape}")
    finite = np.isfinite(v)
    if not finite.all():
        if nonfinite == "raise":
            bad = np.flatnonzero(~finite)
            raise ValueError(
                f"values must be finite; got {bad.size} non-finite value(s) at indices "
                f"{bad[:8].tolist()} (e.g. {v[bad[0]]}); make the optimiser with "
                f"nonfinite='worst' to treat them as +inf"
            )
        v = np.where(finite, v, np.inf)  # "worst": never a best, ranked last
    return v


# --------------------------------------------------------------------------------------------
# The ask/tell base
# --------------------------------------------------------------------------------------------
class Optimizer(abc.ABC):
    """Base of every ask/tell optimiser (minimisation).

    Subclasses implement :meth:`_ask` and :meth:`_tell`; this class owns the protocol checks,
    the best-so-far record and the counters.

    Args:
        dim: D, the number of design variables.
        bounds: ``(lower, upper)``, each a scalar or (D,) array, finite, lower < upper.
        popsize: P >= 2, points per ``ask``.
        seed: int, None or ``numpy.random.Generator``; the only source of randomness.
        nonfinite: policy for NaN / +-inf values in ``tell``: ``"raise"`` (default) raises
            ``ValueError``; ``"worst"`` treats them as ``+inf``: such a point never becomes a
            best, and history means/medians become ``inf`` for that iteration.

    Protocol: ``ask() -> X (P, D)``; ``tell(X, values (P,))`` exactly once per ``ask``;
    ``stop() -> dict`` (empty while running); ``result`` -> :class:`Result`.
    ``tell`` takes the told ``X`` as the evaluated points (a caller may repair them), but it
    must have shape (P, D).
    """

    name: str = "optimizer"

    def __init__(self, dim: int, bounds: Any, popsize: int = 20, seed: Any = None,
                 nonfinite: str = "raise") -> None:
        self.dim, self.lower, self.upper, self.popsize = check_problem(dim, bounds, popsize)
        if nonfinite not in NONFINITE_POLICIES:
            raise ValueError(f"nonfinite must be one of {NONFINITE_POLICIES}; got {nonfinite!r}")
        self.nonfinite = nonfinite
        self.rng = make_rng(seed)
        self._pending = False
        self._x_best: np.ndarray | None = None
        self._f_best = np.inf
        self.evaluations = 0
        self.iterations = 0

    # -- to implement -----------------------------------------------------------------------
    @abc.abstractmethod
    def _ask(self) -> np.ndarray:
        """Return the next population, (P, D) float64 inside the bounds."""

    @abc.abstractmethod
    def _tell(self, X: np.ndarray, values: np.ndarray) -> None:
        """Update the state with the evaluated population X (P, D) and values (P,)."""

    # -- optional hooks ---------------------------------------------------------------------
    def plan(self, budget: int) -> None:
        """Told by :func:`minimize` before the first ``ask``: the run's evaluation budget.
        Schedules whose horizon was not given use ``budget // popsize`` iterations."""

    def _stop(self) -> dict[str, Any]:
        return {}

    @property
    def info(self) -> dict[str, Any]:
        """Optimiser-specific state (copied into :class:`Status` and :class:`Result`)."""
        return {}

    @property
    def events(self) -> dict[str, int]:
        """Named events -> 1-based iteration at which they happened (see :class:`History`)."""
        return {}

    # -- the contract -----------------------------------------------------------------------
    def ask(self) -> np.ndarray:
        """Next population to evaluate: (popsize, dim) float64 within the bounds."""
        if self._pending:
            raise RuntimeError(f"{self.name}: ask() called twice; tell() the pending population first")
        X = self._ask()
        self._pending = True
        return X

    def tell(self, X: Any, values: Any) -> None:
        """Report the values (popsize,) of the population X (popsize, dim) from the last ask."""
        if not self._pending:
            raise RuntimeError(
                f"{self.name}: tell() without a pending ask(); each ask() takes exactly one tell()"
            )
        X = np.asarray(X, dtype=np.float64)
        if X.shape != (self.popsize, self.dim):
            raise ValueError(f"X must have shape ({self.popsize}, {self.dim}); got shape {X.shape}")
        v = check_values(values, self.popsize, self.nonfinite)
        i = int(np.argmin(v))
        if v[i] < self._f_best:
            self._f_best = float(v[i])
            self._x_best = X[i].copy()
        self._tell(X, v)
        self._pending = False
        self.evaluations += self.popsize
        self.iterations += 1

    def discard(self) -> None:
        """Drop the pending population without telling it (the state stays that of the last
        ``tell``); :func:`minimize` does so with a last population the budget cuts."""
        self._pending = False

    def stop(self) -> dict[str, Any]:
        """Termination reasons; empty while the optimiser wants to go on."""
        return self._stop()

    @property
    def f_best(self) -> float:
        return self._f_best

    @property
    def x_best(self) -> np.ndarray | None:
        return self._x_best

    @property
    def result(self) -> Result:
        x = None if self._x_best is None else self._x_best.copy()
        return Result(x, self._f_best, self.evaluations, self.iterations, info=self.info)

    def __repr__(self) -> str:
        return f"{type(self).__name__}(name={self.name!r}, dim={self.dim}, popsize={self.popsize})"


# --------------------------------------------------------------------------------------------
# Recording (shared by minimize and the self-driven SB3 adapter)
# --------------------------------------------------------------------------------------------
class Recorder:
    """Builds the :class:`History` and calls the callbacks; one per run."""

    def __init__(self, budget: int, callbacks: Iterable[Callable[[Status], Any]] = ()) -> None:
        self.budget = budget
        self.callbacks = tuple(callbacks)
        for cb in self.callbacks:
            if not callable(cb):
                raise ValueError(f"callbacks must be callables taking a Status; got {cb!r}")
        self.t0 = time.perf_counter()
        self._rows: list[tuple[int, float, float, float, float]] = []

    def record(self, evaluations: int, f_best: float, x_best: np.ndarray, values: np.ndarray,
               info: Mapping[str, Any]) -> bool:
        """Append a row for this iteration's ``values`` (n,); True if a callback asks to stop."""
        wall = time.perf_counter() - self.t0
        f_mean, f_median = float(np.mean(values)), float(np.median(values))
        self._rows.append((evaluations, f_best, f_mean, f_median, wall))
        if not self.callbacks:
            return False
        x_view = x_best.view()
        x_view.setflags(write=False)
        status = Status(len(self._rows), evaluations, self.budget, f_best, x_view, f_mean,
                        f_median, wall, info)
        stop = False
        for cb in self.callbacks:
            stop = bool(cb(status)) or stop
        return stop

    def close(self) -> None:
        for cb in self.callbacks:
            close = getattr(cb, "close", None)
            if callable(close):
                close()

    def history(self, events: Mapping[str, int] | None = None) -> History:
        rows = np.array(self._rows, dtype=np.float64).reshape(-1, 5)  # (T, 5)
        return History(
            evaluations=rows[:, 0].astype(np.int64),
            f_best=rows[:, 1].copy(),
            f_mean=rows[:, 2].copy(),
            f_median=rows[:, 3].copy(),
            wall_time=rows[:, 4].copy(),
            events=dict(events or {}),
        )


def check_budget(budget: Any, popsize: int) -> int:
    budget = _check_int("budget", budget, 1, MAX_BUDGET, "about 7 core-hours of path evaluations at the most")
    if budget < popsize:
        raise ValueError(f"budget must be >= popsize ({popsize}) evaluations; got {budget}")
    return budget


def evaluate(objective: Callable[[np.ndarray], Any], X: np.ndarray, nonfinite: str) -> np.ndarray:
    """``objective(X (B, D)) -> (B,)`` float64, with the shape and finiteness checks."""
    try:
        return check_values(objective(X), X.shape[0], nonfinite)
    except ValueError as e:
        raise ValueError(f"objective output for X of shape {X.shape}: {e}") from None


# --------------------------------------------------------------------------------------------
# The loop
# --------------------------------------------------------------------------------------------
def minimize(objective: Callable[[np.ndarray], Any], optimizer: Any, budget: int,
             callbacks: Sequence[Callable[[Status], Any]] = ()) -> Result:
    """Drive ``optimizer`` against ``objective`` for at most ``budget`` evaluations.

    Args:
        objective: batched objective, ``X (B, D) float64 -> (B,)`` values to minimise (numpy,
            sequence or torch tensor). Called with ``B = popsize``.
        optimizer: an :class:`Optimizer` (ask/tell), or a self-driven optimiser that has a
            ``run(objective, budget, callbacks) -> Result`` method (the SB3 adapter), to which
            this function hands the run after checking the budget.
        budget: evaluations, >= ``optimizer.popsize``; a run that is not stopped earlier uses
            exactly ``budget``. When ``popsize`` does not divide it, the last population is cut:
            its first ``budget % popsize`` points are evaluated and recorded (a last, shorter
            history row; they can be the best) but not told, as ``tell`` takes whole
            populations only; the optimiser is left with no pending ask (:meth:`Optimizer.discard`).
        callbacks: ``callback(status: Status) -> bool | None`` after each ``tell``; ``True``
            stops the run. See :func:`optimizers.callbacks.progress_bar`.

    The run also ends when ``optimizer.stop()`` is non-empty (e.g. PSO given ``iterations=``).
    Before the first ``ask`` the optimiser is told the budget (``optimizer.plan(budget)``),
    which fixes schedule horizons that were not given explicitly.

    Returns:
        :class:`Result` with ``history`` (one row per iteration), ``stop`` (``{"budget": n}``,
        ``{"callback": True}`` or the optimiser's own reasons) and ``info``.
    """
    if not isinstance(optimizer, Optimizer):
        run = getattr(optimizer, "run", None)
        if not callable(run) or not hasattr(optimizer, "popsize"):
            raise ValueError(
                f"optimizer must be an optimizers.Optimizer or have popsize and run(); got {optimizer!r}"
            )
        return run(objective, check_budget(budget, optimizer.popsize), callbacks)
    budget = check_budget(budget, optimizer.popsize)

    optimizer.plan(budget)
    recorder = Recorder(budget, callbacks)
    P, used, stop = optimizer.popsize, 0, {}
    x_best, f_best = None, np.inf
    try:
        while True:
            if used == budget:
                stop = {"budget": budget}
                break
            stop = optimizer.stop()
            if stop:
                break
            X = optimizer.ask()
            n = min(P, budget - used)
            values = evaluate(objective, X[:n], optimizer.nonfinite)
            if n == P:
                optimizer.tell(X, values)
                x_best, f_best = optimizer.x_best, optimizer.f_best
            else:  # the cut last population: recorded, not told
                optimizer.discard()
                i = int(np.argmin(values))
                if values[i] < f_best:
                    x_best, f_best = X[i].copy(), float(values[i])
            used += n
            if recorder.record(used, f_best, x_best, values, optimizer.info):
                stop = {"callback": True}
                break
    finally:
        recorder.close()
    r = optimizer.result
    history = recorder.history(optimizer.events)
    return Result(None if x_best is None else np.array(x_best), f_best, used, len(history),
                  history=history, stop=stop, info=r.info)
