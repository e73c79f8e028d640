"""nurbs_env.cost: the term table is the one schema the problem, the envs and the study read."""

from __future__ import annotations

import numpy as np
import torch

from nurbs_env import cost, kernels
from optimizers.base import from_unit_box


def test_terms_are_the_named_functions_in_the_order_of_eq_17():
    g = torch.Generator().manual_seed(0)
    joints = torch.rand(3, 9, 6, generator=g, dtype=torch.float64)
    positions = torch.rand(3, 9, 3, generator=g, dtype=torch.float64)
    durations = torch.rand(3, 8, generator=g, dtype=torch.float64)
    collisions = torch.tensor([0, 2, 5])
    failed = torch.tensor([False, True, False])
    out = cost.terms(durations.sum(1), joints, positions, collisions, failed, max_iterations=50)
    assert tuple(out) == cost.TERMS == ("time", "joint_distance", "cartesian_distance", "obstacle", "singularity")
    torch.testing.assert_close(out["time"], durations.sum(1), rtol=0, atol=0)
    torch.testing.assert_close(out["joint_distance"], cost.joint_distance(joints), rtol=0, atol=0)
    torch.testing.assert_close(out["cartesian_distance"], cost.cartesian_distance(positions), rtol=0, atol=0)
    with kernels.enabled(True):  # a torch function: the same torch code whatever the switch (no kernel behind it)
        again = cost.terms(durations.sum(1), joints, positions, collisions, failed, max_iterations=50)
    for key in cost.TERMS:
        assert torch.equal(again[key], out[key]), key
    torch.testing.assert_close(out["obstacle"], torch.tensor([0.0, 18000.0, 45000.0], dtype=torch.float64))
    torch.testing.assert_close(out["singularity"], torch.tensor([0.0, 4500.0, 0.0], dtype=torch.float64))
    # n of the penalties is the samples', not the refined path's points
    refined = cost.terms(durations.sum(1), joints, positions, collisions, failed, max_iterations=50, n_samples=100)
    torch.testing.assert_close(refined["obstacle"], torch.tensor([0.0, 2e5, 5e5], dtype=torch.float64))
    assert set(cost.TERM_UNITS) == set(cost.TERMS) and cost.TERM_UNITS["time"] == "s"
    assert all(t.description and t.symbol.startswith("f_") for t in cost.TERM_TABLE)


def test_the_problem_the_env_and_the_tables_use_the_term_table():
    import nurbs_env.envs.core as core
    import nurbs_env.study.tables as tables
    from nurbs_env import PathProblem

    result = PathProblem("paper-free").evaluate(torch.full((2, 16), 5.0, dtype=torch.float64))
    assert tuple(result.terms) == cost.TERMS
    infos = core.result_infos(result, np.full((2, 16), 5.0), np.zeros(2, bool), details=False, fitness_bound=0.07)
    assert all(infos[t].shape == (2,) for t in cost.TERMS)
    assert tables.TERMS is cost.TERMS


def test_from_unit_box_maps_the_corners_onto_the_bounds():
    lower, upper = np.array([1.0, -2.0]), np.array([10.0, 3.0])
    np.testing.assert_array_equal(from_unit_box(np.array([[-1.0, -1.0], [1.0, 1.0], [0.0, 0.0]]), lower, upper),
                                  [[1.0, -2.0], [10.0, 3.0], [5.5, 0.5]])
