"""Summary tables of a study, as rows of plain values, Markdown and CSV.

- reproduce: one row per (scenario, variant), the paper's Tables 3 and 4 widened: our average
  seconds per run beside the paper's minutes, best / median / IQR of the final fitness, each cost
  term of the best run, collision-free and IK-success rates, PSO-WC's switches, and a two-sided
  Mann-Whitney U test of the final fitness against PSO-WC.
- compare: one row per optimiser: median and IQR of the final fitness, success rates,
  evaluations to reach a target, Mann-Whitney U against the reference (PSO-WC).
- evaluation: the breakdown of one evaluated weight vector (``nurbs-env evaluate``): each cost
  term with its unit, the cost, the fitness beside its bound, collisions, clearance, IK verdict.
"""

from __future__ import annotations

import csv
import io
import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..cost import TERM_UNITS, TERMS
from . import stats
from .results import StudyData, finals, first_reach_evaluations
from .runs import scalar
from .store import atomic_write_text



def _slug(spec: Mapping) -> str:
    """The scenario as the study names it: a built-in name, or a TOML file's stem."""
    from .runs import RunSpec

    return RunSpec.from_dict(spec).scenario_slug


def _success(r: Mapping) -> bool:
    return bool(r["collision_free"] and r["ik_success"])


def _reference_finals(data: StudyData, scenario: str, reference: str) -> np.ndarray:
    return finals(data.runs(scenario, reference)) if reference in data.labels else np.zeros(0)


def reproduce_rows(data: StudyData, paper_minutes: Mapping[str, Mapping[str, float]],
                   reference: str = "pso-wc") -> list[dict[str, Any]]:
    """One row per (scenario, label); every number is computed from the stored records."""
    rows = []
    for scenario in data.scenarios:
        ref = _reference_finals(data, scenario, reference)
        for label in data.labels:
            runs = data.runs(scenario, label)
            fit = finals(runs)
            s = stats.summary(fit)
            best = data.best_run(scenario, label)
            switches = [r["switch_iteration"] for r in runs if r.get("switch_iteration") is not None]
            test = stats.mann_whitney(fit, ref) if label != reference else dict(U=math.nan, p=math.nan, A12=math.nan)
            row = {
                "scenario": scenario, "optimizer": label, "runs": len(runs),
                "failed": len(data.failures(scenario, label)),
                "time_per_run_s": float(np.mean(finals(runs, "wall_time"))) if runs else math.nan,
                "paper_time_per_run_min": paper_minutes.get(scenario, {}).get(label, math.nan),
                "best_fitness": s["max"], "median_fitness": s["median"], "q1_fitness": s["q1"],
                "q3_fitness": s["q3"], "iqr_fitness": s["iqr"], "worst_fitness": s["min"],
                "best_seed": best["spec"]["seed"] if best else None,
                "best_cost": best["best_cost"] if best else math.nan,
            }
            for term in TERMS:
                row[f"best_{term}"] = best["terms"][term] if best else math.nan
            row.update({
                "best_collisions": best["collisions"] if best else None,
                "best_clearance_m": best["clearance"] if best and best["clearance"] is not None else math.nan,
                "collision_free_rate": stats.rate([r["collision_free"] for r in runs]),
                "ik_success_rate": stats.rate([r["ik_success"] for r in runs]),
                "success_rate": stats.rate([_success(r) for r in runs]),
                "can_switch": any(r.get("can_switch", False) for r in runs),
                "switched_runs": len(switches),
                "median_switch_iteration": float(np.median(switches)) if switches else math.nan,
                f"mannwhitney_p_vs_{reference}": test["p"],
                f"A12_vs_{reference}": test["A12"],
            })
            rows.append(row)
    return rows


def compare_rows(data: StudyData, target: float, reference: str = "pso-wc",
                 scenario: str | None = None) -> list[dict[str, Any]]:
    """One row per optimiser of a comparison on one scenario (default the first)."""
    scenario = data.scenarios[0] if scenario is None else scenario
    ref = _reference_finals(data, scenario, reference)
    rows = []
    for label in data.labels:
        runs = data.runs(scenario, label)
        fit = finals(runs)
        s = stats.summary(fit)
        reach = np.array([first_reach_evaluations(r, target) for r in runs], dtype=np.float64)
        reached = reach[np.isfinite(reach)]
        test = stats.mann_whitney(fit, ref) if label != reference else dict(U=math.nan, p=math.nan, A12=math.nan)
        used = budget_check(runs, data.config["budget"])
        rows.append({
            "optimizer": label, "scenario": scenario, "budget": data.config["budget"], "runs": len(runs),
            **used,
            "failed": len(data.failures(scenario, label)),
            "median_fitness": s["median"], "q1_fitness": s["q1"], "q3_fitness": s["q3"],
            "iqr_fitness": s["iqr"], "best_fitness": s["max"], "worst_fitness": s["min"],
            "success_rate": stats.rate([_success(r) for r in runs]),
            "collision_free_rate": stats.rate([r["collision_free"] for r in runs]),
            "ik_success_rate": stats.rate([r["ik_success"] for r in runs]),
            "target_fitness": target,
            "reached_target_rate": float(reached.size / reach.size) if reach.size else math.nan,
            "median_evaluations_to_target": float(np.median(reached)) if reached.size else math.nan,
            "time_per_run_s": float(np.mean(finals(runs, "wall_time"))) if runs else math.nan,
            f"mannwhitney_U_vs_{reference}": test["U"],
            f"mannwhitney_p_vs_{reference}": test["p"],
            f"A12_vs_{reference}": test["A12"],
        })
    return rows


def budget_check(runs: Sequence[Mapping], budget: int) -> dict[str, Any]:
    """``evaluations_min``, ``evaluations_max`` and ``budget_exact`` (every run used exactly
    ``budget`` evaluations, or fewer only where the optimiser itself stopped) of some run records.

    Raises ``ValueError`` for a run charged more evaluations than the budget.
    """
    used = [int(r["evaluations"]) for r in runs]
    over = [r["key"] for r in runs if int(r["evaluations"]) > budget]
    if over:
        raise ValueError(f"runs charged more than the budget of {budget} evaluations: {over}")
    exact = all(int(r["evaluations"]) == budget or set(r.get("stop", {})) - {"budget", "callback"} for r in runs)
    return {"evaluations_min": min(used, default=0), "evaluations_max": max(used, default=0),
            "budget_exact": bool(exact)}


def run_rows(data: StudyData) -> list[dict[str, Any]]:
    """The tidy results table: one row per stored run (failed runs included, with their error)."""
    rows = []
    for r in sorted(data.records + data.failed, key=lambda r: r["key"]):
        spec = r["spec"]
        row = {"key": r["key"], "status": r["status"], "optimizer": spec["label"],
               "registry_name": spec["optimizer"], "scenario": _slug(spec), "seed": spec["seed"],
               "budget": spec["budget"], "popsize": spec["popsize"],
               "scenario_file": spec["scenario"] if spec["scenario"].endswith(".toml") else ""}
        if r["status"] == "ok":
            row.update({"best_fitness": r["best_fitness"], "best_cost": r["best_cost"]})
            row.update({term: r["terms"][term] for term in TERMS})
            row.update({"collisions": r["collisions"],
                        "clearance_m": r["clearance"] if r["clearance"] is not None else math.inf,
                        "collision_free": r["collision_free"], "ik_success": r["ik_success"],
                        "success": _success(r), "via_position_error_m": r["via_position_error"],
                        "evaluations": r["evaluations"], "iterations": r["iterations"],
                        "switch_iteration": r["switch_iteration"], "wall_time_s": r["wall_time"],
                        "error": ""})
        else:
            row["error"] = r.get("error", "")
        rows.append(row)
    return rows


def history_rows(data: StudyData) -> list[dict[str, Any]]:
    """The per-iteration data of every successful run, one row per (run, iteration)."""
    rows = []
    for r in data.records:
        h, spec = r["history"], r["spec"]
        fields = [k for k in h if k != "iteration"]
        for i, it in enumerate(h["iteration"]):
            row = {"key": r["key"], "optimizer": spec["label"], "scenario": _slug(spec),
                   "seed": spec["seed"], "iteration": it}
            row.update({k: h[k][i] for k in fields})
            rows.append(row)
    return rows


# -- formats -------------------------------------------------------------------------------------
def _cell(value: Any, digits: int = 4) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return str(value)
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    if isinstance(value, (float, np.floating)):
        v = float(value)
        if math.isnan(v):
            return "n/a"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return f"{v:.{digits}g}"
    return str(value)


def write_csv(rows: Sequence[Mapping[str, Any]], path: str | os.PathLike) -> Path:
    """Write ``rows`` (dicts; columns = union of keys in first-seen order) as CSV, atomically.

    Floats are written with ``repr`` precision, so a value read back equals the stored one.
    """
    columns: list[str] = []
    for row in rows:
        columns += [k for k in row if k not in columns]
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=columns, lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: ("" if row.get(k) is None else repr(float(v)) if isinstance(v := row.get(k), float)
                             else v) for k in columns})
    atomic_write_text(path, buffer.getvalue())
    return Path(path)


def evaluation_rows(result, fitness_bound: float, index: int = 0) -> list[tuple[str, str, str]]:
    """(label, formatted value, unit) of path ``index`` of a :class:`~nurbs_env.PathResult`: the cost
    terms, the cost f, the fitness (with the scenario's ``fitness_bound``), the samples in
    collision, the clearance [m] and whether the IK converged."""
    def at(t) -> float:
        return scalar(t.reshape(-1)[index:])

    rows = [(name, f"{at(t):.6g}", TERM_UNITS.get(name, "")) for name, t in result.terms.items()]
    rows += [("cost f", f"{at(result.cost):.6g}", ""),
             ("fitness 1/(1+f)", f"{at(result.fitness):.6g}", f"(bound {fitness_bound:.4f})"),
             ("collisions", str(int(at(result.collisions))), "samples"),
             ("clearance", f"{at(result.clearance):.6g}", "m"),
             ("ik converged", str(bool(at(result.ik_converged.double()))), "")]
    return rows


def aligned_text(header: Sequence[str], rows: Sequence[Sequence[str]], widths: Sequence[int] = (22, 14)) -> str:
    """Rows as fixed-width console text: the first column left-aligned, the second right-aligned,
    the rest after two spaces."""
    def line(cells: Sequence[str]) -> str:
        return f"{cells[0]:<{widths[0]}}{cells[1]:>{widths[1]}}" + "".join(f"  {c}" for c in cells[2:])

    return "\n".join(line(r).rstrip() for r in [header, *rows]) + "\n"


def markdown_table(header: Sequence[str], body: Sequence[Sequence[Any]]) -> str:
    """A GitHub Markdown table of already-formatted or plain cells."""
    lines = ["| " + " | ".join(str(h) for h in header) + " |",
             "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(c if isinstance(c, str) else _cell(c) for c in row) + " |" for row in body]
    return "\n".join(lines) + "\n"


REPRODUCE_CRITERIA = (
    ("Average execution time per run, ours (s)", "time_per_run_s", 3),
    ("Average execution time per run, paper (min)", "paper_time_per_run_min", 3),
    ("Runs (failed)", None, 0),
    ("Best final fitness", "best_fitness", 4),
    ("Median final fitness [IQR]", None, 4),
    ("Cost f of the best", "best_cost", 4),
    ("  time f_t (s)", "best_time", 4),
    ("  joint distance f_q (rad)", "best_joint_distance", 4),
    ("  Cartesian distance f_dis (m)", "best_cartesian_distance", 4),
    ("  obstacle f_ob", "best_obstacle", 4),
    ("  singularity f_s", "best_singularity", 4),
    ("Clearance of the best (m)", "best_clearance_m", 3),
    ("Collision-free rate", "collision_free_rate", 3),
    ("IK-success rate", "ik_success_rate", 3),
    ("Runs that switched rule (median iteration)", None, 0),
    ("Mann-Whitney p vs PSO-WC (final fitness)", "mannwhitney_p_vs_pso-wc", 3),
)


def reproduce_markdown(rows: Sequence[Mapping[str, Any]], scenario: str, titles: Mapping[str, str]) -> str:
    """The paper-style table of one scenario: criteria as rows, variants as columns."""
    cols = [r for r in rows if r["scenario"] == scenario]
    body = []
    for name, key, digits in REPRODUCE_CRITERIA:
        cells = []
        for r in cols:
            if name.startswith("Runs ("):
                cells.append(f"{r['runs']} ({r['failed']})")
            elif name.startswith("Median final"):
                cells.append(f"{_cell(r['median_fitness'])} [{_cell(r['q1_fitness'])}, {_cell(r['q3_fitness'])}]")
            elif name.startswith("Runs that switched") and not r["can_switch"]:
                cells.append("no switch")
            elif name.startswith("Runs that switched"):
                cells.append(f"{r['switched_runs']}/{r['runs']}" + (
                    f" ({_cell(r['median_switch_iteration'])})" if r["switched_runs"] else ""))
            else:
                cells.append(_cell(r.get(key), digits))
        body.append([name, *cells])
    header = ["Criterion", *[titles.get(r["optimizer"], r["optimizer"]).split(" (")[0] for r in cols]]
    return markdown_table(header, body)


COMPARE_COLUMNS = (
    ("optimizer", "optimizer"), ("runs", "runs (failed)"), ("median_fitness", "median fitness [IQR]"),
    ("best_fitness", "best"), ("success_rate", "success rate"),
    ("median_evaluations_to_target", "evaluations to target (reached)"),
    ("mannwhitney_p_vs_pso-wc", "Mann-Whitney p vs pso-wc"), ("A12_vs_pso-wc", "A12 vs pso-wc"),
    ("time_per_run_s", "s per run"),
)


def compare_markdown(rows: Sequence[Mapping[str, Any]], reference: str = "pso-wc") -> str:
    header = [h.replace("pso-wc", reference) for _, h in COMPARE_COLUMNS]
    body = []
    for r in rows:
        body.append([
            r["optimizer"], f"{r['runs']} ({r['failed']})",
            f"{_cell(r['median_fitness'])} [{_cell(r['q1_fitness'])}, {_cell(r['q3_fitness'])}]",
            _cell(r["best_fitness"]), _cell(r["success_rate"], 3),
            f"{_cell(r['median_evaluations_to_target'])} ({_cell(r['reached_target_rate'], 3)})",
            _cell(r[f"mannwhitney_p_vs_{reference}"], 3), _cell(r[f"A12_vs_{reference}"], 3),
            _cell(r["time_per_run_s"], 3),
        ])
    return markdown_table(header, body)
