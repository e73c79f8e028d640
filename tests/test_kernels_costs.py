"""The compiled cost pass of ``PathProblem.evaluate`` (nurbs_env.kernels.segment_costs.path_costs) against the torch
terms, and the benchmark's isolation of the pipeline outside the hot stages
(nurbs_env.benchmarks.problem_evaluations)."""

import dataclasses
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from nurbs_env import cost, kernels
from nurbs_env.problem import PathProblem
from nurbs_env.robots import kr15

needs_numba = pytest.mark.skipif(not kernels.available(), reason="numba is not installed")


def _problems():
    from nurbs_env.scenarios import random_scenario

    robot = kr15()
    free = PathProblem("paper-free")
    yield "paper-free", free
    yield "paper-obstacle", PathProblem("paper-obstacle")
    yield "paper-free topp", PathProblem(dataclasses.replace(free.scenario, time_law="topp"))
    for seed in (4, 9):
        yield f"random-{seed}", PathProblem(random_scenario(np.random.default_rng(seed), robot), robot=robot)


def _torch_costs(travel_time, joints, positions, converged, within, max_jump, collisions, n, max_iterations,
                 jump_threshold):
    """The torch path's terms, sum, fitness and verdict (PathProblem.ik_feasible, cost.terms)."""
    feasible = converged.all(dim=1) & within & (max_jump <= jump_threshold)
    terms = cost.terms(travel_time, joints, positions, collisions, ~feasible, max_iterations, n_samples=n)
    total = terms["time"]
    for key in cost.TERMS[1:]:
        total = total + terms[key]
    return terms, total, cost.fitness(total), feasible


@needs_numba
@pytest.mark.parametrize("batch", [5, kernels.PARALLEL_MIN_ITEMS + 7])  # one thread / the parallel kernel
def test_path_costs_equal_the_torch_terms_on_mixed_scenario_tables(batch):
    """Random padded joint paths in two scenarios (S = 2, rows mixed): f_t, f_ob, f_s, the verdict bit-equal,
    f_q and f_dis to 1e-14, the sum and the fitness to 1e-14; every way to fail f_s and collisions present."""
    from nurbs_env.kernels.segment_costs import path_costs
    from nurbs_env.kernels.structures import CostTables

    g = torch.Generator().manual_seed(3)
    joints = torch.cumsum(0.1 * torch.randn(batch, 150, 6, generator=g, dtype=torch.float64), 1)
    joints[:, 120:] = joints[:, 119:120]  # rows padded with their last point
    positions = torch.randn(batch, 150, 3, generator=g, dtype=torch.float64)
    travel_time = torch.rand(batch, generator=g, dtype=torch.float64) * 5
    kind = (torch.arange(batch) // 2) % 4  # 0 feasible, 1 outside the ranges, 2 not converged, 3 a jump
    converged = torch.ones(batch, 100, dtype=torch.bool)
    converged[kind == 2, 37] = False
    within = kind != 1
    max_jump = torch.where(kind == 3, 1.8, 1.0).to(torch.float64)  # 1.8: a jump in scenario 1 only
    collisions = torch.arange(batch) % 3
    scenario = np.arange(batch, dtype=np.int64) % 2
    settings = [(100, 100, 2.0), (37, 20, 1.5)]  # (n, max_iterations, jump_threshold) of each scenario
    tables = CostTables(jump_threshold=np.array([s[2] for s in settings]),
                        penalties=np.array([cost.penalty_weights(n, it) for n, it, _ in settings]))
    threads = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        values, feasible = path_costs(travel_time, joints, positions, converged, within, max_jump, collisions,
                                      tables, scenario)
    finally:
        torch.set_num_threads(threads)
    assert values.shape == (7, batch) and feasible.dtype == torch.bool
    for s, (n, iterations, threshold) in enumerate(settings):
        rows = torch.from_numpy(scenario == s)
        terms, total, fitness, ok = _torch_costs(travel_time[rows], joints[rows], positions[rows], converged[rows],
                                                 within[rows], max_jump[rows], collisions[rows], n, iterations,
                                                 threshold)
        assert torch.equal(feasible[rows], ok)
        assert 0 < int(ok.sum()) < int(rows.sum()) and int(collisions[rows].sum()) > 0  # both verdicts present
        for i, key in enumerate(cost.TERMS):
            exact = key in ("time", "obstacle", "singularity")
            torch.testing.assert_close(values[i][rows], terms[key], rtol=0 if exact else 1e-14, atol=0, msg=key)
        torch.testing.assert_close(values[5][rows], total, rtol=1e-14, atol=0)
        torch.testing.assert_close(values[6][rows], fitness, rtol=1e-14, atol=0)


@needs_numba
@pytest.mark.usefixtures("one_torch_thread")
@pytest.mark.parametrize("name, problem", list(_problems()), ids=lambda x: x if isinstance(x, str) else "")
def test_evaluate_outside_the_hot_stages_equals_the_torch_path(name, problem):
    """One joint path, time law and collision check for both sides (the hot stages are tested apart): the kernels'
    cost pass gives the torch path's terms (f_q, f_dis to 1e-13), verdicts, collisions, sum and fitness."""
    from nurbs_env.backend import get

    w = torch.as_tensor(np.random.default_rng(2).uniform(1.0, 10.0, (3, 16)))
    scenes, reference = problem._scenes, get("torch")
    control_points = reference.curve(scenes, w)
    jp, poses = reference.joint_path(scenes, w, control_points)
    timing = reference.timing(scenes, jp)
    hits, clearance, _ = reference.collisions(scenes, jp, w, control_points)
    passes = {}
    for backend in (get("compiled"), reference):
        terms, total, fitness, feasible = backend.cost_terms(scenes, jp, timing, hits)
        passes[backend.name] = SimpleNamespace(terms=terms, cost=total, fitness=fitness, ik_converged=feasible,
                                               collisions=hits, clearance=clearance)
    ours, ref = passes["compiled"], passes["torch"]
    for key in cost.TERMS:
        exact = key in ("time", "obstacle", "singularity")
        torch.testing.assert_close(ours.terms[key], ref.terms[key], rtol=0 if exact else 1e-13, atol=0,
                                   msg=f"{name} {key}")
    torch.testing.assert_close(ours.cost, ref.cost, rtol=1e-13, atol=0)
    torch.testing.assert_close(ours.fitness, ref.fitness, rtol=1e-13, atol=0)
    for key in ("ik_converged", "collisions", "clearance"):
        assert torch.equal(getattr(ours, key), getattr(ref, key)), key
    assert ours.fitness.dtype == torch.float64 and ours.fitness.shape == (3,)


@needs_numba
def test_cost_pass_keeps_chunked_and_single_results_alike():
    """Rows of a chunked batch give the single call's figures (the cost tables are per problem, not per chunk)."""
    w = np.random.default_rng(7).uniform(1.0, 10.0, (5, 16))
    whole = PathProblem("paper-free").evaluate(w)
    chunked = PathProblem("paper-free", max_batch=2).evaluate(w)
    assert torch.equal(whole.fitness, chunked.fitness) and torch.equal(whole.ik_converged, chunked.ik_converged)


# ------------------------------------------------------------------ the benchmark's pieces


@pytest.mark.usefixtures("one_torch_thread")
@pytest.mark.parametrize("path", ["kernels", "torch"])
def test_rest_stub_runs_no_hot_stage_and_returns_the_evaluation(monkeypatch, path):
    """Under ``hot_stages_stubbed`` evaluate returns what it returns without it and calls none of the joint path's
    or the collision check's functions (so "rest" times the glue alone); the grid poses run where the torch path
    takes them, and only there."""
    import nurbs_env.backend.compiled as compiled_module
    import nurbs_env.backend.reference as reference_module
    from nurbs_env.benchmarks import problem_evaluations as bench

    if path == "kernels" and not kernels.available():
        pytest.skip("numba is not installed")
    problem = PathProblem("paper-obstacle")
    w = torch.as_tensor(np.random.default_rng(4).uniform(1.0, 10.0, (2, 16)))
    with bench._path_switch(path):
        ref = problem.evaluate(w)
        grid = []
        with bench.hot_stages_stubbed(problem, w):
            def forbidden(*args, **kwargs):
                raise AssertionError("a hot stage ran under the stub")

            for module, fns in ((compiled_module, ("tabled_joint_path", "compiled_curve_solver", "tabled_curve_solver",
                                                   "compiled_collisions")),
                                (reference_module, ("refined_joint_path", "solve_joint_path", "collisions_along"))):
                for fn in fns:
                    monkeypatch.setattr(module, fn, forbidden)
            monkeypatch.setattr(problem, "collision_model", None)  # any use of it fails
            monkeypatch.setattr(problem, "_nurbs", _Recorder(problem._nurbs, grid))
            out = problem.evaluate(w)
            problem.evaluate(w)
        monkeypatch.undo()
    assert torch.equal(out.fitness, ref.fitness) and torch.equal(out.collisions, ref.collisions)
    assert grid == ([] if path == "kernels" else [2, 2])


class _Recorder:
    """A NurbsPath whose ``points_on`` calls are recorded (their batch sizes)."""

    def __init__(self, nurbs, calls: list) -> None:
        self._nurbs, self._calls = nurbs, calls

    def __getattr__(self, name):
        return getattr(self._nurbs, name)

    def points_on(self, control_points, weights, basis):
        self._calls.append(weights.shape[0])
        return self._nurbs.points_on(control_points, weights, basis)


def test_overhead_fit_recovers_a_line_and_ops_are_counted():
    from nurbs_env.benchmarks.problem_evaluations import count_ops, fit_overhead

    batches = [1, 2, 5, 20, 100, 1024]
    fixed, per_vector = fit_overhead(batches, [3e-4 + 5e-6 * b for b in batches])
    assert fixed == pytest.approx(3e-4, rel=1e-9) and per_vector == pytest.approx(5e-6, rel=1e-9)
    x = torch.ones(3, dtype=torch.float64)
    top, aten = count_ops(lambda: (x + 1).sum())
    assert top == 2 and aten == 2
