"""Measured difficulty of a scenario, and the seeded selection of the calibrated (``-v2``) suites.

    nurbs-env difficulty paper-obstacle              # the measure of any scenario (name or TOML path)
    nurbs-env difficulty --suite small-v2 --write    # of every member, stored in data/difficulty.json
    nurbs-env difficulty --select small-v2           # rebuild the candidate pool and choose the members

**The measure** (:func:`measure`, settings :data:`MEASURE`). ``samples`` = 4000 weight vectors drawn
uniformly in the scenario's weight bounds (``numpy.random.default_rng(seed)``, seed 0), evaluated by
``PathProblem.evaluate``; a vector is *feasible* when its path is collision-free and the IK converged.

- ``feasible_share``: the share of them that is feasible; the difficulty the suites are ordered by
  (larger is easier). Its standard error is ``sqrt(share (1 - share) / samples)``.
- ``random_success``: the chance that random search (uniform, independent draws) finds a feasible path
  within ``block`` = 200 evaluations, ``1 - (1 - share) ** block``: exact for independent draws, given
  the share.
- ``random_gap`` and ``bound_gap``: random search's median gap after ``block`` evaluations, measured
  on the same draws cut into ``samples / block`` = 20 disjoint blocks (each a random-search run of 200
  evaluations): per block the best feasible cost f (``inf`` without one), then the median over the
  blocks of ``(f - f_ref) / f_ref`` (the scenario's reference value,
  :mod:`~nurbs_env.scenarios.reference_values`; None without one) and of ``(f - f*) / f*`` (the bound
  ``f* = 1 / fitness_bound - 1``, known for every scenario).

**The pool and the selection** (:data:`POOL`, :data:`SELECTIONS`, :func:`select_members`). The candidates are
every generator setting of :data:`~nurbs_env.scenarios.random.DIFFICULTIES` (free, easy, medium,
hard) with 5, 7, 10 and 14 via points and seeds 1-3 (48 draws; a draw the generator refuses is
left out and recorded), each measured as above. A suite has slots, each a target share and a number
of via points: ``small-v2`` has 8 targets log-spaced from 0.9 down to 0.002 (``0.9 (0.002 / 0.9) **
(i / 7)``), with the via points ``5, 7, 10, 14, 14, 10, 7, 5`` (each dimension once in the easier half
and once in the harder half, so that dimension and difficulty are not confounded: every dimension's
two slots have the same mean rank). Slot by slot, the candidate with that many via points whose
share is nearest the target in ``log`` share is taken (ties: the lower setting, then seed; a candidate
with no feasible draw has no measured share and is not taken; none is taken twice). The members are
then listed by decreasing share, easy to hard. Nothing is hand-picked: ``nurbs-env difficulty
--select small-v2`` rebuilds the pool and prints the choice, which ``suite.SMALL_V2_MEMBERS`` holds.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["DIFFICULTY_FILE", "MEASURE", "POOL", "SELECTIONS", "Difficulty", "load_difficulty", "measure",
           "measure_pool", "select_members", "select_suite", "write_members"]

DIFFICULTY_FILE = Path(__file__).parent / "data" / "difficulty.json"

#: Settings of :func:`measure`: uniform weight vectors, their generator's seed, and the random-search
#: budget of ``random_success`` and of the gaps (the draws cut into blocks of that many).
MEASURE: dict[str, int] = {"samples": 4000, "seed": 0, "block": 200}

#: The candidate pool: generator settings (``DIFFICULTIES``), via points and seeds.
POOL: dict[str, Any] = {"settings": ["free", "easy", "medium", "hard"], "n_via": [5, 7, 10, 14], "seeds": [1, 2, 3]}

#: Per calibrated suite: its slots' target shares and via points (see the module docstring).
SELECTIONS: dict[str, dict[str, list]] = {
    "small-v2": {"targets": [0.9 * (0.002 / 0.9) ** (i / 7) for i in range(8)],
                 "n_via": [5, 7, 10, 14, 14, 10, 7, 5]},
}


@dataclass(frozen=True)
class Difficulty:
    """The measure of one scenario (see the module docstring): ``samples`` uniform weight vectors drawn
    with seed ``sample_seed``, ``feasible`` of them feasible; shares and chances in [0, 1], gaps relative
    (``inf``: the median block found no feasible path), ``dim`` the number of weights."""

    scenario: str
    content_hash: str
    n_via: int
    dim: int
    samples: int
    sample_seed: int
    block: int
    feasible: int
    feasible_share: float
    random_success: float
    bound_gap: float
    random_gap: float | None = None
    reference_cost: float | None = None

    def to_dict(self) -> dict[str, Any]:
        return {k: (_finite_or_str(v) if isinstance(v, float) else v) for k, v in asdict(self).items()}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Difficulty:
        out = dict(data)
        for k in ("feasible_share", "random_success", "bound_gap", "random_gap", "reference_cost"):
            if out.get(k) is not None:
                out[k] = float(out[k])
        return cls(**out)


def _finite_or_str(v: float):
    return v if math.isfinite(v) else ("inf" if v > 0 else "nan" if math.isnan(v) else "-inf")


def _check_count(name: str, value, low: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
        raise ValueError(f"{name} must be an integer >= {low}; got {value!r}")
    return int(value)


def measure(scenario, *, samples: int = MEASURE["samples"], seed: int = MEASURE["seed"],
            block: int = MEASURE["block"], reference: float | None = None, lookup: bool = True,
            robot=None, evaluator=None) -> Difficulty:
    """The difficulty of ``scenario`` (a :class:`~nurbs_env.scenarios.Scenario`, built-in name or TOML
    path): see the module docstring. ``reference``: the reference cost of ``random_gap``; None: the
    stored feasible reference of this exact scenario where ``lookup`` and there is one (a stored file of
    another objective version is refused, ``ValueError``). ``evaluator``: ``(scenario, robot=...) ->
    problem``, default ``nurbs_env.PathProblem`` (``random.default_evaluator``). Evaluates ``samples``
    weight vectors (about one second per 4000 on one core)."""
    from .files import load
    from .overrides import content_hash
    from .random import default_evaluator
    from .reference_values import load_references

    samples, block = _check_count("samples", samples, 1), _check_count("block", block, 1)
    seed = _check_count("seed", seed, 0)
    if samples % block:
        raise ValueError(f"samples must be a multiple of block ({block}); got {samples!r}")
    scn = load(scenario)
    digest = content_hash(scn)
    if reference is None and lookup:
        ref = next((r for r in load_references().values() if r.content_hash == digest), None)
        reference = None if ref is None or not ref.feasible else ref.cost
    evaluator = default_evaluator() if evaluator is None else evaluator  # scenario -> problem (PathProblem)
    problem = evaluator(scn) if robot is None else evaluator(scn, robot=robot)
    lower, upper = (np.asarray(b, dtype=np.float64) for b in problem.bounds)
    weights = np.random.default_rng(seed).uniform(lower, upper, (samples, problem.dim))  # (N, D)
    result = problem.evaluate(weights)
    ok = ((result.collisions == 0) & result.ik_converged).cpu().numpy()  # (N,)
    cost = result.cost.detach().cpu().double().numpy()  # (N,)
    best = np.where(ok, cost, np.inf).reshape(samples // block, block).min(axis=1)  # (N / block,) per run
    share = float(ok.mean())
    bound = 1.0 / float(problem.fitness_bound()) - 1.0
    with np.errstate(invalid="ignore"):
        bound_gap = float(np.median((best - bound) / bound))
        gap = None if reference is None else float(np.median((best - reference) / reference))
    return Difficulty(scn.name, digest, scn.n_via, problem.dim, samples, seed, block, int(ok.sum()), share,
                      float(1.0 - (1.0 - share) ** block), bound_gap, gap, reference)


# -- the pool and the selection --------------------------------------------------------------------
def measure_pool(pool: Mapping[str, Any] = POOL, progress: Callable[[str], Any] | None = None,
                 robot=None, **settings) -> list[dict[str, Any]]:
    """Generate and measure every candidate of ``pool`` (:data:`POOL`; ``settings`` go to :func:`measure`):
    one dict per candidate, ``setting, n_via, seed`` and either the :class:`Difficulty` fields or
    ``error`` (the generator's message)."""
    from . import suite

    if robot is None:
        from ..robots import kr15

        robot = kr15()
    out = []
    combos = [(st, k, sd) for st in pool["settings"] for k in pool["n_via"] for sd in pool["seeds"]]
    for i, (setting, n_via, seed) in enumerate(combos, 1):
        t0 = time.perf_counter()
        row: dict[str, Any] = {"setting": setting, "n_via": int(n_via), "seed": int(seed)}
        try:
            scn = suite.generated_member(setting, int(n_via), int(seed), robot)
        except ValueError as err:
            row["error"] = str(err)
        else:
            row.update(measure(scn, robot=robot, lookup=False, **settings).to_dict())
        out.append(row)
        if progress:
            what = f"share {row['feasible_share']:.4f}" if "error" not in row else "not generated"
            progress(f"[{i}/{len(combos)}] {suite.generated_name(setting, n_via, seed)}: {what} "
                     f"({time.perf_counter() - t0:.1f} s)")
    return out


def select_members(candidates: Sequence[Mapping[str, Any]], targets: Sequence[float],
           n_via: Sequence[int]) -> list[tuple[str, int, int]]:
    """The members ``(setting, n_via, seed)`` chosen from measured ``candidates`` for the slots
    ``zip(targets, n_via)`` (rule in the module docstring), listed by decreasing share."""
    if len(targets) != len(n_via) or not targets:
        raise ValueError(f"targets and n_via must be equal-length, non-empty; got {len(targets)} and {len(n_via)}")
    order = {s: i for i, s in enumerate(POOL["settings"])}
    usable = [c for c in candidates if "error" not in c and c["feasible"] > 0]
    taken: list[Mapping[str, Any]] = []
    for target, k in zip(targets, n_via):
        if not 0 < target <= 1:
            raise ValueError(f"targets must be shares in (0, 1]; got {target!r}")
        free = [c for c in usable if c["n_via"] == k and not any(c is t for t in taken)]
        if not free:
            raise ValueError(f"no measured candidate with {k} via points is left for the slot of share {target:g}")
        taken.append(min(free, key=lambda c: (abs(math.log(c["feasible_share"] / target)),
                                              order.get(c["setting"], len(order)), c["seed"])))
    taken.sort(key=lambda c: -c["feasible_share"])
    return [(c["setting"], int(c["n_via"]), int(c["seed"])) for c in taken]


def load_difficulty(path: str | Path = DIFFICULTY_FILE) -> dict[str, Any]:
    """The stored measurements (``{}`` when the file does not exist); ``ValueError`` in one line when they
    were made under another objective version."""
    from ..objective_version import load_versioned_json

    return load_versioned_json(path, "the difficulty measurements",
                               "remeasure them with `nurbs-env difficulty --select SUITE`")


def _write(path: Path, data: Mapping[str, Any]) -> None:
    from ..objective_version import OBJECTIVE_VERSION

    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps({**data, "objective_version": OBJECTIVE_VERSION}, indent=1) + "\n", encoding="utf-8")
    tmp.replace(path)


def _kept(path: Path) -> dict[str, Any]:
    try:
        return load_difficulty(path)
    except ValueError:
        return {}  # another objective: nothing of it is kept


def select_suite(name: str, path: str | Path = DIFFICULTY_FILE,
                 progress: Callable[[str], Any] | None = print) -> list[tuple[str, int, int]]:
    """Rebuild the pool, choose the members of calibrated suite ``name`` (:data:`SELECTIONS`), store pool
    and choice in ``path`` and return the members."""
    if name not in SELECTIONS:
        raise ValueError(f"suite must be a calibrated suite, one of {sorted(SELECTIONS)}; got {name!r}")
    path = Path(path)
    t0 = time.perf_counter()
    if progress:
        progress(f"difficulty pool: {len(POOL['settings']) * len(POOL['n_via']) * len(POOL['seeds'])} candidates, "
                 f"{MEASURE['samples']} uniform weight vectors each")
    candidates = measure_pool(POOL, progress)
    members = select_members(candidates, **SELECTIONS[name])
    data = _kept(path)
    data.update(measure=MEASURE, pool={"spec": POOL, "candidates": candidates})
    data.setdefault("selections", {})[name] = {**SELECTIONS[name], "members": [list(m) for m in members]}
    _write(path, data)
    if progress:
        progress(f"chose {len(members)} members in {time.perf_counter() - t0:.1f} s; wrote {path}")
    return members


def write_members(name: str, path: str | Path = DIFFICULTY_FILE,
                  progress: Callable[[str], Any] | None = print) -> dict[str, Difficulty]:
    """Measure every member of suite ``name`` (with its reference gap where a reference exists) and store
    the measures in ``path`` under ``members``; returns them."""
    from . import suite

    path = Path(path)
    out = {}
    for scn in suite.scenarios(name):
        out[scn.name] = measure(scn)
        if progress:
            progress(_line(out[scn.name]))
    data = _kept(path)
    data.setdefault("members", {}).update({n: d.to_dict() for n, d in out.items()})
    data["members"] = dict(sorted(data["members"].items()))
    _write(path, data)
    return out


def _line(d: Difficulty) -> str:
    gap = "n/a (no reference)" if d.random_gap is None else f"{d.random_gap:.4g}"
    return (f"{d.scenario}: {d.n_via} via points ({d.dim} weights), feasible share {d.feasible_share:.4f} "
            f"({d.feasible}/{d.samples}), random search finds a feasible path within {d.block} evaluations with "
            f"p = {d.random_success:.3f}; its median gap after {d.block}: to the reference {gap}, "
            f"to the bound {d.bound_gap:.4g}")
