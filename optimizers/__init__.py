"""Pluggable ask/tell optimisers for batched objectives ``f(X: (B, D)) -> (B,)`` (minimised).

    >>> import optimizers
    >>> from optimizers.functions import sphere
    >>> opt = optimizers.make("pso-c", dim=16, bounds=(-5.12, 5.12), popsize=20, seed=0)
    >>> res = optimizers.minimize(sphere, opt, budget=8000)
    >>> bool(res.f_best < 1e-8)
    True

Names: ``pso`` (Eq. 8), ``pso-w`` (Eq. 10), ``pso-c`` (Eqs. 11-12), ``pso-wc`` (Section
2.3.4), ``cma``, ``cma-ipop`` and ``cma-bipop`` (IPOP- / BIPOP-CMA-ES; extra ``[cma]``),
``random``, ``sb3-ppo`` / ``sb3-sac`` / ``sb3-td3`` (extra ``[sb3]``), the outside baselines ``ng:<name>`` (any Nevergrad optimiser, extra ``[nevergrad]``),
``optuna:tpe`` / ``optuna:cmaes`` (extra ``[optuna]``) and ``pyswarms`` (extra ``[pyswarms]``;
see :mod:`optimizers.external`), plus plug-ins of the ``nurbs_env.optimizers`` entry-point group.
This package imports nothing from ``nurbs_env`` and loads cma, stable-baselines3, torch and the
outside libraries only when an optimiser that needs them is made.
"""

from __future__ import annotations

from .base import Callback, History, Optimizer, Result, Status, minimize
from .callbacks import progress_bar
from .registry import ENTRY_POINT_GROUP, make, names, register

__all__ = [
    "ENTRY_POINT_GROUP",
    "Callback",
    "History",
    "Optimizer",
    "Result",
    "Status",
    "make",
    "minimize",
    "names",
    "progress_bar",
    "register",
]
