"""The native vector env: N one-step episodes evaluated by one batched ``PathProblem.evaluate``."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import torch
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from nurbs_env.envs import core
from nurbs_env.envs import spaces as _spaces

__all__ = ["PathVectorEnv"]


class PathVectorEnv(VectorEnv):
    """N copies of :class:`~nurbs_env.envs.path_env.PathEnv` stepped by one batched evaluation.

    Built by ``gymnasium.make_vec(id, num_envs=N)`` (the ids' ``vector_entry_point``); takes the
    arguments of :class:`~nurbs_env.envs.path_env.PathEnv` plus ``num_envs``.

    Spaces: ``single_action_space`` and ``single_observation_space`` are the scalar env's;
    ``action_space`` is (N, 16), ``observation_space`` (N, 122).

    Step: ``step(actions (N, 16))`` maps the N actions to weights (the scalar env's map, clipping
    and ``ValueError`` for non-finite values), evaluates them in ONE ``PathProblem.evaluate`` call
    and returns rewards (N,) float64 (the ``reward=`` option of the scalar env, the fitness by
    default), terminations all True, truncations
    all False. Sub-env i's reward equals that of a scalar env stepped with ``actions[i]``.

    Autoreset: ``metadata["autoreset_mode"]`` is ``AutoresetMode.SAME_STEP``. Every episode is one
    step, so every step ends all N episodes and resets them at once: the returned observations
    are the new episodes' first observations, ``infos["final_obs"]`` (object array of N arrays)
    holds the observations of the finished episodes and ``infos["final_info"]`` the step infos,
    batched (each key an array with the batch first, plus its ``_key`` mask), with the keys of
    the scalar env's step info.

    Random scenarios (``KR15Random-v0``): all N sub-envs share ONE scenario per reset, drawn from
    this env's ``np_random`` (so the N actions still go in one batched call on one problem); a new
    one is drawn at every step's autoreset. With ``reset(seed=s)`` the shared scenario is the one
    a scalar env draws with ``reset(seed=s)``. For N independent scenarios per step use
    ``nurbs_env.envs.make_vec(id, N, vectorization_mode="sync")`` instead (N problems, N calls,
    SAME_STEP autoreset; with ``gymnasium.make_vec`` pass
    ``vector_kwargs={"autoreset_mode": AutoresetMode.SAME_STEP}``, or every other step is a reset).

    Rendering: ``render()`` returns a tuple of N frames (rgb_array) of the last step's paths, all
    drawn over the shared scenario.
    """

    metadata = {
        "render_modes": ["rgb_array"],
        "render_fps": 4,
        "autoreset_mode": AutoresetMode.SAME_STEP,
    }

    def __init__(
        self,
        num_envs: int,
        scenario: Any = None,
        *,
        random_scenarios: bool = False,
        action_space: str = "normalized",
        reward: str = "fitness",
        return_details: bool = False,
        render_mode: str | None = None,
        device: str | torch.device = "cpu",
        dtype: torch.dtype = torch.float64,
        robot: Any = None,
    ) -> None:
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ValueError(f"num_envs must be a positive int; got {num_envs!r}")
        core.check_arguments(render_mode, self.metadata["render_modes"], action_space)
        self.num_envs = int(num_envs)
        self.render_mode = render_mode
        self.reward = core.check_reward(reward)
        self.return_details = bool(return_details)
        self._source = core.ProblemSource(
            scenario, random_scenarios=random_scenarios, dtype=dtype, device=device, robot=robot
        )
        self._action_kind = action_space
        self._bounds = self._source.bounds()
        self.single_action_space = _spaces.action_space(action_space, *self._bounds)
        self.single_observation_space = _spaces.observation_space()
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self._problem = self._source.fixed
        self._obs = None if self._problem is None else core.observe(self._problem)  # (122,)
        self._last: dict[str, np.ndarray] | None = None
        self._renderer = None

    @property
    def problem(self):
        """The PathProblem shared by the sub-envs in the current episodes."""
        return self._problem

    def _new_episodes(self) -> tuple[np.ndarray, dict[str, Any]]:
        if self._source.random_scenarios:
            self._problem, self._obs = core.new_random_episode(self._source, self.np_random, self._bounds)
        obs = np.repeat(self._obs[None], self.num_envs, axis=0)  # (N, 122) a new array
        info = core.reset_info(self._problem)
        every = np.ones(self.num_envs, bool)
        infos = {
            "scenario": np.full(self.num_envs, info["scenario"], dtype=object), "_scenario": every,
            "witness": np.repeat(info["witness"][None], self.num_envs, axis=0), "_witness": every.copy(),
        }
        return obs, infos

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)  # seeds self.np_random
        self._last = None
        return self._new_episodes()

    def step(self, actions):
        if self._problem is None:
            raise gym.error.ResetNeeded("call reset() before step()")
        actions = np.asarray(actions)
        if actions.shape != self.action_space.shape:
            raise ValueError(f"actions must have shape {self.action_space.shape}; got shape {actions.shape}")
        weights, clipped = _spaces.action_to_weights(actions, self._action_kind, *self._bounds)  # (N, 16), (N,)
        details = self.return_details or self.render_mode is not None
        result = self._problem.evaluate(weights, details=details)  # one batched call
        step_infos = core.result_infos(result, weights, clipped, details, self._problem.fitness_bound())
        rewards = core.reward(step_infos, self.reward)  # (N,)
        if self.render_mode is not None:
            self._last = {
                "problem": self._problem,
                "weights": step_infos["weights"],
                "poses": step_infos["path"],
                "joints": step_infos["joints"],
                **{key: step_infos[key] for key in ("fitness", "collisions", "clearance")},
            }
            if not self.return_details:
                for key in ("path", "joints", "torques", "times"):
                    del step_infos[key]
        ended = np.repeat(self._obs[None], self.num_envs, axis=0)  # (N, 122) a new array
        final_obs = np.empty(self.num_envs, dtype=object)  # Gymnasium's layout: one array per sub-env
        for i in range(self.num_envs):  # object-array fill (numpy would broadcast a list of rows)
            final_obs[i] = ended[i]
        every = np.ones(self.num_envs, dtype=bool)
        final_info = dict(step_infos)
        final_info.update({f"_{key}": every.copy() for key in step_infos})
        obs, infos = self._new_episodes()  # SAME_STEP autoreset of all N
        infos.update({"final_obs": final_obs, "_final_obs": every.copy(), "final_info": final_info, "_final_info": every.copy()})
        terminations = np.ones(self.num_envs, dtype=bool)
        truncations = np.zeros(self.num_envs, dtype=bool)
        return obs, rewards, terminations, truncations, infos

    def render(self) -> tuple[np.ndarray, ...] | None:
        """N (H, W, 3) uint8 frames of the last step (the scene without paths before any step)."""
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; make the env with render_mode='rgb_array'")
            return None
        if self._problem is None:
            raise gym.error.ResetNeeded("call reset() before render()")
        if self._renderer is None:
            from nurbs_env.envs.scene_renderer import SceneRenderer

            self._renderer = SceneRenderer(self.render_mode, fps=self.metadata["render_fps"])
        if self._last is None:
            frame = self._renderer.render(self._problem, None)
            return tuple(frame.copy() for _ in range(self.num_envs))
        last = self._last
        keys = [key for key in last if key != "problem"]
        return tuple(
            self._renderer.render(last["problem"], {key: last[key][i] for key in keys}) for i in range(self.num_envs)
        )

    def close_extras(self, **kwargs: Any) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
