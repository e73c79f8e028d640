"""The outside optimisers (Nevergrad, Optuna, pyswarms) as plug-ins: better than random search on
sphere and Rosenbrock in 16-D at equal budget, seeded, exact budgets, no global state touched,
pyswarms equal to its own GlobalBestPSO loop, clear errors for missing extras and typos."""

from __future__ import annotations

import contextlib
import io
import logging
import sys

import numpy as np
import pytest

import optimizers
from optimizers.functions import BENCHMARKS

PLUGINS = ["ng:NGOpt", "ng:TwoPointsDE", "ng:PSO", "ng:TBPSA", "ng:CMA", "optuna:tpe", "optuna:cmaes",
           "pyswarms"]
# evaluations per run: the model-based ones are slow per ask (TPE grows with the trials)
BUDGET = {"ng:NGOpt": 400, "ng:CMA": 400, "optuna:cmaes": 400, "optuna:tpe": 300}
DIM, POPSIZE = 16, 20


def run(name, function, budget, seed=0, **config):
    f, bounds, _ = BENCHMARKS[function]
    opt = optimizers.make(name, dim=DIM, bounds=bounds, popsize=POPSIZE, seed=seed, **config)
    return optimizers.minimize(f, opt, budget=budget)


def test_names_list_the_plugins_and_accept_the_patterns():
    names = optimizers.names()
    assert set(PLUGINS) <= set(names)
    assert optimizers.registry.is_known("ng:DiscreteOnePlusOne") and not optimizers.registry.is_known("ng:")
    with pytest.raises(ValueError, match="unknown Nevergrad optimizer 'NGOptt'. Did you mean 'NGOpt'"):
        optimizers.make("ng:NGOptt", dim=2, bounds=(0, 1))
    with pytest.raises(ValueError, match="unknown Optuna sampler 'tpee'; known: tpe, cmaes, random"):
        optimizers.make("optuna:tpee", dim=2, bounds=(0, 1))


@pytest.mark.parametrize("function", ["sphere", "rosenbrock"])
@pytest.mark.parametrize("name", PLUGINS)
def test_beats_random_search_at_equal_budget(name, function):
    budget = BUDGET.get(name, 800)
    res = run(name, function, budget)
    random = [run("random", function, budget, seed=s).f_best for s in range(5)]
    assert res.evaluations == budget and res.history.evaluations[-1] == budget
    assert res.f_best < np.median(random), (res.f_best, random)


@pytest.mark.parametrize("name", PLUGINS)
def test_same_seed_same_run_and_exact_budget(name):
    f, bounds, _ = BENCHMARKS["rosenbrock"]
    calls = []

    def objective(X):
        calls.append(len(X))
        return f(X)

    state = np.random.get_state()
    runs = []
    for seed in (3, 3, 4):
        opt = optimizers.make(name, dim=DIM, bounds=bounds, popsize=POPSIZE, seed=seed)
        runs.append(optimizers.minimize(objective, opt, budget=130))  # 6 populations of 20, then 10
    after = np.random.get_state()
    assert after[0] == state[0] and np.array_equal(after[1], state[1]) and after[2:] == state[2:]
    np.testing.assert_array_equal(runs[0].history.f_best, runs[1].history.f_best)
    np.testing.assert_array_equal(runs[0].x_best, runs[1].x_best)
    assert not np.array_equal(runs[0].history.f_median, runs[2].history.f_median)
    assert calls == 3 * ([POPSIZE] * 6 + [10])
    assert all(r.evaluations == 130 and list(r.history.evaluations) == [20, 40, 60, 80, 100, 120, 130]
               for r in runs)


def test_pyswarms_adapter_is_globalbestpso(tmp_path, monkeypatch):
    """Seeded with s, the adapter's run equals pyswarms' own ``GlobalBestPSO.optimize`` after
    ``numpy.random.seed(s)`` with the same options (s is the int the adapter draws from its seed)."""
    from pyswarms.single import GlobalBestPSO

    from optimizers.external.pyswarms_ import CHI

    f, bounds, _ = BENCHMARKS["rosenbrock"]
    res = run("pyswarms", "rosenbrock", 30 * POPSIZE, seed=5)
    s = int(np.random.default_rng(5).integers(0, 2**31 - 1))
    monkeypatch.chdir(tmp_path)  # GlobalBestPSO writes report.log here and reconfigures the root logger
    root = logging.getLogger()
    handlers, level = list(root.handlers), root.level
    state = np.random.get_state()
    try:
        np.random.seed(s)
        ref = GlobalBestPSO(n_particles=POPSIZE, dimensions=DIM,
                            options={"w": CHI, "c1": 2.05 * CHI, "c2": 2.05 * CHI},
                            bounds=(np.full(DIM, bounds[0]), np.full(DIM, bounds[1])),
                            velocity_clamp=(-10.0, 10.0), bh_strategy="nearest", vh_strategy="zero")
        with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
            best_cost, best_pos = ref.optimize(f, iters=30, verbose=False)
    finally:
        np.random.set_state(state)
        for h in root.handlers[:]:
            if h not in handlers:
                root.removeHandler(h)
                h.close()
        root.setLevel(level)
    np.testing.assert_allclose(res.history.f_best, ref.cost_history, rtol=1e-12)
    assert res.f_best == pytest.approx(best_cost, rel=1e-12)
    np.testing.assert_allclose(res.x_best, best_pos, rtol=1e-12)


def test_the_adapter_writes_no_log_file(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    handlers = list(logging.getLogger().handlers)
    run("pyswarms", "sphere", 40)
    assert list(tmp_path.iterdir()) == [] and logging.getLogger().handlers == handlers


@pytest.mark.parametrize("name, module, extra", [
    ("ng:NGOpt", "nevergrad", "nevergrad"), ("optuna:tpe", "optuna", "optuna"),
    ("pyswarms", "pyswarms", "pyswarms"),
])
def test_missing_extra_names_what_to_install(monkeypatch, name, module, extra):
    monkeypatch.setitem(sys.modules, module, None)  # makes `import module` raise ImportError
    with pytest.raises(ImportError, match=rf"pip install nurbs-env\[{extra}\]"):
        optimizers.make(name, dim=2, bounds=(0, 1))


@pytest.mark.parametrize("name", ["ng:TwoPointsDE", "optuna:cmaes"])
def test_repaired_points_are_told(name):
    """Told points that differ from the asked ones are what the library learns from."""
    opt = optimizers.make(name, dim=3, bounds=(0, 1), popsize=6, seed=0)
    X = opt.ask()
    Xr = np.round(X, 1)
    f = BENCHMARKS["sphere"][0]
    opt.tell(Xr, f(Xr))
    np.testing.assert_array_equal(opt.result.x_best, Xr[np.argmin(f(Xr))])
    opt.tell(opt.ask(), np.zeros(6))


def test_ngopt_asked_without_a_budget_says_so():
    opt = optimizers.make("ng:NGOpt", dim=3, bounds=(0, 1), popsize=4, seed=0)
    with pytest.raises(ValueError, match="ng:NGOpt needs the evaluation budget before its first ask"):
        opt.ask()
    opt = optimizers.make("ng:NGOpt", dim=3, bounds=(0, 1), popsize=4, seed=0, budget=40)
    assert opt.ask().shape == (4, 3)
