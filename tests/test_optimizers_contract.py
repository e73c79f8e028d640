"""The ask/tell contract, minimize, history and bad input, for every ask/tell optimiser."""

from __future__ import annotations

import io

import numpy as np
import pytest

import optimizers
from optimizers.functions import sphere

# every registered ask/tell optimiser: the built-ins and the outside plug-ins (ng:*, optuna:*, pyswarms)
ASK_TELL = [n for n in optimizers.names() if not n.startswith("sb3-")]
BOUNDS = (np.array([-1.0, 0.0, 2.0]), np.array([1.0, 5.0, 3.0]))


def make(name, **kw):
    kw = {"dim": 3, "bounds": BOUNDS, "popsize": 6, "seed": 0, **kw}
    opt = optimizers.make(name, **kw)
    opt.plan(600)  # as minimize does before the first ask (ng:NGOpt chooses its algorithm by it)
    return opt


@pytest.mark.parametrize("name", ASK_TELL)
def test_ask_tell_contract(name):
    opt = make(name)
    assert isinstance(opt, optimizers.Optimizer) and opt.name == name
    assert opt.stop() == {} and opt.result.evaluations == 0 and opt.result.x_best is None
    best = np.inf
    for it in range(1, 6):
        X = opt.ask()
        assert X.shape == (6, 3) and X.dtype == np.float64
        assert np.all((X >= BOUNDS[0]) & (X <= BOUNDS[1]))
        f = sphere(X)
        opt.tell(X, f)
        best = min(best, f.min())
        r = opt.result
        assert (r.evaluations, r.iterations) == (6 * it, it)
        assert r.f_best == best and sphere(r.x_best[None])[0] == best
    assert opt.stop() == {}


@pytest.mark.parametrize("name", ASK_TELL)
def test_tell_refuses_misuse(name):
    opt = make(name)
    with pytest.raises(RuntimeError, match="without a pending ask"):
        opt.tell(np.zeros((6, 3)), np.zeros(6))
    X = opt.ask()
    with pytest.raises(RuntimeError, match="ask\\(\\) called twice"):
        opt.ask()
    with pytest.raises(ValueError, match=r"values must have shape \(6,\); got shape \(5,\)"):
        opt.tell(X, np.zeros(5))
    with pytest.raises(ValueError, match=r"X must have shape \(6, 3\); got shape \(6, 2\)"):
        opt.tell(X[:, :2], np.zeros(6))
    with pytest.raises(ValueError, match="non-finite"):
        opt.tell(X, np.array([0, 1, np.nan, 2, np.inf, 3.0]))
    opt.tell(X, sphere(X))  # the failed tells left the ask pending
    with pytest.raises(RuntimeError, match="without a pending ask"):
        opt.tell(X, sphere(X))  # a second tell for the same ask


@pytest.mark.parametrize("name", ASK_TELL)
def test_nonfinite_worst_policy(name):
    opt = make(name, nonfinite="worst")
    X = opt.ask()
    f = sphere(X)
    f[[0, 3]] = [np.nan, -np.inf]
    opt.tell(X, f)
    finite = np.isfinite(f)
    assert opt.result.f_best == f[finite].min()
    X = opt.ask()  # the optimiser carries on
    opt.tell(X, sphere(X))
    with pytest.raises(ValueError, match="nonfinite must be one of"):
        make(name, nonfinite="ignore")


@pytest.mark.parametrize("name", ASK_TELL)
def test_same_seed_same_run(name):
    runs = [optimizers.minimize(sphere, make(name, seed=s), budget=120) for s in (7, 7, 8)]
    np.testing.assert_array_equal(runs[0].history.f_best, runs[1].history.f_best)
    np.testing.assert_array_equal(runs[0].x_best, runs[1].x_best)
    assert not np.array_equal(runs[0].history.f_median, runs[2].history.f_median)


@pytest.mark.parametrize("name", ASK_TELL)
def test_minimize_history(name):
    seen = []
    calls = []

    def objective(X):
        calls.append(len(X))
        return sphere(X)

    res = optimizers.minimize(objective, make(name), budget=125, callbacks=[seen.append])
    h = res.history
    # exactly the budget: 20 whole populations of 6, then the first 5 points of the 21st
    assert res.iterations == len(h) == 21 and res.evaluations == 125 and calls == [6] * 20 + [5]
    assert res.stop == {"budget": 125}
    np.testing.assert_array_equal(h.evaluations, [*(6 * np.arange(1, 21)), 125])
    assert np.all(np.diff(h.f_best) <= 0) and h.f_best[-1] == res.f_best
    assert np.all(h.f_best <= h.f_median) and np.all(h.f_median <= h.f_mean * 3)
    assert np.all(np.diff(h.wall_time) >= 0)
    assert [s.iteration for s in seen] == list(range(1, 22))
    assert all(s.budget == 125 for s in seen) and seen[-1].f_best == res.f_best
    np.testing.assert_array_equal(seen[-1].x_best, res.x_best)
    d = h.as_dict()
    assert set(d) == {"evaluations", "f_best", "f_mean", "f_median", "wall_time", "events"}


def test_history_mean_and_median_are_the_populations():
    pops = []

    def objective(X):
        f = sphere(X)
        pops.append(f)
        return f

    h = optimizers.minimize(objective, make("pso-c"), budget=60).history
    np.testing.assert_allclose(h.f_mean, [p.mean() for p in pops])
    np.testing.assert_allclose(h.f_median, [np.median(p) for p in pops])
    np.testing.assert_allclose(h.f_best, np.minimum.accumulate([p.min() for p in pops]))


def test_callback_can_stop_and_is_closed():
    class Stopper:
        closed = 0

        def __call__(self, status):
            return status.iteration == 3

        def close(self):
            Stopper.closed += 1

    res = optimizers.minimize(sphere, make("random"), budget=600, callbacks=[Stopper()])
    assert res.iterations == 3 and res.stop == {"callback": True} and Stopper.closed == 1


def test_progress_bar_callback_counts_evaluations():
    out = io.StringIO()
    bar = optimizers.progress_bar(file=out, mininterval=0)
    optimizers.minimize(sphere, make("pso-w"), budget=60, callbacks=[bar])
    text = out.getvalue()
    assert "60/60" in text and "best=" in text and bar.bar is None  # closed at the end


def test_minimize_bad_input():
    opt = make("pso-c")
    with pytest.raises(ValueError, match=r"budget must be >= popsize \(6\) evaluations; got 5"):
        optimizers.minimize(sphere, opt, budget=5)
    with pytest.raises(ValueError, match="budget must be an integer"):
        optimizers.minimize(sphere, opt, budget=100.0)
    with pytest.raises(ValueError, match=r"objective output for X of shape \(6, 3\).*shape \(6,\); got shape \(6, 1\)"):
        optimizers.minimize(lambda X: sphere(X)[:, None], make("pso-c"), budget=60)
    with pytest.raises(ValueError, match="non-finite"):
        optimizers.minimize(lambda X: np.full(len(X), np.nan), make("pso-c"), budget=60)
    with pytest.raises(ValueError, match="optimizer must be"):
        optimizers.minimize(sphere, object(), budget=60)
    # the documented policy instead of the error
    res = optimizers.minimize(lambda X: np.where(X[:, 0] > 0, np.nan, sphere(X)),
                              make("pso-c", nonfinite="worst"), budget=60)
    assert np.isfinite(res.f_best) and res.x_best[0] <= 0


def test_minimize_accepts_torch_values():
    torch = pytest.importorskip("torch")
    res = optimizers.minimize(lambda X: torch.as_tensor(sphere(X), dtype=torch.float32),
                              make("pso-c"), budget=60)
    assert res.history.f_best.dtype == np.float64 and res.evaluations == 60


@pytest.mark.parametrize("name", ASK_TELL)
@pytest.mark.parametrize("bounds, match", [
    ((1.0, 1.0), r"lower < upper.*lower\[0\]=1.0 >= upper\[0\]=1.0"),
    ((np.array([0.0, 2.0, 0.0]), 1.0), r"lower\[1\]=2.0 >= upper\[1\]=1.0"),
    ((np.zeros(2), np.ones(2)), r"bounds lower must be a scalar or have shape \(3,\); got shape \(2,\)"),
    ((0.0, np.ones((3, 1))), r"bounds upper must be a scalar or have shape \(3,\); got shape \(3, 1\)"),
    ((0.0, np.inf), "must be finite"),
    ((0.0,), "pair"),
])
def test_bad_bounds(name, bounds, match):
    with pytest.raises(ValueError, match=match):
        optimizers.make(name, dim=3, bounds=bounds)


@pytest.mark.parametrize("name", ASK_TELL)
def test_bad_dim_popsize_seed(name):
    with pytest.raises(ValueError, match=r"popsize must be an integer in \[2, 10,000\] \(.*\); got 1$"):
        optimizers.make(name, dim=3, bounds=(0, 1), popsize=1)
    with pytest.raises(ValueError, match="popsize must be an integer"):
        optimizers.make(name, dim=3, bounds=(0, 1), popsize=2.5)
    with pytest.raises(ValueError, match="dim must be an integer >= 1; got 0"):
        optimizers.make(name, dim=0, bounds=(0, 1))
    with pytest.raises(ValueError, match="seed must be"):
        optimizers.make(name, dim=3, bounds=(0, 1), seed="abc")


def test_generator_seed_and_x_repair():
    # a numpy Generator is used as given; told points that differ from the asked ones are used
    opt = optimizers.make("cma", dim=3, bounds=(0, 1), popsize=6, seed=np.random.default_rng(1))
    X = opt.ask()
    Xr = np.round(X, 1)
    opt.tell(Xr, sphere(Xr))
    np.testing.assert_array_equal(opt.result.x_best, Xr[np.argmin(sphere(Xr))])
    opt = make("pso-c")
    X = opt.ask()
    opt.tell(X * 0.5 + 0.5 * BOUNDS[0], sphere(X))
    np.testing.assert_array_equal(opt.positions, X * 0.5 + 0.5 * BOUNDS[0])


def test_cma_is_quiet_and_bounded(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    opt = optimizers.make("cma", dim=4, bounds=(np.zeros(4), np.array([1, 10, 100, 1000.0])),
                          popsize=8, seed=0)
    res = optimizers.minimize(lambda X: sphere(X - [0.5, 5, 50, 500]), opt, budget=800)
    assert capsys.readouterr() == ("", "") and list(tmp_path.iterdir()) == []
    assert res.f_best < 1e-3 * sphere(np.array([[0.5, 5, 50, 500]]))[0]
    assert opt.es.sigma0 == 0.25 and opt.stop() == {}
    with pytest.raises(ValueError, match="sigma0"):
        optimizers.make("cma", dim=2, bounds=(0, 1), sigma0=0.0)


def _rastrigin(X):
    X = np.asarray(X)
    return 10.0 * X.shape[1] + (X**2 - 10.0 * np.cos(2 * np.pi * X)).sum(1)


def test_cma_restarts_are_the_plain_run_until_the_first_and_find_better_basins():
    bounds = (np.full(2, -5.12), np.full(2, 5.12))
    restarting = optimizers.make("cma", dim=2, bounds=bounds, popsize=8, seed=3, restart_below=1e-3)
    asked = []
    while restarting.restarts == 0:
        asked.append(restarting.ask())
        restarting.tell(asked[-1], _rastrigin(asked[-1]))
    assert restarting.es.sigma == restarting.sigma0 and restarting.info["restarts"] == 1
    plain = optimizers.make("cma", dim=2, bounds=bounds, popsize=8, seed=3)  # (pycma seeds numpy's global generator:
    for Y in asked:                                                          # one run at a time)
        X = plain.ask()
        np.testing.assert_array_equal(X, Y)  # identical asks until the first restart
        plain.tell(X, _rastrigin(X))
    best = {}
    for restart_below in (None, 1e-3):
        found = []
        for seed in range(6):
            opt = optimizers.make("cma", dim=2, bounds=bounds, popsize=8, seed=seed, restart_below=restart_below)
            found.append(optimizers.minimize(_rastrigin, opt, budget=3000).f_best)
        best[restart_below] = np.array(found)
    assert np.all(best[1e-3] <= best[None] + 1e-12) and best[1e-3].mean() < best[None].mean()
    with pytest.raises(ValueError, match="restart_below"):
        optimizers.make("cma", dim=2, bounds=(0, 1), restart_below=0.5)


@pytest.mark.parametrize("module", ["optimizers", "optimizers.base"])
def test_docstring_examples(module):
    import doctest
    import importlib

    failed, attempted = doctest.testmod(importlib.import_module(module))
    assert attempted > 0 and failed == 0


def test_bench_prints_every_ask_tell_optimiser(capsys):
    from optimizers import bench

    bench.main(["--iterations", "3", "--dim", "4", "--popsize", "5"])
    lines = capsys.readouterr().out.splitlines()
    rows = {line.split()[0]: line.split()[1:] for line in lines[2:]}
    assert set(ASK_TELL) | {"GlobalBestPSO.optimize"} <= set(rows)
    assert all(float(rows[n][0]) > 0 for n in ASK_TELL)


@pytest.mark.parametrize("name", ["pso-c", "cma", "random"])
def test_popsize_is_bounded_before_any_allocation(name):
    from optimizers.base import MAX_POPSIZE

    assert optimizers.make(name, dim=2, bounds=(0, 1), popsize=MAX_POPSIZE, seed=0).popsize == MAX_POPSIZE == 10_000
    for popsize in (MAX_POPSIZE + 1, 10**9):  # 10**9 x dim would not fit in memory: refused before it is tried
        with pytest.raises(ValueError, match=rf"^popsize must be an integer in \[2, 10,000\] \(popsize x dim arrays "
                                             rf"per iteration\); got {popsize}$"):
            optimizers.make(name, dim=2, bounds=(0, 1), popsize=popsize)


def test_budget_is_bounded():
    from optimizers.base import MAX_BUDGET, check_budget

    assert check_budget(MAX_BUDGET, 20) == MAX_BUDGET == 100_000_000
    opt = optimizers.make("random", dim=2, bounds=(0, 1), popsize=4, seed=0)
    with pytest.raises(ValueError, match=r"^budget must be an integer in \[1, 100,000,000\] \(about 7 core-hours .*\); "
                                         r"got 100000001$"):
        optimizers.minimize(sphere, opt, budget=MAX_BUDGET + 1)
    assert opt.evaluations == 0
