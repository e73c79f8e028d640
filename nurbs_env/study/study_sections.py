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


def _fixed_budget_label(kinds: set, pooled: bool) -> str:
    """The y label of a fixed-budget figure whose scenarios have targets of ``kinds``."""
    if kinds == {"reference"}:
        return "relative precision (f - f_ref) / f_ref"
    if kinds == {"bound"}:
        return "relative gap to the bound (f - f*) / f*" if pooled else "best cost f so far"
    return "(f - f_ref) / f_ref, or (f - f*) / f* without a reference"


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
    targets = [{"scenario": t.scenario, "target": k, "target_cost": float(c), "target_gap": float(c - t.basis),
                "targets": t.kind, "reference_cost": t.reference, "baseline_cost": t.baseline,
                "bound_cost": t.bound} for t in result.targets.values() for k, c in enumerate(t.costs)]
    (root / "anytime").mkdir(exist_ok=True)
    written = [tables.write_csv(rows, root / "anytime" / f"{name}.csv") for name, rows in
               (("targets", targets), ("ecdf", result.ecdf), ("ert", result.ert),
                ("fixed_budget", result.fixed_budget), ("ecdf_area", result.areas))]
    figdir = root / "figures"
    scenarios = list(result.targets) + ([A.ALL] if len(result.targets) > 1 else [])
    n_targets = len(targets) // max(len(result.targets), 1)
    for s in scenarios:
        where = "all scenarios, pooled" if s == A.ALL else s
        kinds_s = {result.targets[s].kind} if s in result.targets else {t.kind for t in result.targets.values()}
        notes = {r["optimizer"]: f"{r['infeasible']}/{r['runs']} runs infeasible" for r in result.areas
                 if r["scenario"] == s and r["infeasible"]}
        figs[f"ecdf_{s}"] = figures.ecdf_figure(result.ecdf, s, data.labels, figdir / f"ecdf_{s}.png",
                                          f"{where}: fixed-target ECDF, {n_targets} targets per scenario\n"
                                          f"(relative to the {' or '.join(sorted(kinds_s, reverse=True))}; infeasible runs "
                                          f"reach none)", notes)
        ylabel = _fixed_budget_label(kinds_s, s == A.ALL)
        figs[f"fixed_budget_{s}"] = figures.fixed_budget_figure(
            result.fixed_budget, s, data.labels, figdir / f"fixed_budget_{s}.png",
            f"{where}: best so far, median and IQR over runs", ylabel)
    written += [figs[k] for k in figs if k.startswith(("ecdf_", "fixed_budget_"))]
    written += export_ioh(data, root / "ioh")
    kinds = {t.kind for t in result.targets.values()}
    lines = ["## Anytime performance", ""]
    if "reference" in kinds:
        with_ref = [s for s, t in result.targets.items() if t.kind == "reference"]
        lines += [f"Targets relative to the reference (on {', '.join(f'`{s}`' for s in with_ref)}): "
                  f"{n_targets} costs f_ref (1 + p), p log-spaced from {A.REFERENCE_PRECISIONS[0]:g} down to "
                  f"{A.REFERENCE_PRECISIONS[1]:g}, where f_ref is the "
                  f"scenario's best-known cost (`nurbs_env/scenarios/data/references.json`, from a documented long "
                  f"search); a run reaching f_ref reaches every target; fixed-budget curves show the relative "
                  f"precision (f - f_ref) / f_ref (pooled over the scenarios in `all`).", ""]
        unknown = [s for s in with_ref if not result.targets[s].reference_feasible]
        if unknown:
            lines += [f"No feasible path is known on {', '.join(f'`{s}`' for s in unknown)}: the reference there "
                      f"is the least penalised cost found (obstacle penalty included) and every run counts.", ""]
    if "bound" in kinds:
        without = [s for s, t in result.targets.items() if t.kind == "bound"]
        lines += [f"Targets relative to the bound (on {', '.join(f'`{s}`' for s in without)}, which have no "
                  f"reference: not a suite member, or run with scenario overrides): {n_targets} costs log-spaced in "
                  f"their gap to the bound f* = 1 / fitness_bound - 1 from the baseline f_base (the cost of equal "
                  f"weights, the plain B-spline) down to 1 % above the bound.", ""]
    lines += [f"Infeasible runs (best path in collision or IK failed) reach no target and are counted apart. "
              f"Runtimes are counted at the end of the population that reached a target (`anytime/targets.csv`). "
              f"ECDF: fraction of (run, target) pairs reached; ECDF area: the area under it over log10 evaluations "
              f"from 1 to the budget, over log10 budget (1 = every target at the first evaluation); ERT: (evaluations "
              f"of the successful runs to the target + evaluations of the others) / successes.", ""]
    header = ["scenario"] + [f"{lab}" for lab in data.labels]
    body = []
    for s in scenarios:
        row = {r["optimizer"]: r for r in result.areas if r["scenario"] == s}
        body.append([s] + [f"{row[lab]['area']:.4f} ({row[lab]['infeasible']}/{row[lab]['runs']} infeasible)"
                           if lab in row else "-" for lab in data.labels])
    lines += ["ECDF area per optimiser and scenario (`anytime/ecdf_area.csv`; larger is better; infeasible "
              "runs / runs):", "", tables.markdown_table(header, body)]
    for s in scenarios:
        for key, alt in (("ecdf", "fixed-target ECDF"), ("fixed_budget", "fixed-budget curves")):
            lines.append(f"![{s} {alt}]({relpath(figs[f'{key}_{s}'], root)})\n")
    for s, t in result.targets.items():
        ks = sorted({0, len(t.costs) // 2, len(t.costs) - 1})
        header = ["optimizer"] + [f"ERT to f <= {t.costs[k]:.6g} (successes)" for k in ks]
        body = []
        for lab in data.labels:
            row = {r["target"]: r for r in result.ert if r["scenario"] == s and r["optimizer"] == lab}
            if row:
                body.append([lab] + [f"{tables._cell(row[k]['ert'])} ({row[k]['successes']}/{row[k]['runs']})" for k in ks])
        basis = f"reference {t.reference:.6g}" if t.reference is not None else f"baseline {t.baseline:.4g}, bound {t.bound:.4g}"
        lines += [f"ERT on `{s}` ({basis}):", "", tables.markdown_table(header, body)]
    lines += ["IOHprofiler export of every run (IOHanalyzer loads the folder): `ioh/`.", ""]
    return written, lines
