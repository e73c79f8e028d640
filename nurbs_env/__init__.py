"""nurbs-env: the NURBS path-planning problem of a KUKA KR15 as a black-box and Gymnasium benchmark.

``import nurbs_env`` registers the Gymnasium ids (:func:`nurbs_env.envs.register_envs`) and nothing
more: it imports neither torch nor the physics. :class:`PathProblem`, :class:`PathResult`,
:mod:`robots` and :mod:`scenarios` are loaded on first access (``nurbs_env.PathProblem`` or
``from nurbs_env import PathProblem``).

It also bounds OpenMP's spinning (``GOMP_SPINCOUNT``) unless the user set an OpenMP wait policy
(:mod:`nurbs_env._openmp` says why: torch's and numba's OpenMP runtimes would spin against each other).
"""

from __future__ import annotations

import importlib
from typing import Any

from ._openmp import bound_spinning as _bound_spinning

_bound_spinning()  # before anything imports torch

from . import _defaults  # noqa: E402
from .envs import register_envs as _register_envs  # noqa: E402

__version__ = "0.2.0"

__all__ = ["PathProblem", "PathResult", "robots", "scenarios", "__version__"]

# lazily loaded public names -> (module, attribute or None for the module itself)
_LAZY = {
    "PathProblem": ("nurbs_env.problem", "PathProblem"),
    "PathResult": ("nurbs_env.problem", "PathResult"),
    "robots": ("nurbs_env.robots", None),
    "scenarios": ("nurbs_env.scenarios", None),
}

_register_envs()
# what the random scenario generator checks its witness with, unless given an evaluator (the scenarios sit below
# the problem and do not import it)
_defaults.register("scenario evaluator", "nurbs_env.problem:PathProblem")


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        module_name, attribute = _LAZY[name]
        module = importlib.import_module(module_name)
        return module if attribute is None else getattr(module, attribute)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
