"""The single-step Gymnasium env: choose the 16 NURBS weights of a path, get its fitness."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import torch

from nurbs_env.envs import core
from nurbs_env.envs import spaces as _spaces

__all__ = ["PathEnv"]


class PathEnv(gym.Env[np.ndarray, np.ndarray]):
    """
    ## Description

    The NURBS path-planning problem of a KUKA KR15 ("Particle Swarm Optimization of Non Uniform
    Rational B-Splines for Robot Manipulators Path Planning", Sections 3-4): a degree-4 NURBS
    through K = 7 via poses with assigned tangents is fixed up to its 16 weights, which shape
    the path between the via points. An episode is one
    decision: the action sets the weights, the env evaluates the path (NURBS samples, inverse
    kinematics along the path, timing, Newton-Euler torques, collisions with the obstacle
    cylinders, singularities) through ``PathProblem.evaluate`` and the episode ends.

    ## Action Space

    ``Box(-1, 1, (16,), float32)``: action component j is mapped affinely onto weight j's bounds,
    ``w = lower + (a + 1) / 2 (upper - lower)`` ([1, 10] by default). With
    ``action_space="weights"`` the action space is the raw ``Box(lower, upper, (16,), float32)``.
    An action outside the box is clipped into it and ``info["clipped"]`` is True; a NaN or
    infinite action raises ``ValueError``.

    ## Observation Space

    A float32 vector of 122 values describing the scenario, constant for a fixed scenario:

    | Num     | Observation                                                      | Min  | Max  |
    |---------|------------------------------------------------------------------|------|------|
    | 0-48    | via pose k (k = 0..6): x, y, z [m], qw, qx, qy, qz at 7k..7k+6   | -5/-1| 5/1  |
    | 49-97   | tangent dC/du at via pose k, same layout (pose units per unit u) | -100 | 100  |
    | 98-117  | obstacle i (i = 0..3): x0, y0, r, z_min, z_max [m]; 0 if absent   | -5   | 5    |
    | 118-121 | obstacle mask i: 1 for a real obstacle, 0 for padding             | 0    | 1    |

    Quaternions are unit, (w, x, y, z), sign-continuous along the via poses. A scenario that
    does not fit (K != 7, more than 4 obstacles, values outside the bounds) raises ``ValueError``.

    ## Rewards

    ``reward="fitness"`` (default): the paper's fitness ``1 / (1 + f)``, where f is the cost: travel
    time [s] + joint travel distance [rad] + Cartesian path length [m] + the weighted obstacle and
    singularity terms. It equals ``PathProblem.evaluate(weights).fitness`` for the mapped weights
    and lies in (0, b], b = ``info["fitness_bound"]`` = ``env.unwrapped.problem.fitness_bound()``
    (no path through the scenario's via points does better; about 0.07 on the paper's scenarios).
    ``spec.reward_threshold`` is None: the bound depends on the scenario, so it is in ``info``.

    ``reward="log"``: ``log(fitness / b)`` in (-inf, 0], the same order as the fitness on a scale an
    agent can learn from (see :func:`nurbs_env.envs.core.reward` for the measured ranges).

    ``reward="shaped"``: ``"log"`` on feasible paths; on colliding or IK-failing ones below every
    feasible path, and higher the shorter the path and the shallower its penetration of the obstacles
    (:func:`nurbs_env.envs.core.reward`).

    ## Starting State

    The scenario: fixed (``KR15Free-v1``, ``KR15Obstacle-v1``, ``KR15-v1``), or, for
    ``KR15Random-v1``, a new ``random_scenario(self.np_random, robot)`` with 7 via points at every
    reset, so ``reset(seed=s)`` always draws the same scenario. Random scenarios are solvable by
    construction (a witness path, verified by ``PathProblem.evaluate``) and their obstacles block
    the all-equal-weights path; drawing one takes about 0.3-6 s (2 loaded cores). ``scenario=[s0, s1, ...]`` (any id)
    draws each reset's scenario uniformly from that pool instead, each problem built once.

    ## Episode End

    Every episode is one step: ``terminated=True``, ``truncated=False``.

    ## Info

    After a step: each cost term ("time" [s], "joint_distance" [rad], "cartesian_distance" [m],
    "obstacle", "singularity"), "cost" and "value" (both f, the minimised cost), "fitness",
    "fitness_bound", "travel_time" [s] (the time term), "collisions" (samples in collision),
    "clearance" [m] (inf without obstacles), "ik_converged", "weights" (16,) and "clipped".
    With ``return_details=True`` also "path" (n, 7) poses, "joints" (n, 6) [rad],
    "torques" (n, 6) [N m] and "times" (n,) [s]. ``reset`` returns ``{"scenario": name, "witness": (16,) weights}``: the
    weights of a path known to be collision-free and IK-feasible (``Scenario.witness``; random
    scenarios always carry one), all NaN where none is known.

    ## Arguments

    | Parameter          | Type                       | Default        | Description                                  |
    |--------------------|----------------------------|----------------|----------------------------------------------|
    | `scenario`         | Scenario, str, path, list  | per id         | built-in name or TOML path, or a pool         |
    | `random_scenarios` | bool                       | per id         | a new random scenario at every reset          |
    | `action_space`     | "normalized" or "weights"  | "normalized"   | [-1, 1] box, or the raw weight bounds         |
    | `reward`           | "fitness" or "log"         | "fitness"      | the paper's fitness, or log(fitness / bound)  |
    | `return_details`   | bool                       | False          | add path, joints, torques, times to ``info``  |
    | `render_mode`      | None, "rgb_array", "human" | None           | draw the arm, path, via points, obstacles     |
    | `device`           | str or torch.device        | "cpu"          | where the problem's tensors live              |
    | `dtype`            | torch.dtype                | torch.float64  | float64 or float32                            |
    | `robot`            | Robot or None              | KR15           | the manipulator                               |

    ```python
    >>> import gymnasium as gym
    >>> import nurbs_env
    >>> env = gym.make("nurbs_env/KR15Obstacle-v1")
    >>> env.action_space
    Box(-1.0, 1.0, (16,), float32)
    >>> env.observation_space.shape
    (122,)
    >>> obs, info = env.reset(seed=0)
    >>> obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    >>> bool(0.0 < reward <= 1.0), terminated, truncated
    (True, True, False)
    >>> sorted(k for k in info if k in ("time", "joint_distance", "cartesian_distance", "obstacle", "singularity"))
    ['cartesian_distance', 'joint_distance', 'obstacle', 'singularity', 'time']

    ```

    ## Vectorised

    ``gymnasium.make_vec(id, num_envs=N)`` builds :class:`~nurbs_env.envs.vector_env.PathVectorEnv`,
    which evaluates all N actions in one batched call, each sub-env on its own scenario (drawn from its
    own stream: sub-env i as this env reset with ``seed=s + i``); :class:`~nurbs_env.envs.sb3_vec_env.PathSB3VecEnv`
    offers the same to stable-baselines3. For many sub-envs of ``KR15Random-v1`` pass
    ``scenario=nurbs_env.scenarios.random_pool(P)``: P seeded random scenarios, generated once (seconds
    each, progress on stderr) and cached on disk, drawn from uniformly.

    ## Version History

    * v1: objective version 1 (:mod:`nurbs_env.objective_version`): a weight vector's reward is the same bits in
      any batch, vector env size and CPU; rewards moved from v0 by rounding only.
    * v0: the objective of package version 0.1.0 (its values varied with the batch and the CPU in the
      last digits, and it moved several times without a new id); retired: making it raises an error
      that names v1.
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 4}

    def __init__(
        self,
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
        core.check_arguments(render_mode, self.metadata["render_modes"], action_space)
        self.render_mode = render_mode
        self.reward = core.check_reward(reward)
        self.return_details = bool(return_details)
        self._source = core.ProblemSource(
            scenario, random_scenarios=random_scenarios, dtype=dtype, device=device, robot=robot
        )
        self._action_kind = action_space
        self._bounds = self._source.bounds()
        self.action_space = _spaces.action_space(action_space, *self._bounds)
        self.observation_space = _spaces.observation_space()
        self._problem = self._source.fixed
        self._obs = None if self._problem is None else core.observe(self._problem)
        self._last: dict[str, np.ndarray] | None = None  # the last step's weights/poses/joints
        self._renderer = None
        self._episode_over = True  # until the first reset

    @property
    def problem(self):
        """The PathProblem of the current episode (None for random scenarios before the first reset)."""
        return self._problem

    @property
    def renderer(self):
        """The :class:`~nurbs_env.envs.scene_renderer.SceneRenderer` (None before the first render)."""
        return self._renderer

    def action_to_weights(self, action) -> np.ndarray:
        """The (16,) float64 weights an action maps to (after clipping into the action box)."""
        return _spaces.action_to_weights(action, self._action_kind, *self._bounds)[0]

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        if self._source.random_scenarios:
            self._problem, self._obs = core.new_random_episode(self._source, self.np_random, self._bounds)
        self._last = None
        self._episode_over = False
        if self.render_mode == "human":
            self.render()
        return self._obs.copy(), core.reset_info(self._problem)

    def step(self, action):
        if self._problem is None or self._episode_over:
            raise gym.error.ResetNeeded("call reset() before step(): every episode is one step")
        action = np.asarray(action)
        if action.shape != self.action_space.shape:
            raise ValueError(f"action must have shape {self.action_space.shape}; got shape {action.shape}")
        weights, clipped = _spaces.action_to_weights(action[None], self._action_kind, *self._bounds)  # (1, 16), (1,)
        details = self.return_details or self.render_mode is not None
        result = self._problem.evaluate(weights, details=details)
        infos = core.result_infos(result, weights, clipped, details, self._problem.fitness_bound())
        info = core.row(infos, 0)
        reward = float(core.reward(infos, self.reward)[0])
        if self.render_mode is not None:
            self._last = {"weights": info["weights"], "poses": infos["path"][0], "joints": infos["joints"][0],
                          **{key: info[key] for key in ("fitness", "collisions", "clearance")}}
            if not self.return_details:
                for key in ("path", "joints", "torques", "times"):
                    del info[key]
        if self.render_mode == "human":
            self.render()
        self._episode_over = True
        return self._obs.copy(), reward, True, False, info

    def render(self):
        """The last step's scene: an (H, W, 3) uint8 frame for "rgb_array", a window for "human".

        Before any step the scene holds the via points, the obstacles and the arm at the via poses.
        """
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; make the env with render_mode='rgb_array' or 'human'")
            return None
        if self._problem is None:
            raise gym.error.ResetNeeded("call reset() before render()")
        if self._renderer is None:
            from nurbs_env.envs.scene_renderer import SceneRenderer

            self._renderer = SceneRenderer(self.render_mode, fps=self.metadata["render_fps"])
        return self._renderer.render(self._problem, self._last)

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
