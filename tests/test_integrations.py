"""The path problem inside IOHexperimenter, Nevergrad and pymoo (nurbs_env.integrations), each used as its
library uses its own problems: an IOH algorithm with a logger writing IOHanalyzer files, Nevergrad optimisers
and a benchmark experiment, pymoo's NSGA-II; and bad input refused as PathProblem.evaluate refuses it."""

from __future__ import annotations

import importlib
import math
import sys
import types
from pathlib import Path

import numpy as np
import pytest

from nurbs_env import PathProblem, scenarios
from nurbs_env.integrations import fronts

N_SAMPLES = 30  # fewer samples than the paper's 100: fast tests, the same code paths


def small(name: str):
    return scenarios.apply_overrides(scenarios.load(name), {"n_samples": N_SAMPLES})


@pytest.fixture(scope="module")
def obstacle_problem() -> PathProblem:
    return PathProblem(small("paper-obstacle"))


def weights(n: int, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).uniform(1.0, 10.0, (n, 16))


#: inputs evaluate refuses, each with its one-line message
BAD = {
    "below the bounds": np.full((2, 16), 0.5),
    "above the bounds": np.full(16, 10.5),
    "wrong width": np.full((3, 15), 2.0),
    "no rows": np.empty((0, 16)),
    "3-D": np.full((1, 2, 16), 2.0),
    "nan": np.where(np.arange(16) == 3, np.nan, 2.0),
    "strings": np.array(["2.0"] * 16),
    "bools": np.ones(16, dtype=bool),
}


def refusal(function, x) -> str:
    with pytest.raises(ValueError) as caught:
        function(x)
    message = str(caught.value)
    assert "\n" not in message
    return message


# ---------------------------------------------------------------------------------------------------- IOH


class RandomSearch:
    """An IOH algorithm (``__call__(problem)``, as ``ioh.Experiment`` runs them): uniform batches in the
    problem's bounds, then a Gaussian walk around the best point, clipped to the bounds."""

    def __init__(self, budget: int, batch: int, seed: int) -> None:
        self.budget, self.batch, self.seed = budget, batch, seed

    def __call__(self, problem) -> None:
        rng = np.random.default_rng(self.seed)
        lb, ub = np.asarray(problem.bounds.lb), np.asarray(problem.bounds.ub)
        while problem.state.evaluations < self.budget:
            best = np.asarray(problem.state.current_best.x)
            if problem.state.evaluations == 0 or not np.all(np.isfinite(best)):
                X = rng.uniform(lb, ub, (self.batch, lb.size))
            else:
                X = np.clip(best + rng.normal(0.0, 0.5, (self.batch, lb.size)), lb, ub)
            problem(X)


def test_ioh_problem_has_the_bounds_minimises_the_cost_and_evaluates_batches(obstacle_problem):
    ioh = pytest.importorskip("ioh")
    from nurbs_env.integrations import ioh_problem

    problem = ioh_problem(obstacle_problem)
    assert problem.meta_data.n_variables == 16
    assert problem.meta_data.optimization_type == ioh.OptimizationType.MIN
    assert np.all(np.asarray(problem.bounds.lb) == 1.0) and np.all(np.asarray(problem.bounds.ub) == 10.0)
    assert problem.meta_data.name == "nurbs-env:paper-obstacle" and math.isinf(problem.optimum.y)
    X = weights(6)
    expected = obstacle_problem.evaluate(X).cost.numpy()
    values = problem(X)
    assert isinstance(values, np.ndarray) and values.shape == (6,)
    np.testing.assert_array_equal(values, expected)
    assert problem.state.evaluations == 6 and problem.state.current_best.y == expected.min()
    single = problem(X[2])
    assert isinstance(single, float) and single == expected[2] and problem.state.evaluations == 7
    assert problem(X[2].tolist()) == expected[2]


def test_an_ioh_algorithm_runs_with_a_logger_that_writes_ioh_analyzer_data(tmp_path, obstacle_problem):
    ioh = pytest.importorskip("ioh")
    from nurbs_env.integrations import ioh_problem
    from nurbs_env.study.ioh import read_ioh

    problem = ioh_problem(obstacle_problem)
    logger = ioh.logger.Analyzer(root=str(tmp_path), folder_name="ioh-data", algorithm_name="random-search",
                                 algorithm_info="batches of 10")
    problem.attach_logger(logger)
    for seed in (1, 2):
        RandomSearch(budget=60, batch=10, seed=seed)(problem)
        assert problem.state.evaluations == 60
        problem.reset()
    logger.close()
    runs = read_ioh(tmp_path / "ioh-data")[("random-search", "nurbs-env:paper-obstacle")]
    assert len(runs) == 2
    for run in runs:
        assert run["dimension"] == 16 and run["evals"] == 60
        # the improvements, then the run's last evaluation (IOH's Analyzer closes each run with it)
        assert np.all(np.diff(run["raw_y"][:-1]) < 0) and run["evaluations"][-1] == 60
        best_x = np.asarray(run["best"]["x"])
        cost = float(obstacle_problem.evaluate(best_x).cost[0])
        assert run["best"]["y"] == pytest.approx(cost, rel=1e-9)  # the files hold 10 significant digits
        assert run["raw_y"].min() == pytest.approx(cost, rel=1e-9)


def test_ioh_problem_refuses_what_evaluate_refuses(obstacle_problem):
    pytest.importorskip("ioh")
    from nurbs_env.integrations import ioh_problem

    problem = ioh_problem(obstacle_problem)
    for name, x in BAD.items():
        assert refusal(problem, x) == refusal(obstacle_problem.evaluate, x), name
    assert problem.state.evaluations == 0


# ---------------------------------------------------------------------------------------------------- Nevergrad


@pytest.fixture(scope="module")
def experiment_function():
    pytest.importorskip("nevergrad")
    from nurbs_env.integrations import PathExperimentFunction

    return PathExperimentFunction("paper-obstacle", overrides={"n_samples": N_SAMPLES})


@pytest.fixture(scope="module")
def ng_benchmark():
    """``nevergrad.benchmark``'s ``xpbase`` (``Experiment``, ``create_seed_generator``). The package's
    ``__init__`` imports every Nevergrad experiment, the image ones needing OpenCV and torchvision
    (``nevergrad[benchmark]``); where it does not import, the package is entered without its ``__init__``
    (a bare package module over the same folder), for this test module only. These tests use none of
    those experiments."""
    ng = pytest.importorskip("nevergrad")
    saved = {k: v for k, v in sys.modules.items() if k.startswith("nevergrad.benchmark")}
    try:
        import nevergrad.benchmark.xpbase as xpbase
        yield xpbase
        return
    except ModuleNotFoundError:
        pass
    bare = types.ModuleType("nevergrad.benchmark")
    bare.__path__ = [str(Path(ng.__file__).parent / "benchmark")]
    for name in [k for k in sys.modules if k.startswith("nevergrad.benchmark")]:
        del sys.modules[name]
    sys.modules["nevergrad.benchmark"] = bare
    xpbase = importlib.import_module("nevergrad.benchmark.xpbase")
    if not hasattr(xpbase, "torch"):  # it takes torch from its RL experiments (which need gym), else fails to seed
        import torch

        xpbase.torch = torch
    yield xpbase
    for name in [k for k in sys.modules if k.startswith("nevergrad.benchmark")]:
        del sys.modules[name]
    sys.modules.update(saved)


def test_experiment_function_is_the_cost_with_the_bounds(experiment_function, obstacle_problem):
    f = experiment_function
    assert f.dimension == 16
    np.testing.assert_array_equal(f.parametrization.bounds[0], np.full(16, 1.0))
    np.testing.assert_array_equal(f.parametrization.bounds[1], np.full(16, 10.0))
    x = weights(1, seed=5)[0]
    assert f(x) == float(obstacle_problem.evaluate(x).cost[0]) == f.cost(x)
    assert f.descriptors["scenario"] == "paper-obstacle" and f.descriptors["noise_level"] == 0.0
    copy = f.copy()
    assert copy.equivalent_to(f) and copy.path_problem.n_samples == N_SAMPLES and copy(x) == f(x)


def test_a_nevergrad_optimiser_minimises_through_the_experiment_function(experiment_function, obstacle_problem):
    import nevergrad as ng

    f = experiment_function.copy()
    f.parametrization.random_state.seed(0)
    optimizer = ng.optimizers.TwoPointsDE(parametrization=f.parametrization, budget=60, num_workers=1)
    recommendation = optimizer.minimize(f)
    assert optimizer.num_tell == 60
    assert f.evaluation_function(recommendation) == float(obstacle_problem.evaluate(recommendation.value).cost[0])


def test_a_nevergrad_benchmark_experiment_runs_on_it_reproducibly(experiment_function, ng_benchmark):
    Experiment = ng_benchmark.Experiment
    summaries = [Experiment(experiment_function, "OnePlusOne", budget=30, seed=7).run() for _ in range(2)]
    other = Experiment(experiment_function, "OnePlusOne", budget=30, seed=8).run()
    for summary in (*summaries, other):
        assert summary["error"] == "" and summary["elapsed_budget"] == 30 and np.isfinite(summary["loss"])
        assert summary["scenario"] == "paper-obstacle" and summary["optimizer_name"] == "OnePlusOne"
    assert summaries[0]["loss"] == summaries[1]["loss"]


def test_noise_is_seeded_and_the_evaluation_function_is_noise_free():
    pytest.importorskip("nevergrad")
    from nurbs_env.integrations import PathExperimentFunction

    f = PathExperimentFunction("paper-free", noise_level=0.5, overrides={"n_samples": N_SAMPLES})
    x = weights(1, seed=3)[0]
    draws = []
    for _ in range(2):
        f.parametrization.random_state.seed(11)
        draws.append([f(x) for _ in range(3)])
    assert draws[0] == draws[1] and len(set(draws[0])) == 3
    candidate = f.parametrization.spawn_child(new_value=x)
    assert f.evaluation_function(candidate) == f.cost(x) != draws[0][0]
    with pytest.raises(ValueError, match="noise_level must be a finite number >= 0"):
        PathExperimentFunction("paper-free", noise_level=-1.0)


def test_path_planning_experiments_is_a_benchmark_generator(ng_benchmark):
    Experiment = ng_benchmark.Experiment
    from nurbs_env.integrations import path_planning_experiments

    xps = list(path_planning_experiments(seed=1, optimizers=("RandomSearch", "CMA"), budgets=(20,),
                                         overrides={"n_samples": N_SAMPLES}))
    assert len(xps) == 4 and all(isinstance(xp, Experiment) for xp in xps)
    assert len({xp.seed for xp in xps}) == 4
    summary = xps[0].run()
    assert summary["error"] == "" and summary["scenario"] == "paper-free" and np.isfinite(summary["loss"])


def test_experiment_function_refuses_what_evaluate_refuses(experiment_function, obstacle_problem):
    for name, x in BAD.items():
        assert refusal(experiment_function, x) == refusal(obstacle_problem.evaluate, x), name
    assert "one point per call" in refusal(experiment_function, weights(2))


# ---------------------------------------------------------------------------------------------------- pymoo


def test_nsga2_runs_and_the_constraints_follow_evaluates_verdicts_row_by_row(obstacle_problem):
    pytest.importorskip("pymoo")
    from pymoo.algorithms.moo.nsga2 import NSGA2
    from pymoo.optimize import minimize

    from nurbs_env.integrations import MultiObjectivePathProblem

    problem = MultiObjectivePathProblem(obstacle_problem)
    assert (problem.n_var, problem.n_obj, problem.n_ieq_constr) == (16, 3, 2)
    assert problem.constraint_names == ("ik", "collision") and problem.front_estimate is None
    history = []
    result = minimize(problem, NSGA2(pop_size=24), ("n_gen", 4), seed=1, verbose=False,
                      callback=lambda algorithm: history.append(algorithm.pop.copy()))
    assert result.algorithm.evaluator.n_eval == 96 and len(history) == 4
    X = np.concatenate([pop.get("X") for pop in history])
    F = np.concatenate([pop.get("F") for pop in history])
    G = np.concatenate([pop.get("G") for pop in history])
    r = obstacle_problem.evaluate(X)
    np.testing.assert_array_equal(F, np.column_stack([r.terms[k].numpy() for k in fronts.OBJECTIVES]))
    np.testing.assert_array_equal(G[:, 0] <= 0, r.ik_converged.numpy())
    np.testing.assert_array_equal(G[:, 1] <= 0, r.collisions.numpy() == 0)
    np.testing.assert_array_equal(G[:, 1], -r.clearance.numpy())
    assert (G[:, 0] <= 0).any() and (G[:, 0] > 0).any() and (G[:, 1] > 0).any()  # both verdicts seen
    CV = np.concatenate([pop.get("CV") for pop in history])[:, 0]
    np.testing.assert_array_equal(CV <= 0, r.ik_converged.numpy() & (r.collisions.numpy() == 0))
    if result.F is not None:  # the front found: feasible points only
        front = obstacle_problem.evaluate(np.atleast_2d(result.X))
        assert front.ik_converged.all() and (front.collisions == 0).all()


def test_a_scenario_without_obstacles_has_the_ik_constraint_only():
    pytest.importorskip("pymoo")
    from nurbs_env.integrations import MultiObjectivePathProblem

    problem = MultiObjectivePathProblem(small("paper-free"))
    assert problem.constraint_names == ("ik",) and problem.n_ieq_constr == 1
    X = weights(8, seed=2)
    out = problem.evaluate(X, return_as_dictionary=True)
    r = problem.path_problem.evaluate(X)
    assert out["G"].shape == (8, 1) and np.isfinite(out["G"]).all()
    np.testing.assert_array_equal(out["G"][:, 0] <= 0, r.ik_converged.numpy())
    np.testing.assert_array_equal(out["cost"], r.cost.numpy())


def test_the_paper_scenarios_carry_their_front_estimates():
    pytest.importorskip("pymoo")
    from nurbs_env.integrations import FRONT_ESTIMATES, MultiObjectivePathProblem

    assert set(FRONT_ESTIMATES) == {"paper-free", "paper-obstacle"}
    for name, estimate in FRONT_ESTIMATES.items():
        ideal, nadir, ref = (np.asarray(v) for v in (estimate.ideal, estimate.nadir, estimate.reference_point))
        assert np.all(ideal < nadir) and np.all(nadir < ref), name
        np.testing.assert_allclose(ref, fronts.reference_point(ideal, nadir))
        assert np.all(ideal >= [1.73, 6.72, 4.95])  # the bounds of cost.lower_bound on the paper's via points
        problem = MultiObjectivePathProblem(name)
        np.testing.assert_array_equal(problem.ideal_point(), ideal)
        np.testing.assert_array_equal(problem.nadir_point(), nadir)
    assert MultiObjectivePathProblem(small("paper-free")).front_estimate is None  # not the built-in scenario


def test_estimate_front_gives_a_feasible_front():
    pytest.importorskip("pymoo")
    from nurbs_env.integrations import estimate_front

    estimate, F, X = estimate_front(small("paper-free"), pop_size=16, n_gen=3, seeds=(0, 1))
    r = PathProblem(small("paper-free")).evaluate(X)
    assert r.ik_converged.all() and np.all(np.diff(F[:, 0]) >= 0)
    np.testing.assert_array_equal(F, np.column_stack([r.terms[k].numpy() for k in fronts.OBJECTIVES]))
    np.testing.assert_array_equal(estimate.ideal, F.min(axis=0))
    np.testing.assert_array_equal(estimate.nadir, F.max(axis=0))


def test_pymoo_problem_refuses_what_evaluate_refuses(obstacle_problem):
    pytest.importorskip("pymoo")
    from nurbs_env.integrations import MultiObjectivePathProblem

    problem = MultiObjectivePathProblem(obstacle_problem)
    for name, x in BAD.items():
        assert refusal(problem.evaluate, x) == refusal(obstacle_problem.evaluate, x), name
    with pytest.raises(ValueError, match="a PathProblem was given"):
        MultiObjectivePathProblem(obstacle_problem, kernels=False)


def test_the_nsga2_example_writes_its_figure(tmp_path):
    pytest.importorskip("pymoo")
    pytest.importorskip("matplotlib")
    from example_scripts import load_example

    example = load_example("multiobjective_nsga2")
    problem, F, X = example.run(small("paper-free"), pop_size=12, n_gen=3, seed=0)
    assert len(F) >= 1 and np.all(np.diff(F[:, 0]) >= 0)
    assert len(example.picks(F)) == 3
    out = tmp_path / "front.png"
    example.figure(problem.path_problem, F, X, str(out))
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
