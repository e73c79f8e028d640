"""RLlib (Ray's RL library) on the one-step environments, without a step spent on resets (extra ``[rllib]``).

RLlib's env runners build their envs with ``gymnasium.make_vec(id, num_envs, vectorization_mode)``
("sync" by default) and their sampling loop follows Gymnasium's NEXT_STEP autoreset: the step after an
episode ends is a reset, whose action is computed and thrown away. Every episode here is one step, so
with RLlib's defaults every other vector step is such a reset and half of the sampled actions carry no
evaluation (measured by :class:`StepCountingEnvRunner`: 50 %).

:func:`configure` sets an RLlib ``AlgorithmConfig`` up to use instead:

- the env registered under :data:`ENV_NAME` (:func:`register`, :func:`make_env`): RLlib's env runners pass
  ``num_envs`` to the registered creator, which then builds the native vector env
  (:class:`~nurbs_env.envs.PathVectorEnv`, ``gym_env_vectorize_mode="vector_entry_point"``): the N rows of
  a step in one batched evaluation, SAME_STEP autoreset (each step returns the next episodes' first
  observations; the finished ones' in ``infos["final_obs"]``, their step infos in ``infos["final_info"]``);
- :class:`SameStepEnvRunner`: RLlib's ``SingleAgentEnvRunner`` that starts the next episode of a sub-env
  from the observation its final step returned, so every step RLlib samples carries an action and an
  evaluation (100 %, the share :func:`action_share` reads from a training result);
- ``gamma = 0``: nothing bootstraps in a one-step episode. A finished episode's last observation, as RLlib
  records it, is the next episode's first (the SAME_STEP observation, which the next action is computed
  from); with gamma 0 no value of it enters an advantage or a target.

Bad input is refused by the env itself with the messages of :class:`~nurbs_env.envs.PathVectorEnv` and
``PathProblem.evaluate`` (a non-finite action, an unknown ``reward``, a scenario that does not load).
"""

from __future__ import annotations

from typing import Any

try:
    import gymnasium as gym
    from ray.rllib.env.single_agent_env_runner import SingleAgentEnvRunner
    from ray.rllib.utils.spaces.space_utils import unbatch
except ImportError as exc:  # pragma: no cover - the development venv has ray[rllib]
    raise ImportError("nurbs_env.integrations.rllib needs RLlib: pip install 'nurbs-env[rllib]'") from exc

__all__ = ["ENV_NAME", "ROWS_STEPPED", "SameStepEnvRunner", "StepCountingEnvRunner", "action_share", "configure",
           "make_env", "register"]

#: The name :func:`register` gives the env in Ray Tune's registry (``config.environment(ENV_NAME)``).
ENV_NAME = "nurbs_env_rllib"
#: The env-runner metric :class:`StepCountingEnvRunner` adds: sub-env rows stepped (``env.step`` calls x N).
ROWS_STEPPED = "num_env_rows_stepped_lifetime"
_SAMPLED = "num_env_steps_sampled_lifetime"  # RLlib's own: the steps recorded with an action in an episode


def make_env(config: dict) -> Any:
    """The creator :func:`register` registers: a Gymnasium env of ``config["env_id"]``.

    Args:
        config: RLlib's ``env_config`` (an ``EnvContext``): ``env_id`` (default
            ``"nurbs_env/KR15Random-v1"``), ``num_envs`` (added by RLlib's env runners when they ask for a
            vector env) and the env's own keyword arguments (``scenario``, ``reward``, ``shared_scenario``...).

    Returns:
        ``gymnasium.make_vec(env_id, num_envs, vectorization_mode="vector_entry_point", **kwargs)`` (the native
        SAME_STEP vector env) when ``num_envs`` is given, else ``gymnasium.make(env_id, **kwargs)``.
    """
    # the ids are registered: importing this module imported the package (also in a fresh Ray worker)
    kwargs = {k: v for k, v in dict(config).items() if k not in ("env_id", "num_envs")}
    env_id = dict(config).get("env_id", "nurbs_env/KR15Random-v1")
    if "num_envs" not in config:
        return gym.make(env_id, **kwargs)
    return gym.make_vec(env_id, num_envs=config["num_envs"], vectorization_mode="vector_entry_point", **kwargs)


def register(name: str = ENV_NAME) -> str:
    """Register :func:`make_env` under ``name`` in Ray Tune's env registry (again: replaced); returns ``name``."""
    from ray.tune.registry import register_env

    register_env(name, make_env)
    return name


def configure(config: Any, env_id: str = "nurbs_env/KR15Random-v1", num_envs: int = 8, **env_kwargs: Any) -> Any:
    """Set an RLlib ``AlgorithmConfig`` up for the one-step env ``env_id`` (modified in place and returned).

    Registers the env (:func:`register`) and sets ``environment(ENV_NAME, env_config={"env_id": env_id,
    **env_kwargs})``, ``env_runners(env_runner_cls=SameStepEnvRunner, num_envs_per_env_runner=num_envs,
    gym_env_vectorize_mode="vector_entry_point")``, ``environment(normalize_actions=False)`` (the action space is the
    normalised box already and the env clips an action to it, as every env of the package does, so the
    action an episode records is the one the env was given) and ``training(gamma=0.0)``. The rest (the
    algorithm's batch sizes, learning rates, the number of env runners) is the caller's.

    Args:
        config: an ``AlgorithmConfig`` (e.g. ``ray.rllib.algorithms.ppo.PPOConfig()``).
        env_id: one of ``nurbs_env.envs.ENV_IDS``.
        num_envs: sub-envs of each env runner's vector env (>= 1).
        **env_kwargs: the env's keyword arguments, e.g. ``scenario=nurbs_env.scenarios.random_pool(64)``,
            ``reward="shaped"``.
    """
    if isinstance(num_envs, bool) or not isinstance(num_envs, int) or num_envs < 1:
        raise ValueError(f"num_envs must be an int >= 1; got {num_envs!r}")
    register()
    config.environment(ENV_NAME, env_config={"env_id": env_id, **env_kwargs})
    config.env_runners(env_runner_cls=SameStepEnvRunner, num_envs_per_env_runner=num_envs,
                       gym_env_vectorize_mode="vector_entry_point")
    config.environment(normalize_actions=False)
    config.training(gamma=0.0)
    return config


class StepCountingEnvRunner(SingleAgentEnvRunner):
    """RLlib's ``SingleAgentEnvRunner``, unchanged but for one more metric, :data:`ROWS_STEPPED`: the sub-env rows
    its ``env.step`` calls stepped (N a call). Beside RLlib's ``num_env_steps_sampled_lifetime`` (the steps
    recorded with an action) it gives the share of sampled steps that carry an action (:func:`action_share`)."""

    def _try_env_step(self, actions):
        results = super()._try_env_step(actions)
        self.metrics.log_value(ROWS_STEPPED, self.num_envs, reduce="lifetime_sum")
        return results


class SameStepEnvRunner(StepCountingEnvRunner):
    """An env runner for envs with SAME_STEP autoreset: no sampled step is a reset.

    RLlib's loop records a step's observation as the last of a finished episode and then expects the next
    ``env.step`` to return the next episode's first observation (NEXT_STEP). With SAME_STEP the step that ends
    an episode already returns that observation; this runner starts the sub-env's next episode from it at once
    (``add_env_reset``, then the ``on_episode_start`` callbacks), so the next step is recorded as that
    episode's first step, with its action and reward. The vector env must declare
    ``metadata["autoreset_mode"] = AutoresetMode.SAME_STEP`` (the native vector env does); any other is refused.
    """

    _reset_from_step: dict[int, tuple[Any, Any]] | None = None  # env index -> (observation, infos) of the last step

    def make_env(self) -> None:
        super().make_env()
        if self.env is None:  # pragma: no cover - RLlib's runners without an env (e.g. a learner-only setup)
            return
        mode = self.env.unwrapped.metadata.get("autoreset_mode")
        if mode != gym.vector.AutoresetMode.SAME_STEP:
            raise ValueError(
                "SameStepEnvRunner needs a vector env with SAME_STEP autoreset (the native vector env: "
                f"gym_env_vectorize_mode='vector_entry_point'; see nurbs_env.integrations.rllib.configure); got "
                f"autoreset_mode {mode!r} from gym_env_vectorize_mode {self.config.gym_env_vectorize_mode!r}")

    def _reset_envs(self, episodes, shared_data, explore):
        self._reset_from_step = None
        return super()._reset_envs(episodes, shared_data, explore)

    def _try_env_step(self, actions):
        results = super()._try_env_step(actions)
        if isinstance(results, tuple):

            observations, _, _, _, infos = results
            self._reset_from_step = dict(enumerate(zip(unbatch(observations), infos)))
        return results

    def _new_episode(self, env_index, episodes=None):
        super()._new_episode(env_index, episodes)
        pending = self._reset_from_step.pop(env_index, None) if self._reset_from_step else None
        if pending is None:  # a reset by env.reset() (RLlib's own path)
            return
        episodes = episodes if episodes is not None else self._ongoing_episodes
        observation, infos = pending
        episodes[env_index].add_env_reset(observation=observation, infos=infos)
        self._make_on_episode_callback("on_episode_start", env_index, episodes)


def action_share(result: dict) -> float:
    """The share of sampled steps that carry an action, from ``Algorithm.train()``'s result: RLlib's
    ``num_env_steps_sampled_lifetime`` over :data:`ROWS_STEPPED` of the env runners (1.0 with
    :class:`SameStepEnvRunner`, 0.5 for one-step episodes under RLlib's default NEXT_STEP loop)."""
    runners = result["env_runners"]
    if ROWS_STEPPED not in runners:
        raise ValueError(f"the result has no {ROWS_STEPPED!r}: the env runners must be StepCountingEnvRunner or "
                         f"SameStepEnvRunner; got env_runners keys {sorted(runners)}")
    return float(runners[_SAMPLED]) / float(runners[ROWS_STEPPED])
