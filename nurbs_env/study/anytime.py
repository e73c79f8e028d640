"""Anytime performance, as COCO and IOHprofiler report it: fixed-target runtimes and fixed budgets.

The cost f is minimised. A scenario's *targets* are costs; which ones depends on what is known:

- **Relative to the reference** (where the scenario has one: a built-in suite member, run without
  scenario overrides; :mod:`nurbs_env.scenarios.reference_values`). As COCO measures ``f - f_opt``, the
  targets are the reference cost ``f_ref`` plus log-spaced relative precisions of it, from 1e-1 down to
  1e-3 (K = 21, ten per decade):

      target_k = f_ref (1 + p_k),   p_k = 10 ** (-1 - 2 k / (K - 1)),   k = 0 .. K-1

  The range is where the runs of a study are. The first feasible path a run finds is already within 1e-1 of
  the reference (measured on ``small-v1``: median 0.02-0.07 per member, equal weights 0.08 on ``paper-free``),
  so a coarser target is reached the moment a run becomes feasible and counts only that moment, which the
  infeasible runs already show apart; six such targets (1e0 .. 1e-1 at five per decade) outweighed the
  precisions that separate optimisers, and random search could score above an optimiser whose final costs
  were better. At 800 evaluations the best runs reach about 1e-2; 1e-3 leaves room for longer budgets (the
  reference searches take 75 000).

  A run whose best cost reaches ``f_ref`` (or beats it: a reference is a best-known value) reaches
  every target. The fixed-budget curves show the relative precision ``(f - f_ref) / f_ref``.
- **Relative to the bound** (any other scenario): costs log-spaced in their distance to the bound
  ``f* = 1 / fitness_bound - 1`` (no path through the via points costs less,
  ``PathProblem.fitness_bound()``), from the *baseline* down to a gap of ``precision * f*`` (default
  1 % above the bound):

      target_k = f* + (f_base - f*) * r ** (k / (K - 1)),   r = precision f* / (f_base - f*)

  The baseline ``f_base`` is the cost of equal weights (the plain B-spline through the via points,
  stored with each run as ``baseline_cost``). The fixed-budget curves show the best cost f (per
  scenario) and the relative gap ``(f - f*) / f*`` (pooled).

*Infeasible runs*, whose best path collides with an obstacle or where the IK failed
(``collision_free`` / ``ik_success`` false in the record), reach no target, whatever their cost; they
are counted apart (:attr:`Anytime.areas`). (A best-so-far cost at or below ``2 f_ref`` is feasible
anyway: one sample in collision costs 1000 n.) The exception is a scenario whose reference is itself
infeasible (no feasible path known): there the targets are relative to the least penalised cost known
and every run counts (fewer samples in collision is progress).

- *Runtime* of a run for a target: the evaluations after which its best-so-far cost first is
  <= the target (``inf`` if never); at the resolution of the history, one row per population,
  since a population is evaluated as one batch.
- *ECDF* (fixed target): over (run, target) pairs, the fraction whose runtime is <= x
  evaluations; per scenario, and over a suite by pooling the pairs of every scenario (each with
  its own targets).
- *ECDF area*: the area under the ECDF over ``log10`` evaluations from 1 to the budget ``B``,
  divided by ``log10 B``: the mean over the pairs of ``1 - log(runtime) / log(B)`` (0 for a pair
  not reached). 1 would be every target at the first evaluation; larger is better.
- *ERT* per target: (sum of the runtimes of the successful runs + the evaluations used by the
  unsuccessful ones) / number of successful runs (``inf`` with none), with that number.
- *Fixed budget*: the measure above after x evaluations, median and inter-quartile band over runs;
  over a suite pooled on the relative measure (scale-free: 0.01 is 1 % above the reference or bound).

Every function here takes plain arrays; :func:`study_anytime` applies them to a study's records.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

DEFAULT_TARGETS = 21  # K
DEFAULT_PRECISION = 0.01  # the last bound target is 1 % above the bound
REFERENCE_PRECISIONS = (1e-1, 1e-3)  # the first and last relative precision of the reference targets
ALL = "all"  # the scenario label of the suite-wide aggregate


def reference_targets(reference: float, n: int = DEFAULT_TARGETS,
                      precisions: tuple[float, float] = REFERENCE_PRECISIONS) -> np.ndarray:
    """(n,) cost targets ``reference (1 + p_k)``, ``p_k`` log-spaced from ``precisions[0]`` down to
    ``precisions[1]`` (see the module docstring)."""
    if not (math.isfinite(reference) and reference > 0):
        raise ValueError(f"reference targets need a finite reference cost > 0; got {reference!r}")
    hi, lo = (float(p) for p in precisions)
    if not (hi > lo > 0):
        raise ValueError(f"precisions must be (first, last) with first > last > 0; got {precisions!r}")
    if isinstance(n, bool) or not isinstance(n, int) or n < 2:
        raise ValueError(f"n must be an integer >= 2; got {n!r}")
    p = hi * (lo / hi) ** (np.arange(n) / (n - 1))  # (n,) decreasing
    return reference * (1.0 + p)


def feasible(record: Mapping) -> bool:
    """Whether a run's best path is collision-free and its IK converged (a record without the
    verdicts counts as feasible)."""
    return bool(record.get("collision_free", True)) and bool(record.get("ik_success", True))


def ecdf_area(runtime: np.ndarray, budget: float) -> float:
    """The normalised area under the ECDF of ``runtime`` (any shape, ``inf`` = not reached) over
    ``log10`` evaluations in ``[1, budget]``: the mean of ``1 - log(rt) / log(budget)`` over the pairs,
    0 for a pair not reached (or reached after ``budget``); NaN without pairs."""
    rt = np.asarray(runtime, dtype=np.float64).ravel()
    if rt.size == 0:
        return math.nan
    if not budget > 1:
        raise ValueError(f"budget must be > 1 evaluation; got {budget!r}")
    ok = np.isfinite(rt) & (rt <= budget)
    score = np.where(ok, 1.0 - np.log(np.maximum(np.where(ok, rt, 1.0), 1.0)) / math.log(budget), 0.0)
    return float(score.mean())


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
    """The targets of one scenario: ``baseline`` and ``bound`` costs, the (K,) ``costs``, and the
    ``reference`` cost they are relative to (None: relative to the bound; see the module docstring);
    ``reference_feasible`` false where no feasible path is known (then infeasible runs are not set apart)."""

    scenario: str
    baseline: float
    bound: float
    costs: np.ndarray
    reference: float | None = None
    reference_feasible: bool = True

    @property
    def kind(self) -> str:
        """``"reference"`` or ``"bound"``: what the targets are relative to."""
        return "bound" if self.reference is None else "reference"

    @property
    def basis(self) -> float:
        """The cost the targets are measured from: ``f_ref``, else ``f*``."""
        return self.bound if self.reference is None else self.reference

    def relative_gap(self, cost: np.ndarray) -> np.ndarray:
        """``(f - f*) / f*`` of costs of any shape."""
        return (np.asarray(cost, dtype=np.float64) - self.bound) / self.bound

    def relative_precision(self, cost: np.ndarray) -> np.ndarray:
        """``(f - f_basis) / f_basis`` of costs of any shape (:attr:`basis`)."""
        return (np.asarray(cost, dtype=np.float64) - self.basis) / self.basis


def _history(record: Mapping) -> tuple[np.ndarray, np.ndarray]:
    h = record["history"]
    return (np.asarray(h["evaluations"], dtype=np.float64),
            np.asarray([float(v) for v in h["best_cost"]], dtype=np.float64))


def scenario_targets(records: Sequence[Mapping], scenario: str, n: int = DEFAULT_TARGETS,
                     precision: float = DEFAULT_PRECISION, references: Mapping | None = None) -> ScenarioTargets:
    """The targets of the runs ``records`` of one scenario: relative to the reference where every run
    has the same one (``references``: name -> :class:`~nurbs_env.scenarios.reference_values.Reference`,
    default the package's), else relative to the stored bound, from the stored baseline."""
    if not records:
        raise ValueError(f"scenario {scenario!r} has no successful run to take targets from")
    bounds = {1.0 / float(r["fitness_bound"]) - 1.0 for r in records}
    baselines = {float(r["baseline_cost"]) for r in records}
    if len(bounds) != 1 or len(baselines) != 1:
        raise ValueError(f"the runs of scenario {scenario!r} disagree on the bound {sorted(bounds)} or "
                         f"the baseline {sorted(baselines)}")
    baseline, bound = baselines.pop(), bounds.pop()
    from nurbs_env.scenarios.reference_values import load_references, reference_for

    plain = [r for r in records if "spec" in r and not r["spec"].get("scenario_overrides")]
    if plain and references is None:
        references = load_references()  # refuses references of another objective version
    refs = {reference_for(r["spec"], references) for r in plain} | ({None} if len(plain) < len(records) else set())
    ref = refs.pop() if len(refs) == 1 else None
    if ref is not None:
        return ScenarioTargets(scenario, baseline, bound, reference_targets(ref.cost, n), ref.cost, ref.feasible)
    return ScenarioTargets(scenario, baseline, bound, cost_targets(baseline, bound, n, precision))


@dataclass(frozen=True)
class Anytime:
    """The anytime tables of a study, as rows for CSV (see :func:`study_anytime`).

    Attributes:
        targets: scenario -> its :class:`ScenarioTargets`.
        ecdf: rows ``scenario, optimizer, evaluations, fraction, pairs`` (``scenario = "all"``
            for the pooled suite; only with more than one scenario).
        ert: rows ``scenario, optimizer, target, target_cost, target_gap, ert, successes, runs``
            (``target_gap``: the target minus :attr:`ScenarioTargets.basis`).
        fixed_budget: rows ``scenario, optimizer, evaluations, median, q1, q3, runs`` of the best
            cost (per scenario with bound targets) or of the relative precision
            (:meth:`ScenarioTargets.relative_precision`; scenarios with a reference, and ``"all"``).
        grid: (G,) the evaluation counts of the ECDF and fixed-budget rows.
        areas: rows ``scenario, optimizer, area, pairs, runs, infeasible, targets`` (:func:`ecdf_area`
            over the scenario's budget; ``infeasible`` runs reach no target; ``targets`` the kind).
    """

    targets: dict
    ecdf: list
    ert: list
    fixed_budget: list
    grid: np.ndarray
    areas: list


def study_anytime(data, n_targets: int = DEFAULT_TARGETS, precision: float = DEFAULT_PRECISION,
                  references: Mapping | None = None) -> Anytime:
    """ECDF, ERT, fixed-budget and ECDF-area tables of a :class:`~nurbs_env.study.results.StudyData`
    (``references``: see :func:`scenario_targets`)."""
    grid = np.unique(np.concatenate([_history(r)[0] for r in data.records] or [np.zeros(0)]))  # (G,)
    targets, ecdf_rows, ert_rows, fb_rows, area_rows = {}, [], [], [], []
    pooled: dict[str, list] = {lab: [] for lab in data.labels}  # label -> (R_s, K) runtimes per scenario
    pooled_gap: dict[str, list] = {lab: [] for lab in data.labels}
    pooled_count: dict[str, list] = {lab: [0, 0] for lab in data.labels}  # runs, infeasible runs
    budget_all = max((float(r["evaluations"]) for r in data.records), default=0.0)
    for s in data.scenarios:
        runs_s = [r for lab in data.labels for r in data.runs(s, lab)]
        if not runs_s:
            continue
        t = targets[s] = scenario_targets(runs_s, s, n_targets, precision, references)
        budget = max(float(r["evaluations"]) for r in runs_s)
        for lab in data.labels:
            runs = data.runs(s, lab)
            if not runs:
                continue
            hist = [_history(r) for r in runs]
            ok = np.array([feasible(r) or not t.reference_feasible for r in runs])  # (R,)
            rt = np.stack([runtimes(ev, best, t.costs) for ev, best in hist])  # (R, K)
            rt[~ok] = math.inf  # infeasible runs reach no target
            used = np.array([float(r["evaluations"]) for r in runs])  # (R,)
            pooled[lab].append(rt)
            pooled_count[lab][0] += len(runs)
            pooled_count[lab][1] += int((~ok).sum())
            area_rows.append({"scenario": s, "optimizer": lab, "area": ecdf_area(rt, budget), "pairs": int(rt.size),
                              "runs": len(runs), "infeasible": int((~ok).sum()), "targets": t.kind})
            e, n_ok = ert(rt, used)
            ert_rows += [{"scenario": s, "optimizer": lab, "target": k, "target_cost": float(c),
                          "target_gap": float(c - t.basis), "ert": float(e[k]), "successes": int(n_ok[k]),
                          "runs": len(runs)} for k, c in enumerate(t.costs)]
            ecdf_rows += _ecdf_rows(s, lab, rt, grid)
            best = np.stack([best_on_grid(ev, b, grid) for ev, b in hist])  # (R, G)
            fb_rows += _band_rows(s, lab, best if t.reference is None else t.relative_precision(best), grid)
            pooled_gap[lab].append(t.relative_precision(best))
    if len(targets) > 1:
        kinds = sorted({t.kind for t in targets.values()})
        for lab in data.labels:
            if pooled[lab]:
                every = np.concatenate([rt.ravel() for rt in pooled[lab]])
                ecdf_rows += _ecdf_rows(ALL, lab, every, grid)
                fb_rows += _band_rows(ALL, lab, np.concatenate(pooled_gap[lab]), grid)
                area_rows.append({"scenario": ALL, "optimizer": lab, "area": ecdf_area(every, budget_all),
                                  "pairs": int(every.size), "runs": pooled_count[lab][0],
                                  "infeasible": pooled_count[lab][1], "targets": "+".join(kinds)})
    return Anytime(targets, ecdf_rows, ert_rows, fb_rows, grid, area_rows)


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
