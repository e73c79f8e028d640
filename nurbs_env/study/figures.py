"""The study's figures, drawn from stored runs alone (matplotlib, extra ``nurbs-env[plot]``).

Every function takes a :class:`~nurbs_env.study.results.StudyData` (or one run's arrays) and a
file path, draws one PNG through matplotlib's object API (no pyplot, no global backend) and
returns the path. The path figures use :func:`nurbs_env.plotting.draw_scene`, the same scene
drawing as the environment's renderer.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from .._safe_files import check_regular, replace_with
from . import stats
from .results import StudyData, curves, finals, on_evaluation_grid

COLORS = {"pso-w": "#1f77b4", "pso-c": "#d62728", "pso-wc": "#2ca02c", "pso-wc-alt": "#9467bd",
          "cma": "#ff7f0e", "random": "#7f7f7f", "sb3-ppo": "#8c564b", "sb3-sac": "#e377c2",
          "sb3-td3": "#17becf", "pso": "#bcbd22", "cma-ipop": "#fdae6b", "cma-bipop": "#e6550d",
          # the outside plug-ins: darker shades, none shared with the above
          "pyswarms": "#393b79", "ng:NGOpt": "#000000", "ng:TwoPointsDE": "#637939", "ng:PSO": "#8c6d31",
          "ng:TBPSA": "#843c39", "ng:CMA": "#7b4173", "optuna:tpe": "#e7ba52", "optuna:cmaes": "#ce6dbd"}
_FALLBACK = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2",
             "#7f7f7f", "#bcbd22", "#17becf")
DASHED = {"pso-wc"}  # drawn dashed: with the paper's rule it coincides with PSO-C
DPI = 110


def _figure(width: float, height: float, **pads: float):
    """A figure whose layout engine (constrained layout) keeps every label, tick label and title
    inside it, whatever the width of the tick labels; ``pads``: the engine's ``w_pad``, ``h_pad``,
    ``wspace``, ``hspace``."""
    try:
        from matplotlib.figure import Figure
    except ImportError as exc:  # pragma: no cover - matplotlib is in the dev venv
        raise ImportError("the study's figures need matplotlib: pip install 'nurbs-env[plot]'") from exc
    fig = Figure(figsize=(width, height), dpi=DPI, layout="constrained")
    fig.get_layout_engine().set(**{"w_pad": 0.06, "h_pad": 0.06, **pads})
    return fig


def _short_log_labels(axis) -> None:
    """Short tick labels on a log ``axis``: plain numbers from 1e-3 to 1e5 (20, 300, 0.05 rather
    than 2 x 10^1, whose width made neighbours overlap), 10^k outside. Ticks between the decades
    are labelled only where at most one power of 10 lies inside the axis (all of them where the axis
    spans under 0.4 decade, else those at 1, 2, 3, 4, 6 x 10^k), as matplotlib's own log labels."""
    from matplotlib.ticker import LogFormatter

    class Short(LogFormatter):
        def _num_to_string(self, x, vmin, vmax):
            if 1e-3 <= x < 1e5:
                return f"{x:.4g}"
            k = np.log10(x)
            return f"$10^{{{int(round(k))}}}$" if abs(k - round(k)) < 1e-9 else f"{x:.1g}"

    axis.set_major_formatter(Short())
    axis.set_minor_formatter(Short(labelOnlyBase=False, minor_thresholds=(1, 0.4)))


def color(label: str, labels: Sequence[str] = ()) -> str:
    if label in COLORS:
        return COLORS[label]
    i = list(labels).index(label) if label in labels else abs(hash(label))
    return _FALLBACK[i % len(_FALLBACK)]


def _save(fig, path: str | os.PathLike) -> Path:
    """``fig`` as a PNG at ``path``, atomically; only a missing path or a regular file is replaced
    (:func:`nurbs_env._safe_files.check_regular`)."""
    path = check_regular(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp.png")
    try:
        fig.savefig(tmp, format="png")
        replace_with(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return path


def _band(ax, x, c, label, col, dashed=False):
    med, q1, q3 = stats.band(c)
    ax.plot(x, med, color=col, linestyle="--" if dashed else "-", linewidth=1.8, label=label)
    ax.fill_between(x, q1, q3, color=col, alpha=0.15, linewidth=0)


# -- reproduce -----------------------------------------------------------------------------------
def convergence(data: StudyData, scenario: str, field: str, path, titles: Mapping[str, str] = {}) -> Path:
    """Median (line) and inter-quartile band (shade) over the runs of ``field`` per iteration.

    ``field``: ``"best_fitness"`` (best particle so far, paper Figs. 3 and 17) or
    ``"mean_fitness"`` (mean fitness of the population, Figs. 4 and 18).
    """
    fig = _figure(6.4, 4.0)
    ax = fig.add_subplot()
    for label in data.labels:
        runs = data.runs(scenario, label)
        if not runs:
            continue
        c = curves(runs, field)  # (R, T)
        x = np.arange(1, c.shape[1] + 1)
        _band(ax, x, c, f"{titles.get(label, label)} (R={len(runs)})", color(label, data.labels),
              label in DASHED)
    what = "best particle (best so far)" if field == "best_fitness" else "population mean"
    ax.set_title(f"{scenario}: fitness of the {what}, median and IQR over runs", fontsize=10, wrap=True)
    ax.set_xlabel("iteration")
    ax.set_ylabel("fitness 1 / (1 + f)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="lower right")
    return _save(fig, path)


def final_distribution(data: StudyData, scenario: str, path, field: str = "best_fitness",
                       bound: float | None = None, titles: Mapping[str, str] = {}) -> Path:
    """Box plot with every run as a point (strip) of the final best fitness per optimiser."""
    labels = [lab for lab in data.labels if data.runs(scenario, lab)]
    fig = _figure(max(4.8, 1.3 * len(labels) + 1.5), 4.0)
    ax = fig.add_subplot()
    values = [finals(data.runs(scenario, lab), field) for lab in labels]
    if labels:
        ax.boxplot(values, positions=np.arange(len(labels)), widths=0.5, showfliers=False)
        for i, (lab, v) in enumerate(zip(labels, values)):
            jitter = np.linspace(-0.18, 0.18, v.size) if v.size > 1 else np.zeros(1)  # deterministic
            ax.plot(i + jitter, v, "o", color=color(lab, data.labels), alpha=0.75, markersize=4)
        ax.set_xticks(np.arange(len(labels)), [titles.get(lab, lab).split(" (")[0] for lab in labels],
                      fontsize=8)
    if bound is not None:
        ax.axhline(bound, color="k", linestyle=":", linewidth=1, label=f"fitness bound {bound:.4f}")
        ax.legend(fontsize=7, loc="lower right")
    ax.set_ylabel("final best fitness")
    ax.set_title(f"{scenario}: final best fitness of every run", fontsize=10, wrap=True)
    ax.grid(alpha=0.3, axis="y")
    return _save(fig, path)


def path_figure(arrays: Mapping[str, np.ndarray], path, title: str, robot=None) -> Path:
    """The best path in 3-D and in its xy and xz projections: arm at a few poses, via points,
    obstacles (paper Figs. 5-10 and 19-24)."""
    from nurbs_env.plotting import draw_scene

    if robot is None:
        from nurbs_env.robots import kr15

        robot = kr15()
    fig = _figure(12.0, 4.2, wspace=0.06, h_pad=0.12)
    scene = dict(path=arrays["poses"], via_points=arrays["via_poses"], robot=robot, joints=arrays["joints"],
                 obstacles=arrays["obstacles"] if arrays["obstacles"].size else None)
    ax3 = fig.add_subplot(1, 3, 1, projection="3d")
    draw_scene(ax3, **scene)
    ax3.set_title("3-D", fontsize=9)
    for i, plane in enumerate(("xy", "xz")):
        ax = fig.add_subplot(1, 3, i + 2)
        draw_scene(ax, plane=plane, **scene)
        ax.set_title(f"{plane} projection", fontsize=9)
        ax.grid(alpha=0.3)
    fig.suptitle(title, fontsize=10, wrap=True)
    return _save(fig, path)


def dynamics_figure(arrays: Mapping[str, np.ndarray], path, title: str) -> Path:
    """Joint torques [N m] and the end-effector quaternion (w, x, y, z) against time [s] along the
    best path, one panel each (paper Figs. 11-16 and 25-30)."""
    fig = _figure(11.0, 3.8, wspace=0.04)
    t, tau, quat = arrays["times"], arrays["torques"], arrays["poses"][:, 3:]  # (n,), (n, 6), (n, 4)
    ax = fig.add_subplot(1, 2, 1)
    for j in range(tau.shape[1]):
        ax.plot(t, tau[:, j], linewidth=1.4, label=f"joint {j + 1}")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("torque [N m]")
    ax.set_title("joint torques", fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, ncols=3)
    ax = fig.add_subplot(1, 2, 2)
    for j, name in enumerate("wxyz"):
        ax.plot(t, quat[:, j], linewidth=1.4, label=f"q{name}")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("quaternion component")
    ax.set_title("end-effector orientation", fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, ncols=4)
    fig.suptitle(title, fontsize=10, wrap=True)
    return _save(fig, path)


def trajectory_figure(arrays: Mapping[str, np.ndarray], path, title: str, caption: str) -> Path:
    """The best path's time-optimal (``topp``) trajectory against time [s]: joint velocities [rad/s],
    accelerations [rad/s^2] and torques [N m], one panel each; ``caption`` (the limits) below."""
    fig = _figure(13.0, 4.0, wspace=0.04)
    t = arrays["topp_times"]
    for i, (key, name, unit) in enumerate((("topp_velocities", "joint velocities", "rad/s"),
                                           ("topp_accelerations", "joint accelerations", "rad/s^2"),
                                           ("topp_torques", "joint torques", "N m"))):
        ax = fig.add_subplot(1, 3, i + 1)
        for j in range(arrays[key].shape[1]):
            ax.plot(t, arrays[key][:, j], linewidth=1.2, label=f"joint {j + 1}")
        ax.set_xlabel("time [s]")
        ax.set_ylabel(f"[{unit}]")
        ax.set_title(name, fontsize=9)
        ax.grid(alpha=0.3)
        if i == 2:
            ax.legend(fontsize=7, ncols=3)
    fig.suptitle(title, fontsize=10, wrap=True)
    fig.supxlabel(caption, fontsize=8, wrap=True)  # below the panels, in the layout
    return _save(fig, path)


# -- compare -------------------------------------------------------------------------------------
def evaluation_grid(data: StudyData, points: int = 200) -> np.ndarray:
    """(G,) evaluation counts from the smallest first iteration to the budget."""
    first = min((int(r["history"]["evaluations"][0]) for r in data.records if r["history"]["evaluations"]),
                default=1)
    return np.unique(np.linspace(first, data.config["budget"], points).round())


def best_vs_evaluations(data: StudyData, path, target: float | None = None) -> Path:
    """Best-so-far fitness against evaluations: median and IQR band over seeds per optimiser."""
    scenario = data.scenarios[0]
    grid = evaluation_grid(data)
    fig = _figure(6.4, 4.0)
    ax = fig.add_subplot()
    for label in data.labels:
        runs = data.runs(scenario, label)
        if not runs:
            continue
        c = on_evaluation_grid(runs, grid)  # (R, G)
        keep = ~np.isnan(c).any(axis=0)  # (G,) where every run has a value
        if keep.any():
            _band(ax, grid[keep], c[:, keep], f"{label} (n={len(runs)})", color(label, data.labels))
    if target is not None:
        ax.axhline(target, color="k", linestyle=":", linewidth=1, label=f"target {target:.4f}")
    ax.set_xlabel("objective evaluations")
    ax.set_ylabel("best fitness so far")
    ax.set_title(f"{scenario}: best so far, median and IQR over seeds", fontsize=10, wrap=True)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="lower right")
    return _save(fig, path)


# -- anytime (fixed target, fixed budget) -----------------------------------------------------------
def ecdf_figure(rows: Sequence[Mapping], scenario: str, labels: Sequence[str], path, title: str,
                notes: Mapping[str, str] | None = None) -> Path:
    """Fixed-target ECDF: fraction of (run, target) pairs reached against evaluations (log x);
    ``rows`` are :attr:`nurbs_env.study.anytime.Anytime.ecdf` rows; ``notes``: label -> text shown
    after it in the legend (e.g. its infeasible runs)."""
    fig = _figure(6.4, 4.0)
    ax = fig.add_subplot()
    for label in labels:
        sel = [r for r in rows if r["scenario"] == scenario and r["optimizer"] == label]
        if sel:
            ax.step([r["evaluations"] for r in sel], [r["fraction"] for r in sel], where="post",
                    color=color(label, labels), linewidth=1.8,
                    label=f"{label} ({notes[label]})" if notes and notes.get(label) else label)
    ax.set_xscale("log")
    _short_log_labels(ax.xaxis)
    ax.set_ylim(-0.02, 1.02)
    ax.set_xlabel("objective evaluations")
    ax.set_ylabel("fraction of (run, target) pairs reached")
    ax.set_title(title, fontsize=10, wrap=True)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="upper left")
    return _save(fig, path)


def fixed_budget_figure(rows: Sequence[Mapping], scenario: str, labels: Sequence[str], path, title: str,
                        ylabel: str) -> Path:
    """Fixed-budget curves: median (line) and IQR band (shade) over runs against evaluations;
    ``rows`` are :attr:`nurbs_env.study.anytime.Anytime.fixed_budget` rows."""
    fig = _figure(6.4, 4.0)
    ax = fig.add_subplot()
    for label in labels:
        sel = [r for r in rows if r["scenario"] == scenario and r["optimizer"] == label]
        if not sel:
            continue
        x = np.array([r["evaluations"] for r in sel], dtype=np.float64)
        col = color(label, labels)
        ax.plot(x, [r["median"] for r in sel], color=col, linewidth=1.8, label=f"{label} (n={sel[0]['runs']})")
        ax.fill_between(x, [r["q1"] for r in sel], [r["q3"] for r in sel], color=col, alpha=0.15, linewidth=0)
    ax.set_xscale("log")
    ax.set_yscale("log")
    _short_log_labels(ax.xaxis)
    _short_log_labels(ax.yaxis)
    ax.set_xlabel("objective evaluations")
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=10, wrap=True)
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7, loc="upper right")
    return _save(fig, path)


def critical_difference_figure(mean_ranks: Mapping[str, float], cd: float, path, title: str) -> Path:
    """Demšar's critical-difference diagram: optimisers on the mean-rank axis (1 = best, left),
    the Nemenyi critical difference as a bar, and a thick line joining every group of optimisers
    whose mean ranks lie within one CD of each other (not significantly different)."""
    labels = sorted(mean_ranks, key=mean_ranks.get)
    k = len(labels)
    fig = _figure(7.0, 1.6 + 0.28 * k)
    ax = fig.add_subplot()
    ax.set_xlim(-1.2, k + 2.2)  # room for the names on both sides
    ax.set_ylim(-(k + 1) * 0.5, 1.2)
    ax.axis("off")
    ax.hlines(0, 1, k, color="k", linewidth=1)
    for r in range(1, k + 1):
        ax.vlines(r, 0, 0.12, color="k", linewidth=1)
        ax.text(r, 0.22, str(r), ha="center", fontsize=8)
    ax.hlines(0.85, 1, 1 + cd, color="k", linewidth=2)
    ax.text(1 + cd / 2, 0.95, f"CD = {cd:.2f}", ha="center", fontsize=8)
    for i, lab in enumerate(labels):
        y = -0.5 * (i + 1)
        x = mean_ranks[lab]
        side = 0.8 if i < (k + 1) // 2 else k + 0.2
        ax.plot([x, x, side], [0, y, y], color=color(lab, labels), linewidth=1)
        ax.text(side, y, f"{lab} ({x:.2f})", ha="right" if side < 1 else "left", va="center", fontsize=8)
    level = 0
    for i in range(k):  # maximal groups within one CD, drawn once each
        j = max(jj for jj in range(i, k) if mean_ranks[labels[jj]] - mean_ranks[labels[i]] <= cd)
        if j > i and (i == 0 or mean_ranks[labels[j]] - mean_ranks[labels[i - 1]] > cd):
            ax.hlines(-0.12 - 0.12 * level, mean_ranks[labels[i]] - 0.03, mean_ranks[labels[j]] + 0.03,
                      color="k", linewidth=3)
            level += 1
    ax.set_title(title, fontsize=10, wrap=True)
    return _save(fig, path)
