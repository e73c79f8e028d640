"""The native vector env and the SB3 VecEnv with a scenario per sub-env: a native step equals N scalar envs
on the same scenarios; seeding; the shared-scenario option; the cached random pool."""

from __future__ import annotations

import dataclasses
import io

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import nurbs_env  # noqa: F401  (registers the ids)
from nurbs_env.cost import TERMS
from nurbs_env.envs.vector_env import PathVectorEnv
from nurbs_env.scenarios import load, random_pool, random_scenario
from nurbs_env.robots import kr15


def _moved(seed: int, obstacles: tuple):
    base = load("paper-obstacle")
    via = np.array(base.via_joints)
    via[:, :3] += np.random.default_rng(seed).uniform(-0.3, 0.3, (via.shape[0], 3))
    return dataclasses.replace(base, name=f"moved-{seed}", via_joints=tuple(map(tuple, via)), obstacles=obstacles)


@pytest.fixture(scope="module")
def pool():
    """Scenarios of 0-2 obstacles, with and without singular via points."""
    return [load("paper-free"), load("paper-obstacle"), random_scenario(1, kr15(), n_obstacles=0),
            _moved(1, ((1.0, 0.3, 0.08, -0.6, 0.4), (0.9, -0.4, 0.05, -0.5, 0.3)))]


def test_native_step_equals_n_scalar_envs_on_their_scenarios(pool):
    """Sub-env i after reset(seed=s) is a scalar env after reset(seed=s + i): the same scenarios (also after the
    autoreset), observations, rewards and step infos; the N rows went through one ScenarioBatch call."""
    n = 7
    venv = gym.make_vec("nurbs_env/KR15Random-v1", num_envs=n, scenario=pool)
    assert isinstance(venv.unwrapped, PathVectorEnv)
    actions = np.random.default_rng(4).uniform(-1.1, 1.1, (n, 16)).astype(np.float32)
    obs, infos = venv.reset(seed=10)
    assert len(set(infos["scenario"])) > 1  # the sub-envs do not share one scenario
    next_obs, rewards, _, _, step = venv.step(actions)
    batch = venv.unwrapped._batch  # the pool's ScenarioBatch
    assert batch is not None and len(batch) == len(pool)
    final = step["final_info"]
    scalars = [gym.make("nurbs_env/KR15Random-v1", scenario=pool).unwrapped for _ in range(n)]
    for i, env in enumerate(scalars):
        obs_i, info_i = env.reset(seed=10 + i)
        assert infos["scenario"][i] == info_i["scenario"]
        np.testing.assert_array_equal(obs[i], obs_i)
        np.testing.assert_array_equal(step["final_obs"][i], obs_i)
        _, reward, _, _, info = env.step(actions[i])
        assert rewards[i] == reward
        assert final["fitness_bound"][i] == info["fitness_bound"]
        for key in (*TERMS, "cost", "fitness", "clearance", "collisions", "ik_converged", "clipped"):
            assert final[key][i] == info[key], key
        np.testing.assert_array_equal(final["weights"][i], info["weights"])
        next_i, info_next = env.reset()  # the autoreset's draw from the same stream
        np.testing.assert_array_equal(next_obs[i], next_i)
        assert step["scenario"][i] == info_next["scenario"]
    # the same seed, the same scenarios; another seed, others
    again, again_infos = venv.reset(seed=10)
    np.testing.assert_array_equal(again, obs)
    assert list(again_infos["scenario"]) == list(infos["scenario"])
    venv.close()


def test_sync_vector_env_draws_the_same_scenarios(pool):
    """Gymnasium's SyncVectorEnv (SAME_STEP) of scalar envs on the pool gives the native env's rows."""
    n = 4
    actions = np.random.default_rng(5).uniform(-1, 1, (n, 16)).astype(np.float32)
    native = gym.make_vec("nurbs_env/KR15Random-v1", num_envs=n, scenario=pool)
    sync = gym.make_vec("nurbs_env/KR15Random-v1", num_envs=n, vectorization_mode="sync", scenario=pool,
                        vector_kwargs={"autoreset_mode": AutoresetMode.SAME_STEP})
    for env in (native, sync):
        env.reset(seed=3)
    a, b = native.step(actions), sync.step(actions)
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])


def test_shared_scenario_keeps_one_scenario_per_step(pool):
    venv = PathVectorEnv(5, pool, shared_scenario=True)
    obs, infos = venv.reset(seed=2)
    assert len(set(infos["scenario"])) == 1 and (obs == obs[0]).all()
    scalar = gym.make("nurbs_env/KR15-v1", scenario=pool).unwrapped
    first, _ = scalar.reset(seed=2)
    np.testing.assert_array_equal(obs[0], first)
    assert venv.problem is venv.problems[0]
    independent = PathVectorEnv(5, pool)
    independent.reset(seed=2)
    with pytest.raises(ValueError, match="problems"):
        independent.problem  # noqa: B018
    with pytest.raises(ValueError, match="shared_scenario must be a bool"):
        PathVectorEnv(2, pool, shared_scenario="yes")
    with pytest.raises(ValueError, match="list of 5 ints"):
        independent.reset(seed=[1, 2])


def test_newly_generated_random_scenarios_per_sub_env():
    """Without a pool each sub-env generates its own random scenario: sub-env i that of reset(seed=s + i)."""
    venv = PathVectorEnv(2, random_scenarios=True)
    obs, infos = venv.reset(seed=2)  # seeds 2 and 3 generate in about a second each (seed 1 takes a minute)
    scalar = gym.make("nurbs_env/KR15Random-v1").unwrapped
    for i in range(2):
        obs_i, info_i = scalar.reset(seed=2 + i)
        np.testing.assert_array_equal(obs[i], obs_i)
        assert infos["scenario"][i] == info_i["scenario"]
    assert not np.array_equal(obs[0], obs[1])


def test_sb3_vec_env_sub_envs_have_their_own_scenarios(pool):
    pytest.importorskip("stable_baselines3")
    from nurbs_env.envs.sb3_vec_env import make_sb3_vec_env

    env = make_sb3_vec_env("nurbs_env/KR15Random-v1", 6, seed=20, scenario=pool)
    obs = env.reset()
    names = [info["scenario"] for info in env.reset_infos]
    assert len(set(names)) > 1
    scalar = gym.make("nurbs_env/KR15Random-v1", scenario=pool).unwrapped
    for i in range(6):  # SB3 hands sub-env i the seed 20 + i
        np.testing.assert_array_equal(obs[i], scalar.reset(seed=20 + i)[0])
    actions = np.random.default_rng(0).uniform(-1, 1, (6, 16)).astype(np.float32)
    env.step_async(actions)
    _, rewards, dones, step_infos = env.step_wait()
    assert dones.all() and rewards.dtype == np.float32
    for i in range(6):
        scalar.reset(seed=20 + i)
        _, reward, _, _, info = scalar.step(actions[i])
        assert rewards[i] == np.float32(reward) and step_infos[i]["cost"] == info["cost"]
    env.close()


def test_random_pool_is_cached_and_reproducible(tmp_path, monkeypatch):
    """The pool's scenarios are random_scenario(seed + i); written once (progress shown), read back equal."""
    monkeypatch.setenv("NURBS_ENV_CACHE_DIR", str(tmp_path))
    robot = kr15()
    log = io.StringIO()
    first = random_pool(2, seed=1, robot=robot, n_obstacles=0, progress=log)
    assert "2/2 generated" in log.getvalue()
    assert [s.name for s in first] == ["random-1", "random-2"]
    assert first[0] == random_scenario(1, robot, n_obstacles=0)
    files = sorted(p.name for p in tmp_path.rglob("*.toml"))
    assert files == ["seed-1.toml", "seed-2.toml"]
    quiet = io.StringIO()
    second = random_pool(2, seed=1, robot=robot, n_obstacles=0, progress=quiet)
    assert second == first and quiet.getvalue() == ""  # read back, nothing generated
    other = random_pool(1, seed=1, robot=robot, n_obstacles=0, cache=False, progress=False)
    assert other == first[:1]
    with pytest.raises(ValueError, match="size must be an int >= 1"):
        random_pool(0)


def test_pool_reset_reads_the_pool_tables_and_checks_every_bound(pool):
    """The reset of a pool gathers observations, names and witnesses from tables built once (new arrays each
    reset); a pool scenario whose weight bounds differ from the action bounds is refused at the first reset."""
    venv = PathVectorEnv(6, pool)
    obs, infos = venv.reset(seed=1)
    scalar = gym.make("nurbs_env/KR15Random-v1", scenario=pool).unwrapped
    for i in range(6):
        obs_i, info_i = scalar.reset(seed=1 + i)
        np.testing.assert_array_equal(obs[i], obs_i)
        np.testing.assert_array_equal(infos["witness"][i], info_i["witness"])
        assert infos["scenario"][i] == info_i["scenario"]
    obs[:] = 0  # the returned arrays are the caller's
    infos["witness"][:] = 0
    again, again_infos = venv.reset(seed=1)
    np.testing.assert_array_equal(again[0], scalar.reset(seed=1)[0])
    assert not (again_infos["witness"] == 0).all()
    wider = dataclasses.replace(load("paper-free"), name="wider", weight_bounds=(1.0, 20.0))
    with pytest.raises(ValueError, match="weight bounds"):
        PathVectorEnv(3, [*pool, wider]).reset(seed=0)
