"""Everything a study folder shows, drawn from its stored runs alone (``nurbs-env plot DIR``).

:func:`render_study` reads ``runs/`` and the manifest and (re)writes the raw-data exports
(``runs.csv`` or ``results.csv``, ``history.csv``, ``best_weights.json``), the tables, the figures
under ``figures/`` and ``report.md``. It never runs an optimiser or evaluates a path.
"""

from __future__ import annotations

import os
from pathlib import Path

from optimizers.paper import PAPER_MINUTES, TITLES

from . import figures
from . import tables
from .findings import reproduce_findings
from .report import compare_report, relpath, reproduce_report
from .results import StudyData
from .store import atomic_write_text
from .study_sections import compare_target, exports, render_anytime


def limits_caption(limits) -> str:
    """One line naming the topp law's limits per joint."""
    def row(name, values, unit):
        return f"{name} " + "/".join(f"{v:.3g}" for v in values) + f" {unit}"
    parts = [row("velocity", limits["velocity"], "rad/s"), row("acceleration", limits["acceleration"], "rad/s^2")]
    parts.append(row("torque", limits["torque"], "N m") if limits.get("torque") is not None else "no torque limits")
    return "limits, joints 1-6: " + "; ".join(parts)


def render_reproduce(data: StudyData) -> list[Path]:
    root = data.root
    written = exports(data, root, "runs.csv")
    rows = tables.reproduce_rows(data, PAPER_MINUTES)
    written.append(tables.write_csv(rows, root / "table.csv"))
    tables_md = {}
    for s in data.scenarios:
        tables_md[s] = tables.reproduce_markdown(rows, s, TITLES)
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
            "convergence_best": figures.convergence(data, s, "best_fitness", figdir / f"{s}_convergence_best.png", TITLES),
            "convergence_population": figures.convergence(data, s, "mean_fitness",
                                                    figdir / f"{s}_convergence_population.png", TITLES),
            "final_fitness": figures.final_distribution(data, s, figdir / f"{s}_final_fitness.png", bound=bound,
                                                  titles=TITLES),
        }
        robot, drawn = None, {}
        for lab in data.labels:
            best = data.best_run(s, lab)
            if best is None:
                continue
            same = drawn.get(tuple(best["best_weights"]))
            if same is not None:  # e.g. pso-wc with the paper's rule: PSO-C's very path
                for key in ("path", "dynamics", "topp"):
                    if f"{same}_{key}" in made:
                        made[f"{lab}_{key}"] = made[f"{same}_{key}"]
                continue
            drawn[tuple(best["best_weights"])] = lab
            arrays = data.arrays(best)
            if robot is None:
                from nurbs_env.robots import kr15

                robot = kr15()
            title = f"{s}: best path of {TITLES.get(lab, lab)} (seed {best['spec']['seed']}, " \
                    f"fitness {best['best_fitness']:.4f})"
            made[f"{lab}_path"] = figures.path_figure(arrays, figdir / f"{s}_{lab}_path.png", title, robot)
            made[f"{lab}_dynamics"] = figures.dynamics_figure(
                arrays, figdir / f"{s}_{lab}_torques_quaternion.png",
                f"{s}: best path of {TITLES.get(lab, lab).split(' (')[0]}")
            if "topp_torques" in arrays and "time_laws" in best:
                made[f"{lab}_topp"] = figures.trajectory_figure(
                    arrays, figdir / f"{s}_{lab}_topp_trajectory.png",
                    f"{s}: best path of {TITLES.get(lab, lab).split(' (')[0]}, time-optimal (topp) trajectory, "
                    f"f_t = {best['time_laws']['topp']['time']:.2f} s", limits_caption(best["time_laws"]["limits"]))
        for key, path in made.items():
            f[key] = relpath(path, root)
        written += sorted(set(made.values()))
    findings = reproduce_findings(data)
    anytime_paths, anytime_lines = render_anytime(data, {})
    written += anytime_paths
    text = reproduce_report(data, rows, findings, figs, tables_md, TITLES) + "\n".join(anytime_lines)
    atomic_write_text(root / "report.md", text)
    return written + [root / "report.md"]


def render_compare(data: StudyData) -> list[Path]:
    if data.config.get("suite"):
        from .suite_report import render_suite

        return render_suite(data)
    root = data.root
    written = exports(data, root, "results.csv")
    reference = data.config["reference"]
    target = compare_target(data)
    rows = tables.compare_rows(data, target, reference)
    written.append(tables.write_csv(rows, root / "summary.csv"))
    summary_md = tables.compare_markdown(rows, reference)
    atomic_write_text(root / "summary.md", summary_md)
    written.append(root / "summary.md")
    figs = {}
    if data.records:
        figdir = root / "figures"
        bound = max(float(r["fitness_bound"]) for r in data.records)
        made = {"best_vs_evaluations": figures.best_vs_evaluations(data, figdir / "best_vs_evaluations.png", target),
                "final_fitness": figures.final_distribution(data, data.scenarios[0], figdir / "final_fitness.png",
                                                      bound=bound)}
        for key, path in made.items():
            figs[key] = relpath(path, root)
            written.append(path)
    anytime_paths, anytime_lines = render_anytime(data, {})
    written += anytime_paths
    atomic_write_text(root / "report.md", compare_report(data, rows, summary_md, figs, target, reference,
                                                         sections=anytime_lines))
    return written + [root / "report.md"]


def render_study(root: str | os.PathLike) -> list[Path]:
    """Redraw every export, table, figure and the report of the study in ``root``; the paths written."""
    data = StudyData.load(root)
    if data.kind == "reproduce":
        return render_reproduce(data)
    return render_compare(data)
