"""The ``"shaped"`` reward option: values, range and ordering against the cost on random actions."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import nurbs_env  # noqa: F401  (registers the ids)
from nurbs_env import cost
from nurbs_env.envs import core

# a corner of the action box whose path on paper-obstacle is feasible (fitness 0.024), so that the
# random actions there, which all collide, are ordered against at least one feasible path
FEASIBLE_OBSTACLE_ACTION = [-1, 1, 1, -1, 1, -1, 1, -1, -1, -1, 1, 1, -1, 1, 1, 1]


def step(env_id: str, actions: np.ndarray, kind: str):
    venv = gym.make_vec(env_id, num_envs=len(actions), reward=kind)
    venv.reset(seed=0)
    _, rewards, _, _, infos = venv.step(actions)
    problem = venv.unwrapped.problem
    venv.close()
    return rewards, infos["final_info"], problem


@pytest.mark.parametrize("env_id", ["nurbs_env/KR15Free-v1", "nurbs_env/KR15Obstacle-v1"])
def test_shaped_reward_values_range_and_order_follow_the_cost(env_id):
    actions = np.random.default_rng(3).uniform(-1, 1, (40, 16))
    actions[0] = FEASIBLE_OBSTACLE_ACTION
    actions = actions.astype(np.float32)
    shaped, info, problem = step(env_id, actions, "shaped")
    log, _, _ = step(env_id, actions, "log")
    lower, upper = (np.asarray(b) for b in problem.bounds)
    result = problem.evaluate(lower + (actions.astype(np.float64) + 1.0) / 2.0 * (upper - lower))
    f = result.cost.numpy()
    collisions, converged, clearance = result.collisions.numpy(), result.ik_converged.numpy(), result.clearance.numpy()
    feasible = (collisions == 0) & converged
    assert feasible.any() and (~feasible).any()  # both kinds of path are present
    np.testing.assert_array_equal(info["cost"], f)

    # the definition, written out from the PathResult: f_0 = time + joint and Cartesian distance
    f_min = 1.0 / problem.fitness_bound() - 1.0
    f0 = (result.terms["time"] + result.terms["joint_distance"] + result.terms["cartesian_distance"]).numpy()
    depth = np.where(collisions > 0, np.maximum(0.0, -clearance), 0.0)
    expected = np.log1p(f_min) - np.log1p(f)
    expected[~feasible] += np.minimum(0.0, np.log1p(f_min) - np.log1p(f0[~feasible])) - depth[~feasible] / 0.1
    np.testing.assert_allclose(shaped, expected, rtol=1e-9, atol=1e-12)

    # range and order: equal to "log" (the fitness' order) on feasible paths, every infeasible one below
    # every feasible one and below the ceiling of one 1e5 penalty, never above "log", finite, <= 0
    np.testing.assert_array_equal(shaped[feasible], log[feasible])
    order = np.argsort(f[feasible])
    assert (np.diff(shaped[feasible][order]) < 0).all()
    n, iterations = problem.n_samples, problem.ik.max_iterations
    ceiling = np.log1p(f_min) - np.log1p(min(cost.penalty_weights(n, iterations)))
    assert shaped[~feasible].max() <= ceiling < shaped[feasible].min()
    assert (shaped[~feasible] <= log[~feasible]).all()
    assert np.isfinite(shaped).all() and (shaped <= 0).all()
    if env_id.endswith("Obstacle-v1"):  # the slope "log" lacks: a deeper path scores lower
        assert (shaped[~feasible] < log[~feasible] - 1.0).all()
        assert np.ptp(depth[~feasible]) > 0.01


def test_shaped_reward_increases_with_clearance_and_falls_with_each_penalty():
    clearance = np.array([-0.14, -0.1, -0.05, -0.01, 0.0])
    B = len(clearance)
    infos = {"fitness_bound": np.full(B, 0.07), "clearance": clearance, "collisions": np.full(B, 3),
             "ik_converged": np.ones(B, bool), "time": np.full(B, 3.0), "joint_distance": np.full(B, 30.0),
             "cartesian_distance": np.full(B, 5.0), "obstacle": np.full(B, 3e5), "singularity": np.zeros(B)}
    infos["cost"] = sum(infos[t] for t in cost.TERMS)
    infos["fitness"] = 1.0 / (1.0 + infos["cost"])
    shaped = core.reward(infos, "shaped")
    assert (np.diff(shaped) > 0).all()  # the same path but for its clearance: nearer to free scores higher
    np.testing.assert_allclose(np.diff(shaped), np.diff(clearance) / core.SHAPED_DEPTH_SCALE, rtol=1e-12)
    fewer = dict(infos, collisions=np.full(B, 1), obstacle=np.full(B, 1e5))
    fewer["cost"] = sum(fewer[t] for t in cost.TERMS)
    fewer["fitness"] = 1.0 / (1.0 + fewer["cost"])
    assert (core.reward(fewer, "shaped") > shaped).all()  # fewer samples in collision scores higher


def test_reward_option_names_the_choices():
    assert core.REWARDS == ("fitness", "log", "shaped")
    with pytest.raises(ValueError, match=r"reward must be one of \('fitness', 'log', 'shaped'\); got 'shape'"):
        gym.make("nurbs_env/KR15Free-v1", reward="shape")
