"""Gymnasium environments of the NURBS weight-design problem.

The ids (registered by :func:`register_envs`, which ``import nurbs_env`` calls):

======================================  ==========================================================
``nurbs_env/KR15Free-v1``               built-in scenario ``paper-free`` (Section 4.1 of the paper)
``nurbs_env/KR15Obstacle-v1``           built-in scenario ``paper-obstacle`` (Section 4.2)
``nurbs_env/KR15Random-v1``             a new random scenario at every reset, from ``np_random``
``nurbs_env/KR15-v1``                   ``scenario=`` a built-in name, a TOML path or a Scenario
======================================  ==========================================================

The ``-v1`` ids compute objective version 1 (:mod:`nurbs_env.objective_version`). The ``-v0`` ids of package
version 0.1.0 are retired: ``gymnasium.make`` of one raises :class:`RetiredEnvError` naming its successor.

Every id takes ``reward="fitness"`` (the paper's, default), ``reward="log"`` (``log(fitness /
bound)``) or ``reward="shaped"`` (``"log"`` with a slope inside the infeasible region: see
:func:`nurbs_env.envs.core.reward`); ``info`` always carries "fitness", "cost" and
"fitness_bound" (``PathProblem.fitness_bound()``, the largest fitness any path through the via
points can reach; ``spec.reward_threshold`` stays None because the bound depends on the scenario).

Each id has a scalar entry point (:class:`~nurbs_env.envs.path_env.PathEnv`) and a native vector
entry point (:class:`~nurbs_env.envs.vector_env.PathVectorEnv`, used by ``gymnasium.make_vec``).
With random scenarios or a pool (``scenario=[...]``, e.g. ``nurbs_env.scenarios.random_pool(64)``:
seeded random scenarios generated once and cached on disk) every sub-env of the native vector env
draws its own scenario from its own stream (``reset(seed=s)``: sub-env i as a scalar env reset with
``seed=s + i``, as in the "sync" mode), and all N are evaluated in one call
(:class:`~nurbs_env.scenario_batch.ScenarioBatch`); ``shared_scenario=True`` gives all N one scenario
per step instead.
Entry points are strings, so registering imports neither torch nor the physics.
:func:`make_vec` is ``gymnasium.make_vec`` with SAME_STEP autoreset in the "sync" and "async" modes
too (Gymnasium's default there, NEXT_STEP, would spend every other step of these one-step episodes
on a reset: reward 0, action ignored); with ``gymnasium.make_vec`` itself pass
``vector_kwargs={"autoreset_mode": gymnasium.vector.AutoresetMode.SAME_STEP}``. In every mode a step's
infos hold "final_obs" and "final_info" (the finished episodes' step infos, batched, with ``_key``
masks) and the new episodes' "scenario" and "witness". The classes are
importable from here too (``from nurbs_env.envs import PathEnv``), loaded on first access.
"""

from __future__ import annotations

import importlib
from typing import Any

__all__ = [
    "ENV_IDS",
    "RETIRED_IDS",
    "RetiredEnvError",
    "PathEnv",
    "PathObjective",
    "PathSB3VecEnv",
    "PathVectorEnv",
    "make_vec",
    "register_envs",
]

_NAMESPACE = "nurbs_env"
_ENTRY_POINT = "nurbs_env.envs.path_env:PathEnv"
_VECTOR_ENTRY_POINT = "nurbs_env.envs.vector_env:PathVectorEnv"

#: id -> the keyword arguments its entry points receive.
_IDS: dict[str, dict[str, Any]] = {
    f"{_NAMESPACE}/KR15Free-v1": {"scenario": "paper-free"},
    f"{_NAMESPACE}/KR15Obstacle-v1": {"scenario": "paper-obstacle"},
    f"{_NAMESPACE}/KR15Random-v1": {"random_scenarios": True},
    f"{_NAMESPACE}/KR15-v1": {},
}

#: The registered ids, in the order above.
ENV_IDS: tuple[str, ...] = tuple(_IDS)

#: Retired ids -> their successors: registered so that making one raises :class:`RetiredEnvError`.
RETIRED_IDS: dict[str, str] = {env_id.replace("-v1", "-v0"): env_id for env_id in ENV_IDS}
_RETIRED_ENTRY_POINT = "nurbs_env.envs:retired_env"


class RetiredEnvError(RuntimeError):
    """Raised by ``gymnasium.make`` of a retired id: its objective is no longer computed."""


def retired_env(**kwargs: Any):
    """Entry point of the retired ``-v0`` ids: raises :class:`RetiredEnvError` naming the ``-v1`` id."""
    raise RetiredEnvError(
        "the nurbs_env -v0 environments are retired: that id stood for every objective of nurbs-env 0.1.0, "
        f"which changed several times; use the -v1 ids ({', '.join(ENV_IDS)}), objective version 1: the "
        "latest 0.1.0 problem with rewards that are the same bits in any batch and on any CPU (see the CHANGELOG)")

# lazily imported public names -> "module:attribute"
_LAZY = {
    "PathEnv": _ENTRY_POINT,
    "PathVectorEnv": _VECTOR_ENTRY_POINT,
    "PathSB3VecEnv": "nurbs_env.envs.sb3_vec_env:PathSB3VecEnv",
    "PathObjective": "nurbs_env.envs.objective:PathObjective",
}


def register_envs() -> None:
    """Register the ids above with Gymnasium's registry; calling it again does nothing.

    Gymnasium 1.x has no plug-in autoloading: ``import nurbs_env`` calls this, and
    ``gymnasium.make("nurbs_env:nurbs_env/KR15Obstacle-v1")`` imports ``nurbs_env`` first.
    """
    from gymnasium.envs.registration import register, registry

    for env_id, kwargs in _IDS.items():
        if env_id in registry:
            continue
        register(
            id=env_id,
            entry_point=_ENTRY_POINT,
            vector_entry_point=_VECTOR_ENTRY_POINT,
            kwargs=dict(kwargs),
        )
    for env_id in RETIRED_IDS:
        if env_id not in registry:
            register(id=env_id, entry_point=_RETIRED_ENTRY_POINT, vector_entry_point=_RETIRED_ENTRY_POINT)


def make_vec(env_id: str, num_envs: int = 1, vectorization_mode: str = "vector_entry_point", **kwargs: Any):
    """``gymnasium.make_vec(env_id, num_envs, vectorization_mode, **kwargs)`` with SAME_STEP autoreset.

    For "sync" and "async" it adds ``vector_kwargs={"autoreset_mode": AutoresetMode.SAME_STEP}``
    (unless ``vector_kwargs`` names another mode); the native "vector_entry_point" is SAME_STEP
    already. So every mode returns the finished episode's step in ``infos["final_info"]`` and the
    next episode's first observation at once. "async" starts its workers with ``context="spawn"`` unless
    ``vector_kwargs`` names another: a forked child of a process that already ran torch's or numba's thread
    pools can hang or be terminated.
    """
    import gymnasium as gym

    if vectorization_mode in ("sync", "async"):
        vector_kwargs = dict(kwargs.pop("vector_kwargs", None) or {})
        vector_kwargs.setdefault("autoreset_mode", gym.vector.AutoresetMode.SAME_STEP)
        if vectorization_mode == "async":
            vector_kwargs.setdefault("context", "spawn")
        kwargs["vector_kwargs"] = vector_kwargs
    return gym.make_vec(env_id, num_envs, vectorization_mode=vectorization_mode, **kwargs)


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        module, attribute = _LAZY[name].split(":")
        return getattr(importlib.import_module(module), attribute)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
