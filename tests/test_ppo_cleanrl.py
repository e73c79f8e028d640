"""The single-file PPO of examples/ppo_cleanrl.py: a tiny budget runs, counts its evaluations, finds paths
better than the all-equal weights, and a seed fixes the run."""

from __future__ import annotations

import math

import numpy as np
import pytest

from example_scripts import load_example
from nurbs_env.problem import PathProblem

ppo = load_example("ppo_cleanrl")


def test_a_tiny_run_beats_the_equal_weights_and_a_seed_fixes_it():
    problem = PathProblem("paper-free")
    equal = float(problem.evaluate(np.full((1, problem.dim), 5.5)).fitness[0])  # the policy's initial mean
    first = ppo.train("paper-free", budget=160, seed=3)
    assert first["evaluations"] == 160 and first["action_share"] == 1.0
    assert math.isfinite(first["best"]) and first["best"] > equal
    assert first["feasible"] and 0.9 * equal < first["policy"] <= first["best"]
    again = ppo.train("paper-free", budget=160, seed=3)
    assert {k: v for k, v in again.items() if k != "seconds"} == {k: v for k, v in first.items() if k != "seconds"}


def test_the_budget_must_fill_whole_rollouts():
    with pytest.raises(ValueError, match=r"^budget must be a multiple of num_envs \(20\) and >= one rollout \(80\); "
                                         r"got 50$"):
        ppo.train("paper-obstacle", budget=50, seed=0)
