"""IPOP- and BIPOP-CMA-ES (``cma-ipop``, ``cma-bipop``): pycma's schedule, exact budgets, seeds, and
that they beat random search on a multimodal function. The ask/tell contract itself is checked for
them by tests/test_optimizers_contract.py (every registered ask/tell name)."""

from __future__ import annotations

import numpy as np
import pytest

import optimizers
from optimizers.functions import rastrigin

cma = pytest.importorskip("cma")
RESTARTS = ("cma-ipop", "cma-bipop")


def _rastrigin_box(X):
    """Rastrigin on [-5.12, 5.12]^D seen from the unit box: (B, D) in [0, 1] -> (B,)."""
    return rastrigin(np.asarray(X) * 10.24 - 5.12)


def test_ipop_asks_the_points_pycma_fmin2_evaluates():
    D, P, seed = 2, 6, 4
    rng = np.random.default_rng(seed)  # the optimiser's draws, in its order: the pycma seed, then the means
    seed0 = int(rng.integers(1, 2**31 - 2**20))
    evaluated = []

    def parallel(X):
        evaluated.append(np.array(X))
        return list(_rastrigin_box(np.array(X)))

    opts = {"bounds": [0, 1], "popsize": P, "seed": seed0, "eval_final_mean": False, "verbose": -9,
            "verb_log": 0, "verb_disp": 0, "verb_plot": 0, "verb_time": False}
    cma.fmin2(None, lambda: rng.random(D), 0.25, opts, restarts=3, parallel_objective=parallel)
    ref = np.concatenate(evaluated)                                     # (N, D)
    assert {len(X) for X in evaluated} == {P, 2 * P, 4 * P, 8 * P}      # four runs, doubling
    asked = []
    opt = optimizers.make("cma-ipop", dim=D, bounds=(0.0, 1.0), popsize=P, seed=seed, max_restarts=3)
    res = optimizers.minimize(lambda X: (asked.append(X.copy()), _rastrigin_box(X))[1], opt, budget=len(ref) + P)
    np.testing.assert_array_equal(np.concatenate(asked), ref)           # bit for bit, then it stops
    assert res.stop == {"restarts": 3} and res.evaluations == len(ref)
    assert opt.info["restarts"] == 3 and opt.info["popsize"] == 8 * P


def test_bipop_alternates_regimes_with_whole_batches():
    opt = optimizers.make("cma-bipop", dim=4, bounds=(-5.12, 5.12), popsize=6, seed=1,
                          cma_options={"tolfun": 1e-3, "tolx": 1e-3})
    sizes, regimes = set(), set()

    def f(X):
        sizes.add(opt.es.sp.popsize)
        regimes.add(opt.regime)
        return rastrigin(X)

    res = optimizers.minimize(f, opt, budget=30000)
    assert res.evaluations == 30000 and opt.restarts >= 4 and regimes == {"small", "large"}
    assert all(lam % 6 == 0 for lam in sizes) and max(sizes) >= 24
    info = opt.info
    # the regime with fewer evaluations is the one run next: neither lags far behind
    assert 0 < info["evaluations_small"] and 0 < info["evaluations_large"]
    assert info["evaluations_small"] <= 2 * info["evaluations_large"] + 6 * 4 * 100


@pytest.mark.parametrize("name", RESTARTS)
def test_exact_budget_across_restarts_and_seeds(name):
    def run(seed, budget):
        calls = []

        def f(X):
            calls.append(len(X))
            return rastrigin(X)

        opt = optimizers.make(name, dim=3, bounds=(-5.12, 5.12), popsize=7, seed=seed,
                              cma_options={"tolfun": 1e-2})
        return optimizers.minimize(f, opt, budget=budget), calls, opt

    a, calls, opt = run(5, 2003)
    assert opt.restarts >= 2  # the budget spans several runs
    assert a.evaluations == sum(calls) == 2003 and calls == [7] * 286 + [1] and a.stop == {"budget": 2003}
    b, _, _ = run(5, 2003)
    c, _, _ = run(6, 2003)
    np.testing.assert_array_equal(a.history.f_best, b.history.f_best)
    np.testing.assert_array_equal(a.x_best, b.x_best)
    assert not np.array_equal(a.history.f_median, c.history.f_median)


def test_restarts_beat_random_search_on_rastrigin():
    best = {}
    for name in (*RESTARTS, "random"):
        best[name] = np.array([optimizers.minimize(
            rastrigin, optimizers.make(name, dim=6, bounds=(-5.12, 5.12), popsize=8, seed=s), budget=6000).f_best
            for s in range(5)])
    for name in RESTARTS:
        assert best[name].max() < best["random"].min(), best  # every seed beats random's best seed
        assert np.median(best[name]) < 0.25 * np.median(best["random"]), best


def test_bad_options():
    with pytest.raises(ValueError, match="sigma0"):
        optimizers.make("cma-ipop", dim=2, bounds=(0, 1), sigma0=2.0)
    with pytest.raises(ValueError, match="no bipop option"):
        optimizers.make("cma-ipop", dim=2, bounds=(0, 1), bipop=1.0)
    with pytest.raises(ValueError, match="needs bipop > 0"):
        optimizers.make("cma-bipop", dim=2, bounds=(0, 1), bipop=0)
    with pytest.raises(ValueError, match="incpopsize"):
        optimizers.make("cma-bipop", dim=2, bounds=(0, 1), incpopsize=1.5)
    with pytest.raises(ValueError, match="max_restarts"):
        optimizers.make("cma-ipop", dim=2, bounds=(0, 1), max_restarts=-1)
    with pytest.raises(ValueError, match=r"may not set \['popsize'\]"):
        optimizers.make("cma-ipop", dim=2, bounds=(0, 1), cma_options={"popsize": 3})
