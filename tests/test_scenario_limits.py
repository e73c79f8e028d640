"""No silent NaN, no cost above the bound: scenario values that cannot give a finite, meaningful cost are
refused with their reason, ``evaluate`` never returns a NaN cost, the envs never a NaN or infinite reward,
and no accepted scenario has a path fitter than ``fitness_bound()``."""

from __future__ import annotations

import dataclasses

import gymnasium as gym
import numpy as np
import pytest
import torch

import nurbs_env  # noqa: F401  (registers the ids)
from nurbs_env import PathProblem, scenarios
from nurbs_env.envs import core
from nurbs_env.robots import kr15
from nurbs_env.scenarios import ScenarioError, random_scenario

FREE = scenarios.load("paper-free")


@pytest.mark.parametrize("fields, where, why, given", [
    (dict(time_law="topp", velocity_limits=[1e-300] * 6), "velocity_limits[0]", r"\[0.001, 1000\] \[rad/s\]", 1e-300),
    (dict(velocity_limits=[2.0, 2.0, 2.0, 5.0, 5.0, 1e4]), "velocity_limits[5]", "joint speeds", 1e4),
    (dict(time_law="topp", acceleration_limits=[1e-9] * 6), "acceleration_limits[0]", r"\[0.001, 100000\]", 1e-9),
    (dict(time_law="topp", torque_limits=[1e9] * 6), "torque_limits[0]", r"\[0.001, 1e\+06\] \[N m\]", 1e9),
    (dict(end_curvatures=[[1e300] * 7] * 2), "end_curvatures[0][0]", "every arm's reach", 1e300),
    (dict(tangents=[[0.0] * 7] * 6 + [[0.0, 0.0, -2e4, 0.0, 0.0, 0.0, 0.0]]), "tangents[6][2]",
     r"\[-10000, 10000\]", -2e4),
])
def test_values_outside_their_physical_range_are_refused_with_the_reason(fields, where, why, given):
    with pytest.raises(ScenarioError, match=why) as err:
        dataclasses.replace(FREE, **fields)
    assert err.value.field == where and "\n" not in str(err.value)
    assert str(err.value).endswith(f"got {given!r}")  # the exact value given


def test_via_positions_beyond_the_length_limit_are_refused():
    pose = [0.5, 0.0, 0.8, 1.0, 0.0, 0.0, 0.0]
    with pytest.raises(ScenarioError, match=r"via_poses\[1\]\.y must lie in \[-100, 100\] \[m\].*got 1e\+200"):
        scenarios.Scenario(name="far", via_poses=[pose, [0.5, 1e200, 0.8, 1.0, 0.0, 0.0, 0.0]])


def test_torque_limits_that_cannot_hold_gravity_at_a_via_point_are_refused():
    hold = PathProblem(FREE).robot.gravity_torques(PathProblem(FREE).via_joints).abs()  # (K, 6) [N m]
    need = hold.amax(0)  # (6,)
    limits = (need + 1.0).tolist()
    limits[2] = float(need[2]) * 0.9  # joint 3 cannot hold the heaviest via point
    scenario = dataclasses.replace(FREE, time_law="topp", torque_limits=limits)
    with pytest.raises(ScenarioError, match=r"torque_limits\[2\] is .* below the .* gravity alone needs at via "
                                            r"point \d+ .*at least [\d.]+ N m on joint 3"):
        PathProblem(scenario)
    PathProblem(dataclasses.replace(scenario, time_law="speed"))  # the speed law ignores torque limits
    PathProblem(dataclasses.replace(scenario, torque_limits=(need + 1.0).tolist()))  # enough: accepted


def test_evaluate_refuses_a_nan_cost_in_one_line(monkeypatch):
    from nurbs_env.backend import pipeline

    problem = PathProblem(FREE)
    real = pipeline.evaluate

    def with_nan(*args, **kwargs):
        result = real(*args, **kwargs)
        cost = result.cost.clone()
        cost[1] = float("nan")
        return dataclasses.replace(result, cost=cost)

    monkeypatch.setattr(pipeline, "evaluate", with_nan)
    with pytest.raises(ScenarioError, match=r"scenario 'paper-free' gives a non-finite cost for 1 of 3 weight "
                                            r"vectors \(row 1: cost nan; time "):
        problem.evaluate(np.full((3, 16), 5.0))


def _torque_bound_scenario():
    """Accepted (gravity held at every via point, by 1 %), yet most paths pass where it is not: time inf."""
    problem = PathProblem(FREE)
    need = problem.robot.gravity_torques(problem.via_joints).abs().amax(0)  # (6,)
    return dataclasses.replace(FREE, time_law="topp", torque_limits=(need * 1.01 + 1e-3).tolist())


@pytest.mark.parametrize("kind", core.REWARDS)
def test_env_rewards_stay_finite_where_the_cost_is_infinite(kind):
    scenario = _torque_bound_scenario()
    actions = np.random.default_rng(0).uniform(-1, 1, (8, 16)).astype(np.float32)
    problem = PathProblem(scenario)
    lower, upper = (np.asarray(b) for b in problem.bounds)
    cost = problem.evaluate(lower + (actions.astype(np.float64) + 1.0) / 2.0 * (upper - lower)).cost
    assert torch.isinf(cost).any()  # the case the envs must survive: fitness 0
    venv = gym.make_vec("nurbs_env/KR15Free-v1", num_envs=8, reward=kind, scenario=scenario)
    venv.reset(seed=0)
    _, rewards, *_ = venv.step(actions)
    venv.close()
    env = gym.make("nurbs_env/KR15Free-v1", reward=kind, scenario=scenario)
    env.reset(seed=0)
    one = env.step(actions[0])[1]
    env.close()
    assert np.isfinite(rewards).all() and np.isfinite(one), (rewards, one)
    assert (rewards <= 0).all() if kind != "fitness" else (rewards >= 0).all()


# Via points 2..100, sample counts from below K (the cost's grid skips via points unless they lie on it) to
# 100, with and without obstacles.
BOUND_CASES = [(2, 10, 0), (7, 30, (1, 2)), (12, 8, 0), (25, 12, 0), (40, 100, 0), (60, 30, 0), (100, 50, 0)]


@pytest.mark.parametrize("n_via, n_samples, n_obstacles", BOUND_CASES)
def test_no_accepted_random_scenario_has_a_path_above_the_fitness_bound(n_via, n_samples, n_obstacles):
    seed = 100 * n_via + n_samples
    scenario = random_scenario(seed, kr15(), n_via=n_via, n_samples=n_samples, n_obstacles=n_obstacles)
    problem = PathProblem(scenario)
    lo, hi = scenario.weight_bounds
    rng = np.random.default_rng(seed)
    W = np.vstack([rng.uniform(lo, hi, (48, problem.dim)),
                   rng.choice([lo, hi], (8, problem.dim)),  # corners of the box: the most uneven weights
                   np.full((1, problem.dim), lo), np.asarray(scenario.witness)[None]])
    result = problem.evaluate(W)
    fitness, bound = result.fitness.numpy(), problem.fitness_bound()
    assert np.isfinite(result.cost.numpy()).all()
    assert fitness.max() <= bound, (f"{int((fitness > bound).sum())} of {len(W)} paths above the bound "
                                    f"{bound!r}: {fitness.max()!r}")
