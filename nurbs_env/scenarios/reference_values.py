"""Reference values: the best-known cost of every member of the built-in suites, with the weights that reach it.

A reference is what the anytime targets of a study are measured against (COCO's ``f_opt``; see
:mod:`nurbs_env.study.anytime`): ``f - f_ref`` is the precision a run has reached. The references are
package data (``nurbs_env/scenarios/data/references.json``), one entry per scenario name with

- ``cost``: the best cost found, ``weights``: the (16,)-shaped (generally ``(dim,)``) weight vector that
  evaluates to it (``PathProblem(scenario).evaluate(weights[None]).cost``, CPU float64, bit for bit),
  both stored as exact JSON floats;
- ``feasible``: whether that path is collision-free with the IK converged. A member on which the search
  found no such path (a collision-free path need not exist, see ``random_scenario``) stores the least
  penalised cost it found (obstacle penalty included) with ``feasible`` false;
- ``content_hash``: :func:`~nurbs_env.scenarios.content_hash` of the scenario it was computed on (a run
  uses a reference only for that exact scenario, with no overrides), and ``toml``, the scenario's text;
- ``found_by``: which search found it, and ``search``: the search (below) that produced it.

The file records the :data:`~nurbs_env.objective_version.OBJECTIVE_VERSION` it was computed with; under another
objective :func:`load_references` refuses it with a one-line message (recompute with
``nurbs-env reference SUITE``).

The search (:func:`search_reference`, :data:`SEARCH`): per member, fixed-seed runs of BIPOP-CMA-ES,
IPOP-CMA-ES and PSO-WC (population 20), where none of them found a feasible path two runs of PySwarms'
global-best PSO (extra ``[pyswarms]``; it finds the narrow feasible region of ``random-medium-1``), then a
local CMA-ES run started at the best point found with a small step; the best feasible (collision-free, IK converged) point of all is the reference (else the least
penalised one, refined by the local run). A reference
is a best-known value, not a proven optimum: a run may beat it (and then reaches every target).
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .overrides import content_hash

__all__ = ["REFERENCES_FILE", "SEARCH", "Reference", "compute_references", "load_references",
           "reference_for", "search_reference"]

REFERENCES_FILE = Path(__file__).parent / "data" / "references.json"

#: The reference search per member: (registry name, seeds, evaluations per run) of the global runs; the
#: fallback runs, made only where those found no feasible path; then the local run (CMA-ES from the best
#: point, ``sigma0`` as a fraction of the range). 75 000 evaluations (85 000 with the fallback).
SEARCH: dict[str, Any] = {
    "popsize": 20,
    "runs": [["cma-bipop", [0, 1], 20000], ["cma-ipop", [0], 15000], ["pso-wc", [0], 15000]],
    "fallback": [["pyswarms", [0, 1], 5000]],
    "local": {"optimizer": "cma", "sigma0": 0.02, "seed": 0, "evaluations": 5000},
}


@dataclass(frozen=True, eq=False)
class Reference:
    """The best-known ``cost`` of ``scenario`` and its ``weights`` (D,) float64 (see the module docstring);
    compared and hashed by identity."""

    scenario: str
    cost: float
    weights: np.ndarray
    content_hash: str
    toml: str
    found_by: str
    feasible: bool = True

    def to_dict(self) -> dict[str, Any]:
        return {"cost": self.cost, "weights": [float(w) for w in self.weights], "content_hash": self.content_hash,
                "toml": self.toml, "found_by": self.found_by, "feasible": self.feasible}


def load_references(path: str | Path = REFERENCES_FILE) -> dict[str, Reference]:
    """Scenario name -> :class:`Reference` from ``path`` (default the package's file; ``{}`` if it does not
    exist); ``ValueError`` if it was computed under another objective version."""
    from ..objective_version import load_versioned_json

    data = load_versioned_json(path, "the reference values", "recompute them with `nurbs-env reference SUITE`")
    if not data:
        return {}
    return {name: Reference(name, float(m["cost"]), np.array(m["weights"], dtype=np.float64), m["content_hash"],
                            m["toml"], m["found_by"], bool(m.get("feasible", True)))
            for name, m in data["members"].items()}


def reference_for(spec: Mapping[str, Any], references: Mapping[str, Reference] | None = None) -> Reference | None:
    """The reference of a run's scenario, from its spec (:meth:`~nurbs_env.study.runs.RunSpec.to_dict`):
    the one whose ``content_hash`` is the run's ``scenario_hash`` (or that of the scenario file it names),
    None where there is none or the run replaced scenario fields (``scenario_overrides``)."""
    if spec.get("scenario_overrides"):
        return None
    refs = load_references() if references is None else references
    digest = spec.get("scenario_hash")
    if digest is None:
        from .files import load

        try:
            digest = content_hash(load(spec["scenario"]))
        except Exception:  # noqa: BLE001 - a scenario that cannot be read has no reference
            return None
    return next((r for r in refs.values() if r.content_hash == digest), None)


def _evaluate(problem, X: np.ndarray):
    return problem.evaluate(np.asarray(X, dtype=np.float64))


def search_reference(scenario, search: Mapping[str, Any] | None = None,
                     progress: Callable[[str], Any] | None = None, *, evaluator=None) -> Reference:
    """Run the reference search (``search``, default :data:`SEARCH`) on one :class:`~nurbs_env.scenarios.Scenario`;
    ``evaluator`` (``scenario -> problem``, default ``nurbs_env.PathProblem``) builds the problem it searches."""
    import optimizers

    from .files import to_toml
    from .random import default_evaluator

    search = SEARCH if search is None else search
    problem = (default_evaluator() if evaluator is None else evaluator)(scenario)
    lower, upper = (np.asarray(b, dtype=np.float64) for b in problem.bounds)

    least: list = [math.inf, None, ""]  # the least penalised cost seen, its point, by which run

    def cost(X):  # (B, D) -> (B,); infeasible points lose against every feasible one
        r = _evaluate(problem, X)
        c = r.cost.detach().cpu().numpy().astype(np.float64)
        ok = (r.collisions.cpu().numpy() == 0) & r.ik_converged.cpu().numpy().astype(bool)
        i = int(np.argmin(c))
        if c[i] < least[0]:
            least[:] = [float(c[i]), np.array(X[i], dtype=np.float64), running]
        return np.where(ok, c, c + 1e12)

    best_x, best_f, found_by = None, math.inf, ""
    popsize = int(search["popsize"])
    for stage in ("runs", "fallback"):
        if stage == "fallback" and best_f < 1e12:
            break  # the fallback runs only where no feasible path was found
        for name, seeds, budget in search.get(stage, ()):
            for seed in seeds:
                t0 = time.perf_counter()
                running = f"{name} seed {seed}"
                opt = optimizers.make(name, dim=problem.dim, bounds=(lower, upper), popsize=popsize, seed=int(seed))
                res = optimizers.minimize(cost, opt, budget=int(budget))
                if res.f_best < best_f:
                    best_x, best_f, found_by = np.array(res.x_best), float(res.f_best), running
                if progress:
                    progress(f"  {scenario.name}: {name} seed {seed}, {budget} evaluations: {res.f_best:.6g} "
                             f"(best {best_f:.6g}, {time.perf_counter() - t0:.1f} s)")
    loc = search["local"]
    t0 = time.perf_counter()
    feasible = best_f < 1e12
    if not feasible:  # no feasible path found: the local run refines the least penalised point
        best_x, best_f, found_by = least[1], least[0], least[2]
    running = f"local {loc['optimizer']}"
    opt = optimizers.make(loc["optimizer"], dim=problem.dim, bounds=(lower, upper), popsize=popsize,
                          seed=int(loc["seed"]), x0=best_x, sigma0=float(loc["sigma0"]))
    res = optimizers.minimize(cost, opt, budget=int(loc["evaluations"]))
    if res.f_best < (best_f if feasible else 1e12):
        best_x, best_f, found_by, feasible = np.array(res.x_best), float(res.f_best), running, True
    elif not feasible:
        best_x, best_f, found_by = least[1], least[0], least[2]
    if progress:
        progress(f"  {scenario.name}: local {loc['optimizer']} from the best, {loc['evaluations']} evaluations: "
                 f"{res.f_best:.6g} (best {best_f:.6g}, {time.perf_counter() - t0:.1f} s)")
    final = _evaluate(problem, best_x[None, :])  # the stored cost is the cost of the stored weights
    return Reference(scenario.name, float(final.cost[0]), best_x, content_hash(scenario), to_toml(scenario), found_by,
                     feasible)


def compute_references(suite_name: str, path: str | Path = REFERENCES_FILE, search: Mapping[str, Any] | None = None,
                       members: Sequence[str] | None = None,
                       progress: Callable[[str], Any] | None = print) -> dict[str, Reference]:
    """Recompute the references of suite ``suite_name`` (or of its ``members`` named) with ``search``
    (default :data:`SEARCH`) and write them into ``path``, keeping the other scenarios' entries of that
    file where it holds the current objective version. Returns the recomputed references; ``progress``
    gets one line per run and member."""
    from ..objective_version import OBJECTIVE_VERSION
    from . import suite

    search = SEARCH if search is None else search

    t_start = time.perf_counter()
    spec = suite.get(suite_name)
    wanted = list(spec.members if members is None else members)
    unknown = sorted(set(wanted) - set(spec.members))
    if unknown:
        raise ValueError(f"{unknown} are not members of suite {suite_name!r} ({', '.join(spec.members)})")
    if progress:
        progress(f"reference search on {suite_name}: {len(wanted)} member(s), "
                 f"{_evaluations(search)} evaluations each; building the members")
    built = suite.scenarios(suite_name, members=wanted)
    path = Path(path)
    try:
        kept = {n: r.to_dict() for n, r in load_references(path).items()}
    except ValueError:
        kept = {}  # another objective: nothing of it is kept
    out: dict[str, Reference] = {}
    for i, scn in enumerate(built, 1):
        t0 = time.perf_counter()
        if progress:
            progress(f"[{i}/{len(built)}] {scn.name}")
        out[scn.name] = ref = search_reference(scn, search, progress)
        kept[scn.name] = ref.to_dict()
        if progress:
            verdict = "" if ref.feasible else ", no feasible path found: the least penalised cost"
            progress(f"[{i}/{len(built)}] {scn.name}: reference cost {ref.cost!r} ({ref.found_by}, "
                     f"{time.perf_counter() - t0:.1f} s{verdict})")
        data = {"objective_version": OBJECTIVE_VERSION, "search": dict(search),
                "members": dict(sorted(kept.items()))}
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(".tmp")
        tmp.write_text(json.dumps(data, indent=1) + "\n", encoding="utf-8")
        tmp.replace(path)
    if progress:
        progress(f"wrote {len(out)} reference(s) to {path} in {time.perf_counter() - t_start:.1f} s")
    return out


def _evaluations(search: Mapping[str, Any]) -> int:
    """Evaluations per member without the fallback runs."""
    return sum(len(seeds) * int(b) for _, seeds, b in search["runs"]) + int(search["local"]["evaluations"])
