"""RLlib on the one-step envs: one PPO iteration, every sampled step with an action, and each recorded
(observation, action, reward) the scalar env's for that action on that scenario."""

from __future__ import annotations

import math

import numpy as np
import pytest

pytest.importorskip("ray.rllib", reason="RLlib is not installed (extra nurbs-env[rllib])")

import gymnasium as gym  # noqa: E402
import ray  # noqa: E402
from ray.rllib.algorithms.ppo import PPOConfig  # noqa: E402

import nurbs_env  # noqa: E402, F401
from nurbs_env.envs import core  # noqa: E402
from nurbs_env.integrations import rllib as nr  # noqa: E402
from nurbs_env.problem import PathProblem  # noqa: E402

POOL = ["paper-free", "paper-obstacle"]
ENV_KWARGS = {"scenario": POOL, "reward": "shaped"}


def tiny(config: PPOConfig, num_envs: int = 4) -> PPOConfig:
    """One local env runner of ``num_envs`` sub-envs, 16 steps an iteration, a small network."""
    config.framework("torch").debugging(seed=0)
    config.env_runners(num_env_runners=0, rollout_fragment_length=16 // num_envs)
    config.training(train_batch_size_per_learner=16, minibatch_size=8, num_epochs=1)
    config.learners(num_learners=0)
    config.rl_module(model_config={"fcnet_hiddens": [16]})
    return config


@pytest.fixture(scope="module")
def local_ray():
    started = not ray.is_initialized()
    if started:
        ray.init(num_cpus=1, include_dashboard=False, log_to_driver=False)
    yield
    if started:
        ray.shutdown()


def scalar_reward(name: str, action: np.ndarray) -> float:
    env = gym.make("nurbs_env/KR15-v1", scenario=name, reward="shaped")
    env.reset(seed=0)
    return float(env.step(action)[1])


def test_one_ppo_iteration_samples_only_steps_with_actions(local_ray):
    config = tiny(nr.configure(PPOConfig(), "nurbs_env/KR15Random-v1", num_envs=4, **ENV_KWARGS))
    algo = config.build_algo()
    try:
        result = algo.train()
        runners = result["env_runners"]
        assert nr.action_share(result) == 1.0
        assert runners["num_env_steps_sampled_lifetime"] == 16 == runners[nr.ROWS_STEPPED]
        assert runners["num_episodes_lifetime"] == 16  # every sampled step ends a one-step episode
        assert math.isfinite(runners["episode_return_mean"])
        assert "learners" in result and result["training_iteration"] == 1

        # each recorded step: the observation of a pool scenario, and the reward a scalar env gives its action
        observations = {name: core.observe(PathProblem(name)) for name in POOL}
        episodes = algo.env_runner.sample(num_timesteps=8, explore=True)
        finished = [e for e in episodes if e.is_done]
        assert len(finished) >= 8 and all(len(e) == 1 for e in finished)
        for episode in finished:
            obs, action = episode.get_observations(0), episode.get_actions(0)
            name = next(n for n, o in observations.items() if np.array_equal(obs, o))
            assert episode.get_rewards(0) == scalar_reward(name, action), name  # the env was given this action
    finally:
        algo.stop()


def test_rllibs_default_loop_spends_every_other_step_on_a_reset(local_ray):
    nr.register()
    config = tiny(PPOConfig(), num_envs=2)
    config.environment(nr.ENV_NAME, env_config={"env_id": "nurbs_env/KR15Free-v1", "reward": "shaped"})
    config.env_runners(env_runner_cls=nr.StepCountingEnvRunner, num_envs_per_env_runner=2)  # "sync": NEXT_STEP
    runner = nr.StepCountingEnvRunner(config=config)
    try:
        runner.sample(num_timesteps=8, explore=True)
        sampled, stepped = (runner.metrics.peek(key) for key in ("num_env_steps_sampled_lifetime", nr.ROWS_STEPPED))
        # 4 vector steps with actions and, between them, 3 whose actions went to resets: 8 of 14 rows
        assert sampled == 8 and stepped == 14
    finally:
        runner.stop()


def test_the_same_step_runner_refuses_a_next_step_env():
    nr.register()
    config = tiny(PPOConfig())
    config.environment(nr.ENV_NAME, env_config={"env_id": "nurbs_env/KR15Random-v1", **ENV_KWARGS})
    config.env_runners(num_envs_per_env_runner=2, gym_env_vectorize_mode="sync")
    with pytest.raises(ValueError, match=r"^SameStepEnvRunner needs a vector env with SAME_STEP autoreset .*"
                                         r"got autoreset_mode <AutoresetMode.NEXT_STEP: 'NextStep'> from "
                                         r"gym_env_vectorize_mode 'sync'$"):
        nr.SameStepEnvRunner(config=config)


def test_the_env_refuses_what_the_native_env_and_evaluate_refuse():
    from nurbs_env.envs import PathVectorEnv

    env = nr.make_env({"env_id": "nurbs_env/KR15-v1", "num_envs": 2, **ENV_KWARGS})
    assert isinstance(env.unwrapped, PathVectorEnv)
    assert env.metadata["autoreset_mode"] == gym.vector.AutoresetMode.SAME_STEP
    native = PathVectorEnv(2, POOL, reward="shaped")
    env.reset(seed=0)
    native.reset(seed=0)
    bad = np.zeros((2, 16))
    bad[1, 3] = np.nan
    with pytest.raises(ValueError) as ours:
        env.step(bad)
    with pytest.raises(ValueError) as theirs:
        native.step(bad)
    assert str(ours.value) == str(theirs.value) and "\n" not in str(ours.value)
    with pytest.raises(ValueError) as ours:
        nr.make_env({"env_id": "nurbs_env/KR15-v1", "num_envs": 2, "scenario": POOL, "reward": "bogus"})
    with pytest.raises(ValueError) as theirs:
        PathVectorEnv(2, POOL, reward="bogus")
    assert str(ours.value) == str(theirs.value) and "\n" not in str(ours.value)
    scalar = nr.make_env({"env_id": "nurbs_env/KR15Obstacle-v1"})  # no num_envs: the scalar env
    assert scalar.unwrapped.__class__.__name__ == "PathEnv"
    with pytest.raises(ValueError, match="num_envs must be an int >= 1; got 0"):
        nr.configure(PPOConfig(), num_envs=0)
