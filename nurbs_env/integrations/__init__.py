"""The path problem inside other frameworks: IOHexperimenter, Nevergrad's benchmarks and pymoo.

Each integration is an optional extra and is imported on first access, so ``import
nurbs_env.integrations`` needs none of them:

- :func:`ioh_problem` (extra ``[ioh]``): an ``ioh`` single-objective problem minimising the paper's
  cost f (Eq. 17); IOH's loggers and experiment machinery run on it
  (:mod:`nurbs_env.integrations.ioh_wrapper`).
- :class:`PathExperimentFunction` and :func:`path_planning_experiments` (extra ``[nevergrad]``): a
  Nevergrad ``ExperimentFunction`` and a benchmark-experiment generator
  (:mod:`nurbs_env.integrations.nevergrad_function`).
- :class:`MultiObjectivePathProblem` (extra ``[pymoo]``): a vectorised pymoo ``Problem`` with the
  objectives (f_t, f_q, f_dis) and the IK and collision verdicts as constraints
  (:mod:`nurbs_env.integrations.pymoo_problem`); :data:`FRONT_ESTIMATES` holds ideal and nadir estimates
  and hypervolume reference points of the paper scenarios (:mod:`nurbs_env.integrations.fronts`).
- :mod:`nurbs_env.integrations.rllib` (extra ``[rllib]``, imported as a module): RLlib's env runners on
  the native SAME_STEP vector env, with no sampled step spent on a reset (``configure(PPOConfig(), ...)``).

Every wrapper checks its input with :meth:`nurbs_env.PathProblem.check_weights` before anything else, so
it refuses exactly what ``PathProblem.evaluate`` refuses, with the same one-line ``ValueError``.
"""

from __future__ import annotations

import importlib
from typing import Any

__all__ = [
    "FRONT_ESTIMATES", "OBJECTIVES", "FrontEstimate", "MultiObjectivePathProblem", "PathExperimentFunction",
    "estimate_front", "ioh_problem", "path_planning_experiments",
]

# lazily loaded public names -> "module:attribute"
_LAZY = {
    "ioh_problem": "nurbs_env.integrations.ioh_wrapper:ioh_problem",
    "PathExperimentFunction": "nurbs_env.integrations.nevergrad_function:PathExperimentFunction",
    "path_planning_experiments": "nurbs_env.integrations.nevergrad_function:path_planning_experiments",
    "MultiObjectivePathProblem": "nurbs_env.integrations.pymoo_problem:MultiObjectivePathProblem",
    "OBJECTIVES": "nurbs_env.integrations.fronts:OBJECTIVES",
    "FRONT_ESTIMATES": "nurbs_env.integrations.fronts:FRONT_ESTIMATES",
    "FrontEstimate": "nurbs_env.integrations.fronts:FrontEstimate",
    "estimate_front": "nurbs_env.integrations.pymoo_problem:estimate_front",
}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        module_name, attribute = _LAZY[name].split(":")
        return getattr(importlib.import_module(module_name), attribute)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
