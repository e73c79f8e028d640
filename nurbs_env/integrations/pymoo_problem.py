"""The path problem as a vectorised multi-objective pymoo ``Problem`` (extra ``[pymoo]``).

The paper adds seconds, radians and metres into one cost (Eq. 17); :class:`MultiObjectivePathProblem` keeps
them apart. For weights X (N, 16) in the scenario's bounds one batched :meth:`~nurbs_env.PathProblem.evaluate`
gives

- ``F`` (N, 3): the objectives :data:`~nurbs_env.integrations.fronts.OBJECTIVES`, f_t [s], f_q [rad],
  f_dis [m] (``PathResult.terms["time"]``, ``["joint_distance"]``, ``["cartesian_distance"]``), minimised;
- ``G`` (N, C): the verdicts as inequality constraints, feasible where ``G <= 0`` (pymoo's convention),
  named by :attr:`MultiObjectivePathProblem.constraint_names`:

  - ``"ik"``: 0 where ``PathResult.ik_converged`` (the IK converged at every sample, the path fits the joint
    ranges without a jump: f_s = 0), else 1. The verdict has no continuous measure in ``PathResult``.
  - ``"collision"`` (only for a scenario with obstacles): minus the clearance [m] (``-PathResult.clearance``,
    the least signed distance of the arm to the obstacles along the whole motion), so ``G <= 0`` exactly where
    ``PathResult.collisions == 0`` and a colliding path's ``G`` is its penetration depth.

The penalties f_ob and f_s of the single-objective cost are thus constraints, not objectives. The problem
also reports ``out["cost"]`` (N,), the paper's f of each row, for comparison with single-objective runs.

Bad input (what ``evaluate`` refuses) raises the same one-line ``ValueError`` from :meth:`evaluate`, before
pymoo sees it.

:func:`estimate_front` runs NSGA-II and gives the ideal and nadir of the front it finds and a hypervolume
reference point; :data:`~nurbs_env.integrations.fronts.FRONT_ESTIMATES` holds those of the paper scenarios,
returned by :meth:`MultiObjectivePathProblem.ideal_point` and :meth:`~MultiObjectivePathProblem.nadir_point`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from optimizers._extras import require

from ..problem import PathProblem
from ..scenarios.scenario import Scenario
from .fronts import FRONT_ESTIMATES, OBJECTIVES, FrontEstimate, reference_point
from .path_source import path_problem

require("pymoo", "pymoo", "nurbs_env.integrations.MultiObjectivePathProblem")
from pymoo.core.problem import Problem  # noqa: E402

__all__ = ["MultiObjectivePathProblem", "estimate_front"]


class MultiObjectivePathProblem(Problem):
    """Three objectives (f_t, f_q, f_dis) and the IK and collision verdicts as constraints (see the module).

    Args:
        scenario: a :class:`~nurbs_env.scenarios.Scenario`, a built-in name, a TOML file, or a
            :class:`~nurbs_env.PathProblem` (used as it is).
        **problem_kwargs: passed to :class:`~nurbs_env.PathProblem` (e.g. ``kernels``).

    Attributes:
        path_problem: the wrapped :class:`~nurbs_env.PathProblem`.
        objective_names: :data:`~nurbs_env.integrations.fronts.OBJECTIVES`, the columns of ``F``.
        constraint_names: ``("ik",)`` or ``("ik", "collision")``, the columns of ``G``.
        front_estimate: the scenario's :class:`~nurbs_env.integrations.fronts.FrontEstimate` when it is a
            paper scenario with its default samples (the scenario equal to the built-in), else None.
        last_result: the :class:`~nurbs_env.PathResult` of the latest batch.
    """

    def __init__(self, scenario: Scenario | str | Path | PathProblem = "paper-obstacle", **problem_kwargs: Any) -> None:
        self.path_problem = path_problem(scenario, **problem_kwargs)
        self.objective_names = OBJECTIVES
        obstacles = self.path_problem.collision_model.obstacles.shape[0] > 0
        self.constraint_names = ("ik", "collision") if obstacles else ("ik",)
        self.front_estimate = _front_estimate(self.path_problem.scenario)
        self.last_result = None
        lower, upper = self.path_problem.bounds
        super().__init__(n_var=self.path_problem.dim, n_obj=len(OBJECTIVES), n_ieq_constr=len(self.constraint_names),
                         xl=np.asarray(lower, dtype=np.float64), xu=np.asarray(upper, dtype=np.float64), vtype=float)

    def evaluate(self, X, *args, **kwargs):
        """pymoo's ``Problem.evaluate``, after :meth:`~nurbs_env.PathProblem.check_weights` of X (N, 16) or (16,)."""
        self.path_problem.check_weights(X)  # the same ValueError as PathProblem.evaluate
        return super().evaluate(X, *args, **kwargs)

    def _evaluate(self, x, out, *args, **kwargs) -> None:
        result = self.path_problem.evaluate(np.asarray(x, dtype=np.float64))
        self.last_result = result
        numpy = lambda t: t.detach().cpu().numpy()  # noqa: E731
        out["F"] = np.column_stack([numpy(result.terms[name]).astype(np.float64) for name in OBJECTIVES])
        columns = [np.where(numpy(result.ik_converged), 0.0, 1.0)]
        if "collision" in self.constraint_names:
            columns.append(-numpy(result.clearance).astype(np.float64))
        out["G"] = np.column_stack(columns)
        out["cost"] = numpy(result.cost).astype(np.float64)

    def ideal_point(self) -> np.ndarray:
        """(3,) the ideal estimate of :attr:`front_estimate` (pymoo's own, from a known front, otherwise)."""
        if self.front_estimate is not None:
            return np.asarray(self.front_estimate.ideal, dtype=np.float64)
        return super().ideal_point()

    def nadir_point(self) -> np.ndarray:
        """(3,) the nadir estimate of :attr:`front_estimate` (pymoo's own, from a known front, otherwise)."""
        if self.front_estimate is not None:
            return np.asarray(self.front_estimate.nadir, dtype=np.float64)
        return super().nadir_point()


def _front_estimate(scenario: Scenario) -> FrontEstimate | None:
    """The stored estimate of ``scenario`` when it equals the built-in scenario of its name."""
    estimate = FRONT_ESTIMATES.get(scenario.name)
    if estimate is None:
        return None
    from ..scenarios.files import load
    from ..scenarios.overrides import content_hash

    return estimate if content_hash(load(scenario.name)) == content_hash(scenario) else None


def estimate_front(scenario: Scenario | str | Path | PathProblem = "paper-obstacle", *, pop_size: int = 100,
                   n_gen: int = 200, seeds: tuple[int, ...] = (0,), margin: float = 0.1,
                   **problem_kwargs: Any) -> tuple[FrontEstimate, np.ndarray, np.ndarray]:
    """NSGA-II (pymoo's defaults: SBX, polynomial mutation) on :class:`MultiObjectivePathProblem`, once per seed;
    the feasible non-dominated points of all runs together.

    Args:
        scenario, problem_kwargs: as for :class:`MultiObjectivePathProblem`.
        pop_size, n_gen: of every run (``pop_size * n_gen`` evaluations each).
        seeds: one run per seed.
        margin: of the reference point, :func:`~nurbs_env.integrations.fronts.reference_point`.

    Returns:
        (estimate, F (P, 3), X (P, 16)): the :class:`~nurbs_env.integrations.fronts.FrontEstimate` (ideal and
        nadir of the front, its reference point) and the front's objectives and weights, sorted by f_t.

    Raises:
        ValueError: no run found a feasible point.
    """
    from pymoo.algorithms.moo.nsga2 import NSGA2
    from pymoo.optimize import minimize
    from pymoo.util.nds.non_dominated_sorting import NonDominatedSorting

    problem = MultiObjectivePathProblem(scenario, **problem_kwargs)
    Fs, Xs = [], []
    for seed in seeds:
        result = minimize(problem, NSGA2(pop_size=pop_size), ("n_gen", n_gen), seed=int(seed), verbose=False)
        if result.F is not None:
            Fs.append(np.atleast_2d(result.F))
            Xs.append(np.atleast_2d(result.X))
    if not Fs:
        raise ValueError(f"no feasible point found on {problem.path_problem.scenario.name!r} by NSGA-II "
                         f"(pop_size {pop_size}, n_gen {n_gen}, seeds {tuple(seeds)})")
    F, X = np.concatenate(Fs), np.concatenate(Xs)
    front = NonDominatedSorting().do(F, only_non_dominated_front=True)
    F, X = F[front], X[front]
    order = np.argsort(F[:, 0], kind="stable")
    F, X = F[order], X[order]
    ideal, nadir = F.min(axis=0), F.max(axis=0)
    estimate = FrontEstimate(ideal=tuple(map(float, ideal)), nadir=tuple(map(float, nadir)),
                             reference_point=tuple(map(float, reference_point(ideal, nadir, margin))),
                             method=f"NSGA-II, pop_size {pop_size}, n_gen {n_gen}, seeds {tuple(seeds)}; "
                                    f"{len(F)} non-dominated feasible points")
    return estimate, F, X
