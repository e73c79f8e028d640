"""Everything a study folder shows, drawn from its stored runs alone (``nurbs-env plot DIR``).

:func:`render_study` reads ``runs/`` and the manifest and (re)writes the raw-data exports
(``runs.csv`` or ``results.csv``, ``history.csv``, ``best_weights.json``), the tables, the figures
under ``figures/`` and ``report.md``. It never runs an optimiser or evaluates a path.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from optimizers.paper import PAPER_MINUTES, TITLES

from . import figures as F
from . import tables as T
from .findings import reproduce_findings
from .report import compare_report, relpath, reproduce_report
from .results import StudyData, finals
from .store import atomic_write_text, to_jsonable


def _best_weights(data: StudyData) -> dict:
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


def _exports(data: StudyData, root: Path, runs_name: str) -> list[Path]:
    written = [T.write_csv(T.run_rows(data), root / runs_name),
               T.write_csv(T.history_rows(data), root / "history.csv")]
    path = root / "best_weights.json"
    atomic_write_text(path, json.dumps(to_jsonable(_best_weights(data)), indent=1, sort_keys=True) + "\n")
    return written + [path]


def render_reproduce(data: StudyData) -> list[Path]:
    root = data.root
    written = _exports(data, root, "runs.csv")
    rows = T.reproduce_rows(data, PAPER_MINUTES)
    written.append(T.write_csv(rows, root / "table.csv"))
    tables_md = {}
    for s in data.scenarios:
        tables_md[s] = T.reproduce_markdown(rows, s, TITLES)
        atomic_write_text(root / f"table_{s}.md", tables_md[s])
        written.append(root / f"table_{s}.md")
    figdir = root / "figures"
    figs: dict[str, dict[str, str]] = {}
    bound = max((float(r["fitness_bound"]) for r in data.records), default=None)
    for s in data.scenarios:
        if not any(data.runs(s, lab) for lab in data.labels):
            continue
        f = figs[s] = {}
        made = {
            "convergence_best": F.convergence(data, s, "best_fitness", figdir / f"{s}_convergence_best.png", TITLES),
            "convergence_population": F.convergence(data, s, "mean_fitness",
                                                    figdir / f"{s}_convergence_population.png", TITLES),
            "final_fitness": F.final_distribution(data, s, figdir / f"{s}_final_fitness.png", bound=bound,
                                                  titles=TITLES),
        }
        robot, drawn = None, {}
        for lab in data.labels:
            best = data.best_run(s, lab)
            if best is None:
                continue
            same = drawn.get(tuple(best["best_weights"]))
            if same is not None:  # e.g. pso-wc with the paper's rule: PSO-C's very path
                made[f"{lab}_path"], made[f"{lab}_dynamics"] = made[f"{same}_path"], made[f"{same}_dynamics"]
                continue
            drawn[tuple(best["best_weights"])] = lab
            arrays = data.arrays(best)
            if robot is None:
                from nurbs_env.robots import kr15

                robot = kr15()
            title = f"{s}: best path of {TITLES.get(lab, lab)} (seed {best['spec']['seed']}, " \
                    f"fitness {best['best_fitness']:.4f})"
            made[f"{lab}_path"] = F.path_figure(arrays, figdir / f"{s}_{lab}_path.png", title, robot)
            made[f"{lab}_dynamics"] = F.dynamics_figure(
                arrays, figdir / f"{s}_{lab}_torques_quaternion.png",
                f"{s}: best path of {TITLES.get(lab, lab).split(' (')[0]}")
        for key, path in made.items():
            f[key] = relpath(path, root)
        written += sorted(set(made.values()))
    findings = reproduce_findings(data)
    text = reproduce_report(data, rows, findings, figs, tables_md, TITLES)
    atomic_write_text(root / "report.md", text)
    return written + [root / "report.md"]


def compare_target(data: StudyData) -> float:
    """The configured target, else the median final fitness of the reference (or of all runs)."""
    cfg = data.config
    if cfg.get("target") is not None:
        return float(cfg["target"])
    ref = data.runs(data.scenarios[0], cfg["reference"])
    pool = ref if ref else data.records
    return float(np.median(finals(pool))) if pool else float("nan")


def render_compare(data: StudyData) -> list[Path]:
    root = data.root
    written = _exports(data, root, "results.csv")
    reference = data.config["reference"]
    target = compare_target(data)
    rows = T.compare_rows(data, target, reference)
    written.append(T.write_csv(rows, root / "summary.csv"))
    summary_md = T.compare_markdown(rows, reference)
    atomic_write_text(root / "summary.md", summary_md)
    written.append(root / "summary.md")
    figs = {}
    if data.records:
        figdir = root / "figures"
        bound = max(float(r["fitness_bound"]) for r in data.records)
        made = {"best_vs_evaluations": F.best_vs_evaluations(data, figdir / "best_vs_evaluations.png", target),
                "final_fitness": F.final_distribution(data, data.scenarios[0], figdir / "final_fitness.png",
                                                      bound=bound)}
        for key, path in made.items():
            figs[key] = relpath(path, root)
            written.append(path)
    atomic_write_text(root / "report.md", compare_report(data, rows, summary_md, figs, target, reference))
    return written + [root / "report.md"]


def render_study(root: str | os.PathLike) -> list[Path]:
    """Redraw every export, table, figure and the report of the study in ``root``; the paths written."""
    data = StudyData.load(root)
    if data.kind == "reproduce":
        return render_reproduce(data)
    return render_compare(data)
