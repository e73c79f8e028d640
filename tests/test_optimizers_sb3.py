"""The stable-baselines3 adapter: one-step envs, budget, history, the vec-env hook."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from stable_baselines3.common.env_checker import check_env  # noqa: E402
from stable_baselines3.common.vec_env import DummyVecEnv  # noqa: E402

import optimizers  # noqa: E402
from optimizers.functions import sphere  # noqa: E402
from optimizers.sb3 import SB3Optimizer  # noqa: E402
from optimizers.sb3_envs import ObjectiveVecEnv, OneStepEnv, action_to_x  # noqa: E402

pytestmark = pytest.mark.usefixtures("one_torch_thread")  # SAC's updates: 40 s with 2 threads on a loaded machine, 6 s with 1

LOWER, UPPER = np.array([-1.0, 0.0, 2.0, -5.0]), np.array([1.0, 5.0, 3.0, 5.0])


def shifted(X):
    return sphere(X - np.array([0.5, 4.0, 2.2, -3.0]))


def test_one_step_env_passes_check_env():
    env = OneStepEnv(shifted, 4, (LOWER, UPPER))
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no warnings either
        check_env(env, warn=True)
    obs, info = env.reset(seed=0)
    assert obs.shape == (1,) and obs.dtype == np.float32 and np.all(obs == 0)
    a = np.array([-1.0, 1.0, 0.0, 0.5], dtype=np.float32)
    obs, reward, terminated, truncated, info = env.step(a)
    x = np.array([-1.0, 5.0, 2.5, 2.5])  # lower + (a + 1) / 2 (upper - lower)
    np.testing.assert_allclose(info["x"], x)
    assert info["value"] == pytest.approx(shifted(x[None])[0]) and reward == -info["value"]
    assert terminated and not truncated
    np.testing.assert_allclose(action_to_x(np.array([[-7.0, 7, 0, 0]]), LOWER, UPPER)[0],
                               [-1, 5, 2.5, 0])  # clipped to [-1, 1] first


def test_vec_env_is_batched_and_equals_the_scalar_env():
    calls = []

    def objective(X):
        calls.append(X.shape)
        return shifted(X)

    venv = ObjectiveVecEnv(objective, 4, (LOWER, UPPER), num_envs=6)
    assert venv.reset().shape == (6, 1)
    actions = np.random.default_rng(0).uniform(-1, 1, size=(6, 4)).astype(np.float32)
    obs, rewards, dones, infos = venv.step(actions)
    assert calls == [(6, 4)] and obs.shape == (6, 1) and dones.all()
    env = OneStepEnv(shifted, 4, (LOWER, UPPER))
    for a, r, info in zip(actions, rewards, infos):
        _, r_ref, _, _, info_ref = env.step(a)
        assert r == pytest.approx(r_ref, rel=1e-6) and info["value"] == pytest.approx(info_ref["value"])
        np.testing.assert_allclose(info["x"], info_ref["x"])
        assert "terminal_observation" in info


@pytest.mark.parametrize("name, budget, n_envs", [
    ("sb3-ppo", 400, None), ("sb3-sac", 300, None), ("sb3-td3", 250, 8),
])
def test_adapter_runs_end_to_end(name, budget, n_envs):
    seen = []

    def objective(X):
        f = shifted(X)
        seen.append(f)
        return f

    config = {} if n_envs is None else {"n_envs": n_envs}
    opt = optimizers.make(name, dim=4, bounds=(LOWER, UPPER), popsize=20, seed=0, **config)
    statuses = []
    res = optimizers.minimize(objective, opt, budget=budget, callbacks=[statuses.append])
    n = opt.n_envs
    values = np.concatenate(seen)
    assert res.evaluations == values.size == budget  # exactly (td3: 31 steps of 8, then 2 of a 32nd)
    assert res.stop == {"budget": budget} and res.info["env"] == "objective"
    h = res.history
    rows = -(-res.evaluations // 20)  # one row per popsize evaluations (+ a shorter last one)
    assert len(h) == res.iterations == rows == len(statuses)
    np.testing.assert_array_equal(h.evaluations[:-1], 20 * np.arange(1, rows))
    assert h.evaluations[-1] == res.evaluations
    np.testing.assert_allclose(h.f_best, [values[:e].min() for e in h.evaluations])
    np.testing.assert_allclose(h.f_median[0], np.median(values[:20]))
    assert res.f_best == values.min() and shifted(res.x_best[None])[0] == pytest.approx(res.f_best)
    assert np.all((res.x_best >= LOWER) & (res.x_best <= UPPER))
    assert opt.model._n_updates > 0  # the agent did train


FAST_PPO = {"n_steps": 4, "batch_size": 32, "n_epochs": 1}  # rollouts of 4 x 8 = 32 evaluations


def test_budget_is_exact_with_rollouts_that_do_not_divide_it():
    """PPO collects rollouts of n_steps x n_envs = 32 evaluations; a budget of 100 is 3 rollouts
    and 4 of 8 envs of a 4th: exactly 100 are evaluated and charged, on either env."""
    calls = []

    def objective(X):
        calls.append(len(X))
        return shifted(X)

    opt = optimizers.make("sb3-ppo", dim=4, bounds=(LOWER, UPPER), popsize=8, seed=0, algo_kwargs=FAST_PPO)
    res = optimizers.minimize(objective, opt, budget=100)
    assert sum(calls) == res.evaluations == 100 and calls == [8] * 12 + [4]
    assert res.history.evaluations[-1] == 100 and res.stop == {"budget": 100}

    problem = RobotLikeProblem()
    problem.__class__ = type("Callable", (RobotLikeProblem,), {"__call__": lambda self, X: objective(X)})
    calls.clear()
    opt = optimizers.make("sb3-ppo", dim=4, bounds=(LOWER, UPPER), popsize=8, seed=0, algo_kwargs=FAST_PPO)
    res = optimizers.minimize(problem, opt, budget=100)
    # 96 evaluations in the objective's own vec env, the cut 97th-100th through objective(X)
    assert len(problem.log) == 96 and calls == [4] and res.evaluations == 100
    assert res.f_best <= min(problem.log) and len(res.history) == 13


def test_adapter_is_seeded():
    runs = [optimizers.minimize(shifted, optimizers.make("sb3-ppo", dim=4, bounds=(LOWER, UPPER),
                                                         popsize=10, seed=3,
                                                         algo_kwargs={"n_steps": 4}), budget=100)
            for _ in range(2)]
    np.testing.assert_array_equal(runs[0].history.f_best, runs[1].history.f_best)


class FitnessEnv(gym.Env):
    """A robot-style env: reward = fitness 1 / (1 + f) (maximised), info["value"] = f."""

    def __init__(self, log, with_value=True):
        self.observation_space = gym.spaces.Box(-1, 1, (2,), np.float32)
        self.action_space = gym.spaces.Box(-1, 1, (4,), np.float32)
        self.log, self.with_value = log, with_value

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return np.zeros(2, np.float32), {}

    def step(self, action):
        f = float(shifted(action_to_x(action[None], LOWER, UPPER))[0])
        self.log.append(f)
        info = {"value": f} if self.with_value else {}
        return np.zeros(2, np.float32), 1.0 / (1.0 + f), True, False, info


class RobotLikeProblem:
    def __init__(self, with_value=True):
        self.log, self.with_value, self.requested = [], with_value, []

    def __call__(self, X):
        raise AssertionError("the adapter must use make_sb3_vec_env")

    def make_sb3_vec_env(self, num_envs):
        self.requested.append(num_envs)
        return DummyVecEnv([lambda: FitnessEnv(self.log, self.with_value)] * num_envs)


def test_adapter_uses_the_objectives_vec_env_and_info_value():
    problem = RobotLikeProblem()
    opt = optimizers.make("sb3-ppo", dim=4, bounds=(LOWER, UPPER), popsize=5, seed=0,
                          algo_kwargs={"n_steps": 8})
    res = optimizers.minimize(problem, opt, budget=60)
    assert problem.requested == [5] and res.info["env"] == "make_sb3_vec_env"
    assert res.evaluations == len(problem.log) == 60
    # the tracked value is info["value"] (minimised), not the reward (fitness, maximised)
    assert res.f_best == min(problem.log) >= 0.0
    assert shifted(res.x_best[None])[0] == pytest.approx(res.f_best, rel=1e-6)
    with pytest.raises(ValueError, match=r"info\['value'\]"):
        optimizers.minimize(RobotLikeProblem(with_value=False), optimizers.make(
            "sb3-ppo", dim=4, bounds=(LOWER, UPPER), popsize=5, seed=0), budget=60)
    with pytest.raises(ValueError, match="action shape"):
        optimizers.minimize(problem, optimizers.make("sb3-ppo", dim=3, bounds=(0, 1), popsize=5),
                            budget=60)


def test_adapter_bad_input_and_callback_stop():
    with pytest.raises(ValueError, match=r"budget must be >= popsize \(20\)"):
        optimizers.minimize(shifted, optimizers.make("sb3-sac", dim=4, bounds=(LOWER, UPPER)), budget=10)
    with pytest.raises(ValueError, match="algorithm"):
        SB3Optimizer(4, (LOWER, UPPER), algorithm="a2c")
    with pytest.raises(ValueError, match="finite"):
        optimizers.minimize(lambda X: np.full(len(X), np.inf),
                            optimizers.make("sb3-ppo", dim=4, bounds=(LOWER, UPPER), popsize=5),
                            budget=20)
    opt = optimizers.make("sb3-ppo", dim=4, bounds=(LOWER, UPPER), popsize=5, seed=0,
                          algo_kwargs={"n_steps": 4})
    res = optimizers.minimize(shifted, opt, budget=500, callbacks=[lambda s: s.iteration == 3])
    assert res.stop == {"callback": True} and res.evaluations == 15 and len(res.history) == 3


def test_adapter_writes_no_log_folder(tmp_path, monkeypatch):
    """SB3's default logger creates a folder under the temp dir; the adapter replaces it."""
    import tempfile

    monkeypatch.setenv("TMPDIR", str(tmp_path))
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    opt = optimizers.make("sb3-ppo", dim=2, bounds=(-1.0, 1.0), popsize=4, seed=0)
    optimizers.minimize(sphere, opt, budget=40)
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith("SB3")] == []


def test_adapter_leaves_the_callers_global_generators_alone():
    import random

    import torch

    random.seed(5), np.random.seed(5), torch.manual_seed(5)
    expected = random.random(), np.random.rand(), torch.rand(1).item()
    random.seed(5), np.random.seed(5), torch.manual_seed(5)
    optimizers.minimize(sphere, optimizers.make("sb3-ppo", dim=2, bounds=(-1.0, 1.0), popsize=4, seed=3), budget=40)
    assert (random.random(), np.random.rand(), torch.rand(1).item()) == expected


def test_one_step_defaults_no_discount_and_whole_minibatches():
    from optimizers.sb3 import one_step_defaults

    for algorithm in ("ppo", "sac", "td3"):
        kw = one_step_defaults(algorithm, 20, 800)
        assert kw["gamma"] == 0.0  # one-step episodes never bootstrap
        assert one_step_defaults(algorithm, 20, 800, {"gamma": 0.5})["gamma"] == 0.5  # given wins
    for n_envs in (1, 7, 20, 32, 64, 100):
        kw = one_step_defaults("ppo", n_envs, 800)
        assert (kw["n_steps"] * n_envs) % kw["batch_size"] == 0
    assert one_step_defaults("td3", 20, 800)["learning_starts"] == 400
    assert one_step_defaults("ppo", 20, 800)["learning_rate_final"] == 3e-4
    assert one_step_defaults("sac", 20, 100)["buffer_size"] == 100


@pytest.mark.parametrize("name", ["sb3-sac", "sb3-td3"])
def test_actor_learning_rate_sets_the_actor_optimiser_only(name):
    from optimizers.sb3 import ACTOR_LEARNING_RATE

    kwargs = {ACTOR_LEARNING_RATE: 2e-5, "learning_rate": 7e-4, "learning_starts": 16}
    opt = optimizers.make(name, dim=4, bounds=(LOWER, UPPER), popsize=8, seed=0, algo_kwargs=kwargs)
    optimizers.minimize(shifted, opt, budget=48)
    model = opt.model
    assert model._n_updates > 0 and type(model).__name__ == name[4:].upper()
    assert [g["lr"] for g in model.actor.optimizer.param_groups] == [2e-5]
    assert [g["lr"] for g in model.critic.optimizer.param_groups] == [7e-4]
    with pytest.raises(ValueError, match="actor_learning_rate must be a number > 0; got 0"):
        optimizers.minimize(shifted, optimizers.make(name, dim=4, bounds=(LOWER, UPPER), popsize=8,
                                                     algo_kwargs={ACTOR_LEARNING_RATE: 0}), budget=16)
    with pytest.raises(ValueError, match="applies to 'sac' and 'td3' only"):
        optimizers.minimize(shifted, optimizers.make("sb3-ppo", dim=4, bounds=(LOWER, UPPER), popsize=8,
                                                     algo_kwargs={ACTOR_LEARNING_RATE: 1e-4}), budget=16)


def test_entropy_and_noise_schedules_decay_geometrically_over_the_budget():
    from optimizers.sb3 import ENT_COEF_FINAL

    sac = optimizers.make("sb3-sac", dim=4, bounds=(LOWER, UPPER), popsize=8, seed=0,
                          algo_kwargs={"ent_coef": 0.1, ENT_COEF_FINAL: 1e-3, "learning_starts": 16})
    optimizers.minimize(shifted, sac, budget=64)
    t = 1.0 - sac.model._current_progress_remaining  # the share spent at the last update
    assert 0.5 < t < 1.0
    assert sac.model.ent_coef_tensor.item() == pytest.approx(0.1 * (1e-3 / 0.1) ** t, rel=1e-6)
    td3 = optimizers.make("sb3-td3", dim=4, bounds=(LOWER, UPPER), popsize=8, seed=0, action_noise_std=0.2,
                          action_noise_final_std=0.02, algo_kwargs={"learning_starts": 16})
    optimizers.minimize(shifted, td3, budget=64)
    t = 1.0 - td3.model._current_progress_remaining
    sigmas = np.array([noise._sigma for noise in td3.model.action_noise.noises])  # (n_envs, D)
    np.testing.assert_allclose(sigmas, 0.2 * (0.02 / 0.2) ** t, rtol=1e-12)
    with pytest.raises(ValueError, match="applies to 'sac' only"):
        optimizers.minimize(shifted, optimizers.make("sb3-td3", dim=4, bounds=(LOWER, UPPER), popsize=8,
                                                     algo_kwargs={ENT_COEF_FINAL: 1e-3}), budget=16)
    with pytest.raises(ValueError, match="needs a float 'ent_coef'"):
        optimizers.minimize(shifted, optimizers.make("sb3-sac", dim=4, bounds=(LOWER, UPPER), popsize=8,
                                                     algo_kwargs={"ent_coef": "auto", ENT_COEF_FINAL: 1e-3}),
                            budget=16)
    with pytest.raises(ValueError, match="action_noise_final_std must be a number > 0; got -1"):
        optimizers.make("sb3-td3", dim=4, bounds=(LOWER, UPPER), action_noise_final_std=-1)


def test_learning_rate_final_decays_the_rate_geometrically():
    from optimizers.sb3 import LEARNING_RATE_FINAL

    opt = optimizers.make("sb3-ppo", dim=4, bounds=(LOWER, UPPER), popsize=8, seed=0,
                          algo_kwargs={"n_steps": 2, "learning_rate": 1e-3, LEARNING_RATE_FINAL: 1e-5})
    optimizers.minimize(shifted, opt, budget=64)
    t = 1.0 - opt.model._current_progress_remaining
    assert 0.5 < t < 1.0
    assert opt.model.policy.optimizer.param_groups[0]["lr"] == pytest.approx(1e-3 * (1e-5 / 1e-3) ** t, rel=1e-9)
    with pytest.raises(ValueError, match="learning_rate_final must be a number > 0; got 0"):
        optimizers.minimize(shifted, optimizers.make("sb3-ppo", dim=4, bounds=(LOWER, UPPER), popsize=8,
                                                     algo_kwargs={LEARNING_RATE_FINAL: 0}), budget=16)
