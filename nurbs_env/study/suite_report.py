"""The outputs of a suite comparison (optimisers x scenarios x seeds), drawn from its stored runs.

Besides the per-run exports and the anytime section every comparison has, a suite study aggregates:

- ``summary.csv`` / the per-scenario tables: the comparison table of each scenario;
- ``ranks.csv``: per optimiser its mean rank over the scenarios and its rank on each, where a
  scenario's performance is the median final best fitness over the seeds (rank 1 = best);
- ``friedman.json``: Friedman's test over the scenarios (the blocks), Nemenyi's critical
  difference at 0.05;
- ``pairwise.csv``: two-sided Wilcoxon signed-rank tests of every pair over the scenarios, with
  Holm's correction;
- ``figures/critical_difference.png``: the critical-difference diagram;
- ``figures/final_fitness_<scenario>.png``: every run's final best fitness per optimiser.

Only scenarios on which every optimiser has a successful run enter the rank statistics.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from . import figures
from . import ranking
from . import tables
from .report import _failed_section, distribution_lines, relpath
from .results import StudyData, finals
from .store import atomic_write_text, to_jsonable
from .study_sections import compare_target, exports, render_anytime

ALPHA = 0.05


def rank_inputs(data: StudyData) -> tuple[list[str], np.ndarray]:
    """The scenarios with runs of every optimiser, and their (N, k) median final best fitness."""
    blocks, rows = [], []
    for s in data.scenarios:
        fit = [finals(data.runs(s, lab)) for lab in data.labels]
        if all(f.size for f in fit):
            blocks.append(s)
            rows.append([float(np.median(f)) for f in fit])
    return blocks, np.asarray(rows, dtype=np.float64).reshape(len(blocks), len(data.labels))


def render_suite(data: StudyData) -> list[Path]:

    root, cfg = data.root, data.config
    reference = cfg["reference"]
    written = exports(data, root, "results.csv")
    rows, tables_md = [], {}
    for s in data.scenarios:
        r = tables.compare_rows(data, compare_target(data, s), reference, scenario=s)
        rows += r
        tables_md[s] = tables.compare_markdown(r, reference)
    written.append(tables.write_csv(rows, root / "summary.csv"))

    blocks, values = rank_inputs(data)
    figs: dict[str, Path] = {}
    lines_ranks: list[str] = []
    if len(blocks) >= 2 and len(data.labels) >= 2:
        fr = ranking.friedman(values)
        r = ranking.ranks(values)  # (N, k)
        mean = dict(zip(data.labels, fr["mean_ranks"].tolist()))
        cd = ranking.critical_difference(len(data.labels), len(blocks), ALPHA)
        rank_rows = [{"optimizer": lab, "mean_rank": mean[lab],
                      **{f"rank_{s}": float(r[i, j]) for i, s in enumerate(blocks)},
                      **{f"median_fitness_{s}": float(values[i, j]) for i, s in enumerate(blocks)}}
                     for j, lab in enumerate(data.labels)]
        rank_rows.sort(key=lambda row: row["mean_rank"])
        written.append(tables.write_csv(rank_rows, root / "ranks.csv"))
        pairs = ranking.pairwise_wilcoxon(values, data.labels)
        written.append(tables.write_csv(pairs, root / "pairwise.csv"))
        path = root / "friedman.json"
        atomic_write_text(path, json.dumps(to_jsonable({"statistic": fr["statistic"], "p": fr["p"], "k": fr["k"],
                                                        "n_blocks": fr["n_blocks"], "blocks": blocks,
                                                        "mean_ranks": mean, "critical_difference": cd,
                                                        "alpha": ALPHA}), indent=1) + "\n")
        written.append(path)
        figs["cd"] = figures.critical_difference_figure(mean, cd, root / "figures" / "critical_difference.png",
                                                  f"mean rank over {len(blocks)} scenarios (Nemenyi CD at {ALPHA})")
        written.append(figs["cd"])
        header = ["optimizer", "mean rank"] + [f"`{s}`" for s in blocks]
        body = [[row["optimizer"], tables._cell(row["mean_rank"], 3)] + [tables._cell(row[f"rank_{s}"], 2) for s in blocks]
                for row in rank_rows]
        significant = [p for p in pairs if p["p_holm"] < ALPHA]
        lines_ranks = [
            "## Ranks over the suite", "",
            f"Performance on a scenario: the median final best fitness over the {cfg['seeds']} seeds; rank 1 = best, "
            f"ties averaged; {len(blocks)} of {len(data.scenarios)} scenarios have runs of every optimiser.", "",
            tables.markdown_table(header, body),
            f"Friedman test over the scenarios: chi2 = {fr['statistic']:.3f}, p = {fr['p']:.3g} "
            f"(k = {fr['k']}, N = {fr['n_blocks']}). Nemenyi critical difference at {ALPHA}: {cd:.3f} mean ranks.", "",
            f"![critical-difference diagram]({relpath(figs['cd'], root)})", "",
            "Pairwise two-sided Wilcoxon signed-rank tests over the scenarios, Holm-corrected (`pairwise.csv`): "
            + (", ".join(f"{p['a']} vs {p['b']} (p_Holm = {p['p_holm']:.3g})" for p in significant)
               if significant else f"no pair differs at {ALPHA}") + ".", "",
        ]
    else:
        lines_ranks = ["## Ranks over the suite", "", "Ranks need two optimisers and two scenarios with runs of every optimiser: none here.", ""]

    anytime_paths, anytime_lines = render_anytime(data, {})
    written += anytime_paths
    suite = cfg["suite"]
    against = cfg.get("against_reference")
    archived = ([f"Against the reference archive: the runs of {', '.join(against['baselines'])} are the archived ones "
                 f"(`baselines/runs.json`, from the archive of nurbs-env {against['archive_package_version']}; not run "
                 f"here), those of {', '.join(cfg['optimizers'])} were run here; every table, test and figure below is "
                 "that of a full study of all of them. Archived runs carry no per-iteration population statistics "
                 "(NaN in `history.csv`).", ""] if against else [])
    lines = [
        f"# Optimiser comparison on suite `{suite['name']}`", "",
        f"{len(data.labels)} optimisers x {len(data.scenarios)} scenarios x {cfg['seeds']} seeds (from "
        f"{cfg['seed']}), {cfg['budget']} evaluations per run, population {cfg['popsize']}. {len(data.records)} runs "
        f"stored, {len(data.failed)} failed. Scenarios: {', '.join(f'`{s}`' for s in data.scenarios)} "
        "(their TOML files in `scenarios/`).", "",
        _budget_line(rows, cfg), "",
    ] + archived
    lines += lines_ranks + anytime_lines
    lines += ["## Per scenario", ""]
    for s in data.scenarios:
        lines += [f"### `{s}`", "", tables_md[s], ""]
        runs = [r for lab in data.labels for r in data.runs(s, lab)]
        if runs:
            path = figures.final_distribution(data, s, root / "figures" / f"final_fitness_{s}.png",
                                        bound=float(runs[0]["fitness_bound"]))
            written.append(path)
            lines += [f"![{s} final fitness]({relpath(path, root)})", ""]
        lines += distribution_lines(data, s) + [""]
    lines += _failed_section(data)
    lines += ["## Files", "", "`results.csv`: one row per run; `history.csv`: every iteration; `summary.csv`: the "
              "per-scenario tables; `ranks.csv`, `pairwise.csv`, `friedman.json`: the rank statistics; `anytime/`: "
              "ECDF, ERT and fixed-budget tables; `ioh/`: the IOHprofiler export; `runs/`: the raw records. "
              "`nurbs-env plot DIR` redraws everything from `runs/`.", ""]
    atomic_write_text(root / "report.md", "\n".join(lines))
    return written + [root / "report.md"]


def _budget_line(rows, cfg) -> str:
    inexact = sorted({f"{r['optimizer']} on {r['scenario']}" for r in rows if not r.get("budget_exact", True)})
    if not inexact:
        return f"Budget: every run used exactly {cfg['budget']} evaluations."
    return f"Budget: fewer than {cfg['budget']} evaluations without stopping themselves: {', '.join(inexact)}."
