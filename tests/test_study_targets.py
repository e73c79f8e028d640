"""Fixed-target analysis relative to the reference: the targets, a run reaching the reference counts at
every target, infeasible runs reach none and are counted apart, the ECDF area, and the fallback to the
bound targets where a run has no reference."""

from __future__ import annotations

import math

import numpy as np
import pytest

from nurbs_env.scenarios.reference_values import Reference
from nurbs_env.study import anytime as A

F_REF = 20.0
REFS = {"s": Reference("s", F_REF, np.ones(16), "h" * 64, "", "test")}


class Data:
    """The part of :class:`~nurbs_env.study.results.StudyData` that :func:`study_anytime` reads."""

    def __init__(self, records):
        self.records = records
        self.labels = sorted({r["spec"]["label"] for r in records})
        self.scenarios = ["s"]

    def runs(self, scenario, label):
        return [r for r in self.records if r["spec"]["label"] == label]


def record(label, seed, best_cost, *, feasible=True, overrides=None, evaluations=(10, 20, 40, 100)):
    return {"spec": {"label": label, "seed": seed, "scenario": "s.toml", "scenario_hash": "h" * 64,
                     "scenario_overrides": overrides or {}},
            "history": {"evaluations": list(evaluations), "best_cost": list(best_cost)},
            "evaluations": evaluations[-1], "fitness_bound": 1.0 / 11.0, "baseline_cost": 40.0,
            "collision_free": feasible, "ik_success": True}


def test_targets_are_relative_precisions_of_the_reference():
    t = A.reference_targets(F_REF)
    assert t.shape == (A.DEFAULT_TARGETS,) and np.all(np.diff(t) < 0)
    np.testing.assert_allclose((t - F_REF) / F_REF, 10.0 ** -np.linspace(1, 3, 21), rtol=1e-12)
    np.testing.assert_allclose(A.reference_targets(10.0, n=3), 10.0 * (1 + np.array([0.1, 0.01, 1e-3])))
    np.testing.assert_allclose(A.reference_targets(10.0, n=5, precisions=(1.0, 1e-4)),
                               10.0 * (1 + np.array([1, 0.1, 0.01, 1e-3, 1e-4])))
    with pytest.raises(ValueError, match="reference cost > 0"):
        A.reference_targets(0.0)
    st = A.scenario_targets([record("a", 0, [30, 25, 21, 20.5])], "s", references=REFS)
    assert st.kind == "reference" and st.reference == F_REF and st.basis == F_REF
    np.testing.assert_array_equal(st.costs, A.reference_targets(F_REF))
    assert st.relative_precision(np.array([22.0])) == pytest.approx(0.1)


def test_runs_with_overrides_or_no_reference_get_the_bound_targets():
    st = A.scenario_targets([record("a", 0, [30, 20, 20, 20], overrides={"n_samples": 30})], "s", references=REFS)
    assert st.kind == "bound" and st.reference is None
    np.testing.assert_array_equal(st.costs, A.cost_targets(40.0, 10.0))
    assert A.scenario_targets([record("a", 0, [30, 20, 20, 20])], "s", references={}).kind == "bound"


def test_a_run_reaching_the_reference_counts_at_every_target_and_infeasible_runs_at_none():
    reach = record("good", 0, [35.0, 30.0, 21.0, F_REF])         # the reference at 100 evaluations
    beyond = record("good", 1, [35.0, F_REF - 1.0, F_REF - 1, F_REF - 1])  # beats it at 20
    blocked = record("bad", 0, [35.0, 30.0, 21.0, F_REF], feasible=False)  # same costs, but infeasible
    half = record("bad", 1, [50.0, 45.0, 21.9, 21.9])          # only the first target (1.1 f_ref = 22)
    res = A.study_anytime(Data([reach, beyond, blocked, half]), references=REFS)
    assert res.targets["s"].kind == "reference"
    ert = {(r["optimizer"], r["target"]): r for r in res.ert}
    K = A.DEFAULT_TARGETS
    assert all(ert[("good", k)]["successes"] == 2 for k in range(K))  # both runs, every target
    assert [ert[("bad", k)]["successes"] for k in range(K)] == [1] + [0] * (K - 1)  # only `half`, only target 0
    final = {r["optimizer"]: r["fraction"] for r in res.ecdf if r["evaluations"] == 100}
    assert final == {"good": 1.0, "bad": 0.5 / K}
    areas = {r["optimizer"]: r for r in res.areas}
    assert areas["bad"]["infeasible"] == 1 and areas["good"]["infeasible"] == 0
    assert areas["good"]["area"] > areas["bad"]["area"] > 0
    # `reach` hits the tight targets at 100 (score 0), `beyond` at 20; the loose ones earlier
    rt = np.stack([A.runtimes(r["history"]["evaluations"], r["history"]["best_cost"], res.targets["s"].costs)
                   for r in (reach, beyond)])
    assert areas["good"]["area"] == pytest.approx(A.ecdf_area(rt, 100))
    # the infeasible run alone: no pair reached, area 0
    only = A.study_anytime(Data([blocked]), references=REFS)
    assert only.areas[0]["area"] == 0.0 and all(r["successes"] == 0 for r in only.ert)
    fb = [r for r in res.fixed_budget if r["optimizer"] == "good" and r["evaluations"] == 100][0]
    assert fb["median"] == pytest.approx(np.median([0.0, -1 / F_REF]))  # relative precision, not the cost


def test_ecdf_area_has_the_known_values():
    assert A.ecdf_area(np.array([[1.0, math.inf]]), 100) == 0.5     # at the first evaluation: 1; never: 0
    assert A.ecdf_area(np.array([10.0]), 100) == pytest.approx(0.5)  # halfway in log10
    assert A.ecdf_area(np.array([100.0, 200.0]), 100) == 0.0         # at or after the budget
    assert math.isnan(A.ecdf_area(np.zeros((0, 3)), 100))


def test_where_no_feasible_path_is_known_every_run_counts():
    refs = {"s": Reference("s", 400020.0, np.ones(16), "h" * 64, "", "test", feasible=False)}
    runs = [record("a", 0, [900000.0, 500000.0, 400020.0, 400020.0], feasible=False)]
    res = A.study_anytime(Data(runs), references=refs)
    assert not res.targets["s"].reference_feasible and res.areas[0]["infeasible"] == 0
    assert all(r["successes"] == 1 for r in res.ert)  # it reached the (infeasible) reference
