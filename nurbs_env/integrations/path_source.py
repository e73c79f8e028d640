"""The :class:`~nurbs_env.PathProblem` an integration wraps, from what its user gives."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from ..problem import PathProblem
from ..scenarios.scenario import Scenario

__all__ = ["path_problem"]


def path_problem(scenario: Scenario | str | Path | PathProblem, **problem_kwargs: Any) -> PathProblem:
    """``scenario`` itself when it is a :class:`PathProblem` (then ``problem_kwargs`` must be empty), else
    ``PathProblem(scenario, **problem_kwargs)`` (a :class:`~nurbs_env.scenarios.Scenario`, a built-in name or
    a TOML file; ``problem_kwargs`` e.g. ``dtype``, ``kernels``).

    Raises:
        ValueError: a :class:`PathProblem` given together with ``problem_kwargs``.
    """
    if isinstance(scenario, PathProblem):
        if problem_kwargs:
            raise ValueError(f"a PathProblem was given: its options are already set; got also "
                             f"{', '.join(sorted(problem_kwargs))}")
        return scenario
    return PathProblem(scenario, **problem_kwargs)
