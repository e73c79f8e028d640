"""A tiny comparison (2 optimisers x 2 seeds) in two local worker processes: every promised file,
summary numbers equal to the raw data, the significance test equal to scipy's on the raw data."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy.stats import mannwhitneyu

from nurbs_env.study import compare
from nurbs_env.study.executors import LocalExecutor

from study_helpers import SMALL, assert_redrawn_figures_readable, check_png, num, read_csv

OPTIMIZERS = ("pso-wc", "random")
SEEDS, BUDGET, POPSIZE = 2, 30, 10


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    out = tmp_path_factory.mktemp("compare") / "study"
    outcome = compare.compare(out, optimizers=OPTIMIZERS, scenario="paper-free", seeds=SEEDS, budget=BUDGET,
                              popsize=POPSIZE, scenario_overrides=SMALL, executor=LocalExecutor(2))
    return out, outcome


def test_every_promised_file_is_written(study):
    out, outcome = study
    assert outcome.complete and len(outcome.executed) == len(OPTIMIZERS) * SEEDS and not outcome.failed
    for name in ("study.json", "results.csv", "history.csv", "summary.csv", "summary.md", "best_weights.json",
                 "report.md"):
        assert (out / name).is_file() and (out / name).stat().st_size > 50, name
    for name in ("best_vs_evaluations.png", "final_fitness.png"):
        check_png(out / "figures" / name)
    report = (out / "report.md").read_text()
    assert "figures/best_vs_evaluations.png" in report and "figures/final_fitness.png" in report


def test_results_table_has_one_row_per_run(study):
    out, _ = study
    rows = read_csv(out / "results.csv")
    assert sorted((r["optimizer"], int(r["seed"])) for r in rows) == sorted(
        (o, s) for o in OPTIMIZERS for s in range(SEEDS))
    for r in rows:
        rec = json.loads((out / "runs" / f"{r['key']}.json").read_text())
        assert r["scenario"] == "paper-free" and int(r["budget"]) == BUDGET
        assert num(r["best_fitness"]) == rec["best_fitness"] and num(r["wall_time_s"]) == rec["wall_time"]
        for term in ("time", "joint_distance", "cartesian_distance", "obstacle", "singularity"):
            assert num(r[term]) == rec["terms"][term]
        assert r["success"] == str(rec["collision_free"] and rec["ik_success"])
        assert int(r["evaluations"]) == BUDGET


def test_summary_equals_the_raw_data(study):
    out, _ = study
    results = read_csv(out / "results.csv")
    history = read_csv(out / "history.csv")
    summary = {r["optimizer"]: r for r in read_csv(out / "summary.csv")}
    fit = {o: [num(r["best_fitness"]) for r in results if r["optimizer"] == o] for o in OPTIMIZERS}
    target = float(np.median(fit["pso-wc"]))  # the default target: PSO-WC's median final fitness
    for o in OPTIMIZERS:
        row = summary[o]
        q1, med, q3 = np.percentile(fit[o], [25, 50, 75])
        assert (num(row["median_fitness"]), num(row["q1_fitness"]), num(row["q3_fitness"])) == (med, q1, q3)
        assert num(row["target_fitness"]) == target
        success = [r["success"] == "True" for r in results if r["optimizer"] == o]
        assert num(row["success_rate"]) == np.mean(success)
        reach = []
        for seed in range(SEEDS):
            h = [r for r in history if r["optimizer"] == o and int(r["seed"]) == seed]
            hit = [int(r["evaluations"]) for r in h if num(r["best_fitness"]) >= target]
            reach.append(min(hit) if hit else math.inf)
        reached = [x for x in reach if math.isfinite(x)]
        assert num(row["reached_target_rate"]) == len(reached) / SEEDS
        assert (num(row["median_evaluations_to_target"]) == np.median(reached)) if reached else \
            math.isnan(num(row["median_evaluations_to_target"]))
    p = mannwhitneyu(fit["random"], fit["pso-wc"], alternative="two-sided").pvalue
    assert num(summary["random"]["mannwhitney_p_vs_pso-wc"]) == pytest.approx(p, rel=1e-12)
    assert math.isnan(num(summary["pso-wc"]["mannwhitney_p_vs_pso-wc"]))


def test_compare_validates_its_configuration(tmp_path):
    with pytest.raises(ValueError, match="Did you mean 'pso-wc'"):
        compare.compare_config(optimizers=["pso-wcc"])
    with pytest.raises(ValueError, match=r"budget must be an integer in \[20, 100,000,000\]"):
        compare.compare_config(optimizers=["random"], budget=10)
    with pytest.raises(ValueError, match="not compared"):
        compare.compare_config(optimizers=["random"], options={"cma": {"sigma0": 0.3}})


def test_seeds_seed_popsize_and_budget_are_bounded_before_any_run_is_listed(monkeypatch):
    from nurbs_env.study import reproduce
    from nurbs_env.study.runs import MAX_SEED, MAX_SEEDS, RunSpec

    assert compare.compare_config(optimizers=["random"], seeds=MAX_SEEDS)["seeds"] == 1_000
    with pytest.raises(ValueError, match=r"^seeds must be an integer in \[1, 1,000\] \(each is a full run.*\); "
                                         r"got 100000000$"):
        compare.compare_config(optimizers=["random"], seeds=100_000_000)
    assert compare.compare_config(optimizers=["random"], seeds=5, seed=MAX_SEED - 4)["seed"] == 2**32 - 5
    with pytest.raises(ValueError, match=r"^seed must be an integer in \[0, 4,294,967,291\] \(the last seed, "
                                         r"seed \+ seeds - 1, at most 4,294,967,295\); got 4294967292$"):
        compare.compare_config(optimizers=["random"], seeds=5, seed=MAX_SEED - 3)
    with pytest.raises(ValueError, match=r"^popsize must be an integer in \[2, 10,000\] .*; got 1000000000$"):
        compare.compare_config(optimizers=["random"], popsize=10**9, budget=2 * 10**9)
    assert compare.compare_config(optimizers=["random"], budget=10**8)["budget"] == 10**8
    with pytest.raises(ValueError, match=r"^budget must be an integer in \[20, 100,000,000\] .*; got 100000001$"):
        compare.compare_config(optimizers=["random"], budget=10**8 + 1)
    # the run count is checked before a suite's random members are generated
    many = ["pso", "pso-w", "pso-c", "pso-wc", "cma", "cma-ipop", "cma-bipop", "random"]
    with pytest.raises(ValueError, match=r"^seeds x optimizers x scenarios must be at most 100,000 runs .*; "
                                         r"got 1000 x 8 x 14 = 112,000$"):
        compare.compare_config(optimizers=many, seeds=1000, suite="standard-v1")
    monkeypatch.setattr(compare, "MAX_RUNS", 4)
    assert compare.compare_config(optimizers=["random", "cma"], seeds=2)["seeds"] == 2
    with pytest.raises(ValueError, match=r"at most 4 runs .*; got 3 x 2 x 1 = 6$"):
        compare.compare_config(optimizers=["random", "cma"], seeds=3)
    # a run of a study, and the paper protocol's configuration
    spec = dict(label="random", optimizer="random", scenario="paper-free", budget=20, popsize=10)
    assert RunSpec(seed=MAX_SEED, **spec).seed == MAX_SEED
    with pytest.raises(ValueError, match=r"^seed must be an integer in \[0, 4,294,967,295\] .*; got 4294967296$"):
        RunSpec(seed=MAX_SEED + 1, **spec)
    assert reproduce.reproduce_config(runs=MAX_SEEDS, popsize=20, iterations=5_000_000)["runs"] == 1_000
    with pytest.raises(ValueError, match=r"^iterations must be an integer in \[1, 5,000,000\] .*; got 5000001$"):
        reproduce.reproduce_config(popsize=20, iterations=5_000_001)
    with pytest.raises(ValueError, match=r"^runs must be an integer in \[1, 1,000\] .*; got 1001$"):
        reproduce.reproduce_config(runs=1001)


def test_every_figure_is_readable(study, tmp_path, monkeypatch):
    """Redrawn from the stored runs, no figure has a text outside it or two texts overlapping."""
    assert_redrawn_figures_readable(study[0], tmp_path, monkeypatch)
