"""One-step environments built from a batched objective, for the SB3 adapter (extra ``[sb3]``).

Both environments share one convention (:func:`action_to_x`): the action ``a`` in
``[-1, 1]^D`` is the design vector rescaled affinely, ``x = lower + (a + 1) / 2 (upper -
lower)``; the observation is a constant ``zeros(1)`` (float32); the reward is ``-f(x)``; every
episode is one step (``terminated=True``); the step's info carries ``"value"`` (``f(x)``, the
minimised value) and ``"x"`` (the (D,) design vector).

- :class:`OneStepEnv`: a Gymnasium env (passes SB3's ``check_env``); evaluates one point a step.
- :class:`ObjectiveVecEnv`: an SB3 ``VecEnv`` of ``num_envs`` such environments that evaluates
  all of a step's actions in ONE call ``objective(X (num_envs, D))``.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np

from ._extras import require
from .base import check_bounds, evaluate, from_unit_box

require("stable_baselines3", "sb3", "the SB3 adapter (sb3-ppo / sb3-sac / sb3-td3)")

from stable_baselines3.common.vec_env.base_vec_env import VecEnv  # noqa: E402

__all__ = ["ObjectiveVecEnv", "OneStepEnv", "VALUE_KEY", "X_KEY", "action_to_x"]

VALUE_KEY = "value"  # info key: the minimised objective value of the step's design vector
X_KEY = "x"          # info key: the step's design vector (D,), in the objective's units


def action_to_x(actions: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """``[-1, 1]^D`` -> bounds, affinely; actions (..., D) are clipped to [-1, 1] first."""
    return from_unit_box(np.clip(np.asarray(actions, dtype=np.float64), -1.0, 1.0), lower, upper)  # (..., D)


def _spaces(dim: int) -> tuple[gym.spaces.Box, gym.spaces.Box]:
    obs = gym.spaces.Box(low=-1.0, high=1.0, shape=(1,), dtype=np.float32)
    act = gym.spaces.Box(low=-1.0, high=1.0, shape=(dim,), dtype=np.float32)
    return obs, act


class OneStepEnv(gym.Env):
    """One evaluation of ``objective`` per episode.

    Args:
        objective: batched objective ``(B, D) -> (B,)``; called with B = 1.
        dim: D.
        bounds: ``(lower, upper)``, scalars or (D,).

    Spaces: observation ``Box(-1, 1, (1,), float32)``, always ``zeros(1)``; action
    ``Box(-1, 1, (D,), float32)``. Reward ``-f(x)``; ``terminated=True`` after each step.
    A non-finite objective value raises ``ValueError``.
    """

    metadata = {"render_modes": []}

    def __init__(self, objective: Callable[[np.ndarray], Any], dim: int, bounds: Any) -> None:
        super().__init__()
        self.objective = objective
        self.lower, self.upper = check_bounds(bounds, dim)
        self.observation_space, self.action_space = _spaces(dim)
        self._obs = np.zeros(1, dtype=np.float32)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        return self._obs.copy(), {}

    def step(self, action: np.ndarray):
        x = action_to_x(np.asarray(action).reshape(1, -1), self.lower, self.upper)  # (1, D)
        value = float(evaluate(self.objective, x, "raise")[0])
        return self._obs.copy(), -value, True, False, {VALUE_KEY: value, X_KEY: x[0]}


class ObjectiveVecEnv(VecEnv):
    """``num_envs`` one-step environments evaluated together: one objective call per step.

    Same spaces, reward and info as :class:`OneStepEnv`; SB3's auto-reset convention (the
    returned observation is the next episode's, the final one is in
    ``info["terminal_observation"]``).
    """

    render_mode = None

    def __init__(self, objective: Callable[[np.ndarray], Any], dim: int, bounds: Any,
                 num_envs: int) -> None:
        obs_space, act_space = _spaces(dim)
        super().__init__(num_envs, obs_space, act_space)
        self.objective = objective
        self.lower, self.upper = check_bounds(bounds, dim)
        self._actions: np.ndarray | None = None
        self._obs = np.zeros((num_envs, 1), dtype=np.float32)                # (n, 1)

    def reset(self):
        self._reset_seeds()
        self._reset_options()
        return self._obs.copy()

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions)

    def step_wait(self):
        X = action_to_x(self._actions.reshape(self.num_envs, -1), self.lower, self.upper)  # (n, D)
        values = evaluate(self.objective, X, "raise")                        # (n,)
        infos = [{VALUE_KEY: float(v), X_KEY: x, "terminal_observation": self._obs[0].copy(),
                  "TimeLimit.truncated": False} for v, x in zip(values, X)]
        dones = np.ones(self.num_envs, dtype=bool)
        return self._obs.copy(), (-values).astype(np.float32), dones, infos

    def close(self) -> None:
        pass

    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        return [getattr(self, attr_name)] * len(self._get_indices(indices))

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        setattr(self, attr_name, value)

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs) -> list[Any]:
        method = getattr(self, method_name)
        return [method(*method_args, **method_kwargs) for _ in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        return [False] * len(self._get_indices(indices))

    def _get_indices(self, indices) -> list[int]:
        if indices is None:
            return list(range(self.num_envs))
        return [indices] if isinstance(indices, int) else list(indices)
