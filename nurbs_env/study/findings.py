"""The paper's findings (Section 4) checked one by one against a reproduction's numbers.

Each check returns a :class:`Finding`: the paper's claim, a verdict (``agree``, ``partly``,
``disagree`` or ``n/a``) and the evidence with the numbers and the criterion used. The criteria
are stated in the evidence text, so a reader can disagree with a threshold and still use the
numbers.

Which PSO-WC: with the paper's rule (switch at fitness 0.1) PSO-WC never switches on this
problem (the fitness bound is about 0.069) and is PSO-C; the claims about PSO-WC are therefore
checked on ``pso-wc-alt`` when the study has it (:data:`COMPROMISE_LABELS`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from . import stats
from .results import StudyData, curves, finals, first_reach_iteration

COMPROMISE_LABELS = ("pso-wc-alt", "pso-wc")
VIA_TOLERANCE = 1e-6  # [m] the curve at u_k against the via position
POPULATION_CONVERGED = 0.9  # population mean fitness / best fitness at which we call it converged
FIRST_ITERATION_CONVERGED = 0.95  # best at iteration 1 / final best: "converged from the first iteration"


@dataclass(frozen=True)
class Finding:
    claim: str
    verdict: str  # "agree", "partly", "disagree", "n/a"
    evidence: str


def _fmt(x: float, digits: int = 3) -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "n/a"
    if isinstance(x, float) and math.isinf(x):
        return "never"
    return f"{x:.{digits}g}"


def compromise_label(data: StudyData) -> str | None:
    return next((lab for lab in COMPROMISE_LABELS if lab in data.labels), None)


def obstacle_scenarios(data: StudyData) -> list[str]:
    """Scenarios whose stored best paths have at least one obstacle."""
    out = []
    for s in data.scenarios:
        rec = next((r for lab in data.labels for r in data.runs(s, lab)), None)
        if rec is not None and data.arrays(rec).get("obstacles", np.zeros((0, 5))).size:
            out.append(s)
    return out


def convergence_iterations(data: StudyData, scenario: str, labels: Sequence[str]):
    """Common target (0.99 x the lowest median final best fitness of ``labels``) and, per label, the
    median over runs of the first iteration at which the best reached it."""
    med_final = {lab: float(np.median(finals(data.runs(scenario, lab)))) for lab in labels}
    target = 0.99 * min(med_final.values())
    iters = {lab: float(np.median([first_reach_iteration(r, target) for r in data.runs(scenario, lab)]))
             for lab in labels}
    return target, iters


def population_ratio(data: StudyData, scenario: str, label: str) -> np.ndarray:
    """(T,) median over runs of population mean fitness / best fitness at each iteration."""
    runs = data.runs(scenario, label)
    return np.nanmedian(curves(runs, "mean_fitness") / curves(runs, "best_fitness"), axis=0)


def _available(data: StudyData, scenario: str, labels: Sequence[str]) -> bool:
    return all(lab in data.labels and data.runs(scenario, lab) for lab in labels)


def check_first_iteration(data: StudyData, scenario: str) -> Finding:
    claim = f"{scenario}: the three PSOs almost converge to the optimum from the first iteration (Fig. 3)"
    labels = [lab for lab in ("pso-w", "pso-c", compromise_label(data)) if lab]
    if not _available(data, scenario, labels):
        return Finding(claim, "n/a", "the study lacks one of PSO-W, PSO-C, PSO-WC")
    parts, ok = [], []
    for lab in labels:
        c = curves(data.runs(scenario, lab), "best_fitness")  # (R, T)
        ratio = float(np.median(c[:, 0] / c[:, -1]))
        ok.append(ratio >= FIRST_ITERATION_CONVERGED)
        parts.append(f"{lab} {_fmt(ratio)}")
    verdict = "agree" if all(ok) else ("partly" if any(ok) else "disagree")
    return Finding(claim, verdict, "median over runs of best fitness at iteration 1 / final best fitness: "
                   + ", ".join(parts) + f" (criterion: >= {FIRST_ITERATION_CONVERGED} for each)")


def check_c_first(data: StudyData, scenario: str) -> Finding:
    wc = compromise_label(data)
    claim = f"{scenario}: PSO-C converges first, then PSO-WC, then PSO-W (Fig. 17)"
    labels = ["pso-c", wc, "pso-w"] if wc else []
    if not wc or not _available(data, scenario, labels):
        return Finding(claim, "n/a", "the study lacks one of PSO-W, PSO-C, PSO-WC")
    target, iters = convergence_iterations(data, scenario, labels)
    order = sorted(labels, key=lambda lab: iters[lab])
    first = min(iters.values())
    c_first = iters["pso-c"] == first
    tie = sum(v == first for v in iters.values()) > 1
    verdict = ("agree" if order == labels and not tie else "partly" if c_first else "disagree")
    evidence = (f"median iteration at which the best reached the common target fitness {target:.4f} "
                f"(0.99 x the lowest median final best): " + ", ".join(f"{lab} {_fmt(iters[lab])}" for lab in labels)
                + f"; order observed: {' < '.join(order)}" + (" (tie for first)" if tie else ""))
    return Finding(claim, verdict, evidence)


def check_w_population(data: StudyData, scenario: str) -> Finding:
    claim = (f"{scenario}: PSO-W's population converges at the final iterations, PSO-C's stays "
             "somewhat far from the optimum (Figs. 4, 18)")
    if not _available(data, scenario, ["pso-w", "pso-c"]):
        return Finding(claim, "n/a", "the study lacks PSO-W or PSO-C")
    w, c = population_ratio(data, scenario, "pso-w"), population_ratio(data, scenario, "pso-c")
    if np.isnan(w[-1]) or np.isnan(c[-1]):
        return Finding(claim, "n/a", "no population fitness recorded")
    reach = np.flatnonzero(w >= POPULATION_CONVERGED)
    a, b = w[-1] >= POPULATION_CONVERGED, w[-1] > c[-1]
    verdict = "agree" if a and b else ("partly" if a or b else "disagree")
    evidence = (f"population mean fitness / best fitness at the last iteration (median over runs): "
                f"PSO-W {_fmt(w[-1])}, PSO-C {_fmt(c[-1])}; at mid-run PSO-W {_fmt(w[len(w) // 2])}; "
                f"PSO-W first reaches {POPULATION_CONVERGED} at iteration "
                f"{int(reach[0]) + 1 if reach.size else 'never'} of {len(w)} "
                f"(criteria: PSO-W's final ratio >= {POPULATION_CONVERGED}, and above PSO-C's)")
    return Finding(claim, verdict, evidence)


def check_compromise(data: StudyData, scenario: str) -> Finding:
    wc = compromise_label(data)
    claim = (f"{scenario}: PSO-WC is a compromise: faster than PSO-W, with a population closer to "
             "the optimum than PSO-C's (Section 4.2, conclusion)")
    if not wc or not _available(data, scenario, ["pso-w", "pso-c", wc]):
        return Finding(claim, "n/a", "the study lacks one of PSO-W, PSO-C, PSO-WC")
    labels = ["pso-c", wc, "pso-w"]
    target, iters = convergence_iterations(data, scenario, labels)
    ratio = {lab: float(population_ratio(data, scenario, lab)[-1]) for lab in labels}

    def between(x, lo_hi):
        lo, hi = sorted(lo_hi)
        return lo <= x <= hi

    speed = between(iters[wc], (iters["pso-c"], iters["pso-w"]))
    pop = between(ratio[wc], (ratio["pso-c"], ratio["pso-w"]))
    verdict = "agree" if speed and pop else ("partly" if speed or pop else "disagree")
    evidence = (f"{wc}: median iterations to the target {target:.4f}: {_fmt(iters[wc])} (PSO-C "
                f"{_fmt(iters['pso-c'])}, PSO-W {_fmt(iters['pso-w'])}); final population mean / best "
                f"fitness {_fmt(ratio[wc])} (PSO-C {_fmt(ratio['pso-c'])}, PSO-W {_fmt(ratio['pso-w'])}) "
                "(criteria: both between PSO-C's and PSO-W's)")
    return Finding(claim, verdict, evidence)


def check_via_points(data: StudyData, scenario: str) -> Finding:
    claim = f"{scenario}: all the via points are fitted (Figs. 5-10, 19-24)"
    runs = [r for lab in data.labels for r in data.runs(scenario, lab)]
    if not runs:
        return Finding(claim, "n/a", "no runs")
    err = max(float(r["via_position_error"]) for r in runs)
    ik = stats.rate([r["ik_success"] for r in runs])
    verdict = "agree" if err <= VIA_TOLERANCE and ik == 1.0 else ("partly" if err <= VIA_TOLERANCE else "disagree")
    return Finding(claim, verdict, f"largest distance between a best curve at u_k and its via position over "
                   f"{len(runs)} runs: {err:.2e} m (criterion <= {VIA_TOLERANCE:g} m); IK succeeded along "
                   f"the best path in {ik:.0%} of the runs")


def check_obstacle(data: StudyData, scenario: str) -> Finding:
    claim = f"{scenario}: the obstacle is avoided (Figs. 19-24)"
    parts, free = [], []
    for lab in data.labels:
        best = data.best_run(scenario, lab)
        if best is None:
            continue
        runs = data.runs(scenario, lab)
        free.append(best["collision_free"])
        parts.append(f"{lab}: best path {'collision-free' if best['collision_free'] else 'collides'} "
                     f"(clearance {_fmt(best['clearance'])} m), {stats.rate([r['collision_free'] for r in runs]):.0%} "
                     "of runs collision-free")
    if not free:
        return Finding(claim, "n/a", "no runs")
    verdict = "agree" if all(free) else ("partly" if any(free) else "disagree")
    return Finding(claim, verdict, "; ".join(parts))


def torque_ranges(arrays) -> tuple[np.ndarray, np.ndarray]:
    """Variation of each joint torque along a path [N m]: (range max - min (6,), IQR over time (6,)).

    The torques are those of the time-optimal (``topp``) trajectory where stored (``topp_torques``),
    else those at the samples under the run's time law. Under the speed law the range is dominated by
    short spikes where the timing changes speed abruptly; the inter-quartile range over time measures
    the variation of the smooth part.
    """
    tau = np.asarray(arrays["topp_torques"] if "topp_torques" in arrays else arrays["torques"])  # (n, 6)
    q1, q3 = np.percentile(tau, [25.0, 75.0], axis=0)  # (6,) each
    return tau.max(axis=0) - tau.min(axis=0), q3 - q1


def _top_two(values: np.ndarray) -> list[int]:
    return sorted((np.argsort(values)[::-1][:2] + 1).tolist())


def check_torques(data: StudyData) -> Finding:
    claim = ("the largest torque variation is on joints 2 and 5, small on joints 1, 3, 4 and 6 "
             "(Figs. 11-16, 25-30)")
    parts, by_range, by_iqr = [], [], []
    for s in data.scenarios:
        for lab in data.labels:
            best = data.best_run(s, lab)
            if best is None:
                continue
            rng, iqr = torque_ranges(data.arrays(best))
            by_range.append(_top_two(rng) == [2, 5])
            by_iqr.append(_top_two(iqr) == [2, 5])
            parts.append(f"{s}/{lab}: largest range on joints {_top_two(rng)}, largest IQR on joints "
                         f"{_top_two(iqr)} (ranges " + "/".join(f"{v:.0f}" for v in rng)
                         + ", IQRs " + "/".join(f"{v:.0f}" for v in iqr) + " N m)")
    if not parts:
        return Finding(claim, "n/a", "no runs")
    hits = [a and b for a, b in zip(by_range, by_iqr)]
    verdict = "agree" if all(hits) else ("partly" if any(by_range) or any(by_iqr) else "disagree")
    return Finding(claim, verdict, "variation of each joint torque along the best path (its time-optimal `topp` "
                   "trajectory where stored), joints 1-6, as range "
                   "(max - min) and as inter-quartile range over time (robust to the spikes at abrupt speed "
                   "changes): " + "; ".join(parts) + " (criterion: joints 2 and 5 largest by both measures)")


def check_times(data: StudyData, scenario: str, slowest: str | None, fastest: str | None, claim: str) -> Finding:
    labels = [lab for lab in ("pso-w", "pso-c", "pso-wc") if data.runs(scenario, lab)]
    if len(labels) < 3:
        return Finding(claim, "n/a", "the study lacks one of PSO-W, PSO-C, PSO-WC")
    t = {lab: float(np.mean(finals(data.runs(scenario, lab), "wall_time"))) for lab in labels}
    ok = []
    if slowest:
        ok.append(max(t, key=t.get) == slowest)
    if fastest:
        ok.append(min(t, key=t.get) == fastest)
    verdict = "agree" if all(ok) else "disagree"
    return Finding(claim, verdict, "mean seconds per run: " + ", ".join(f"{lab} {t[lab]:.3g}" for lab in labels)
                   + " (our evaluation time hardly depends on the variant: these differences are mostly "
                   "noise, unlike the paper's, which it traces to IK iterations)")


def check_paper_switch(data: StudyData) -> Finding:
    claim = "PSO-WC with the paper's rule switches to the inertia rule once the fitness reaches 0.1"
    runs = [r for s in data.scenarios for r in data.runs(s, "pso-wc")]
    if not runs:
        return Finding(claim, "n/a", "the study has no pso-wc runs")
    switched = sum(r.get("switch_iteration") is not None for r in runs)
    best = max(float(r["best_fitness"]) for r in runs)
    bound = max(float(r["fitness_bound"]) for r in runs)
    same = []
    for s in data.scenarios:
        c = {r["spec"]["seed"]: r["best_fitness"] for r in data.runs(s, "pso-c")}
        same += [c.get(r["spec"]["seed"]) == r["best_fitness"] for r in data.runs(s, "pso-wc")]
    identical = f"; its final fitness equals PSO-C's of the same seed in {sum(same)}/{len(same)} runs" if same else ""
    return Finding(claim, "disagree" if switched == 0 else "agree",
                   f"switched in {switched}/{len(runs)} runs: the best fitness reached is {best:.4f} and no path can "
                   f"exceed the bound {bound:.4f} < 0.1, so with this rule PSO-WC is PSO-C{identical}")


def reproduce_findings(data: StudyData) -> list[Finding]:
    """Every check of the paper's findings that the study's scenarios allow."""
    out: list[Finding] = []
    obstacles = obstacle_scenarios(data)
    free = [s for s in data.scenarios if s not in obstacles]
    for s in free:
        out.append(check_first_iteration(data, s))
    for s in obstacles:
        out.append(check_c_first(data, s))
    for s in data.scenarios:
        out.append(check_w_population(data, s))
        out.append(check_compromise(data, s))
    for s in data.scenarios:
        out.append(check_via_points(data, s))
    for s in obstacles:
        out.append(check_obstacle(data, s))
    out.append(check_torques(data))
    for s in free:
        out.append(check_times(data, s, "pso-c", "pso-w",
                               f"{s}: PSO-C takes the most time per run, PSO-W the least (Table 3)"))
    for s in obstacles:
        out.append(check_times(data, s, None, "pso-w", f"{s}: PSO-W takes the least time per run (Table 4)"))
    out.append(check_paper_switch(data))
    return out
