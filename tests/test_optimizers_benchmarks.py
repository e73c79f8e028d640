"""Known results on 16-D sphere, Rosenbrock, Rastrigin and Ackley, population 20."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import rosen

import optimizers
from optimizers.functions import BENCHMARKS, ackley, rastrigin, rosenbrock, sphere


def test_functions_against_references():
    rng = np.random.default_rng(0)
    X = rng.uniform(-5, 5, size=(7, 16))
    np.testing.assert_allclose(rosenbrock(X), [rosen(x) for x in X], rtol=1e-12)
    np.testing.assert_allclose(sphere(X), [x @ x for x in X], rtol=1e-12)
    # at integers cos(2 pi x) = 1, so Rastrigin is sum x^2: [1, 2] -> 20 + 1 + 4 - 20 = 5
    assert rastrigin(np.array([[1.0, 2.0]]))[0] == pytest.approx(5.0, abs=1e-12)
    # Ackley at x = 1: -20 exp(-0.2) - e + 20 + e = 20 (1 - exp(-0.2)) = 3.6253849384...
    assert ackley(np.ones((1, 16)))[0] == pytest.approx(20 * (1 - np.exp(-0.2)), abs=1e-12)
    for name, (f, (lo, hi), x_opt) in BENCHMARKS.items():
        assert f(np.full((1, 16), x_opt))[0] == pytest.approx(0.0, abs=1e-12), name
        assert np.all(f(rng.uniform(lo, hi, size=(100, 16))) > 0), name
    with pytest.raises(ValueError, match=r"shape \(B, D\)"):
        sphere(np.zeros(16))


def run(name, fn, seed, budget):
    f, bounds, _ = BENCHMARKS[fn]
    opt = optimizers.make(name, dim=16, bounds=bounds, popsize=20, seed=seed)
    return optimizers.minimize(f, opt, budget=budget).f_best


def test_pso_c_drives_sphere_below_1e8_within_8000_evaluations():
    f_best = np.array([run("pso-c", "sphere", seed, 8000) for seed in range(10)])
    assert np.sum(f_best < 1e-8) >= 8, f_best  # "most of 10 seeds"; observed: all 10
    assert np.median(f_best) < 1e-9, f_best    # observed median ~2e-11


@pytest.mark.parametrize("fn", list(BENCHMARKS))
def test_every_optimiser_beats_random_search_at_equal_budget(fn):
    """pso-w, pso-c, pso-wc and cma beat random search seed by seed on all four functions
    (2000 evaluations); the standard PSO is left out: see test_standard_pso_diverges."""
    seeds = range(5)
    rnd = np.array([run("random", fn, s, 2000) for s in seeds])
    for name in ("pso-w", "pso-c", "pso-wc", "cma"):
        f_best = np.array([run(name, fn, s, 2000) for s in seeds])
        assert np.all(f_best < rnd), (name, f_best, rnd)
        if fn == "sphere":
            assert np.median(f_best) < 0.1 * np.median(rnd), (name, f_best, rnd)
