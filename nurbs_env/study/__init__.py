"""Studies: the paper's reproduction and optimiser comparisons, resumable and parallel.

Where the ``optimizers`` package and the path problem meet. A study is a list of runs
(:class:`~nurbs_env.study.runs.RunSpec`: optimiser, scenario, seed, budget, options), each a pure
function of its spec; :func:`~nurbs_env.study.runner.run_study` executes the missing ones through an
executor (in-process, local worker processes, Ray) into a :class:`~nurbs_env.study.store.StudyStore`
(one atomic JSON + NPZ per run, a manifest that refuses another configuration), and
:func:`~nurbs_env.study.render.render_study` draws the tables, figures and report from the stored
runs alone.

>>> from nurbs_env.study import reproduce, compare
>>> reproduce.reproduce("paper-study", runs=10)                                 # doctest: +SKIP
>>> compare.compare("cmp", optimizers=["pso-wc", "cma"], seeds=5, budget=800)   # doctest: +SKIP

Modules: ``runs`` (one run), ``store`` (the folder), ``executors``, ``runner``, ``reproduce`` and
``compare`` (the two study kinds), ``results`` (reading runs back), ``stats``, ``tables``,
``figures``, ``findings`` (the paper's claims checked), ``report``, ``render``, ``population_log``.
"""

from __future__ import annotations

from . import compare, reproduce
from .executors import LocalExecutor, RayExecutor, make_executor
from .render import render_study
from .runner import StudyProgress, run_study
from .runs import RunSpec, execute_run, run_safely
from .store import ConfigMismatchError, StudyStore

__all__ = [
    "ConfigMismatchError",
    "LocalExecutor",
    "RayExecutor",
    "RunSpec",
    "StudyProgress",
    "StudyStore",
    "compare",
    "execute_run",
    "make_executor",
    "render_study",
    "reproduce",
    "run_safely",
    "run_study",
]
