"""The Gymnasium envs: registration, checkers, determinism, reward = PathProblem fitness, the native
vector env against N scalar envs, action mapping and clipping, details, rendering."""

from __future__ import annotations

import os
import re
import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.vector import AutoresetMode

import nurbs_env
from nurbs_env.envs import ENV_IDS, RetiredEnvError, register_envs
from nurbs_env.envs.path_env import PathEnv
from nurbs_env.envs.vector_env import PathVectorEnv
from nurbs_env import cost
from nurbs_env.problem import PathProblem

TERMS = cost.TERMS


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def kwargs_for(env_id: str) -> dict:
    return {"scenario": "paper-obstacle"} if env_id.endswith("/KR15-v1") else {}


def mapped(action: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """The affine [-1, 1] -> [lower, upper] map, written out independently of the env."""
    return lower + (action.astype(np.float64) + 1.0) / 2.0 * (upper - lower)


def test_ids_are_registered_with_both_entry_points():
    register_envs()  # idempotent: no "overriding" warning, nothing changes
    for env_id in ENV_IDS:
        spec = gym.spec(env_id)
        assert spec.entry_point == "nurbs_env.envs.path_env:PathEnv"
        assert spec.vector_entry_point == "nurbs_env.envs.vector_env:PathVectorEnv"
    assert set(ENV_IDS) == {
        "nurbs_env/KR15Free-v1", "nurbs_env/KR15Obstacle-v1", "nurbs_env/KR15Random-v1", "nurbs_env/KR15-v1",
    }
    assert gym.spec("nurbs_env/KR15Free-v1").kwargs == {"scenario": "paper-free"}
    assert gym.spec("nurbs_env/KR15Obstacle-v1").kwargs == {"scenario": "paper-obstacle"}


@pytest.mark.parametrize("old", ["nurbs_env/KR15Free-v0", "nurbs_env/KR15Obstacle-v0", "nurbs_env/KR15Random-v0",
                                 "nurbs_env/KR15-v0"])
def test_retired_v0_ids_raise_an_error_naming_v1(old):
    new = old.replace("-v0", "-v1")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)  # gymnasium's own "out of date" notice
        with pytest.raises(RetiredEnvError, match=re.escape(new)):
            gym.make(old)
        with pytest.raises(RetiredEnvError, match="objective version 1"):
            gym.make_vec(old, 2)


def test_make_from_a_fresh_interpreter_with_module_prefix():
    code = (
        "import gymnasium as gym\n"
        "env = gym.make('nurbs_env:nurbs_env/KR15Obstacle-v1')\n"
        "obs, _ = env.reset(seed=0)\n"
        "print(obs.shape, env.unwrapped.problem.scenario.name)\n"
    )
    environment = {**os.environ, "OMP_NUM_THREADS": "1"}  # the child's torch on one thread, as here
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, env=environment)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["(122,)", "paper-obstacle"]


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_gymnasium_check_env_without_warnings(env_id):
    from gymnasium.utils.env_checker import check_env

    env = gym.make(env_id, **kwargs_for(env_id))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)  # silent on a headless machine too (no "human rendering" warning)
    assert [str(w.message) for w in caught] == []
    env.close()


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_sb3_check_env_without_warnings(env_id):
    from stable_baselines3.common.env_checker import check_env

    env = gym.make(env_id, **kwargs_for(env_id))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped, warn=True)
    assert [str(w.message) for w in caught] == []


def test_unknown_scenario_and_missing_scenario_are_refused():
    with pytest.raises(ValueError, match="scenario is required"):
        gym.make("nurbs_env/KR15-v1")
    with pytest.raises(ValueError, match="action_space"):
        gym.make("nurbs_env/KR15Free-v1", action_space="raw")
    with pytest.raises(ValueError, match="render_mode"):
        PathEnv("paper-free", render_mode="ascii")  # (gym.make would warn about the mode first)


def test_scenario_that_the_observation_cannot_hold_is_refused():
    import dataclasses

    from nurbs_env import scenarios

    base = scenarios.load("paper-obstacle")
    five = dataclasses.replace(base, obstacles=tuple((3.0 + 0.3 * i, 3.0, 0.05, -0.5, 0.5) for i in range(5)))
    with pytest.raises(ValueError, match=r"M <= 4"):
        gym.make("nurbs_env/KR15-v1", scenario=five)
    far = dataclasses.replace(base, obstacles=((9.0, 0.0, 0.05, -0.5, 0.5),))
    with pytest.raises(ValueError, match=r"obstacle 0, field x0\) is 9, outside \[-5, 5\]"):
        gym.make("nurbs_env/KR15-v1", scenario=far)
    ok = gym.make("nurbs_env/KR15-v1", scenario=base).unwrapped  # a Scenario object is accepted
    assert ok.problem.scenario is base


@pytest.fixture(scope="module")
def obstacle_env():
    env = gym.make("nurbs_env/KR15Obstacle-v1").unwrapped
    yield env
    env.close()


def test_reward_is_the_fitness_of_the_mapped_weights(obstacle_env):
    env = obstacle_env
    env.reset(seed=0)
    problem = PathProblem("paper-obstacle")
    lower, upper = problem.bounds
    rng = np.random.default_rng(3)
    actions = rng.uniform(-1, 1, (3, 16)).astype(np.float32)
    for action in actions:
        env.reset()
        obs, reward, terminated, truncated, info = env.step(action)
        expected = problem.evaluate(mapped(action, lower, upper))
        assert reward == float(expected.fitness[0])
        assert terminated is True and truncated is False
        np.testing.assert_array_equal(info["weights"], mapped(action, lower, upper))
        assert info["cost"] == info["value"] == float(expected.cost[0])
        for term in TERMS:
            assert info[term] == float(expected.terms[term][0])
        assert info["travel_time"] == info["time"]
        assert info["collisions"] == int(expected.collisions[0])
        assert info["ik_converged"] == bool(expected.ik_converged[0])
        assert info["clipped"] is False
        assert "path" not in info and "torques" not in info
    # the endpoints of the box map onto the bounds exactly
    env.reset()
    _, _, _, _, info = env.step(np.ones(16, np.float32))
    np.testing.assert_array_equal(info["weights"], upper)
    env.reset()
    _, _, _, _, info = env.step(-np.ones(16, np.float32))
    np.testing.assert_array_equal(info["weights"], lower)


def test_observation_layout_is_the_scenario(obstacle_env):
    env = obstacle_env
    obs, _ = env.reset(seed=0)
    problem = env.problem
    assert obs.shape == (122,) and obs.dtype == np.float32 and obs in env.observation_space
    np.testing.assert_allclose(obs[:49].reshape(7, 7), problem.via_poses.numpy(), rtol=1e-6, atol=1e-6)
    m = problem.obstacles.shape[0]
    assert m >= 1
    np.testing.assert_allclose(obs[98:98 + 5 * m].reshape(m, 5), problem.obstacles.numpy(), rtol=1e-6)
    np.testing.assert_array_equal(obs[98 + 5 * m:118], 0.0)
    np.testing.assert_array_equal(obs[118:], [1.0] * m + [0.0] * (4 - m))
    # constant for a fixed scenario
    obs2, *_ = env.step(env.action_space.sample())
    np.testing.assert_array_equal(obs, obs2)
    free = gym.make("nurbs_env/KR15Free-v1").unwrapped
    obs_free, _ = free.reset(seed=0)
    np.testing.assert_array_equal(obs_free[98:], 0.0)  # no obstacles: zero rows, zero mask


def test_clipping_non_finite_and_shape(obstacle_env):
    env = obstacle_env
    problem = env.problem
    lower, upper = problem.bounds
    action = np.zeros(16, np.float32)
    action[[0, 5]] = [3.0, -7.0]
    env.reset()
    _, reward, _, _, info = env.step(action)
    assert info["clipped"] is True
    expected = mapped(np.clip(action, -1, 1), lower, upper)
    np.testing.assert_array_equal(info["weights"], expected)
    assert reward == float(problem.evaluate(expected).fitness[0])
    for bad in (np.nan, np.inf, -np.inf):
        action = np.zeros(16, np.float32)
        action[2] = bad
        with pytest.raises(ValueError, match="finite"):
            env.reset()
            env.step(action)
    with pytest.raises(ValueError, match=r"shape \(16,\)"):
        env.reset()
        env.step(np.zeros(15, np.float32))


def test_raw_weights_action_space():
    env = gym.make("nurbs_env/KR15Obstacle-v1", action_space="weights").unwrapped
    lower, upper = env.problem.bounds
    np.testing.assert_array_equal(env.action_space.low, lower.astype(np.float32))
    np.testing.assert_array_equal(env.action_space.high, upper.astype(np.float32))
    env.reset(seed=0)
    w = np.linspace(1.0, 10.0, 16).astype(np.float32).astype(np.float64)  # what a float32 action holds
    _, reward, _, _, info = env.step(w.astype(np.float32))
    np.testing.assert_array_equal(info["weights"], w)
    assert reward == float(env.problem.evaluate(w).fitness[0])
    env.reset()
    _, _, _, _, info = env.step(np.full(16, 11.0, np.float32))
    assert info["clipped"] is True
    np.testing.assert_array_equal(info["weights"], upper)


def test_an_episode_is_one_step_then_reset_is_needed():
    env = gym.make("nurbs_env/KR15Free-v1").unwrapped
    with pytest.raises(gym.error.ResetNeeded):
        env.step(np.zeros(16, np.float32))
    env.reset(seed=0)
    env.step(np.zeros(16, np.float32))
    with pytest.raises(gym.error.ResetNeeded, match="one step"):
        env.step(np.zeros(16, np.float32))
    env.reset()
    assert env.step(np.zeros(16, np.float32))[2] is True


def test_return_details_adds_path_joints_torques():
    env = gym.make("nurbs_env/KR15Free-v1", return_details=True).unwrapped
    env.reset(seed=0)
    action = np.full(16, 0.25, np.float32)
    _, _, _, _, info = env.step(action)
    n = env.problem.n_samples
    assert info["path"].shape == (n, 7) and info["joints"].shape == (n, 6)
    assert info["torques"].shape == (n, 6) and info["times"].shape == (n,)
    detailed = env.problem.evaluate(env.action_to_weights(action), details=True)
    np.testing.assert_array_equal(info["joints"], detailed.joints[0].numpy())
    np.testing.assert_array_equal(info["torques"], detailed.torques[0].numpy())


def test_same_seed_same_observations_and_rewards():
    a = gym.make("nurbs_env/KR15Random-v1").unwrapped
    b = gym.make("nurbs_env/KR15Random-v1").unwrapped
    action = np.linspace(-0.9, 0.9, 16, dtype=np.float32)
    results = []
    for env in (a, b):
        obs0, info0 = env.reset(seed=7)
        _, r0, *_ = env.step(action)
        obs1, _ = env.reset()  # the next scenario of the same generator
        _, r1, *_ = env.step(action)
        results.append((obs0, r0, obs1, r1, info0["scenario"]))
    (o0a, r0a, o1a, r1a, _), (o0b, r0b, o1b, r1b, _) = results
    np.testing.assert_array_equal(o0a, o0b)
    np.testing.assert_array_equal(o1a, o1b)
    assert r0a == r0b and r1a == r1b
    assert not np.array_equal(o0a, o1a)  # a new scenario at every reset
    obs_other, _ = a.reset(seed=8)
    assert not np.array_equal(o0a, obs_other)


@pytest.mark.parametrize("env_id", ["nurbs_env/KR15Obstacle-v1", "nurbs_env/KR15Random-v1"])
def test_vector_env_equals_n_scalar_envs(env_id):
    random = env_id.endswith("Random-v1")
    n = 3 if random else 5  # random: every sub-env generates its own scenario (seconds each)
    venv = gym.make_vec(env_id, num_envs=n)
    assert isinstance(venv.unwrapped, PathVectorEnv)
    assert venv.metadata["autoreset_mode"] is AutoresetMode.SAME_STEP
    assert venv.action_space.shape == (n, 16) and venv.observation_space.shape == (n, 122)
    rng = np.random.default_rng(11)
    actions = rng.uniform(-1.2, 1.2, (n, 16)).astype(np.float32)  # some clipped
    seed = 2 if random else 5  # random: seeds 2-4 generate fast
    obs, _ = venv.reset(seed=seed)
    next_obs, rewards, terminations, truncations, infos = venv.step(actions)
    assert rewards.shape == (n,) and rewards.dtype == np.float64
    assert terminations.all() and not truncations.any()
    scalar = gym.make(env_id).unwrapped
    final = infos["final_info"]
    for i in range(n):
        obs_i, _ = scalar.reset(seed=seed + i if random else seed)  # sub-env i: the stream of seed s + i
        np.testing.assert_array_equal(obs[i], obs_i)
        np.testing.assert_array_equal(infos["final_obs"][i], obs_i)
        end_obs, reward, _, _, info = scalar.step(actions[i])
        np.testing.assert_allclose(rewards[i], reward, rtol=1e-10, atol=0)
        np.testing.assert_array_equal(final["weights"][i], info["weights"])
        assert final["clipped"][i] == info["clipped"]
        for term in TERMS:
            np.testing.assert_allclose(final[term][i], info[term], rtol=1e-9, atol=1e-12)
    assert final["_fitness"].all()
    if env_id.endswith("Random-v1"):  # SAME_STEP autoreset drew the next scenario
        assert not np.array_equal(next_obs[0], obs[0])
    else:
        np.testing.assert_array_equal(next_obs, obs)
    with pytest.raises(ValueError, match="finite"):
        venv.step(np.full((n, 16), np.nan, np.float32))
    with pytest.raises(ValueError, match="shape"):
        venv.step(np.zeros((n + 1, 16), np.float32))


def test_float32_env_matches_float64():
    a = gym.make("nurbs_env/KR15Free-v1", dtype=torch.float32).unwrapped
    b = gym.make("nurbs_env/KR15Free-v1").unwrapped
    action = np.full(16, -0.3, np.float32)
    a.reset(seed=0)
    b.reset(seed=0)
    _, ra, *_ = a.step(action)
    _, rb, *_ = b.step(action)
    assert a.problem.via_poses.dtype == torch.float32
    assert ra == pytest.approx(rb, rel=1e-3)


# ----------------------------------------------------------------------------------------------
# rendering
# ----------------------------------------------------------------------------------------------


def _near_path_colour(frame: np.ndarray) -> np.ndarray:
    """(H, W) bool: pixels close to the path's pure magenta."""
    f = frame.astype(np.int16)
    return (f[..., 0] > 200) & (f[..., 2] > 200) & (f[..., 1] < 90)


def test_rgb_array_frame_shows_the_path():
    env = gym.make("nurbs_env/KR15Obstacle-v1", render_mode="rgb_array").unwrapped
    env.reset(seed=0)
    before = env.render()
    assert before.shape == (480, 640, 3) and before.dtype == np.uint8
    assert _near_path_colour(before).sum() == 0  # no path drawn before a step
    _, _, _, _, info = env.step(np.full(16, 0.5, np.float32))
    assert "path" not in info  # rendering needs details; the info still follows return_details
    frame = env.render()
    assert frame.shape == (480, 640, 3) and frame.dtype == np.uint8
    title = env.renderer.axes.get_title()  # the frame reads without the logs
    assert f"fitness {info['fitness']:.4f}" in title and f"{info['collisions']} samples in collision" in title
    assert f"clearance {info['clearance']:.3f} m" in title
    magenta = _near_path_colour(frame)
    path = env.problem.evaluate(env.action_to_weights(np.full(16, 0.5)), details=True).poses[0, :, :3].numpy()
    pixels = np.round(env.renderer.project(path)).astype(int)  # (n, 2) column, row
    via_pixels = env.renderer.project(env.problem.via_poses[:, :3].numpy())  # (K, 2)
    inside = (pixels[:, 0] >= 0) & (pixels[:, 0] < 640) & (pixels[:, 1] >= 0) & (pixels[:, 1] < 480)
    assert inside.all()  # the whole path is inside the frame
    # the via markers are drawn over the path: leave out the points they may cover
    covered = np.linalg.norm(pixels[:, None, :] - via_pixels[None], axis=-1).min(axis=1) < 7  # (n,)
    assert (~covered).sum() >= 15
    hits = [magenta[r - 2:r + 3, c - 2:c + 3].any() for c, r in pixels[~covered]]
    assert np.mean(hits) > 0.95  # the path is drawn where it projects
    far = np.ones_like(magenta)
    for c, r in pixels:
        far[max(r - 6, 0):r + 7, max(c - 6, 0):c + 7] = False
    assert magenta[far].sum() < 0.02 * magenta.sum()  # magenta only along the path


def test_vector_env_renders_n_frames():
    venv = gym.make_vec("nurbs_env/KR15Free-v1", num_envs=2, render_mode="rgb_array")
    venv.reset(seed=0)
    venv.step(np.stack([np.full(16, -0.5, np.float32), np.full(16, 0.5, np.float32)]))
    frames = venv.render()
    assert len(frames) == 2 and all(f.shape == (480, 640, 3) and f.dtype == np.uint8 for f in frames)
    assert all(_near_path_colour(f).sum() > 50 for f in frames)


def test_human_mode_without_display_warns_once_and_returns_none():
    import matplotlib

    if os.environ.get("DISPLAY") and matplotlib.get_backend().lower() != "agg":
        pytest.skip("a display exists: human mode would open a window")
    env = gym.make("nurbs_env/KR15Free-v1", render_mode="human").unwrapped
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        env.reset(seed=0)  # nothing to show yet: silent (so check_env is)
        assert env.render() is None
    with pytest.warns(UserWarning, match="human rendering needs"):
        env.step(np.zeros(16, np.float32))  # the first path that cannot be shown
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        env.reset()
        env.step(np.zeros(16, np.float32))  # no second warning
        assert env.render() is None


def test_draw_scene_2d_projection():
    from matplotlib.figure import Figure

    from nurbs_env.plotting import PATH_COLOR, draw_scene

    problem = PathProblem("paper-obstacle")
    result = problem.evaluate(np.full(16, 3.0), details=True)
    fig = Figure()
    ax = fig.add_subplot()
    artists = draw_scene(
        ax, path=result.poses[0], via_points=problem.via_poses, obstacles=problem.obstacles,
        robot=problem.robot, joints=result.joints[0], n_poses=3, plane="xz",
    )
    (line,) = artists["path"]
    np.testing.assert_allclose(line.get_xdata(), result.poses[0, :, 0].numpy())
    np.testing.assert_allclose(line.get_ydata(), result.poses[0, :, 2].numpy())
    assert line.get_color() == PATH_COLOR
    assert len(artists["arm"]) == 3 and len(artists["obstacles"]) == problem.obstacles.shape[0]
    # the last arm pose ends at the flange: the last path point
    arm_end = (artists["arm"][-1].get_xdata()[-1], artists["arm"][-1].get_ydata()[-1])
    np.testing.assert_allclose(arm_end, (result.poses[0, -1, 0], result.poses[0, -1, 2]), atol=1e-3)
    with pytest.raises(ValueError, match="plane"):
        draw_scene(ax, path=result.poses[0], plane="xw")
    with pytest.raises(ValueError, match="robot"):
        draw_scene(ax, joints=result.joints[0])


def test_docstring_example_runs():
    import doctest

    from nurbs_env.envs import path_env

    outcome = doctest.testmod(path_env, optionflags=doctest.ELLIPSIS)
    assert outcome.attempted >= 6 and outcome.failed == 0


def test_nurbs_env_import_registers():
    assert "nurbs_env/KR15Obstacle-v1" in gym.registry
    assert nurbs_env is not None


@pytest.mark.parametrize("env_id", ["nurbs_env/KR15Free-v1", "nurbs_env/KR15Obstacle-v1"])
def test_reward_options_values_range_and_order_follow_the_cost(env_id):
    actions = np.random.default_rng(7).uniform(-1, 1, (48, 16)).astype(np.float32)
    rewards, infos = {}, {}
    for kind in ("fitness", "log"):
        venv = gym.make_vec(env_id, num_envs=len(actions), reward=kind)
        venv.reset(seed=0)
        _, rewards[kind], _, _, step = venv.step(actions)
        infos[kind] = step["final_info"]
        problem = venv.unwrapped.problem
        venv.close()
    expected = problem.evaluate(mapped(actions, *problem.bounds))
    cost = expected.cost.numpy()
    bound = problem.fitness_bound()
    for kind in ("fitness", "log"):  # info: fitness, cost and the bound, whatever the reward
        np.testing.assert_array_equal(infos[kind]["cost"], cost)
        np.testing.assert_array_equal(infos[kind]["fitness"], expected.fitness.numpy())
        np.testing.assert_array_equal(infos[kind]["fitness_bound"], np.full(len(actions), bound))
    np.testing.assert_allclose(rewards["fitness"], 1.0 / (1.0 + cost), rtol=1e-12)
    np.testing.assert_allclose(rewards["log"], np.log1p(bound_cost(bound)) - np.log1p(cost), rtol=1e-9)
    assert (rewards["fitness"] > 0).all() and (rewards["fitness"] <= bound).all()
    assert (rewards["log"] <= 0).all() and np.isfinite(rewards["log"]).all()
    order = np.argsort(cost, kind="stable")  # the lower the cost, the higher every reward
    for kind in ("fitness", "log"):
        assert (np.diff(rewards[kind][order]) <= 0).all()
    feasible = (infos["log"]["collisions"] == 0) & infos["log"]["ik_converged"]
    if feasible.any() and (~feasible).any():  # the log reward separates collisions by orders of magnitude less
        assert rewards["log"][feasible].min() - rewards["log"][~feasible].max() > 5.0


def bound_cost(bound: float) -> float:
    """The cost f_min whose fitness is the bound: 1 / (1 + f_min) = bound."""
    return 1.0 / bound - 1.0


def test_reward_option_is_checked_and_scalar_env_agrees():
    with pytest.raises(ValueError, match="reward must be one of"):
        gym.make("nurbs_env/KR15Free-v1", reward="fitnes")
    env = gym.make("nurbs_env/KR15Free-v1", reward="log").unwrapped
    env.reset(seed=0)
    _, reward, _, _, info = env.step(np.full(16, 0.25, np.float32))
    assert reward == pytest.approx(np.log(info["fitness"] / info["fitness_bound"]), rel=1e-12)
    assert info["fitness_bound"] == env.problem.fitness_bound()


def test_make_vec_gives_same_step_and_one_info_layout_in_every_mode():
    from nurbs_env.envs import make_vec

    actions = np.random.default_rng(1).uniform(-1, 1, (3, 16)).astype(np.float32)
    out = {}
    PathProblem("paper-free").evaluate(np.full((2, 16), 3.0))  # this process's thread pools run: async must not fork
    for mode in ("vector_entry_point", "sync", "async"):
        venv = make_vec("nurbs_env/KR15Free-v1", 3, vectorization_mode=mode)
        assert venv.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP
        _, reset_infos = venv.reset(seed=0)
        out[mode] = (reset_infos, *venv.step(actions))
        venv.close()
    native, sync = out["vector_entry_point"], out["sync"]
    assert sorted(native[0]) == sorted(sync[0]) and sorted(native[5]) == sorted(sync[5])
    assert sorted(native[5]["final_info"]) == sorted(sync[5]["final_info"])
    # every step counts (no reset step with reward 0); batched and one-by-one agree to rounding
    np.testing.assert_allclose(native[2], sync[2], rtol=1e-12)
    for key in ("fitness", "cost", "fitness_bound", "collisions"):
        np.testing.assert_allclose(native[5]["final_info"][key], sync[5]["final_info"][key], rtol=1e-12)
    np.testing.assert_array_equal(native[1], sync[1])
    np.testing.assert_array_equal(out["async"][2], sync[2])  # spawned workers: the same scalar env
    assert sorted(out["async"][5]["final_info"]) == sorted(sync[5]["final_info"])


def test_a_scenario_pool_draws_one_per_reset_and_reset_info_has_the_witness():
    from nurbs_env import scenarios
    from nurbs_env.robots import kr15

    pool = [scenarios.random_scenario(seed, kr15(), n_obstacles=0) for seed in (1, 2)]
    env = gym.make("nurbs_env/KR15-v1", scenario=pool).unwrapped
    seen = set()
    for seed in range(8):
        obs, info = env.reset(seed=seed)
        chosen = next(s for s in pool if s.name == info["scenario"])
        np.testing.assert_array_equal(info["witness"], chosen.witness)
        np.testing.assert_array_equal(obs, nurbs_env.envs.core.observe(PathProblem(chosen)))
        seen.add(info["scenario"])
    assert seen == {"random-1", "random-2"}
    _, info = gym.make("nurbs_env/KR15Free-v1").reset(seed=0)
    assert info["scenario"] == "paper-free" and np.isnan(info["witness"]).all()  # none known
