"""Measured difficulty and the calibrated suites: the measure against a direct count, the stored
selection reproduced by the documented rule, the -v2 order on its own measure (stored values and a
re-measure of two members), the dimensions, and -v1 suites unchanged."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from nurbs_env import scenarios
from nurbs_env.objective_version import OBJECTIVE_VERSION
from nurbs_env.problem import PathProblem
from nurbs_env.scenarios import difficulty as D
from nurbs_env.scenarios import suite as S


def stored() -> dict:
    return D.load_difficulty()


def test_the_measure_equals_a_direct_count_and_random_search_blocks():
    d = D.measure("paper-free", samples=600, seed=3, block=100, reference=13.7)
    problem = PathProblem("paper-free")
    lower, upper = problem.bounds
    rng = np.random.default_rng(3)
    w = rng.uniform(np.asarray(lower), np.asarray(upper), (600, problem.dim))
    costs, ok = [], []
    for i in range(6):  # independent: one block at a time
        r = problem.evaluate(w[100 * i:100 * (i + 1)])
        ok.append(((r.collisions == 0) & r.ik_converged).numpy())
        costs.append(r.cost.numpy())
    ok_all = np.concatenate(ok)
    assert d.feasible == int(ok_all.sum()) and d.feasible_share == ok_all.mean() and d.dim == 16 and d.n_via == 7
    assert d.random_success == pytest.approx(1 - (1 - ok_all.mean()) ** 100, rel=1e-12)
    best = sorted(min((c for c, k in zip(cb, kb) if k), default=math.inf) for cb, kb in zip(costs, ok))
    assert d.random_gap == pytest.approx(np.median([(b - 13.7) / 13.7 for b in best]), rel=1e-12)
    bound = 1 / float(problem.fitness_bound()) - 1
    assert d.bound_gap == pytest.approx(np.median([(b - bound) / bound for b in best]), rel=1e-12)
    assert D.measure("paper-free", samples=600, seed=3, block=100, reference=13.7) == d  # seeded
    with pytest.raises(ValueError, match=r"samples must be a multiple of block \(100\); got 650"):
        D.measure("paper-free", samples=650, block=100)
    with pytest.raises(ValueError, match=r"samples must be an integer >= 1; got 0"):
        D.measure("paper-free", samples=0)


def test_a_harder_scenario_measures_harder():
    free, blocked = D.measure("paper-free", samples=1000), D.measure("paper-obstacle", samples=1000)
    assert free.feasible_share > 10 * blocked.feasible_share and free.random_success > blocked.random_success


def test_the_selection_rule_on_a_made_up_pool():
    pool = [{"setting": st, "n_via": k, "seed": sd, "feasible": 1, "feasible_share": share}
            for st, k, sd, share in [("free", 5, 1, 0.99), ("easy", 5, 1, 0.3), ("hard", 5, 2, 0.01),
                                     ("easy", 7, 1, 0.2), ("medium", 7, 1, 0.05), ("medium", 7, 2, 0.05)]]
    pool.append({"setting": "hard", "n_via": 7, "seed": 3, "feasible": 0, "feasible_share": 0.0})
    pool.append({"setting": "hard", "n_via": 7, "seed": 4, "error": "could not place"})
    chosen = D.select_members(pool, targets=[0.9, 0.25, 0.04, 0.001], n_via=[5, 7, 7, 5])
    # 0.9 -> free-5; 0.25 -> easy-7; 0.04 -> medium-7 seed 1 (tie: lower seed); 0.001 -> hard-5; by share
    assert chosen == [("free", 5, 1), ("easy", 7, 1), ("medium", 7, 1), ("hard", 5, 2)]
    with pytest.raises(ValueError, match="no measured candidate with 14 via points"):
        D.select_members(pool, targets=[0.5], n_via=[14])


def test_the_stored_selection_is_the_rule_applied_to_the_stored_pool_and_the_suite_holds_it():
    data = stored()
    assert data["objective_version"] == OBJECTIVE_VERSION and data["measure"] == D.MEASURE
    assert data["pool"]["spec"] == D.POOL
    candidates = data["pool"]["candidates"]
    assert len(candidates) == len(D.POOL["settings"]) * len(D.POOL["n_via"]) * len(D.POOL["seeds"])
    sel = data["selections"]["small-v2"]
    assert sel["targets"] == pytest.approx(D.SELECTIONS["small-v2"]["targets"], rel=1e-15)
    members = D.select_members(candidates, **D.SELECTIONS["small-v2"])
    assert [tuple(m) for m in sel["members"]] == members == list(S.SMALL_V2_MEMBERS)
    assert S.get("small-v2").generated == S.SMALL_V2_MEMBERS


def test_small_v2_is_ordered_easy_to_hard_and_spans_the_dimensions():
    spec = S.get("small-v2")
    measured = stored()["members"]
    shares = [measured[name]["feasible_share"] for name in spec.members]
    assert all(a > b for a, b in zip(shares, shares[1:])), shares  # strictly easier to harder
    assert shares[0] > 0.5 and shares[-1] < 0.01  # from easy to hard
    n_via = sorted(k for _, k, _ in spec.generated)
    assert n_via == [5, 5, 7, 7, 10, 10, 14, 14]
    for name in spec.members:
        assert measured[name]["dim"] == 2 * measured[name]["n_via"] + 2  # 12, 16, 22, 30 weights
    pool = {(c["setting"], c["n_via"], c["seed"]): c for c in stored()["pool"]["candidates"]}
    for g in spec.generated:  # the members' measures are the pool's (the same draws)
        assert measured[S.generated_name(*g)]["feasible"] == pool[g]["feasible"]


@pytest.mark.parametrize("index", [0, 5])  # cheap to generate: an easy and a hard member
def test_a_member_measures_again_what_is_stored(index):
    setting, n_via, seed = S.SMALL_V2_MEMBERS[index]
    scn = S.generated_member(setting, n_via, seed)
    again = D.measure(scn)
    want = D.Difficulty.from_dict(stored()["members"][scn.name])
    assert again.content_hash == want.content_hash and again.feasible == want.feasible
    assert again.feasible_share == want.feasible_share and again.bound_gap == want.bound_gap
    assert len(scn.via_joints) == n_via and PathProblem(scn).dim == 2 * n_via + 2


def test_v1_suites_keep_their_members():
    assert S.get("small-v1").members == ("paper-free", "paper-obstacle", "random-easy-1", "random-medium-1",
                                         "random-hard-1")
    assert S.get("small-v1").generated == () and S.get("standard-v1").generated == ()
    # the same generator call as before the -v2 suites: random_member is random_scenario with the level's count
    from nurbs_env.robots import kr15

    a = S.random_member("easy", 1)
    b = scenarios.random_scenario(1, kr15(), n_obstacles=0, name="random-easy-1")
    assert scenarios.to_toml(a) == scenarios.to_toml(b)


def test_a_stale_file_is_refused_in_one_line(tmp_path):
    data = json.loads(D.DIFFICULTY_FILE.read_text())
    data["objective_version"] = OBJECTIVE_VERSION + 1
    path = tmp_path / "difficulty.json"
    path.write_text(json.dumps(data))
    with pytest.raises(ValueError, match=r"objective version .*remeasure them with `nurbs-env difficulty") as e:
        D.load_difficulty(path)
    assert "\n" not in str(e.value)


def test_the_command_measures_any_scenario(capsys):
    from nurbs_env.cli import main

    assert main(["difficulty", "paper-obstacle"]) == 0
    out = capsys.readouterr().out
    assert "paper-obstacle: 7 via points (16 weights), feasible share " in out and "time: " in out
    assert main(["difficulty"]) == 2
    assert "name scenarios, --suite SUITE or --select SUITE" in capsys.readouterr().err
