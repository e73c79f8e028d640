"""A stable-baselines3 ``VecEnv`` over the native vector env's batched evaluation.

SB3 does not accept Gymnasium's ``VectorEnv``; wrapping N scalar envs in SB3's ``DummyVecEnv``
would evaluate them one by one. :class:`PathSB3VecEnv` steps a
:class:`~nurbs_env.envs.vector_env.PathVectorEnv`, so PPO, SAC and TD3 get all N actions evaluated
in one ``PathProblem.evaluate`` call.

stable-baselines3 is an optional dependency (``pip install nurbs-env[sb3]``), imported when this
module is.
"""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np

try:
    from stable_baselines3.common.vec_env import VecEnv
except ImportError as error:  # pragma: no cover - depends on the installed extras
    raise ImportError(
        "nurbs_env.envs.sb3_vec_env needs stable-baselines3: pip install 'nurbs-env[sb3]'"
    ) from error

from nurbs_env.envs.vector_env import PathVectorEnv

__all__ = ["PathSB3VecEnv", "make_sb3_vec_env"]


class PathSB3VecEnv(VecEnv):
    """N one-step path episodes as an SB3 ``VecEnv``, evaluated in one batched call per step.

    Args:
        venv: the :class:`~nurbs_env.envs.vector_env.PathVectorEnv` to step (its num_envs, spaces
            and render_mode are this VecEnv's).

    Step (``step_async`` + ``step_wait``): observations (N, 122) float32 of the NEW episodes (every
    episode is one step), rewards (N,) float32 (the vector env's ``reward=``, fitness by default), dones (N,) all True, and a list of N info
    dicts, each with the scalar env's step info (every cost term, ``"value"`` = ``"cost"`` = the
    minimised f, ``"fitness"``, ``"weights"`` (16,), ...), ``"terminal_observation"`` (the
    observation the finished episode saw) and ``"TimeLimit.truncated"`` False.

    Seeding: ``seed(s)`` takes effect at the next ``reset()``, which hands the vector env SB3's seeds
    ``s + i``, one per sub-env. For random scenarios or a pool (``scenario=[...]``) every sub-env draws
    its own scenario at each reset from its own stream seeded with ``s + i``, evaluated together in one
    call, as in :class:`~nurbs_env.envs.vector_env.PathVectorEnv` (whose ``shared_scenario=True``, a
    keyword of :func:`make_sb3_vec_env`, gives all sub-envs one scenario per step instead).

    ``get_attr``, ``set_attr`` and ``env_method`` act on the one shared vector env and return one
    entry per requested index; there are no per-sub-env objects (``env_is_wrapped`` is False).
    """

    def __init__(self, venv: PathVectorEnv) -> None:
        if not isinstance(venv, PathVectorEnv):
            raise ValueError(f"venv must be a nurbs_env PathVectorEnv; got {type(venv).__name__}")
        self.venv = venv
        self._actions: np.ndarray | None = None
        super().__init__(venv.num_envs, venv.single_observation_space, venv.single_action_space)

    def reset(self) -> np.ndarray:
        seeds = None if any(seed is None for seed in self._seeds) else [int(seed) for seed in self._seeds]
        obs, infos = self.venv.reset(seed=seeds, options=self._options[0] or None)
        self.reset_infos = _reset_infos(infos, self.num_envs)
        self._reset_seeds()
        self._reset_options()
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions)

    def step_wait(self):
        if self._actions is None:
            raise RuntimeError("step_wait() called without step_async()")
        actions, self._actions = self._actions, None
        if actions.shape != self.venv.action_space.shape:
            raise ValueError(f"actions must have shape {self.venv.action_space.shape}; got shape {actions.shape}")
        obs, rewards, terminated, truncated, infos = self.venv.step(actions)
        final_info = infos["final_info"]
        keys = [key for key in final_info if not key.startswith("_")]
        columns = [_rows(final_info[key]) for key in keys]
        keys += ["x", "terminal_observation", "TimeLimit.truncated"]
        columns += [_rows(final_info["weights"]),  # the design vector, as optimizers.sb3 reads it
                    list(infos["final_obs"]), (truncated & ~terminated).tolist()]
        step_infos = [dict(zip(keys, values)) for values in zip(*columns)]  # list of N dicts: SB3's info layout
        self.reset_infos = _reset_infos(infos, self.num_envs)
        dones = terminated | truncated  # (N,) all True
        return obs, rewards.astype(np.float32), dones, step_infos

    def close(self) -> None:
        self.venv.close()

    def get_images(self) -> Sequence[np.ndarray | None]:
        if self.venv.render_mode != "rgb_array":
            return [None] * self.num_envs
        return list(self.venv.render())

    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        value = getattr(self.venv, attr_name)
        return [value for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        indices = list(self._get_indices(indices))
        if sorted(indices) != list(range(self.num_envs)):
            raise ValueError(
                f"set_attr acts on the shared vector env, so indices must cover all {self.num_envs} "
                f"sub-envs; got {indices}"
            )
        setattr(self.venv, attr_name, value)

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs) -> list[Any]:
        result = getattr(self.venv, method_name)(*method_args, **method_kwargs)
        return [result for _ in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]


def _reset_infos(infos: dict, n: int) -> list[dict[str, Any]]:
    """The vector env's batched reset infos as N dicts ("scenario", "witness")."""
    return [{"scenario": str(infos["scenario"][i]), "witness": infos["witness"][i].copy()} for i in range(n)]


def _rows(column: np.ndarray) -> list:
    """The N rows of a batched info value: Python scalars of a (N,) array, rows of a copy of a (N, ...) one."""
    if column.ndim == 1 and column.dtype != object:
        return column.tolist()
    return list(column.copy())


def make_sb3_vec_env(env_id: str, num_envs: int, seed: int | None = None, **kwargs: Any) -> PathSB3VecEnv:
    """An SB3 VecEnv of ``num_envs`` sub-envs of a registered id (keyword arguments as ``make_vec``; for
    ``KR15Random-v1`` pass ``scenario=nurbs_env.scenarios.random_pool(P)`` to draw from P cached scenarios).

    Args:
        env_id: a registered id, e.g. "nurbs_env/KR15Obstacle-v1".
        num_envs: N >= 1.
        seed: passed to ``seed()``, so it applies at the first ``reset()``; None leaves it unseeded.
        **kwargs: the env's arguments (scenario, action_space, return_details, device, dtype, ...).
    """
    import gymnasium as gym

    venv = gym.make_vec(env_id, num_envs=num_envs, vectorization_mode="vector_entry_point", **kwargs)
    env = PathSB3VecEnv(venv.unwrapped)
    if seed is not None:
        env.seed(seed)
    return env
