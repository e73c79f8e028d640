"""What the rendered study folders share: raw-data exports, the anytime section, the compare target.

Used by :mod:`nurbs_env.study.render` (reproduce and compare folders) and
:mod:`nurbs_env.study.suite_report` (suite folders).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from . import figures
from . import tables
from .report import relpath
from .results import StudyData, finals
from .store import atomic_write_text, to_jsonable


def best_weights(data: StudyData) -> dict:
    out: dict = {"best": {}, "runs": {}}
    for s in data.scenarios:
        out["best"][s] = {}
        for lab in data.labels:
            best = data.best_run(s, lab)
            if best is not None:
                out["best"][s][lab] = {"key": best["key"], "seed": best["spec"]["seed"],
                                       "fitness": best["best_fitness"], "weights": best["best_weights"]}
    for r in data.records:
        out["runs"][r["key"]] = {"fitness": r["best_fitness"], "weights": r["best_weights"]}
    return out


def exports(data: StudyData, root: Path, runs_name: str) -> list[Path]:
    written = [tables.write_csv(tables.run_rows(data), root / runs_name),
               tables.write_csv(tables.history_rows(data), root / "history.csv")]
    path = root / "best_weights.json"
    atomic_write_text(path, json.dumps(to_jsonable(best_weights(data)), indent=1, sort_keys=True) + "\n")
    return written + [path]


def compare_target(data: StudyData, scenario: str | None = None) -> float:
    """The configured target, else the median final fitness of the reference (or of all runs) on
    ``scenario`` (default the first)."""
    cfg = data.config
    if cfg.get("target") is not None:
        return float(cfg["target"])
    scenario = data.scenarios[0] if scenario is None else scenario
    ref = data.runs(scenario, cfg["reference"])
    pool = ref if ref else [r for lab in data.labels for r in data.runs(scenario, lab)]
    return float(np.median(finals(pool))) if pool else float("nan")


def render_anytime(data: StudyData, figs: dict) -> tuple[list[Path], list[str]]:
    """Anytime CSVs (``anytime/``), figures and the IOHprofiler export (``ioh/``); the paths written
    and the report's section."""
    from . import anytime as A
    from .ioh import export_ioh

    root = data.root
    if not data.records:
        return [], []
    if any("baseline_cost" not in r for r in data.records):
        return [], ["## Anytime performance", "", "Not drawn: runs stored before the runs recorded their "
                    "`baseline_cost` (rerun them into a new folder).", ""]
    result = A.study_anytime(data)
    targets = [{"scenario": t.scenario, "target": k, "target_cost": float(c), "target_gap": float(c - t.bound),
                "baseline_cost": t.baseline, "bound_cost": t.bound} for t in result.targets.values()
               for k, c in enumerate(t.costs)]
    (root / "anytime").mkdir(exist_ok=True)
    written = [tables.write_csv(rows, root / "anytime" / f"{name}.csv") for name, rows in
               (("targets", targets), ("ecdf", result.ecdf), ("ert", result.ert),
                ("fixed_budget", result.fixed_budget))]
    figdir = root / "figures"
    scenarios = list(result.targets) + ([A.ALL] if len(result.targets) > 1 else [])
    for s in scenarios:
        where = "all scenarios, pooled" if s == A.ALL else s
        figs[f"ecdf_{s}"] = figures.ecdf_figure(result.ecdf, s, data.labels, figdir / f"ecdf_{s}.png",
                                          f"{where}: fixed-target ECDF ({len(targets) // max(len(result.targets), 1)} "
                                          "targets per scenario)")
        figs[f"fixed_budget_{s}"] = figures.fixed_budget_figure(
            result.fixed_budget, s, data.labels, figdir / f"fixed_budget_{s}.png",
            f"{where}: best so far, median and IQR over runs",
            "relative gap to the bound (f - f*) / f*" if s == A.ALL else "best cost f so far")
    written += [figs[k] for k in figs if k.startswith(("ecdf_", "fixed_budget_"))]
    written += export_ioh(data, root / "ioh")
    lines = ["## Anytime performance", "",
             f"Targets: {len(targets) // len(result.targets)} costs per scenario, log-spaced in their gap to the bound "
             f"f* = 1 / fitness_bound - 1 from the baseline f_base (the cost of equal weights, the plain B-spline) "
             f"down to 1 % above the bound (`anytime/targets.csv`). Runtimes are counted at the end of the population "
             f"that reached a target. ECDF: fraction of (run, target) pairs reached; ERT: (evaluations of the "
             f"successful runs to the target + evaluations of the others) / successes.", ""]
    for s in scenarios:
        for key, alt in (("ecdf", "fixed-target ECDF"), ("fixed_budget", "fixed-budget curves")):
            lines.append(f"![{s} {alt}]({relpath(figs[f'{key}_{s}'], root)})\n")
    for s, t in result.targets.items():
        ks = sorted({0, len(t.costs) // 2, len(t.costs) - 1})
        header = ["optimizer"] + [f"ERT to f <= {t.costs[k]:.4g} (successes)" for k in ks]
        body = []
        for lab in data.labels:
            row = {r["target"]: r for r in result.ert if r["scenario"] == s and r["optimizer"] == lab}
            if row:
                body.append([lab] + [f"{tables._cell(row[k]['ert'])} ({row[k]['successes']}/{row[k]['runs']})" for k in ks])
        lines += [f"ERT on `{s}` (baseline {t.baseline:.4g}, bound {t.bound:.4g}):", "", tables.markdown_table(header, body)]
    lines += ["IOHprofiler export of every run (IOHanalyzer loads the folder): `ioh/`.", ""]
    return written, lines
