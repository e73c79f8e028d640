"""Anytime performance, as COCO and IOHprofiler report it: fixed-target runtimes and fixed budgets.

The cost f is minimised. A scenario's *targets* are costs log-spaced in their distance to the
scenario's bound ``f* = 1 / fitness_bound - 1`` (no path through the via points costs less,
``PathProblem.fitness_bound()``), from a stated *baseline* down to a gap of ``precision * f*``
(default 1 % above the bound):

    target_k = f* + (f_base - f*) * r ** (k / (K - 1)),   r = precision f* / (f_base - f*),   k = 0 .. K-1

The baseline ``f_base`` is the cost of equal weights (the plain B-spline through the via points,
the path every weight vector ``c * ones`` gives; stored with each run as ``baseline_cost``). Where
that path hits an obstacle its cost holds the obstacle penalty and the targets span more decades.

- *Runtime* of a run for a target: the evaluations after which its best-so-far cost first is
  <= the target (``inf`` if never); at the resolution of the history, one row per population,
  since a population is evaluated as one batch.
- *ECDF* (fixed target): over (run, target) pairs, the fraction whose runtime is <= x
  evaluations; per scenario, and over a suite by pooling the pairs of every scenario (each with
  its own targets).
- *ERT* per target: (sum of the runtimes of the successful runs + the evaluations used by the
  unsuccessful ones) / number of successful runs (``inf`` with none), with that number.
- *Fixed budget*: best-so-far cost after x evaluations, median and inter-quartile band over runs;
  over a suite on the relative gap to the bound ``(f - f*) / f*`` (scale-free: 0.01 is 1 % above
  the bound on any scenario).

Every function here takes plain arrays; :func:`study_anytime` applies them to a study's records.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

DEFAULT_TARGETS = 21  # K
DEFAULT_PRECISION = 0.01  # the last target is 1 % above the bound
ALL = "all"  # the scenario label of the suite-wide aggregate


def cost_targets(baseline: float, bound: float, n: int = DEFAULT_TARGETS,
                 precision: float = DEFAULT_PRECISION) -> np.ndarray:
    """(n,) cost targets from ``baseline`` down to ``bound (1 + precision)`` (see the module docstring)."""
    if not (math.isfinite(baseline) and math.isfinite(bound) and bound > 0):
        raise ValueError(f"targets need a finite baseline and a bound > 0; got baseline={baseline!r}, bound={bound!r}")
    if not (precision > 0 and baseline > bound * (1.0 + precision)):
        raise ValueError(f"targets need a baseline above the last target; got baseline={baseline!r}, "
                         f"bound={bound!r}, precision={precision!r}")
    if isinstance(n, bool) or not isinstance(n, int) or n < 2:
        raise ValueError(f"n must be an integer >= 2; got {n!r}")
    gap = baseline - bound
    return bound + gap * (precision * bound / gap) ** (np.arange(n) / (n - 1))  # (n,) decreasing


def runtimes(evaluations: Sequence[float], best_cost: Sequence[float], targets: np.ndarray) -> np.ndarray:
    """(K,) evaluations at which the best-so-far ``best_cost`` (T,) first is <= each target (K,)."""
    ev = np.asarray(evaluations, dtype=np.float64)  # (T,)
    best = np.asarray(best_cost, dtype=np.float64)  # (T,)
    if ev.shape != best.shape or ev.ndim != 1:
        raise ValueError(f"evaluations and best_cost must be equal-length vectors; got {ev.shape}, {best.shape}")
    hit = best[None, :] <= np.asarray(targets, dtype=np.float64)[:, None]  # (K, T)
    first = hit.argmax(axis=1)  # (K,) first True (0 when none)
    return np.where(hit.any(axis=1), ev[first] if ev.size else math.inf, math.inf)


def ecdf(runtime: np.ndarray, grid: Sequence[float]) -> np.ndarray:
    """(G,) fraction of the runtimes (any shape, ``inf`` = not reached) that are <= each grid point."""
    rt = np.sort(np.asarray(runtime, dtype=np.float64).ravel())  # (N,)
    if rt.size == 0:
        return np.full(len(grid), np.nan)
    return np.searchsorted(rt, np.asarray(grid, dtype=np.float64), side="right") / rt.size


def ert(runtime: np.ndarray, used: Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
    """ERT (K,) and successful runs (K,) from runtimes (R, K) and evaluations used per run (R,)."""
    rt = np.asarray(runtime, dtype=np.float64)  # (R, K)
    u = np.asarray(used, dtype=np.float64)  # (R,)
    if rt.ndim != 2 or u.shape != (rt.shape[0],):
        raise ValueError(f"runtime must be (R, K) and used (R,); got {rt.shape} and {u.shape}")
    ok = np.isfinite(rt)  # (R, K)
    total = np.where(ok, rt, u[:, None]).sum(axis=0)  # (K,)
    n = ok.sum(axis=0)  # (K,)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(n > 0, total / np.maximum(n, 1), math.inf), n


def best_on_grid(evaluations: Sequence[float], best_cost: Sequence[float], grid: Sequence[float]) -> np.ndarray:
    """(G,) best-so-far cost after each grid (G,) number of evaluations (NaN before the first row)."""
    ev = np.asarray(evaluations, dtype=np.float64)
    best = np.asarray(best_cost, dtype=np.float64)
    idx = np.searchsorted(ev, np.asarray(grid, dtype=np.float64), side="right") - 1  # (G,) last row <= x
    return np.where(idx >= 0, best[np.maximum(idx, 0)], np.nan)


# -- a study's runs -------------------------------------------------------------------------------
@dataclass(frozen=True)
class ScenarioTargets:
    """The targets of one scenario: ``baseline`` and ``bound`` costs and the (K,) ``costs``."""

    scenario: str
    baseline: float
    bound: float
    costs: np.ndarray

    def relative_gap(self, cost: np.ndarray) -> np.ndarray:
        """``(f - f*) / f*`` of costs of any shape."""
        return (np.asarray(cost, dtype=np.float64) - self.bound) / self.bound


def _history(record: Mapping) -> tuple[np.ndarray, np.ndarray]:
    h = record["history"]
    return (np.asarray(h["evaluations"], dtype=np.float64),
            np.asarray([float(v) for v in h["best_cost"]], dtype=np.float64))


def scenario_targets(records: Sequence[Mapping], scenario: str, n: int = DEFAULT_TARGETS,
                     precision: float = DEFAULT_PRECISION) -> ScenarioTargets:
    """The targets of the runs ``records`` of one scenario, from their stored baseline and bound."""
    if not records:
        raise ValueError(f"scenario {scenario!r} has no successful run to take targets from")
    bounds = {1.0 / float(r["fitness_bound"]) - 1.0 for r in records}
    baselines = {float(r["baseline_cost"]) for r in records}
    if len(bounds) != 1 or len(baselines) != 1:
        raise ValueError(f"the runs of scenario {scenario!r} disagree on the bound {sorted(bounds)} or "
                         f"the baseline {sorted(baselines)}")
    baseline, bound = baselines.pop(), bounds.pop()
    return ScenarioTargets(scenario, baseline, bound, cost_targets(baseline, bound, n, precision))


@dataclass(frozen=True)
class Anytime:
    """The anytime tables of a study, as rows for CSV (see :func:`study_anytime`).

    Attributes:
        targets: scenario -> its :class:`ScenarioTargets`.
        ecdf: rows ``scenario, optimizer, evaluations, fraction, pairs`` (``scenario = "all"``
            for the pooled suite; only with more than one scenario).
        ert: rows ``scenario, optimizer, target, target_cost, target_gap, ert, successes, runs``.
        fixed_budget: rows ``scenario, optimizer, evaluations, median, q1, q3, runs`` of the best
            cost (per scenario) or of the relative gap to the bound (``"all"``).
        grid: (G,) the evaluation counts of the ECDF and fixed-budget rows.
    """

    targets: dict
    ecdf: list
    ert: list
    fixed_budget: list
    grid: np.ndarray


def study_anytime(data, n_targets: int = DEFAULT_TARGETS, precision: float = DEFAULT_PRECISION) -> Anytime:
    """ECDF, ERT and fixed-budget tables of a :class:`~nurbs_env.study.results.StudyData`."""
    grid = np.unique(np.concatenate([_history(r)[0] for r in data.records] or [np.zeros(0)]))  # (G,)
    targets, ecdf_rows, ert_rows, fb_rows = {}, [], [], []
    pooled: dict[str, list] = {lab: [] for lab in data.labels}  # label -> (R_s, K) runtimes per scenario
    pooled_gap: dict[str, list] = {lab: [] for lab in data.labels}
    for s in data.scenarios:
        runs_s = [r for lab in data.labels for r in data.runs(s, lab)]
        if not runs_s:
            continue
        t = targets[s] = scenario_targets(runs_s, s, n_targets, precision)
        for lab in data.labels:
            runs = data.runs(s, lab)
            if not runs:
                continue
            hist = [_history(r) for r in runs]
            rt = np.stack([runtimes(ev, best, t.costs) for ev, best in hist])  # (R, K)
            used = np.array([float(r["evaluations"]) for r in runs])  # (R,)
            pooled[lab].append(rt)
            e, n_ok = ert(rt, used)
            ert_rows += [{"scenario": s, "optimizer": lab, "target": k, "target_cost": float(c),
                          "target_gap": float(c - t.bound), "ert": float(e[k]), "successes": int(n_ok[k]),
                          "runs": len(runs)} for k, c in enumerate(t.costs)]
            ecdf_rows += _ecdf_rows(s, lab, rt, grid)
            best = np.stack([best_on_grid(ev, b, grid) for ev, b in hist])  # (R, G)
            fb_rows += _band_rows(s, lab, best, grid)
            pooled_gap[lab].append(t.relative_gap(best))
    if len(targets) > 1:
        for lab in data.labels:
            if pooled[lab]:
                ecdf_rows += _ecdf_rows(ALL, lab, np.concatenate([rt.ravel() for rt in pooled[lab]]), grid)
                fb_rows += _band_rows(ALL, lab, np.concatenate(pooled_gap[lab]), grid)
    return Anytime(targets, ecdf_rows, ert_rows, fb_rows, grid)


def _ecdf_rows(scenario: str, label: str, runtime: np.ndarray, grid: np.ndarray) -> list[dict]:
    frac = ecdf(runtime, grid)
    return [{"scenario": scenario, "optimizer": label, "evaluations": int(x), "fraction": float(f),
             "pairs": int(np.size(runtime))} for x, f in zip(grid, frac)]


def _band_rows(scenario: str, label: str, values: np.ndarray, grid: np.ndarray) -> list[dict]:
    """Median and quartiles over runs (rows of ``values`` (R, G)) where every run has a value."""
    rows = []
    for j, x in enumerate(grid):
        col = values[:, j]
        if np.isnan(col).any():
            continue
        q1, med, q3 = np.percentile(col, [25.0, 50.0, 75.0])
        rows.append({"scenario": scenario, "optimizer": label, "evaluations": int(x), "median": float(med),
                     "q1": float(q1), "q3": float(q3), "runs": int(col.size)})
    return rows
