"""The one-page Markdown report of a study: set-up, tables, figures, findings, distributions."""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence

from .._untrusted import escape_controls
from . import stats
from .findings import Finding, compromise_label
from .results import StudyData, finals

VERDICT = {"agree": "**Agree**", "partly": "**Partly**", "disagree": "**Disagree**", "n/a": "n/a"}
CLUSTER_GAP_RATIO = 4.0  # a largest gap this many times the median spacing is reported as two clusters


def _img(path: str, alt: str) -> str:
    return f"![{alt}]({path})\n"


def _failed_section(data: StudyData) -> list[str]:
    """The failed runs and the values flagged on reading (:attr:`StudyData.flags`), escaped for markdown."""
    flags = data.flags
    lines = [] if not flags else [
        "## Values flagged on reading", "",
        f"{len(flags)} value(s) of the stored records cannot be right (a record edited by hand, or a bug); the tables "
        "show them as stored.", ""] + [f"- {escape_controls(f)}" for f in flags] + [""]
    if not data.failed:
        return lines
    lines += ["## Failed runs", "",
             f"{len(data.failed)} run(s) raised; their records (error and traceback) are in `runs/`. "
             "The tables and figures use the successful runs only. Rerun with `--retry-failed` after a fix.", ""]
    lines += [f"- `{escape_controls(r['key'])}`: {escape_controls(r.get('error', '?'))}" for r in data.failed]
    return lines + [""]


def distribution_lines(data: StudyData, scenario: str) -> list[str]:
    """Per label: quartiles and, when the largest gap between sorted final fitnesses is wide, the two
    clusters it separates."""
    out = []
    for lab in data.labels:
        fit = finals(data.runs(scenario, lab))
        if fit.size == 0:
            continue
        s = stats.summary(fit)
        text = (f"- {lab}: {s['n']} runs, min {s['min']:.4f}, Q1 {s['q1']:.4f}, median {s['median']:.4f}, "
                f"Q3 {s['q3']:.4f}, max {s['max']:.4f}")
        split = stats.largest_gap_split(fit)
        if split and split["gap_ratio"] >= CLUSTER_GAP_RATIO:
            text += (f"; two clusters split at {split['threshold']:.4f}: {split['n_low']} runs near "
                     f"{split['median_low']:.4f} and {split['n_high']} near {split['median_high']:.4f}")
        out.append(text)
    return out


def why_runs_lines(data: StudyData, comparisons: int) -> list[str]:
    """Why R runs: the smallest p-value an exact two-sided Mann-Whitney test can reach with R vs R,
    and the cluster sizes of the bimodal final fitness seen in this study."""
    runs = data.config["runs"]
    p_min = stats.min_p_value(runs, runs)
    need = next(r for r in range(2, 60) if stats.min_p_value(r, r) * comparisons < 0.01)
    smaller = []
    for s in data.scenarios:
        for lab in data.labels:
            split = stats.largest_gap_split(finals(data.runs(s, lab)))
            if split and split["gap_ratio"] >= CLUSTER_GAP_RATIO:
                smaller.append(min(split["n_low"], split["n_high"]))
    clusters = (f"in this study {len(smaller)} of the {len(data.scenarios) * len(data.labels)} (scenario, variant) "
                f"distributions split into two clusters, the smaller holding {min(smaller)}-{max(smaller)} of the "
                f"{runs} runs" if smaller else "no distribution of this study splits into clear clusters")
    return [
        f"With R = {runs} runs per variant, the smallest two-sided p-value an exact Mann-Whitney test can "
        f"give for R vs R is {p_min:.2g} (R = 3 cannot go below 0.1, R = 4 below 0.029); with "
        f"{comparisons} comparisons and a Bonferroni correction, p < 0.01 needs R >= {need}. The final "
        f"fitness is bimodal on this problem (the runs end in one of a few basins): {clusters}. With fewer "
        "runs the median jumps from one cluster to the other with the seeds, so the tables give quartiles "
        "and the box plots every run. R = 10 (the default) is the smallest round number that meets both "
        "needs, and the whole study still runs in a few minutes on two cores.",
    ]


def reproduce_report(data: StudyData, rows: Sequence[Mapping], findings: Sequence[Finding],
                     figures: Mapping[str, Mapping[str, str]], tables_md: Mapping[str, str],
                     titles: Mapping[str, str]) -> str:
    cfg = data.config
    wc = compromise_label(data)
    bound = max((float(r["fitness_bound"]) for r in data.records), default=math.nan)
    total = sum(float(r["wall_time"]) for r in data.records)
    alt_cfg = next((v["config"] for v in cfg["variants"] if v["label"] == "pso-wc-alt"), {})
    trigger = ", ".join(f"{k}={v}" for k, v in alt_cfg.items()) or "none"
    lines = [
        "# Reproduction: NURBS-PSO path planning of the KUKA KR15",
        "",
        f"Protocol of the paper (Section 4): PSO-W, PSO-C and PSO-WC, {cfg['popsize']} particles, "
        f"{cfg['iterations']} iterations ({cfg['popsize'] * cfg['iterations']} evaluations per run), NURBS "
        f"weights in the scenario's bounds, R = {cfg['runs']} runs per variant and scenario (seeds "
        f"{cfg['seed']}..{cfg['seed'] + cfg['runs'] - 1}), scenarios {', '.join(data.scenarios)}. "
        f"{len(data.records)} runs stored, {len(data.failed)} failed; {total:.1f} s of optimisation in all.",
        "",
        "## PSO-WC's switch",
        "",
        f"The paper switches PSO-WC from the constriction to the inertia rule when the fitness 1 / (1 + f) "
        f"reaches 0.1. On this problem no path can: every path passes through the via points, which bounds "
        f"its fitness by {bound:.4f} (`PathProblem.fitness_bound()`). With the paper's rule (`pso-wc`) PSO-WC "
        f"therefore never switches and is PSO-C: the same seed gives the very same run. We also run "
        f"`pso-wc-alt`, which switches on another trigger ({trigger}): "
        "after that many iterations without improvement of the best, i.e. once the fast constriction phase has "
        "found its basin, which is what the paper's threshold stands for, without depending on the scale of "
        f"the cost. The figures show all four variants, `pso-wc` dashed (it lies on PSO-C); the findings "
        f"below judge the paper's claims about PSO-WC on `{wc}`.",
        "",
    ]
    lines += ["## Findings of the paper, point by point", ""]
    lines += [f"{i}. {f.claim}: {VERDICT[f.verdict]}. {f.evidence}." for i, f in enumerate(findings, 1)]
    lines += [""]
    for s in data.scenarios:
        fig = figures.get(s, {})
        lines += [f"## Scenario `{s}`", "", "### Performance (paper's Table {})".format(
            3 if "free" in s else 4), "", tables_md[s], ""]
        lines += ["### Convergence (median and inter-quartile band over the runs)", ""]
        for key, alt in (("convergence_best", "best particle"), ("convergence_population", "population mean")):
            if key in fig:
                lines.append(_img(fig[key], f"{s} convergence of the {alt}"))
        lines += ["### Distribution of the final best fitness", ""]
        if "final_fitness" in fig:
            lines.append(_img(fig["final_fitness"], f"{s} final fitness"))
        lines += distribution_lines(data, s) + [""]
        lines += ["### Best path of each variant", ""]
        for lab in data.labels:
            best = data.best_run(s, lab)
            if best is None:
                continue
            same = next((other for other in data.labels[:data.labels.index(lab)]
                         if (b := data.best_run(s, other)) is not None and b["best_weights"] == best["best_weights"]),
                        None)
            lines.append(f"**{titles.get(lab, lab)}**: seed {best['spec']['seed']}, fitness "
                         f"{best['best_fitness']:.4f}, {best['collisions']} samples in collision, IK "
                         f"{'succeeded' if best['ik_success'] else 'failed'}"
                         + (f"; the very path of {same} (same weights), drawn above." if same else ".") + "\n")
            laws = best.get("time_laws")
            if laws:
                lines.append("f_t and the largest |torque| per joint (joints 1-6): " + "; ".join(
                    f"`{law}` {laws[law]['time']:.2f} s, " + "/".join(f"{v:.0f}" for v in laws[law]["max_torque"])
                    + " N m" for law in ("speed", "topp")) + ".\n")
            if same:
                continue
            for key in ("path", "dynamics", "topp"):
                if f"{lab}_{key}" in fig:
                    lines.append(_img(fig[f"{lab}_{key}"], f"{s} {lab} {key}"))
        lines.append("")
    lines += ["## Why R runs", ""] + why_runs_lines(data, max(1, len(data.labels) - 1)) + [""]
    lines += _failed_section(data)
    lines += ["## Files", "",
              "`runs/*.json` and `runs/*.npz`: one record and the best path's arrays per run (the raw data); "
              "`history.csv`: every iteration of every run; `runs.csv`: one row per run; `best_weights.json`: "
              "the weights of every run and the best per variant; `table.csv` and `table_<scenario>.md`: the "
              "tables above; `figures/`: the figures. `nurbs-env plot DIR` redraws all of it from `runs/` alone.",
              ""]
    return "\n".join(lines)


def compare_report(data: StudyData, rows: Sequence[Mapping], summary_md: str,
                   figures: Mapping[str, str], target: float, reference: str,
                   sections: Sequence[str] = ()) -> str:
    cfg = data.config
    s = data.scenarios[0]
    lines = [
        f"# Optimiser comparison on `{s}`",
        "",
        f"{len(cfg['optimizers'])} optimisers x {cfg['seeds']} seeds (from {cfg['seed']}), "
        f"{cfg['budget']} evaluations per run, population {cfg['popsize']}. {len(data.records)} runs stored, "
        f"{len(data.failed)} failed.",
        "",
        "## Summary", "",
        f"Median [Q1, Q3] of the final best fitness; success = collision-free and IK succeeded along the best "
        f"path; evaluations to target = median over the runs that reached fitness {target:.4f} "
        f"({'given' if cfg.get('target') is not None else 'the median final fitness of ' + reference}), with "
        f"the fraction that did; Mann-Whitney U (two-sided, scipy) of the final fitness against {reference}, "
        "A12 = P(this > reference).",
        "",
        summary_md,
    ]
    sig = [r for r in rows if not math.isnan(r[f"mannwhitney_p_vs_{reference}"])]
    if sig:
        lines.append("")
        for r in sig:
            a12, p = r[f"A12_vs_{reference}"], r[f"mannwhitney_p_vs_{reference}"]
            side = "tends above" if a12 > 0.5 else "tends below" if a12 < 0.5 else "level with"
            lines.append(f"- {r['optimizer']}: final fitness {side} {reference}'s (A12 = {a12:.2f}), p = {p:.3g}, "
                         + ("significant at 0.05" if p < 0.05 else "not significant at 0.05"))
    inexact = [r["optimizer"] for r in rows if not r.get("budget_exact", True)]
    lines += ["", f"Budget: every run used exactly {cfg['budget']} evaluations (a last population cut where "
              f"{cfg['popsize']} does not divide it)." if not inexact else
              f"Budget: runs of {', '.join(inexact)} used fewer than {cfg['budget']} evaluations without stopping "
              "themselves (see `results.csv`, column evaluations)."]
    lines += ["", f"The smallest p an exact test can reach with {cfg['seeds']} vs {cfg['seeds']} runs is "
              f"{stats.min_p_value(cfg['seeds'], cfg['seeds']):.2g}.", ""]
    lines += ["## Figures", ""]
    if "best_vs_evaluations" in figures:
        lines.append(_img(figures["best_vs_evaluations"], "best so far against evaluations"))
    if "final_fitness" in figures:
        lines.append(_img(figures["final_fitness"], "final fitness"))
    lines += ["", "## Distributions", ""] + distribution_lines(data, s) + [""]
    lines += list(sections)
    lines += _failed_section(data)
    lines += ["## Files", "", "`results.csv`: one row per run; `history.csv`: every iteration; `summary.csv` / "
              "`summary.md`: the table above; `best_weights.json`; `runs/`: the raw records. "
              "`nurbs-env plot DIR` redraws everything from `runs/`.", ""]
    return "\n".join(lines)


def relpath(path: os.PathLike | str, root: os.PathLike | str) -> str:
    return os.path.relpath(path, root).replace(os.sep, "/")
