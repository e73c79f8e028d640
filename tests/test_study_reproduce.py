"""A tiny reproduction (1 run, 3 iterations, both scenarios): every promised file, real PNGs,
tables equal to the raw data, records consistent with the problem, redraw from raw data alone."""

from __future__ import annotations

import json
import math
import re
import shutil

import numpy as np
import pytest

from nurbs_env.study import reproduce
from nurbs_env.study.render import render_study
from nurbs_env.study.runs import build_problem

from study_helpers import SMALL, assert_readable, capture_figures, check_png, num, read_csv

ITERATIONS, POPSIZE = 3, 10
LABELS = ("pso-w", "pso-c", "pso-wc", "pso-wc-alt")
SCENARIOS = ("paper-free", "paper-obstacle")


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    out = tmp_path_factory.mktemp("reproduce") / "study"
    outcome = reproduce.reproduce(out, runs=1, iterations=ITERATIONS, popsize=POPSIZE, seed=3,
                                  scenario_overrides=SMALL)
    return out, outcome


def records(out):
    return {p.stem: json.loads(p.read_text()) for p in (out / "runs").glob("*.json")}


def test_every_promised_file_is_written(study):
    out, outcome = study
    assert outcome.complete and not outcome.failed and len(outcome.executed) == len(LABELS) * len(SCENARIOS)
    for name in ("study.json", "report.md", "table.csv", "runs.csv", "history.csv", "best_weights.json",
                 "table_paper-free.md", "table_paper-obstacle.md"):
        assert (out / name).is_file() and (out / name).stat().st_size > 100, name
    recs = records(out)
    assert sorted(recs) == sorted(f"{s}__{lab}__seed3" for s in SCENARIOS for lab in LABELS)
    for key in recs:
        assert (out / "runs" / f"{key}.npz").is_file()
    for s in SCENARIOS:
        for kind in ("convergence_best", "convergence_population", "final_fitness"):
            check_png(out / "figures" / f"{s}_{kind}.png")
    # the report embeds every figure, each a real PNG; each variant's best path is drawn (or is the very
    # path of an earlier variant, said in the report)
    report = (out / "report.md").read_text()
    embedded = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", report)
    assert len(embedded) >= 2 * 3 + 2 * 2 * 2
    for rel in sorted(set(embedded)):
        check_png(out / rel)
    for s in SCENARIOS:
        for lab in LABELS:
            drawn = (out / "figures" / f"{s}_{lab}_path.png").is_file()
            assert drawn or re.search(rf"\*\*{re.escape(reproduce.TITLES[lab])}\*\*[^\n]*the very path of", report)
            if drawn:
                assert (out / "figures" / f"{s}_{lab}_torques_quaternion.png").is_file()


def test_the_table_equals_the_raw_data(study):
    out, _ = study
    recs = records(out)
    rows = read_csv(out / "table.csv")
    assert [(r["scenario"], r["optimizer"]) for r in rows] == [(s, lab) for s in SCENARIOS for lab in LABELS]
    for row in rows:
        runs = [r for r in recs.values() if r["spec"]["scenario"] == row["scenario"]
                and r["spec"]["label"] == row["optimizer"]]
        best = max(runs, key=lambda r: r["best_fitness"])
        fit = [r["best_fitness"] for r in runs]
        assert num(row["best_fitness"]) == max(fit)
        assert num(row["median_fitness"]) == float(np.median(fit))
        assert num(row["time_per_run_s"]) == pytest.approx(np.mean([r["wall_time"] for r in runs]), rel=1e-12)
        assert num(row["best_cost"]) == best["best_cost"]
        for term in ("time", "joint_distance", "cartesian_distance", "obstacle", "singularity"):
            assert num(row[f"best_{term}"]) == best["terms"][term]
        assert num(row["collision_free_rate"]) == np.mean([r["collision_free"] for r in runs])
        assert num(row["ik_success_rate"]) == np.mean([r["ik_success"] for r in runs])
        paper = reproduce.PAPER_MINUTES[row["scenario"]].get(row["optimizer"])
        assert (math.isnan(num(row["paper_time_per_run_min"])) if paper is None
                else num(row["paper_time_per_run_min"]) == paper)
    # the Markdown table shows the paper's minutes beside our seconds
    md = (out / "table_paper-free.md").read_text()
    assert "| Average execution time per run, paper (min) | 31 | 41 | 37 | n/a |" in md
    md = (out / "table_paper-obstacle.md").read_text()
    assert "| Average execution time per run, paper (min) | 28 | 31 | 31 | n/a |" in md


def test_history_csv_and_best_weights_equal_the_records(study):
    out, _ = study
    recs = records(out)
    rows = read_csv(out / "history.csv")
    assert len(rows) == len(recs) * ITERATIONS
    for row in rows:
        h = recs[row["key"]]["history"]
        i = int(row["iteration"]) - 1
        for field in ("evaluations", "best_fitness", "mean_fitness", "median_fitness", "best_cost"):
            assert num(row[field]) == float(h[field][i]), field
    weights = json.loads((out / "best_weights.json").read_text())
    for key, rec in recs.items():
        assert weights["runs"][key]["weights"] == rec["best_weights"]


def test_run_records_agree_with_the_problem(study):
    out, _ = study
    for key, rec in records(out).items():
        h = rec["history"]
        assert h["evaluations"] == [POPSIZE * (i + 1) for i in range(ITERATIONS)]
        assert np.all(np.diff(h["best_fitness"]) >= 0)  # best so far never gets worse
        assert all(b >= m for b, m in zip(h["best_fitness"], h["mean_fitness"]))
        assert rec["best_fitness"] == pytest.approx(h["best_fitness"][-1], rel=1e-12)
        assert rec["best_fitness"] <= rec["fitness_bound"]
        problem = build_problem(rec["spec"]["scenario"], SMALL)
        again = problem.evaluate(np.array([rec["best_weights"]]))
        assert float(again.fitness[0]) == rec["best_fitness"]  # a pure function of the weights
        assert rec["collision_free"] == (int(again.collisions[0]) == 0)
        assert rec["via_position_error"] < 1e-8
        if rec["spec"]["label"] == "pso-wc":
            assert rec["switch_iteration"] is None  # fitness 0.1 is out of reach


def test_paper_rule_pso_wc_is_pso_c(study):
    out, _ = study
    recs = records(out)
    for s in SCENARIOS:
        wc, c = recs[f"{s}__pso-wc__seed3"], recs[f"{s}__pso-c__seed3"]
        assert wc["history"]["best_fitness"] == c["history"]["best_fitness"]
        assert wc["best_weights"] == c["best_weights"]


def test_report_checks_the_findings_point_by_point(study):
    out, _ = study
    report = (out / "report.md").read_text()
    assert "## Findings of the paper, point by point" in report
    for claim in ("PSO-C converges first", "PSO-W's population converges", "PSO-WC is a compromise",
                  "all the via points are fitted", "the obstacle is avoided", "joints 2 and 5",
                  "PSO-WC with the paper's rule"):
        line = next(line for line in report.splitlines() if claim in line)
        assert re.search(r"\*\*(Agree|Partly|Disagree)\*\*|: n/a", line), line
    assert "never switches" in report and "fitness_bound()" in report
    assert "## Why R runs" in report and "Mann-Whitney" in report


def test_plot_redraws_everything_from_the_raw_data(study, tmp_path, monkeypatch):
    out, _ = study
    copy = tmp_path / "copy"
    shutil.copytree(out / "runs", copy / "runs")
    shutil.copy(out / "study.json", copy / "study.json")
    made = capture_figures(monkeypatch)
    written = render_study(copy)
    assert (copy / "report.md").is_file() and len(written) > 10
    assert (copy / "table.csv").read_text() == (out / "table.csv").read_text()
    assert (copy / "history.csv").read_text() == (out / "history.csv").read_text()
    assert sorted(p.name for p in (copy / "figures").iterdir()) == sorted(p.name for p in (out / "figures").iterdir())
    assert sorted(made) == sorted(p.name for p in (copy / "figures").iterdir())
    assert_readable(made)  # every figure: no text clipped, no two texts overlapping
