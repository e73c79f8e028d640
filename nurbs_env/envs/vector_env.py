"""The native vector env: N one-step episodes, each on its own scenario, evaluated by one batched call."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import torch
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.utils import seeding
from gymnasium.vector.utils import batch_space

from nurbs_env.envs import core
from nurbs_env.envs import spaces as _spaces
from nurbs_env.scenario_batch import ScenarioBatch

__all__ = ["PathVectorEnv"]


class PathVectorEnv(VectorEnv):
    """N copies of :class:`~nurbs_env.envs.path_env.PathEnv` stepped by one batched evaluation.

    Built by ``gymnasium.make_vec(id, num_envs=N)`` (the ids' ``vector_entry_point``); takes the
    arguments of :class:`~nurbs_env.envs.path_env.PathEnv` plus ``num_envs`` and ``shared_scenario``.

    Spaces: ``single_action_space`` and ``single_observation_space`` are the scalar env's;
    ``action_space`` is (N, 16), ``observation_space`` (N, 122).

    Step: ``step(actions (N, 16))`` maps the N actions to weights (the scalar env's map, clipping
    and ``ValueError`` for non-finite values), evaluates them in ONE call, each on its sub-env's
    scenario (``PathProblem.evaluate`` for one scenario, :class:`~nurbs_env.scenario_batch.ScenarioBatch`
    for several), and returns rewards (N,) float64 (the ``reward=`` option of the scalar env, the
    fitness by default), terminations all True, truncations all False. Sub-env i's reward equals
    that of a scalar env on its scenario stepped with ``actions[i]``.

    Autoreset: ``metadata["autoreset_mode"]`` is ``AutoresetMode.SAME_STEP``. Every episode is one
    step, so every step ends all N episodes and resets them at once: the returned observations
    are the new episodes' first observations, ``infos["final_obs"]`` (object array of N arrays)
    holds the observations of the finished episodes and ``infos["final_info"]`` the step infos,
    batched (each key an array with the batch first, plus its ``_key`` mask), with the keys of
    the scalar env's step info.

    Scenarios (random ones, ``KR15Random-v1``, or a pool, ``scenario=[...]``): every sub-env draws its
    own scenario at each reset and autoreset, from its own random stream, as N scalar envs would:
    ``reset(seed=s)`` seeds sub-env i's stream with ``s + i`` (a list of N seeds sets them one by one),
    so sub-env i sees the scenarios of a scalar env reset with ``seed=s + i`` and then autoreset, the
    same as Gymnasium's ``SyncVectorEnv`` (``make_vec(..., vectorization_mode="sync")``) and SB3
    (which hands sub-env i the seed ``s + i``). ``reset()`` without a seed seeds the streams from
    ``np_random`` the first time and then continues them. ``infos["scenario"]`` (names) and
    ``infos["witness"]`` (N, 16) say each sub-env's scenario. The N rows go through one
    :class:`~nurbs_env.scenario_batch.ScenarioBatch` call (over the whole pool, or over the N problems
    drawn). Generating a random scenario takes seconds, so for more than a few sub-envs draw from a
    pool: ``scenario=nurbs_env.scenarios.random_pool(P)`` (P seeded random scenarios, generated once
    and cached on disk). A pool's problems, observations and reset infos are built once, at the first
    reset, which also checks every pool scenario's weight bounds against the action bounds
    (``ValueError``); a reset then gathers them by the N draws.

    ``shared_scenario=True``: all N sub-envs share ONE scenario per reset,
    drawn from ``np_random`` (with ``reset(seed=s)``: the one a scalar env draws with ``reset(seed=s)``).

    Rendering: ``render()`` returns a tuple of N frames (rgb_array) of the last step's paths, each
    drawn over its sub-env's scenario.

    ``stage_times``: None, or a :class:`~nurbs_env.scenario_batch.StageTimes` to which every step adds the
    seconds of its evaluation's stages (``nurbs-env bench env --stages``); the results do not change.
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
        shared_scenario: bool = False,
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
        if not isinstance(shared_scenario, bool):
            raise ValueError(f"shared_scenario must be a bool; got {shared_scenario!r}")
        core.check_arguments(render_mode, self.metadata["render_modes"], action_space)
        self.num_envs = int(num_envs)
        self.render_mode = render_mode
        self.reward = core.check_reward(reward)
        self.return_details = bool(return_details)
        self.shared_scenario = shared_scenario
        self._source = core.ProblemSource(
            scenario, random_scenarios=random_scenarios, dtype=dtype, device=device, robot=robot
        )
        self._action_kind = action_space
        self._bounds = self._source.bounds()
        self.single_action_space = _spaces.action_space(action_space, *self._bounds)
        self.single_observation_space = _spaces.observation_space()
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        fixed = self._source.fixed
        self._problems: list | None = None if fixed is None else [fixed] * self.num_envs  # each sub-env's
        self._index: np.ndarray | None = None if fixed is None else np.zeros(self.num_envs, dtype=np.int64)
        self._batch = None  # the ScenarioBatch the rows are evaluated on (a pool's: built once)
        self._fitness_bounds: np.ndarray | None = None  # (S,) those of the batch's problems
        self._pool: _PoolTables | None = None  # a pool's per-scenario observations and reset infos (built once)
        self._rngs: list[np.random.Generator] | None = None
        self._last: dict[str, Any] | None = None
        self._renderer = None
        self.stage_times = None
        if self._source.random_scenarios and not self._source.finite and not shared_scenario and self.num_envs > 4:
            gym.logger.warn(
                f"{self.num_envs} sub-envs each draw a newly generated random scenario at every step (seconds "
                "each): pass scenario=nurbs_env.scenarios.random_pool(P) to draw from P cached scenarios instead"
            )

    @property
    def problem(self):
        """The PathProblem shared by the sub-envs (a fixed scenario, or ``shared_scenario=True``); with
        a scenario per sub-env, ``ValueError`` (see :attr:`problems`)."""
        if self._problems is None:
            return None
        first = self._problems[0]
        if any(p is not first for p in self._problems):
            raise ValueError("the sub-envs have their own scenarios: use .problems (one per sub-env)")
        return first

    @property
    def problems(self) -> tuple | None:
        """The N sub-envs' PathProblems in the current episodes (None before the first reset of random ones)."""
        return None if self._problems is None else tuple(self._problems)

    def _pool_tables(self) -> _PoolTables | None:
        """The tables of a fixed scenario (a pool of one) or of a pool every sub-env draws its own scenario from
        (None otherwise: generated scenarios, one shared scenario per step): built, and every pool scenario's
        weight bounds checked against the action bounds, at the first reset."""
        source = self._source
        tabled = source.finite and (not source.random_scenarios or not self.shared_scenario)
        if self._pool is None and tabled:
            problems = source.problems()
            for problem in problems:
                source.check_bounds(problem, self._bounds)
            self._pool = _PoolTables.build(problems)
        return self._pool

    def _new_episodes(self) -> tuple[np.ndarray, dict[str, Any]]:
        pool = self._pool_tables()
        if pool is not None:  # N draws from a pool (one per stream, as ProblemSource.pick), the rest gathered
            if self._source.random_scenarios:
                self._index = np.array([int(rng.integers(pool.size)) for rng in self._rngs], dtype=np.int64)
                self._problems = [pool.problems[i] for i in self._index]
            every = np.ones(self.num_envs, bool)
            infos = {"scenario": pool.names[self._index], "_scenario": every,
                     "witness": pool.witness[self._index], "_witness": every.copy()}
            return pool.observations[self._index], infos  # (N, 122) a new array
        if self._source.random_scenarios:
            if self.shared_scenario:
                picks = [self._source.pick(self.np_random)] * self.num_envs
            else:
                picks = [self._source.pick(rng) for rng in self._rngs]  # N streams, one draw each
            for _, problem in picks[: 1 if self.shared_scenario else None]:
                self._source.check_bounds(problem, self._bounds)
            self._index = np.array([i for i, _ in picks], dtype=np.int64)
            self._problems = [p for _, p in picks]
        obs = np.stack([core.observe(p) for p in self._problems])  # (N, 122) a new array
        infos_each = [core.reset_info(p) for p in self._problems]
        every = np.ones(self.num_envs, bool)
        scenario = np.empty(self.num_envs, dtype=object)
        scenario[:] = [info["scenario"] for info in infos_each]
        infos = {
            "scenario": scenario, "_scenario": every,
            "witness": np.stack([info["witness"] for info in infos_each]), "_witness": every.copy(),
        }
        return obs, infos

    def reset(self, *, seed: int | list[int] | None = None, options: dict[str, Any] | None = None):
        seeds = None
        if isinstance(seed, (list, tuple)):
            if len(seed) != self.num_envs or not all(isinstance(s, (int, np.integer)) and not isinstance(s, bool)
                                                     for s in seed):
                raise ValueError(f"seed must be an int, None or a list of {self.num_envs} ints; got {seed!r}")
            seeds = [int(s) for s in seed]
            seed = seeds[0]
        super().reset(seed=seed)  # seeds self.np_random
        if self._source.random_scenarios and not self.shared_scenario:
            if seeds is None and seed is not None:
                seeds = [seed + i for i in range(self.num_envs)]
            if seeds is not None:
                self._rngs = [seeding.np_random(s)[0] for s in seeds]
            elif self._rngs is None:
                self._rngs = [seeding.np_random(int(s))[0] for s in self.np_random.integers(2**31, size=self.num_envs)]
        self._last = None
        return self._new_episodes()

    def _evaluate(self, weights: np.ndarray, details: bool):
        """(PathResult, fitness bounds (N,)) of the N rows, each on its sub-env's problem, in one call."""
        first = self._problems[0]
        if all(p is first for p in self._problems):
            if self.stage_times is not None:
                self.stage_times.start()
            result = first.evaluate(weights, details=details)
            if self.stage_times is not None:
                self.stage_times.mark("PathProblem.evaluate")
            return result, first.fitness_bound()
        if self._source.finite:  # a pool: rows index its problems
            if self._batch is None:
                self._batch = ScenarioBatch(self._source.problems())
                self._fitness_bounds = self._batch.fitness_bounds()
            index = self._index
        else:  # newly generated scenarios: a batch of this step's distinct problems
            distinct = {id(p): p for p in self._problems}
            position = {key: i for i, key in enumerate(distinct)}
            self._batch = ScenarioBatch(list(distinct.values()))
            self._fitness_bounds = self._batch.fitness_bounds()
            index = np.array([position[id(p)] for p in self._problems], dtype=np.int64)
        result = self._batch.evaluate(weights, index, details=details, stages=self.stage_times)
        return result, self._fitness_bounds[index]

    def step(self, actions):
        if self._problems is None:
            raise gym.error.ResetNeeded("call reset() before step()")
        actions = np.asarray(actions)
        if actions.shape != self.action_space.shape:
            raise ValueError(f"actions must have shape {self.action_space.shape}; got shape {actions.shape}")
        weights, clipped = _spaces.action_to_weights(actions, self._action_kind, *self._bounds)  # (N, 16), (N,)
        details = self.return_details or self.render_mode is not None
        result, bounds = self._evaluate(weights, details)  # one batched call
        step_infos = core.result_infos(result, weights, clipped, details, bounds)
        rewards = core.reward(step_infos, self.reward)  # (N,)
        if self.render_mode is not None:
            self._last = {
                "problems": list(self._problems),
                "weights": step_infos["weights"],
                "poses": step_infos["path"],
                "joints": step_infos["joints"],
                **{key: step_infos[key] for key in ("fitness", "collisions", "clearance")},
            }
            if not self.return_details:
                for key in ("path", "joints", "torques", "times"):
                    del step_infos[key]
        pool = self._pool
        if pool is not None:  # (N, 122) a new array
            ended = pool.observations[self._index]
        else:
            ended = np.stack([core.observe(p) for p in self._problems])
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
        if self._problems is None:
            raise gym.error.ResetNeeded("call reset() before render()")
        if self._renderer is None:
            from nurbs_env.envs.scene_renderer import SceneRenderer

            self._renderer = SceneRenderer(self.render_mode, fps=self.metadata["render_fps"])
        if self._last is None:
            return tuple(self._renderer.render(p, None).copy() for p in self._problems)
        last = self._last
        keys = [key for key in last if key != "problems"]
        return tuple(
            self._renderer.render(problem, {key: last[key][i] for key in keys})
            for i, problem in enumerate(last["problems"])
        )

    def close_extras(self, **kwargs: Any) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


class _PoolTables:
    """What a reset reads of a pool's P scenarios, as tables indexed by the pool index: problems (P,), their
    observations (P, 122) float32, names (P,) object and witnesses (P, 16) float64 (``core.reset_info``)."""

    def __init__(self, problems: list, observations: np.ndarray, names: np.ndarray, witness: np.ndarray) -> None:
        self.problems, self.observations, self.names, self.witness = problems, observations, names, witness
        self.size = len(problems)

    @classmethod
    def build(cls, problems: list) -> _PoolTables:
        infos = [core.reset_info(p) for p in problems]
        names = np.empty(len(problems), dtype=object)
        names[:] = [info["scenario"] for info in infos]
        return cls(list(problems), np.stack([core.observe(p) for p in problems]), names,
                   np.stack([info["witness"] for info in infos]))
