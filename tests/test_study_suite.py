"""Scenario suites: deterministic, resumable as one study (nothing done twice), and rank statistics
equal to scipy's and Demšar's tables on the same numbers."""

from __future__ import annotations

import json
import math
from collections import Counter

import numpy as np
import pytest
from scipy.stats import friedmanchisquare, rankdata, wilcoxon

from nurbs_env import cli
from nurbs_env.scenarios import suite as S
from nurbs_env.scenarios import to_toml
from nurbs_env.study import compare, ranking
from nurbs_env.study.executors import LocalExecutor
from nurbs_env.study.runner import run_study
from nurbs_env.study.runs import run_safely
from nurbs_env.study.store import StudyStore

from study_helpers import SMALL, assert_redrawn_figures_readable, check_png, num, read_csv

TINY = S.Suite("tiny-test-v1", "a paper scenario and one random scenario", ("paper-free",), (("medium", 1),))
CONFIG = dict(optimizers=["pso-c", "random", "ng:TBPSA"], suite=TINY.name, seeds=2, budget=25, popsize=10,
              scenario_overrides=SMALL)
EXECUTED: Counter = Counter()


@pytest.fixture(autouse=True)
def tiny_suite(monkeypatch):
    monkeypatch.setitem(S.SUITES, TINY.name, TINY)


def counting_run(spec):
    EXECUTED[spec.key] += 1
    return run_safely(spec)


# -- the suites -----------------------------------------------------------------------------------
def test_same_name_same_scenarios():
    a, b = S.scenarios("small-v1"), S.scenarios("small-v1")
    assert [s.name for s in a] == list(S.SUITES["small-v1"].members) == [
        "paper-free", "paper-obstacle", "random-easy-1", "random-medium-1", "random-hard-1"]
    assert [to_toml(s) for s in a] == [to_toml(s) for s in b] and S.fingerprints(a) == S.fingerprints(b)
    assert [len(s.obstacles) for s in a[2:]] == [0, 1, 2]  # the difficulty levels
    assert len(S.SUITES["standard-v1"].members) == 14 and set(S.names()) >= {"small-v1", "standard-v1"}
    with pytest.raises(ValueError, match="unknown suite 'small-v3'. Did you mean 'small-v2'"):
        S.get("small-v3")


# -- rank statistics ------------------------------------------------------------------------------
def test_friedman_and_ranks_equal_scipy():
    rng = np.random.default_rng(0)
    values = rng.random((7, 4)).round(1)  # rounding makes ties
    assert any(len(set(row)) < 4 for row in values)
    fr = ranking.friedman(values)
    ref = friedmanchisquare(*values.T)
    assert fr["statistic"] == pytest.approx(ref.statistic, rel=1e-12) and fr["p"] == pytest.approx(ref.pvalue, rel=1e-12)
    np.testing.assert_allclose(fr["mean_ranks"], np.mean([rankdata(-row) for row in values], axis=0), rtol=1e-15)
    pairs = ranking.pairwise_wilcoxon(values, list("abcd"))
    assert len(pairs) == 6
    p_ab = wilcoxon(values[:, 0], values[:, 1], zero_method="wilcox").pvalue
    assert pairs[0]["a"] == "a" and pairs[0]["b"] == "b" and pairs[0]["p"] == pytest.approx(p_ab, rel=1e-12)


def test_holm_and_critical_difference_against_known_values():
    np.testing.assert_allclose(ranking.holm([0.01, 0.04, 0.03, 0.005]), [0.03, 0.06, 0.06, 0.02])
    # Demšar (2006), Table 5(a): Nemenyi q_0.05 for k = 2..7 (CD = q sqrt(k (k + 1) / (6 N)))
    for k, q in zip(range(2, 8), (1.960, 2.343, 2.569, 2.728, 2.850, 2.949)):
        assert ranking.critical_difference(k, 6) == pytest.approx(q * math.sqrt(k * (k + 1) / 36.0), abs=2e-3)


# -- a suite study --------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    out = tmp_path_factory.mktemp("suite") / "study"
    mp = pytest.MonkeyPatch()
    mp.setitem(S.SUITES, TINY.name, TINY)
    try:  # in two worker processes: they load the members from the study's scenarios/ folder
        outcome = compare.compare(out, **CONFIG, executor=LocalExecutor(2))
    finally:
        mp.undo()
    assert outcome.complete and not outcome.failed and len(outcome.executed) == 3 * 2 * 2
    return out


def _tidy(out):
    rows = read_csv(out / "results.csv")
    return [{k: v for k, v in r.items() if k not in ("wall_time_s", "scenario_file")} for r in rows]


def test_a_suite_study_resumes_without_redoing_runs(tmp_path, uninterrupted):
    EXECUTED.clear()
    out = tmp_path / "study"
    cfg = compare.compare_config(**CONFIG)
    compare.scenario_files(cfg, out)
    specs = compare.compare_specs(cfg, out)
    from nurbs_env.study import runner

    cfg, specs = runner.stamp(cfg, specs, runner.scenario_hashes(specs))  # as run_and_render opens it
    store = StudyStore.create_or_open(out, compare.KIND, cfg, runs=[s.to_dict() for s in specs])
    seen = []

    def interrupt_after_three(record):
        seen.append(record["key"])
        if len(seen) == 3:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_study(store, specs, run_fn=counting_run, on_record=interrupt_after_three)
    outcome = compare.compare(out, **CONFIG)  # the same command again
    assert outcome.complete and sorted(outcome.skipped) == sorted(seen) and len(outcome.executed) == 9
    assert max(EXECUTED.values()) == 1 and len(EXECUTED) == 3
    assert _tidy(out) == _tidy(uninterrupted)
    with pytest.raises(ValueError, match=r"differing keys: .*suite.fingerprints.random-medium-1"):
        other = S.Suite(TINY.name, "changed", ("paper-free",), (("medium", 2),))
        mp = pytest.MonkeyPatch()
        mp.setitem(S.SUITES, TINY.name, other)
        compare.suite_members.cache_clear()
        try:
            compare.compare(out, **CONFIG)
        finally:
            mp.undo()
            compare.suite_members.cache_clear()


def test_the_rank_tables_equal_scipy_on_the_stored_results(uninterrupted):
    out = uninterrupted
    results = read_csv(out / "results.csv")
    table = [[np.median([num(r["best_fitness"]) for r in results if r["optimizer"] == o and r["scenario"] == s])
              for o in CONFIG["optimizers"]] for s in TINY.members]
    fr = json.loads((out / "friedman.json").read_text())
    ref = friedmanchisquare(*np.asarray(table).T)
    assert fr["statistic"] == pytest.approx(ref.statistic, rel=1e-12) and fr["p"] == pytest.approx(ref.pvalue, rel=1e-12)
    ranks = {r["optimizer"]: r for r in read_csv(out / "ranks.csv")}
    expected = np.mean([rankdata(-np.asarray(row)) for row in table], axis=0)
    for o, m in zip(CONFIG["optimizers"], expected):
        assert num(ranks[o]["mean_rank"]) == pytest.approx(m) == fr["mean_ranks"][o]
    assert len(read_csv(out / "pairwise.csv")) == 3
    check_png(out / "figures" / "critical_difference.png")
    check_png(out / "figures" / "ecdf_all.png")
    check_png(out / "figures" / "final_fitness_random-medium-1.png")
    report = (out / "report.md").read_text()
    assert "## Ranks over the suite" in report and "Friedman test" in report and "### `random-medium-1`" in report
    summary = read_csv(out / "summary.csv")
    assert {r["scenario"] for r in summary} == set(TINY.members) and all(r["budget_exact"] == "True" for r in summary)
    assert sorted(p.name for p in (out / "scenarios").iterdir()) == sorted(f"{m}.toml" for m in TINY.members)
    assert (out / "runs" / "paper-free__ng_TBPSA__seed0.json").is_file()  # ':' is written '_' in keys
    assert (out / "ioh" / "ng_TBPSA" / "IOHprofiler_f2_random-medium-1.json").is_file()


def test_cli_compare_suite(tmp_path, capsys):
    out = tmp_path / "cli"
    code = cli.main(["compare", "--optimizers", "random", "--suite", TINY.name, "--seeds", "1", "--budget", "20",
                     "--popsize", "10", "--workers", "1", "--no-progress", "--set", "n_samples=30", "--out", str(out)])
    assert code == 0 and "suite tiny-test-v1" in capsys.readouterr().out
    assert (out / "report.md").is_file() and (out / "ioh").is_dir()


def test_every_figure_is_readable(uninterrupted, tmp_path, monkeypatch):
    """Redrawn from the stored runs, no figure has a text outside it or two texts overlapping."""
    assert_redrawn_figures_readable(uninterrupted, tmp_path, monkeypatch)
