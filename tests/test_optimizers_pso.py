"""PSO (paper Section 2.3, Eqs. 8-12): hand-computed updates, schedules, switching, bounds."""

from __future__ import annotations

import numpy as np
import pytest

import optimizers
from optimizers.functions import sphere
from optimizers.pso import PRESETS, Swarm, SwarmConfig, apply_bounds, constriction_factor

CHI = 0.7298437881283576  # Eq. 12 at phi = 4.1: 2 / |2 - 4.1 - sqrt(0.41)| = 2 / 2.7403124237


class FixedDraws(np.random.Generator):
    """A Generator whose ``random(size)`` returns the given arrays in order (shape-checked)."""

    def __init__(self, *draws):
        super().__init__(np.random.PCG64(0))
        self.draws = [np.asarray(d, dtype=np.float64) for d in draws]

    def random(self, size=None, dtype=np.float64, out=None):
        a = self.draws.pop(0)
        assert a.shape == tuple(np.atleast_1d(size)), (a.shape, size)
        return a.copy()


# Two particles in [0, 10]^2 (v_max = x_max = 10):
#   x0 = 10 U_x = [[1, 2], [5, 9]],  v0 = 10 (2 U_v - 1) = [[1, -1], [0, 2]]
#   tell f = [3, 1]  -> p = x0, g = particle 2 = [5, 9]
#   step 1 draws phi1, phi2; tell f = [5, 0.5] -> p1 stays [1, 2], p2 = g = [5, 10]
#   step 2 draws phi1, phi2.
U_X = [[0.1, 0.2], [0.5, 0.9]]
U_V = [[0.55, 0.45], [0.5, 0.6]]
PHI_1 = [[[0.5, 0.25], [0.1, 0.2]], [[0.2, 0.4], [0.3, 0.6]]]
PHI_2 = [[[0.4, 0.1], [0.7, 0.3]], [[0.5, 0.2], [0.9, 0.8]]]


def two_particle_run(name, **config):
    opt = optimizers.make(name, dim=2, bounds=(0.0, 10.0), popsize=2,
                          seed=FixedDraws(U_X, U_V, PHI_1, PHI_2), iterations=5, **config)
    x0 = opt.ask()
    opt.tell(x0, [3.0, 1.0])
    x1, v1 = opt.ask(), opt.velocities.copy()
    opt.tell(x1, [5.0, 0.5])
    x2, v2 = opt.ask(), opt.velocities.copy()
    return opt, x0, (x1, v1), (x2, v2)


# Hand computation, step 1: p - x = 0 for both; g - x = [4, 7] and [0, 0].
#   particle 2: v = w v0 = [0, 2w], x = [5, 9 + 2w] > 10 -> x = [5, 10], v = [0, 0] (Eq. 9)
# Step 2 (p1 = [1, 2], g = [5, 10]); particle 2 sits on p = g with v = 0 and stays.
EXPECTED = {
    # Eq. 8, c1 = c2 = 2. Step 1: v = [1, -1] + 2 [0.2, 0.4] [4, 7] = [2.6, 4.6], x = [3.6, 6.6]
    # Step 2: v = [2.6, 4.6] + 2 [0.4, 0.1] [-2.6, -4.6] + 2 [0.5, 0.2] [1.4, 3.4]
    #           = [2.6 - 2.08 + 1.4, 4.6 - 0.92 + 1.36] = [1.92, 5.04]; x = [5.52, 11.64 -> 10]
    "pso": (
        ([[3.6, 6.6], [5.0, 10.0]], [[2.6, 4.6], [0.0, 0.0]]),
        ([[5.52, 10.0], [5.0, 10.0]], [[1.92, 0.0], [0.0, 0.0]]),
    ),
    # Eq. 10, c1 = 0.9, c2 = 3, T = 5 -> w(1) = 0.9 - 0.5/4 = 0.775, w(2) = 0.65.
    # Step 1: v = 0.775 [1, -1] + 3 [0.2, 0.4] [4, 7] = [3.175, 7.625]; x = [4.175, 9.625]
    # Step 2: v = 0.65 [3.175, 7.625] + 0.9 [0.4, 0.1] [-3.175, -7.625] + 3 [0.5, 0.2] [0.825, 0.375]
    #           = [2.06375 - 1.143 + 1.2375, 4.95625 - 0.68625 + 0.225] = [2.15825, 4.495]
    #         x = [6.33325, 14.12 -> 10]
    "pso-w": (
        ([[4.175, 9.625], [5.0, 10.0]], [[3.175, 7.625], [0.0, 0.0]]),
        ([[6.33325, 10.0], [5.0, 10.0]], [[2.15825, 0.0], [0.0, 0.0]]),
    ),
    # Eqs. 11-12, c1 = c2 = 2.05, chi = 0.72984378813.
    # Step 1: v = chi ([1, -1] + 2.05 [0.2, 0.4] [4, 7]) = chi [2.64, 4.74]
    #           = [1.92678760066, 3.45945955573]; x = [2.92678760066, 5.45945955573]
    # Step 2: c1 phi1 (p - x) = [0.82 (-1.92678760066), 0.205 (-3.45945955573)]
    #                         = [-1.57996583254, -0.70918920892]
    #         c2 phi2 (g - x) = [1.025 (2.07321239934), 0.41 (4.54054044427)]
    #                         = [2.12504270932, 1.86162158215]
    #         v = chi [2.47186447744, 4.61189192896] = [1.80407493396, 3.36596067587]
    #         x = [4.73086253462, 8.82542023160]
    "pso-c": (
        ([[2.92678760066, 5.45945955573], [5.0, 10.0]], [[1.92678760066, 3.45945955573], [0.0, 0.0]]),
        ([[4.73086253462, 8.82542023160], [5.0, 10.0]], [[1.80407493396, 3.36596067587], [0.0, 0.0]]),
    ),
    # PSO-WC with switch_value = 0.7: after tell 1 f_best = 1 > 0.7 (step 1 is PSO-C's), after
    # tell 2 f_best = 0.5 <= 0.7 -> switch; step 2 is Eq. 10 with c1 = c2 = 2.05, w(2) = 0.65:
    #         v = 0.65 [1.92678760066, 3.45945955573] + [-1.57996583254 + 2.12504270932,
    #             -0.70918920892 + 1.86162158215] = [1.25241194043 + 0.54507687678,
    #             2.24864871122 + 1.15243237323] = [1.79748881721, 3.40108108445]
    #         x = [4.72427641787, 8.86054064018]
    "pso-wc": (
        ([[2.92678760066, 5.45945955573], [5.0, 10.0]], [[1.92678760066, 3.45945955573], [0.0, 0.0]]),
        ([[4.72427641787, 8.86054064018], [5.0, 10.0]], [[1.79748881721, 3.40108108445], [0.0, 0.0]]),
    ),
}


@pytest.mark.parametrize("name", list(EXPECTED))
def test_two_particle_update_matches_hand_computation(name):
    config = {"switch_value": 0.7} if name == "pso-wc" else {}
    opt, x0, step1, step2 = two_particle_run(name, **config)
    np.testing.assert_allclose(x0, [[1.0, 2.0], [5.0, 9.0]], rtol=0, atol=1e-12)
    for (x, v), (x_exp, v_exp) in zip((step1, step2), EXPECTED[name]):
        np.testing.assert_allclose(x, x_exp, rtol=1e-10, atol=1e-10)
        np.testing.assert_allclose(v, v_exp, rtol=1e-10, atol=1e-10)
    if name == "pso-wc":
        assert opt.switch_iteration == 2 and opt.rule == "inertia"
        assert opt.events == {"switch": 2}


def test_constriction_factor_eq12():
    assert constriction_factor(4.1) == pytest.approx(CHI, abs=1e-15)
    assert PRESETS["pso-c"].chi == pytest.approx(0.7298, abs=1e-4)
    with pytest.raises(ValueError, match="phi"):
        constriction_factor(4.0)
    with pytest.raises(ValueError, match="phi"):
        optimizers.make("pso-c", dim=2, bounds=(0, 1), c1=1.0, c2=1.0)


def test_presets_carry_the_papers_parameters():
    assert (PRESETS["pso-w"].rule, PRESETS["pso-w"].c1, PRESETS["pso-w"].c2) == ("inertia", 0.9, 3.0)
    assert (PRESETS["pso-w"].w_start, PRESETS["pso-w"].w_end) == (0.9, 0.4)
    assert (PRESETS["pso-c"].rule, PRESETS["pso-c"].c1, PRESETS["pso-c"].c2) == ("constriction", 2.05, 2.05)
    wc = PRESETS["pso-wc"]
    assert (wc.rule, wc.switch_to, wc.c1, wc.c2) == ("constriction", "inertia", 2.05, 2.05)
    assert wc.switch_threshold == pytest.approx(9.0)  # fitness 1/(1+f) = 0.1  <=>  f = 9
    assert PRESETS["pso"].rule == "standard"


def test_pso_w_inertia_follows_its_schedule():
    opt = optimizers.make("pso-w", dim=3, bounds=(-1, 1), popsize=5, seed=0)
    ws = []
    res = optimizers.minimize(sphere, opt, budget=55, callbacks=[lambda s: ws.append(s.info["w"])])
    # budget 55 / popsize 5 = 11 iterations -> 10 updates, w(t) = 0.9 - 0.5 t / 10
    assert res.iterations == 11 and opt.horizon == 11
    assert ws[0] is None  # population 0: no update
    np.testing.assert_allclose(ws[1:], 0.9 - 0.05 * np.arange(1, 11), rtol=0, atol=1e-12)
    assert ws[-1] == pytest.approx(0.4)
    # explicit horizon wins, then stop() ends the run; unplanned default is the paper's 40
    opt = optimizers.make("pso-w", dim=3, bounds=(-1, 1), popsize=5, seed=0, iterations=4)
    res = optimizers.minimize(sphere, opt, budget=1000)
    assert res.iterations == 4 and res.stop == {"iterations": 4} and opt.w == pytest.approx(0.4)
    assert optimizers.make("pso-w", dim=3, bounds=(-1, 1), seed=0).horizon == 40
    assert opt.inertia(100) == pytest.approx(0.4)  # held at w_end beyond the horizon


def test_pso_wc_switches_exactly_when_the_fitness_trigger_fires():
    opt = optimizers.make("pso-wc", dim=16, bounds=(-5.12, 5.12), popsize=20, seed=3)
    log = []
    res = optimizers.minimize(sphere, opt, budget=2000, callbacks=[
        lambda s: log.append((s.iteration, s.f_best, s.info["rule"], s.info["w"]))])
    it, f_best, rule, w = map(np.array, zip(*log))
    fired = np.flatnonzero(f_best <= 9.0)  # fitness 1/(1+f) >= 0.1
    assert fired.size and fired[0] > 0  # the test is only meaningful if it switches mid-run
    t_s = int(it[fired[0]])
    assert res.history.events == {"switch": t_s} and res.info["switch_iteration"] == t_s
    assert all(r == "constriction" for r in rule[: t_s - 1]) and all(r == "inertia" for r in rule[t_s - 1:])
    # constriction updates have w = 1; afterwards w(t) = 0.9 - 0.5 t / (T - 1), T = 100
    assert np.all(w[1:t_s] == 1.0)
    t = np.arange(t_s, 100)
    np.testing.assert_allclose(w[t_s:].astype(float), 0.9 - 0.5 * t / 99, atol=1e-12)
    assert w[t_s] < 0.9 and w[-1] == pytest.approx(0.4)


def test_pso_wc_iteration_and_stagnation_triggers():
    opt = optimizers.make("pso-wc", dim=4, bounds=(-1, 1), popsize=4, seed=0,
                          switch_fitness=None, switch_iteration=6)
    res = optimizers.minimize(sphere, opt, budget=40)
    assert res.history.events == {"switch": 6}
    # a flat objective never improves after iteration 1: switch after 3 stagnant iterations
    opt = optimizers.make("pso-wc", dim=4, bounds=(-1, 1), popsize=4, seed=0,
                          switch_fitness=None, switch_stagnation=3)
    res = optimizers.minimize(lambda X: np.ones(len(X)), opt, budget=40)
    assert res.history.events == {"switch": 4}
    # the value trigger of an unreachable threshold never fires
    opt = optimizers.make("pso-wc", dim=4, bounds=(-1, 1), popsize=4, seed=0, switch_value=-1.0)
    assert optimizers.minimize(sphere, opt, budget=40).history.events == {}


def test_boundary_rule_zeroes_exactly_the_clamped_components():
    rng = np.random.default_rng(0)
    lower, upper = np.array([-1.0, 0.0, 2.0]), np.array([1.0, 5.0, 3.0])
    x = rng.uniform(-3, 6, size=(50, 3))
    v = rng.normal(size=(50, 3))
    xn, vn = apply_bounds(x, v, lower, upper)
    out = (x < lower) | (x > upper)
    assert out.any() and (~out).any()
    np.testing.assert_array_equal(vn[out], 0.0)
    np.testing.assert_array_equal(vn[~out], v[~out])
    np.testing.assert_array_equal(xn[~out], x[~out])
    np.testing.assert_array_equal(xn, np.where(x < lower, lower, np.where(x > upper, upper, x)))
    # in a running swarm: a coordinate inside moved by exactly its velocity; one on a bound was
    # either clamped there (velocity zeroed) or landed on it exactly (allowed: not outside)
    opt = optimizers.make("pso", dim=8, bounds=(-5.12, 5.12), popsize=20, seed=1)
    X_prev = opt.ask()
    opt.tell(X_prev, sphere(X_prev))
    n_clamped = 0
    for _ in range(30):
        X = opt.ask()
        V = opt.velocities
        on_bound = (X == -5.12) | (X == 5.12)
        moved = X == X_prev + V
        assert np.all(moved[~on_bound])
        clamped = on_bound & ~moved
        np.testing.assert_array_equal(V[clamped], 0.0)
        n_clamped += clamped.sum()
        opt.tell(X, sphere(X))
        X_prev = X
    assert n_clamped > 50


def test_velocity_clamp_and_default_v_max():
    opt = optimizers.make("pso", dim=3, bounds=([1, -4, -3], [10, 4, 0]), seed=0)
    np.testing.assert_array_equal(opt.v_max, [10, 4, 3])  # |x_max|, or the range where x_max = 0
    for _ in range(20):
        X = opt.ask()
        assert np.all(np.abs(opt.velocities) <= opt.v_max)
        assert np.all((X >= opt.lower) & (X <= opt.upper))
        opt.tell(X, sphere(X))
    with pytest.raises(ValueError, match="v_max"):
        optimizers.make("pso", dim=3, bounds=(0, 1), v_max=[1, 2])


def test_ring_topology_uses_the_best_of_each_neighbourhood():
    # standard rule, phi1 = 0, phi2 = 1, v0 = 0:  x1 = x0 + 2 (g_i - x0)
    P = 5
    x0 = np.array([[1.0], [2.0], [3.0], [4.0], [5.0]])
    draws = FixedDraws(x0 / 10, np.full((P, 1), 0.5), np.stack([np.zeros((P, 1)), np.ones((P, 1))]))
    opt = Swarm(1, (0.0, 10.0), P, draws, config=SwarmConfig(rule="standard", c1=2, c2=2,
                                                                topology="ring", v_max=100.0))
    X = opt.ask()
    opt.tell(X, [5.0, 1.0, 4.0, 3.0, 2.0])
    # neighbourhoods {4,0,1}, {0,1,2}, {1,2,3}, {2,3,4}, {3,4,0} -> best particles 1, 1, 1, 4, 4
    g = np.array([2.0, 2.0, 2.0, 5.0, 5.0])
    np.testing.assert_allclose(opt.ask()[:, 0], np.clip(x0[:, 0] + 2 * (g - x0[:, 0]), 0, 10))


def test_standard_pso_diverges():
    """Eq. 8 without inertia or constriction: the swarm explodes instead of contracting."""
    spread, f0, f_end, pso_c_ratio = [], [], [], []
    for seed in range(5):
        opt = optimizers.make("pso", dim=16, bounds=(-5.12, 5.12), popsize=20, seed=seed)
        speed = []
        h = optimizers.minimize(sphere, opt, budget=8000, callbacks=[
            lambda s: speed.append(np.abs(opt.velocities).mean())]).history
        # velocities grow instead of decaying; the population never contracts
        assert np.mean(speed[-100:]) > speed[0]
        assert h.f_median[-100:].mean() > 0.5 * h.f_median[0]
        c = optimizers.minimize(sphere, optimizers.make("pso-c", dim=16, bounds=(-5.12, 5.12),
                                                        popsize=20, seed=seed), budget=8000).history
        assert c.f_median[-1] < 1e-6 * c.f_median[0]
    # without the v_max clamp of Section 3.3 the explosion piles the swarm on the bounds:
    # the population gets worse than the uniform random start, and the best loses to random search
    pso, rnd = [], []
    for seed in range(7):
        opt = optimizers.make("pso", dim=16, bounds=(-5.12, 5.12), popsize=20, seed=seed, v_max=np.inf)
        r = optimizers.minimize(sphere, opt, budget=8000)
        assert r.history.f_median[-100:].mean() > r.history.f_median[0]
        pso.append(r.f_best)
        rnd.append(optimizers.minimize(sphere, optimizers.make("random", dim=16, bounds=(-5.12, 5.12),
                                                               popsize=20, seed=seed), budget=8000).f_best)
    assert np.median(pso) > np.median(rnd)


def test_swarm_config_validation():
    with pytest.raises(ValueError, match="rule"):
        SwarmConfig(rule="momentum")
    with pytest.raises(ValueError, match="topology"):
        optimizers.make("pso-c", dim=2, bounds=(0, 1), topology="star")
    with pytest.raises(ValueError, match="unknown option"):
        optimizers.make("pso-c", dim=2, bounds=(0, 1), inertia=0.5)
    with pytest.raises(ValueError, match="switch_fitness"):
        optimizers.make("pso-wc", dim=2, bounds=(0, 1), switch_fitness=2.0)
    with pytest.raises(ValueError, match="iterations"):
        optimizers.make("pso-wc", dim=2, bounds=(0, 1), iterations=0)
