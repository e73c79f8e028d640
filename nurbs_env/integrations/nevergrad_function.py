"""The path problem as a Nevergrad ``ExperimentFunction`` (extra ``[nevergrad]``), and benchmark experiments on it.

:class:`PathExperimentFunction` is the paper's cost f (Eq. 17) of one weight vector, parametrised by
``ng.p.Array(shape=(16,), lower, upper)`` with the scenario's weight bounds. It copies itself as
Nevergrad's benchmarks expect (``copy()`` rebuilds it from its arguments), so ``nevergrad.benchmark.Experiment``
runs any Nevergrad optimiser on it, and :func:`path_planning_experiments` is a benchmark-experiment generator
of the kind ``nevergrad.benchmark.registry`` holds.

Noise and seeds: f is deterministic. With ``noise_level > 0`` each call adds Gaussian noise of that standard
deviation (units of f) drawn from the parametrisation's ``random_state`` (seeded by the benchmark's seed, or by
``parametrization.random_state.seed(...)``), so the optimiser sees a noisy f while
:meth:`PathExperimentFunction.evaluation_function` (what a benchmark reports as the loss) is the noise-free f
of the recommendation.

A point the parametrisation never gives (outside the bounds, wrong shape, non-finite) raises the one-line
``ValueError`` of :meth:`nurbs_env.PathProblem.check_weights`, as ``evaluate`` does.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from optimizers._extras import require

from ..problem import PathProblem
from ..scenarios.files import load
from ..scenarios.overrides import apply_overrides, content_hash
from ..scenarios.scenario import Scenario

ng = require("nevergrad", "nevergrad", "nurbs_env.integrations.PathExperimentFunction")
from nevergrad.functions import ExperimentFunction  # noqa: E402

__all__ = ["PathExperimentFunction", "path_planning_experiments"]


class PathExperimentFunction(ExperimentFunction):
    """f (Eq. 17) of one NURBS weight vector (16,) on a scenario, as a Nevergrad ``ExperimentFunction``.

    Args:
        scenario: a built-in name, a TOML file or a :class:`~nurbs_env.scenarios.Scenario`.
        noise_level: standard deviation of the Gaussian noise added to f per call (0: noise free).
        overrides: scenario fields replaced (:func:`nurbs_env.scenarios.apply_overrides`), e.g.
            ``{"n_samples": 30}``.

    Attributes:
        path_problem: the :class:`~nurbs_env.PathProblem` evaluated.
        parametrization: ``ng.p.Array`` (16,) bounded by the scenario's weight bounds (name ``""``).

    Descriptors (Nevergrad's benchmark columns): ``scenario`` (its name), ``scenario_hash`` (its content
    hash, first 12 hex digits), ``noise_level``, ``dimension``.
    """

    def __init__(self, scenario: str | Path | Scenario = "paper-obstacle", noise_level: float = 0.0,
                 overrides: dict[str, Any] | None = None) -> None:
        if isinstance(noise_level, bool) or not isinstance(noise_level, (int, float)) or not noise_level >= 0 \
                or not np.isfinite(noise_level):
            raise ValueError(f"noise_level must be a finite number >= 0; got {noise_level!r}")
        if overrides:
            scenario = apply_overrides(scenario if isinstance(scenario, Scenario) else load(scenario), overrides)
        problem = PathProblem(scenario)
        self.path_problem = problem
        self.noise_level = float(noise_level)
        lower, upper = problem.bounds
        parametrization = ng.p.Array(shape=(problem.dim,), lower=lower, upper=upper).set_name("")
        super().__init__(self._noisy_cost, parametrization)
        self.add_descriptors(scenario=problem.scenario.name, scenario_hash=content_hash(problem.scenario)[:12])
        self._descriptors.pop("overrides", None)

    def cost(self, weights) -> float:
        """The noise-free f of ``weights`` (16,) (or the first row of (1, 16)): ``PathResult.cost``."""
        w = self.path_problem.check_weights(weights)
        if w.shape[0] != 1:
            raise ValueError(f"weights must have shape (1, {self.path_problem.dim}) or ({self.path_problem.dim},) "
                             f"here (one point per call); got shape {tuple(w.shape)}")
        return float(self.path_problem.evaluate(w).cost[0])

    def _noisy_cost(self, weights) -> float:
        value = self.cost(weights)
        if self.noise_level > 0:
            value += self.noise_level * float(self.parametrization.random_state.normal())
        return value

    def evaluation_function(self, *recommendations) -> float:
        """The noise-free f of the (single) recommendation: the loss a Nevergrad benchmark reports."""
        if len(recommendations) != 1:
            raise ValueError(f"one recommendation expected (a single-objective function); got {len(recommendations)}")
        return self.cost(recommendations[0].value)


def path_planning_experiments(seed: int | None = None, *, scenarios: Sequence[str] = ("paper-free", "paper-obstacle"),
                              optimizers: Sequence[str] = ("NGOpt", "TwoPointsDE", "CMA", "PSO", "RandomSearch"),
                              budgets: Sequence[int] = (1000, 4000), repetitions: int = 1,
                              overrides: dict[str, Any] | None = None) -> Iterator[Any]:
    """Nevergrad benchmark experiments on the path problem: every scenario x optimiser x budget x repetition.

    The form of ``nevergrad.benchmark.registry``'s generators (register it with
    ``nevergrad.benchmark.registry.register(path_planning_experiments)`` to run it from Nevergrad's
    command line); the seeds of the experiments come from Nevergrad's ``create_seed_generator(seed)``.

    Yields:
        ``nevergrad.benchmark.Experiment``, each with one worker.

    Raises:
        ImportError: ``nevergrad.benchmark`` does not import (it imports every experiment of Nevergrad's, some
            of which need its ``benchmark`` extra, e.g. OpenCV).
    """
    try:
        from nevergrad.benchmark.xpbase import Experiment, create_seed_generator
    except ModuleNotFoundError as err:  # nevergrad.benchmark imports all its experiments, some needing OpenCV
        raise ImportError(f"nevergrad.benchmark does not import ({err}); it needs nevergrad's benchmark "
                          f"dependencies: pip install 'nevergrad[benchmark]'") from err

    seeds = create_seed_generator(seed)
    functions = [PathExperimentFunction(s, overrides=overrides) for s in scenarios]
    for function in functions:
        for optimizer in optimizers:
            for budget in budgets:
                for _ in range(repetitions):
                    yield Experiment(function, optimizer, budget=int(budget), num_workers=1, seed=_int(next(seeds)))


def _int(seed) -> int | None:
    """A seed of ``create_seed_generator`` (a numpy integer) as a Python int: ``Experiment.run`` passes it to
    ``torch.manual_seed``, which refuses numpy integers."""
    return None if seed is None else int(seed)
