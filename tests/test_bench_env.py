"""``nurbs-env bench env``: every vector env runs the same steps from one reset; the stage split of a native step
adds up to the step; a native env timing its stages steps exactly as without."""

from __future__ import annotations

import io

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import nurbs_env  # noqa: F401  (registers the ids)
from nurbs_env.benchmarks.env_steps import _same_steps, bench_env, stage_split
from nurbs_env.scenario_batch import StageTimes
from nurbs_env.scenarios import load, random_scenario
from nurbs_env.robots import kr15


@pytest.fixture(scope="module")
def pool():
    return [load("paper-free"), load("paper-obstacle"), random_scenario(1, kr15(), n_obstacles=0)]


def test_bench_env_table_and_stage_split(one_torch_thread):
    out = io.StringIO()
    rows = bench_env("nurbs_env/KR15Obstacle-v1", (3,), min_time=0.0, sync_min_time=0.0, steps=2, stages=True,
                     clock="cpu", file=out)
    assert [r.mode for r in rows] == ["scalar", "native", "sync"]
    assert rows[1].steps == rows[2].steps == 2 * 3  # one round of the same 2 steps of 3 sub-envs
    text = out.getvalue()
    assert "the same 2 steps from reset(seed=0)" in text and "SyncVectorEnv (SAME_STEP)" in text
    assert "cpu clock" in text
    split = text[text.index("native step split at N = 3 (2 steps, CPU time"):].splitlines()
    assert not any("collisions' work" in line for line in split)  # one fixed scenario: not a ScenarioBatch's stages
    shares = {line[:60].strip(): float(line.split()[-1].rstrip("%")) for line in split[2:-2]}
    assert list(shares)[0].startswith("env:") and "evaluate: PathProblem.evaluate" in shares
    assert shares["native step"] == 100.0
    assert sum(v for k, v in shares.items() if k != "native step") == pytest.approx(100.0, abs=0.5)
    assert "PathProblem.evaluate at batch 1" in split[-2] and "fixed = sync - per-row" in split[-1]
    with pytest.raises(ValueError, match="steps must be an int >= 1"):
        bench_env("nurbs_env/KR15Obstacle-v1", (2,), steps=0)
    with pytest.raises(ValueError, match="clock must be one of"):
        bench_env("nurbs_env/KR15Obstacle-v1", (2,), clock="gpu")


def test_stage_times_of_a_native_step_change_nothing(pool, one_torch_thread):
    actions = np.random.default_rng(0).uniform(-1, 1, (2, 4, 16)).astype(np.float32)
    plain = gym.make_vec("nurbs_env/KR15Random-v1", num_envs=4, scenario=pool)
    timed = gym.make_vec("nurbs_env/KR15Random-v1", num_envs=4, scenario=pool)
    timed.unwrapped.stage_times = times = StageTimes()
    for env in (plain, timed):
        env.reset(seed=5)
    for batch in actions:
        a, b = plain.step(batch), timed.step(batch)
        np.testing.assert_array_equal(a[0], b[0])
        np.testing.assert_array_equal(a[1], b[1])
    assert times.calls == 2 and "collisions" in times.seconds
    assert times.totals["rows"] == 2 * 4 and times.totals["configurations checked"] >= times.totals["refined points"]
    steps, seconds = _same_steps(timed, actions, seed=5, min_time=0.0)
    assert steps == 2 * 4 and seconds > 0
    sync = gym.make_vec("nurbs_env/KR15Random-v1", num_envs=4, vectorization_mode="sync",
                        vector_kwargs={"autoreset_mode": AutoresetMode.SAME_STEP}, scenario=pool)
    work = stage_split(plain, sync, actions, seed=5).splitlines()[-1]  # the collision stage's work per row
    assert work.startswith("  collisions' work per row:") and "% colliding" in work
    assert int(work.split()[4]) >= int(work.split()[8][1:])  # configurations checked >= the refined points


def test_without_obstacles_measures_the_same_pool_with_no_collision_work(one_torch_thread):
    out = io.StringIO()
    rows = bench_env("nurbs_env/KR15Random-v1", (2,), min_time=0.0, sync_min_time=0.0, steps=2, pool=2,
                     without_obstacles=True, stages=True, clock="cpu", file=out)
    assert [r.mode for r in rows] == ["scalar", "native", "shared", "sync"]
    text = out.getvalue()
    assert "scenarios from a pool of 2 with their obstacles removed" in text
    work = text.splitlines()[-1]
    assert work.startswith("  collisions' work per row:") and "0 % of rows with obstacles, 0 % colliding" in work
    with pytest.raises(ValueError, match="without_obstacles needs a pool"):
        bench_env("nurbs_env/KR15Random-v1", (2,), without_obstacles=True)
