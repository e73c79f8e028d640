"""Anytime performance: ECDF, ERT and fixed-budget numbers on a hand-made history with known
answers and equal to a direct recomputation from a study's stored histories; the IOHprofiler
export has the layout the ``ioh`` package writes and reads back with the same numbers."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from nurbs_env.study import anytime as A
from nurbs_env.study import compare
from nurbs_env.study.ioh import HEADER, improvements, read_ioh

from study_helpers import SMALL, check_png, num, read_csv

OPTIMIZERS = ("pso-c", "random")
SEEDS, BUDGET, POPSIZE = 2, 35, 10  # 3 whole populations and a cut 4th of 5


# -- hand-made ------------------------------------------------------------------------------------
def test_targets_are_log_spaced_in_the_gap_to_the_bound():
    t = A.cost_targets(11.0, 1.0, n=3, precision=0.1)  # gaps 10, 1, 0.1
    np.testing.assert_allclose(t, [11.0, 2.0, 1.1], rtol=1e-15)
    with pytest.raises(ValueError, match="baseline above the last target"):
        A.cost_targets(1.005, 1.0)


def test_hand_made_histories_have_the_known_answers():
    targets = np.array([11.0, 1.0 + 10.0 ** 0.5, 2.0])
    ev = [10, 20, 30]
    rt = np.stack([A.runtimes(ev, [12.0, 5.0, 1.5], targets),   # run a: 20, 30, 30
                   A.runtimes(ev, [11.0, 11.0, 3.0], targets)])  # run b: 10, 30, never
    np.testing.assert_array_equal(rt, [[20, 30, 30], [10, 30, math.inf]])
    ert, ok = A.ert(rt, used=[30, 30])
    np.testing.assert_array_equal(ert, [15.0, 30.0, 60.0])  # (20+10)/2, (30+30)/2, (30+30)/1
    np.testing.assert_array_equal(ok, [2, 2, 1])
    np.testing.assert_array_equal(A.ecdf(rt, [5, 10, 20, 30]), [0, 1 / 6, 2 / 6, 5 / 6])
    np.testing.assert_array_equal(A.ert(np.full((2, 1), math.inf), [30, 30])[0], [math.inf])
    np.testing.assert_array_equal(A.best_on_grid(ev, [12.0, 5.0, 1.5], [5, 10, 25, 30]), [np.nan, 12, 5, 1.5])


def test_improvements_keep_the_first_row_and_strict_improvements():
    ev, y = improvements([10, 20, 30, 40], [5.0, 5.0, 4.0, 4.0])
    assert ev.tolist() == [10, 30] and y.tolist() == [5.0, 4.0]


# -- a study --------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def study(tmp_path_factory):
    out = tmp_path_factory.mktemp("anytime") / "study"
    outcome = compare.compare(out, optimizers=OPTIMIZERS, scenario="paper-free", seeds=SEEDS, budget=BUDGET,
                              popsize=POPSIZE, scenario_overrides=SMALL)
    assert outcome.complete and not outcome.failed
    records = [json.loads(p.read_text()) for p in sorted((out / "runs").glob("*.json"))]
    return out, records


def test_every_run_is_charged_exactly_the_budget(study):
    out, records = study
    assert all(r["evaluations"] == BUDGET and r["history"]["evaluations"] == [10, 20, 30, 35] for r in records)
    for row in read_csv(out / "summary.csv"):
        assert row["budget_exact"] == "True" and int(row["evaluations_min"]) == int(row["evaluations_max"]) == BUDGET
    assert f"every run used exactly {BUDGET} evaluations" in (out / "report.md").read_text()


def test_anytime_tables_equal_a_direct_recomputation(study):
    out, records = study
    baseline = records[0]["baseline_cost"]
    bound = 1.0 / records[0]["fitness_bound"] - 1.0
    assert baseline > bound > 0
    ratio = A.DEFAULT_PRECISION * bound / (baseline - bound)  # the last gap over the first
    targets = [bound + (baseline - bound) * ratio ** (k / (A.DEFAULT_TARGETS - 1)) for k in range(A.DEFAULT_TARGETS)]
    assert targets[-1] == pytest.approx(bound * 1.01, rel=1e-12)
    stored = read_csv(out / "anytime" / "targets.csv")
    np.testing.assert_allclose([num(r["target_cost"]) for r in stored], targets, rtol=1e-12)

    ert_rows = {(r["optimizer"], int(r["target"])): r for r in read_csv(out / "anytime" / "ert.csv")}
    ecdf_rows = read_csv(out / "anytime" / "ecdf.csv")
    fb_rows = read_csv(out / "anytime" / "fixed_budget.csv")
    for opt in OPTIMIZERS:
        runs = [r for r in records if r["spec"]["label"] == opt]
        pairs = []  # runtime of every (run, target), by plain loops over the stored histories
        for r in runs:
            for t in targets:
                hit = [e for e, c in zip(r["history"]["evaluations"], r["history"]["best_cost"]) if c <= t]
                pairs.append(hit[0] if hit else math.inf)
        for k in range(len(targets)):
            rts = pairs[k::len(targets)]
            ok = [x for x in rts if math.isfinite(x)]
            expected = (sum(ok) + BUDGET * (len(rts) - len(ok))) / len(ok) if ok else math.inf
            row = ert_rows[(opt, k)]
            assert int(row["successes"]) == len(ok) and num(row["ert"]) == pytest.approx(expected, rel=1e-12)
        for row in (r for r in ecdf_rows if r["optimizer"] == opt):
            x = int(row["evaluations"])
            assert num(row["fraction"]) == pytest.approx(sum(p <= x for p in pairs) / len(pairs), rel=1e-12)
        for row in (r for r in fb_rows if r["optimizer"] == opt):
            x = int(row["evaluations"])
            best = [min(c for e, c in zip(r["history"]["evaluations"], r["history"]["best_cost"]) if e <= x)
                    for r in runs]
            assert num(row["median"]) == pytest.approx(np.median(best), rel=1e-12)
            assert (num(row["q1"]), num(row["q3"])) == pytest.approx(tuple(np.percentile(best, [25, 75])), rel=1e-12)
    assert {int(r["evaluations"]) for r in ecdf_rows} == {10, 20, 30, 35}


def test_anytime_figures_and_report(study):
    out, _ = study
    for name in ("ecdf_paper-free.png", "fixed_budget_paper-free.png"):
        check_png(out / "figures" / name)
    report = (out / "report.md").read_text()
    assert "## Anytime performance" in report and "figures/ecdf_paper-free.png" in report and "ERT on" in report
    # overridden scenario fields: no reference, the bound targets, said so; the ECDF areas printed
    assert "Targets relative to the bound (on `paper-free`" in report and "ECDF area per optimiser" in report
    areas = read_csv(out / "anytime" / "ecdf_area.csv")
    assert {r["optimizer"] for r in areas} == set(OPTIMIZERS) and all(r["targets"] == "bound" for r in areas)


def test_ioh_export_reads_back_with_the_same_numbers(study):
    out, records = study
    data = read_ioh(out / "ioh")
    assert set(data) == {(opt, "paper-free") for opt in OPTIMIZERS}
    for opt in OPTIMIZERS:
        runs = sorted((r for r in records if r["spec"]["label"] == opt), key=lambda r: r["spec"]["seed"])
        back = data[(opt, "paper-free")]
        assert [b["seed"] for b in back] == [r["spec"]["seed"] for r in runs]
        for b, r in zip(back, runs):
            ev, y = improvements(r["history"]["evaluations"], r["history"]["best_cost"])
            np.testing.assert_array_equal(b["evaluations"], ev)
            np.testing.assert_array_equal(b["raw_y"], y)  # repr-precision text: exactly the stored floats
            assert b["evals"] == BUDGET and b["dimension"] == 16 and b["best"]["y"] == r["history"]["best_cost"][-1]
            assert b["best"]["x"] == r["best_weights"]


def test_ioh_export_has_the_layout_of_the_ioh_writer(study, tmp_path):
    """The same kind of data written by ``ioh.logger.Analyzer`` has the same files, keys and header,
    and our reader parses it."""
    ioh = pytest.importorskip("ioh")
    out, _ = study
    values = iter([5.0, 4.0, 4.5, 3.0])
    ioh.wrap_problem(lambda x: float(next(values)), name="nurbs_layout_check",
                     optimization_type=ioh.OptimizationType.MIN, lb=1, ub=10)
    problem = ioh.get_problem("nurbs_layout_check", instance=1, dimension=16)
    logger = ioh.logger.Analyzer(root=str(tmp_path), folder_name="ref", algorithm_name="x", store_positions=False)
    problem.attach_logger(logger)
    for _ in range(4):
        problem(np.full(16, 2.0))
    problem.reset()
    logger.close()
    ref_meta_path = next((tmp_path / "ref").glob("IOHprofiler_f*_nurbs_layout_check.json"))
    ref = json.loads(ref_meta_path.read_text())
    ours = json.loads(next((out / "ioh" / "random").glob("IOHprofiler_f1_paper-free.json")).read_text())
    assert set(ours) == set(ref) and ours["attributes"] == ref["attributes"] == HEADER.split()
    assert set(ours["scenarios"][0]) == set(ref["scenarios"][0])
    assert set(ref["scenarios"][0]["runs"][0]) <= set(ours["scenarios"][0]["runs"][0])
    fid = ref["function_id"]
    assert ref["scenarios"][0]["path"] == f"data_f{fid}_nurbs_layout_check/IOHprofiler_f{fid}_DIM16.dat"
    assert ours["scenarios"][0]["path"] == "data_f1_paper-free/IOHprofiler_f1_DIM16.dat"
    ref_dat = (ref_meta_path.parent / ref["scenarios"][0]["path"]).read_text()
    assert ref_dat.splitlines()[0] == HEADER
    back = read_ioh(tmp_path / "ref")[("x", "nurbs_layout_check")]
    np.testing.assert_array_equal(back[0]["evaluations"], [1, 2, 4])
    np.testing.assert_array_equal(back[0]["raw_y"], [5.0, 4.0, 3.0])


def test_runs_stored_without_a_baseline_are_rendered_without_anytime(study, tmp_path):
    import shutil

    from nurbs_env.study.render import render_study

    out, _ = study
    old = tmp_path / "old"
    shutil.copytree(out, old)
    for path in (old / "runs").glob("*.json"):
        record = json.loads(path.read_text())
        del record["baseline_cost"]
        path.write_text(json.dumps(record))
    shutil.rmtree(old / "anytime")
    render_study(old)
    assert "Not drawn: runs stored before the runs recorded their `baseline_cost`" in (old / "report.md").read_text()
    assert not (old / "anytime").exists()
