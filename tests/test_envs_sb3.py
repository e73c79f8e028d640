"""The SB3 VecEnv adapter over the batched evaluation, the objective hook, and a PPO smoke run."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
import torch

pytest.importorskip("stable_baselines3")

from stable_baselines3.common.vec_env import VecEnv  # noqa: E402

import nurbs_env  # noqa: E402,F401
from nurbs_env.envs.objective import PathObjective  # noqa: E402
from nurbs_env.envs.sb3_vec_env import PathSB3VecEnv, make_sb3_vec_env  # noqa: E402
from nurbs_env import cost
from nurbs_env.problem import PathProblem  # noqa: E402
from example_scripts import load_example  # noqa: E402

TERMS = cost.TERMS


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def test_sb3_vec_env_steps_one_batched_episode_per_env():
    n = 4
    env = make_sb3_vec_env("nurbs_env/KR15Obstacle-v1", n, seed=3)
    assert isinstance(env, VecEnv) and env.num_envs == n
    assert env.action_space.shape == (16,) and env.observation_space.shape == (122,)
    obs = env.reset()
    assert obs.shape == (n, 122) and obs.dtype == np.float32
    actions = np.random.default_rng(0).uniform(-1, 1, (n, 16)).astype(np.float32)
    new_obs, rewards, dones, infos = env.step(actions)
    assert rewards.shape == (n,) and dones.all() and len(infos) == n
    problem = PathProblem("paper-obstacle")
    lower, upper = problem.bounds
    weights = lower + (actions.astype(np.float64) + 1) / 2 * (upper - lower)
    expected = problem.evaluate(weights)
    np.testing.assert_allclose(rewards, expected.fitness.numpy().astype(np.float32), rtol=1e-6)
    for i, info in enumerate(infos):
        np.testing.assert_array_equal(info["weights"], weights[i])
        assert info["value"] == pytest.approx(float(expected.cost[i]), rel=1e-10)
        assert info["value"] == pytest.approx(1.0 / info["fitness"] - 1.0, rel=1e-9)
        for term in TERMS:
            assert info[term] == pytest.approx(float(expected.terms[term][i]), rel=1e-9, abs=1e-12)
        np.testing.assert_array_equal(info["terminal_observation"], obs[i])
        assert info["TimeLimit.truncated"] is False
    np.testing.assert_array_equal(new_obs, obs)  # a fixed scenario: the same observation after reset
    assert env.get_attr("render_mode") == [None] * n
    assert env.env_is_wrapped(gym.Wrapper) == [False] * n
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros((n + 1, 16), np.float32))
    env.close()


def test_sb3_vec_env_seeding_is_reproducible():
    def first_obs(seed):
        env = make_sb3_vec_env("nurbs_env/KR15Random-v1", 2, seed=seed)
        obs = env.reset()
        env.close()
        return obs

    np.testing.assert_array_equal(first_obs(5), first_obs(5))
    assert not np.array_equal(first_obs(5), first_obs(6))


def test_objective_hook_for_the_optimizers():
    objective = PathObjective("paper-free")
    problem = objective.problem
    assert objective.dim == 16
    np.testing.assert_array_equal(objective.bounds[0], problem.bounds[0])
    x = np.random.default_rng(1).uniform(1, 10, (3, 16))
    np.testing.assert_array_equal(objective(x), problem.evaluate(x).cost.numpy())
    env = objective.make_sb3_vec_env(3, seed=0)
    assert isinstance(env, PathSB3VecEnv) and env.num_envs == 3
    assert env.venv.problem is problem  # the same problem object, no rebuild
    env.reset()
    _, _, _, infos = env.step(np.zeros((3, 16), np.float32))
    midpoint = (problem.bounds[0] + problem.bounds[1]) / 2
    assert infos[0]["value"] == pytest.approx(float(objective(midpoint[None])[0]), rel=1e-10)


def test_ppo_smoke_on_obstacle_env():
    from stable_baselines3 import PPO

    env = make_sb3_vec_env("nurbs_env/KR15Obstacle-v1", 16, seed=0)
    model = PPO("MlpPolicy", env, n_steps=25, batch_size=100, n_epochs=2, seed=0, device="cpu", verbose=0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no warning from our side of the VecEnv
        model.learn(total_timesteps=800)
    assert model.num_timesteps <= 800
    action, _ = model.predict(env.reset(), deterministic=True)
    assert action.shape == (16, 16)
    env.close()


def test_optimizers_sb3_baseline_uses_the_batched_vec_env():
    import optimizers

    objective = PathObjective("paper-obstacle")
    opt = optimizers.make("sb3-ppo", dim=objective.dim, bounds=objective.bounds, popsize=16, seed=0)
    result = optimizers.minimize(objective, opt, budget=64)
    assert result.info["env"] == "make_sb3_vec_env"  # our VecEnv, not the generic fallback
    assert result.evaluations == 64
    # the best value it reports is the objective's value at the best weights it reports
    assert result.f_best == pytest.approx(float(objective(result.x_best[None])[0]), rel=1e-10)


def test_train_example_sensitivity_points_away_from_the_obstacle():
    """The example's sensitivity observation: its clearance slope, followed, raises the clearance
    (paper-obstacle, where the all-equal path collides), and its slopes are the central differences."""
    example = load_example("train_sb3")
    problem = PathProblem("paper-obstacle")
    step = 0.2
    features = example.sensitivity(problem, step)
    assert features.shape == (example.SENSITIVITY_SIZE,) and np.isfinite(features).all()
    d = problem.dim
    result = problem.evaluate(example.to_weights(problem, np.stack([step * np.eye(d)[3], -step * np.eye(d)[3]])))
    clearance = result.clearance.numpy()
    assert features[3] == pytest.approx((clearance[0] - clearance[1]) / (2 * step), rel=1e-5)
    base = problem.evaluate(example.to_weights(problem, np.zeros((1, d)))).clearance.numpy()[0]
    assert features[2 * d] == pytest.approx(base, rel=1e-5) and base < 0  # the all-equal path collides
    moved = example.gradient_steps(features[None], np.array([True]), (0.25,))[0]  # (1, D)
    assert float(problem.evaluate(example.to_weights(problem, moved)).clearance[0]) > base


def test_train_example_wrapper_appends_the_sensitivity_and_adds_the_prior():
    """with_sensitivity looks each sub-env's scenario up by its raw observation and evaluates
    ``clip(prior + action)``."""
    from nurbs_env.envs import core

    example = load_example("train_sb3")
    problems = [PathProblem(name) for name in ("paper-free", "paper-obstacle")]
    keys = [core.observe(p).tobytes() for p in problems]
    features = [np.full(example.SENSITIVITY_SIZE, float(i), np.float32) for i in range(2)]
    priors = [np.full(16, 0.5 * i) for i in range(2)]
    env = make_sb3_vec_env("nurbs_env/KR15-v1", 4, seed=0, scenario=[p.scenario for p in problems])
    venv = example.with_sensitivity(env, dict(zip(keys, features)), dict(zip(keys, priors)))
    obs = venv.reset()
    assert obs.shape == (4, 122 + example.SENSITIVITY_SIZE)
    which = [keys.index(row[:122].tobytes()) for row in obs]
    np.testing.assert_array_equal(obs[:, 122:], np.stack([features[i] for i in which]))
    _, _, _, infos = venv.step(np.full((4, 16), 0.75, np.float32))
    for i, info in zip(which, infos):
        expected = example.to_weights(problems[i], np.clip(priors[i] + 0.75, -1, 1)[None])[0]
        np.testing.assert_allclose(info["weights"], expected, rtol=1e-12)
        assert info["terminal_observation"].shape == (122 + example.SENSITIVITY_SIZE,)
    env.close()


def test_bench_example_states_the_item_4_targets_from_the_runs():
    example = load_example("bench_sb3")
    rows = lambda values, free=True: [{"best": v, "collision_free": free} for v in values]  # noqa: E731
    results = {
        (20000, "paper-obstacle", "sb3-ppo"): rows([0.30, 0.31, 0.32, 0.33, 0.34]),
        (20000, "paper-obstacle", "sb3-td3"): rows([0.10, 0.12, 0.20, 0.21, 0.22], free=False),
        (20000, "paper-obstacle", "random"): rows([0.10, 0.11, 0.12, 0.13, 0.14]),
        (20000, "paper-obstacle", "cma"): rows([0.00, 0.32, 0.32, 0.32, 0.33]),
        (20000, "paper-free", "sb3-sac"): rows([0.5] * 5),
    }
    ppo, td3 = example.target_lines(results)  # paper-free's SAC has neither random search nor CMA to compare with
    assert "beats random search: yes (p = 0.00397)" in ppo
    assert "reaches CMA's median: yes (0.320000 against 0.320000" in ppo
    assert "policy collision-free: yes (5/5)" in ppo
    assert "beats random search: NO" in td3 and "reaches CMA's median: NO (0.200000" in td3
    assert "policy collision-free: NO (0/5)" in td3


def test_an_sb3_run_is_the_same_on_any_caller_thread_count():
    """The adapter trains on one torch thread by default (the networks' reductions change order with the count,
    which made PPO's 400-evaluation run on paper-free differ between 1 and 2 threads) and gives the caller's
    count back."""
    import optimizers

    objective = PathObjective("paper-free")
    threads = torch.get_num_threads()
    results = []
    try:
        for t in (1, 2):
            torch.set_num_threads(t)
            opt = optimizers.make("sb3-ppo", dim=objective.dim, bounds=objective.bounds, popsize=20, seed=0)
            results.append(optimizers.minimize(objective, opt, budget=400))
            assert torch.get_num_threads() == t
    finally:
        torch.set_num_threads(threads)
    assert results[0].f_best == results[1].f_best
    np.testing.assert_array_equal(results[0].x_best, results[1].x_best)
    with pytest.raises(ValueError, match="torch_threads must be None or an int >= 1; got 0"):
        optimizers.make("sb3-ppo", dim=16, bounds=objective.bounds, torch_threads=0)
