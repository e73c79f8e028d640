"""The path problem as an IOHexperimenter problem (extra ``[ioh]``): :func:`ioh_problem`.

The problem is an ``ioh.problem.RealSingleObjective`` (:class:`IOHPathProblem`): 16 variables in the
scenario's weight bounds, the paper's cost f (Eq. 17, :attr:`nurbs_env.PathResult.cost`) minimised, one
instance, the optimum unknown (IOH's ``optimum.y`` is +inf: no path's cost is known to be least, and the
bound of :meth:`~nurbs_env.PathProblem.fitness_bound` is not attained). Any IOH logger attaches to it
(``problem.attach_logger(ioh.logger.Analyzer(...))``), so an algorithm that calls ``problem(x)`` leaves
IOHanalyzer data as it runs; ``ioh.Experiment`` machinery and :func:`nurbs_env.study.ioh.read_ioh` (to read
the files back) work on it as on IOH's own problems.

Batches: ``problem(X)`` with X (B, 16) is one batched :meth:`~nurbs_env.PathProblem.evaluate` of the B rows;
IOH then records them one by one, in order (B evaluations, each logged as IOH logs a single call), and the
(B,) costs are returned. A single point ``problem(x)`` (16,) returns a float.

Input is checked by :meth:`~nurbs_env.PathProblem.check_weights` before IOH sees it: what ``evaluate``
refuses (not real numbers, a wrong shape, non-finite, outside the bounds) raises the same one-line
``ValueError`` and counts no evaluation (IOH itself would evaluate a point outside the bounds).
"""

from __future__ import annotations

from collections import deque
from pathlib import Path
from typing import Any

import numpy as np

from optimizers._extras import require

from ..problem import PathProblem
from ..scenarios.scenario import Scenario
from .path_source import path_problem

ioh = require("ioh", "ioh", "nurbs_env.integrations.ioh_problem")

__all__ = ["IOHPathProblem", "ioh_problem"]


class IOHPathProblem(ioh.problem.RealSingleObjective):
    """An ``ioh`` real single-objective problem evaluating a :class:`~nurbs_env.PathProblem` (see the module).

    Args:
        problem: the path problem; its ``dim`` and ``bounds`` are the problem's.
        name: IOH's function name (default ``"nurbs-env:<scenario name>"``).
        instance: IOH's instance id (one scenario has one instance; kept for IOH's bookkeeping).
        problem_id: IOH's function id (default: the first one IOH has free).

    Attributes:
        path_problem: the wrapped :class:`~nurbs_env.PathProblem`.
        last_result: the :class:`~nurbs_env.PathResult` of the latest call (terms, verdicts, clearance).
    """

    def __init__(self, problem: PathProblem, name: str | None = None, instance: int = 1,
                 problem_id: int | None = None) -> None:
        lower, upper = problem.bounds
        name = name if name is not None else f"nurbs-env:{problem.scenario.name}"
        super().__init__(name, int(problem.dim), int(instance), True,
                         ioh.RealBounds(list(map(float, lower)), list(map(float, upper))))
        if problem_id is not None:
            self.set_id(int(problem_id))
        self.path_problem = problem
        self.last_result = None
        self._pending: deque[tuple[np.ndarray, float]] = deque()  # rows of a batch, waiting for IOH's per-row call

    def __call__(self, x: Any):
        """f of one point (16,) -> float, or of a batch (B, 16) -> (B,) float64 (one batched evaluation)."""
        w = self.path_problem.check_weights(x)  # (B, 16); the same ValueError as evaluate
        rows = np.ascontiguousarray(w.detach().cpu().numpy(), dtype=np.float64)
        result = self.path_problem.evaluate(w)
        self.last_result = result
        costs = result.cost.detach().cpu().numpy().astype(np.float64)
        self._pending.clear()
        self._pending.extend(zip(rows, costs.tolist()))
        try:
            if np.ndim(x) == 1:
                return super().__call__(rows[0])
            return super().__call__(rows)
        finally:
            self._pending.clear()

    def evaluate(self, x) -> float:
        """IOH's per-point hook: the cost of the batch row IOH is recording, or one evaluation of ``x``."""
        x = np.asarray(x, dtype=np.float64)
        if self._pending and np.array_equal(self._pending[0][0], x):
            return self._pending.popleft()[1]
        result = self.path_problem.evaluate(x)  # IOH called with a point we did not see (e.g. C++ code)
        self.last_result = result
        return float(result.cost[0])


def ioh_problem(scenario: Scenario | str | Path | PathProblem = "paper-obstacle", *, name: str | None = None,
                instance: int = 1, problem_id: int | None = None, **problem_kwargs: Any) -> IOHPathProblem:
    """An ``ioh`` problem minimising the paper's cost on ``scenario`` (see the module docstring).

    Args:
        scenario: a :class:`~nurbs_env.scenarios.Scenario`, a built-in name, a TOML file, or a
            :class:`~nurbs_env.PathProblem` (used as it is).
        name, instance, problem_id: IOH's meta data (:class:`IOHPathProblem`).
        **problem_kwargs: passed to :class:`~nurbs_env.PathProblem` (e.g. ``kernels``).

    Returns:
        An :class:`IOHPathProblem` (an ``ioh.problem.RealSingleObjective``).

    >>> problem = ioh_problem("paper-free")   # doctest: +SKIP
    >>> problem.attach_logger(ioh.logger.Analyzer(root="ioh-data", algorithm_name="random search"))  # doctest: +SKIP
    >>> problem(np.full((4, 16), 5.0)).shape   # doctest: +SKIP
    (4,)
    """
    return IOHPathProblem(path_problem(scenario, **problem_kwargs), name=name, instance=instance,
                          problem_id=problem_id)
