"""The fitness bound holds because every via point lies on the path the cost is summed over."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from nurbs_env import PathProblem
from nurbs_env.joint_path import sampled_joint_path
from nurbs_env.robots import kr15
from nurbs_env.scenarios import random_scenario


@pytest.fixture(scope="module")
def many_vias():
    """40 via points and only 10 samples: most via points fall between samples."""
    return dataclasses.replace(random_scenario(2, kr15(), n_via=40, n_obstacles=0), n_samples=10)


def _with_method(scenario, method):
    return dataclasses.replace(scenario, ik=dataclasses.replace(scenario.ik, method=method))


@pytest.mark.parametrize("method", ["analytic", "iterative"])
def test_via_points_lie_on_the_summed_path(many_vias, method):
    problem = PathProblem(_with_method(many_vias, method))
    w = torch.as_tensor(np.random.default_rng(0).uniform(1.0, 10.0, (4, problem.dim)))
    r = problem.evaluate(w, details=True)
    u = r.refined_u  # (B, m)
    u_via = problem.u_via
    for row in range(w.shape[0]):
        on_path = u[row, : int(r.refined_count[row])]
        assert torch.isin(u_via, on_path).all(), f"row {row}: a via parameter is missing from the refined path"
    via_positions = problem.via_poses[:, :3]
    for row in range(w.shape[0]):  # the path's points at the via parameters are the via positions
        at = torch.searchsorted(u[row, : int(r.refined_count[row])].contiguous(), u_via)
        points = problem.robot.fk(r.refined_joints[row, at])[:, :3, 3]
        torch.testing.assert_close(points, via_positions, atol=2e-5, rtol=0)  # within the IK tolerance


@pytest.mark.parametrize("method", ["analytic", "iterative"])
def test_fitness_never_exceeds_the_bound_with_few_samples(many_vias, method):
    """Summed over 10 samples alone, the path's length and travel fall below the via chords (fitness
    above the bound by up to 2x with the iterative IK); with the via points on the path they cannot."""
    problem = PathProblem(_with_method(many_vias, method))
    w = torch.as_tensor(np.random.default_rng(1).uniform(1.0, 10.0, (32, problem.dim)))
    r = problem.evaluate(w)
    bound = problem.fitness_bound()
    assert bool(torch.isfinite(r.fitness).all())
    assert float(r.fitness.max()) <= bound * (1.0 + 1e-12), (float(r.fitness.max()), bound)
    terms = {k: v for k, v in r.terms.items()}
    chord = float((problem.via_poses[1:, :3] - problem.via_poses[:-1, :3]).norm(dim=-1).sum())
    assert float(terms["cartesian_distance"].min()) >= chord * (1.0 - 1e-9)


def test_an_ik_failure_between_samples_counts_at_the_next_sample():
    """``sampled_joint_path``: 5 points, samples at 0, 2 and 4; a failure at point 1 (a via point) marks
    sample 1 (point 2), one at point 3 marks sample 2; the refined path keeps all 5 points."""
    B, m = 3, 5
    u = torch.linspace(0.0, 1.0, m, dtype=torch.float64)
    joints = torch.zeros(B, m, 6, dtype=torch.float64)
    converged = torch.ones(B, m, dtype=torch.bool)
    converged[1, 1] = False
    converged[2, 3] = False
    is_sample = torch.tensor([True, False, True, False, True])
    limits = torch.tensor([[-3.0] * 6, [3.0] * 6], dtype=torch.float64)  # (2, dof)
    jp = sampled_joint_path(joints, u, torch.zeros(B, m, 3, dtype=torch.float64), converged,
                            torch.zeros(B, m, dtype=torch.int64), limits, is_sample)
    assert jp.converged.tolist() == [[True, True, True], [True, False, True], [True, True, False]]
    assert jp.joints.shape == (B, 3, 6) and jp.refined.joints.shape == (B, m, 6)
    assert jp.refined.sample_index.tolist() == [[0, 2, 4]] * B
