"""One run of a study: (optimiser, scenario, seed, budget, config) -> a JSON record + arrays.

A run is a pure function of its :class:`RunSpec`: the optimiser's generator comes from the seed
and ``PathProblem.evaluate`` is deterministic, so running a spec twice gives the same record
(wall times aside). That is what makes a study resumable.
"""

from __future__ import annotations

import dataclasses
import functools
import re
import time
import traceback
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from optimizers.base import MAX_BUDGET, MAX_POPSIZE

from .._interrupts import reraise_interrupt
from ..objective_version import OBJECTIVE_VERSION
from .population_log import PopulationLog
from .record import RunRecord

# Arrays of the best path kept with each run (the figures are drawn from these alone).
MAX_SEED = 2**32 - 1
"""Largest seed of a run: the range of a uint32, which every seed consumer (numpy, torch, SB3's
``set_random_seed``) takes as is; the seed is also part of each run's file name."""
MAX_SEEDS = 1_000
"""Most seeds (runs per optimiser and scenario) of one study: each is a full run of the budget, and
1,000 samples already resolve differences of a few per cent of a standard deviation in the rank tests."""
MAX_RUNS = 100_000
"""Most runs of one study (seeds x optimisers x scenarios): the run list, the records and the report's
tables are built in memory and on disk before or after any run (a few kB each)."""


def check_study_int(name: str, value: Any, low: int, high: int, why: str) -> int:
    """``value`` as an int in [low, high], or ``ValueError`` naming ``name``, the range, ``why`` and the value."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not low <= value <= high:
        raise ValueError(f"{name} must be an integer in [{low:,}, {high:,}] ({why}); got {value!r}")
    return int(value)


SEED_WHY = "the uint32 range every seed consumer takes"
SEEDS_WHY = "each is a full run; 1,000 already resolve tiny differences"
POPSIZE_WHY = "popsize x dim arrays per iteration"
BUDGET_WHY = "about 7 core-hours of path evaluations at the most"


PATH_ARRAYS = ("u", "times", "poses", "joints", "joint_velocities", "joint_accelerations", "torques",
               "control_points")


@dataclass(frozen=True)
class RunSpec:
    """Everything that determines one run.

    Attributes:
        label: the name the study shows (e.g. ``"pso-wc-alt"``); unique per scenario and seed.
        optimizer: the registry name passed to ``optimizers.make`` (e.g. ``"pso-wc"``).
        scenario: a built-in scenario name or a TOML path.
        seed: the optimiser's seed.
        budget: objective evaluations.
        popsize: points per iteration.
        iterations: the schedule horizon given to the optimiser (``iterations=``), or None.
        config: further keyword options of the optimiser.
        scenario_overrides: fields of the scenario replaced before the problem is built
            (e.g. ``{"n_samples": 40}`` for quick tests, ``{"ik": {"method": "iterative"}}``;
            :func:`nurbs_env.scenarios.apply_overrides`).
        scenario_hash: :func:`nurbs_env.scenarios.content_hash` of the scenario (before the
            overrides) the study was started on, or None; a run refuses a scenario that differs.
        root: the study folder that a relative TOML path ``scenario`` (a suite member,
            ``scenarios/<name>.toml``) is read from, or None. Not part of the spec (:meth:`to_dict`, equality):
            a study folder moved elsewhere holds the same runs.
    """

    label: str
    optimizer: str
    scenario: str
    seed: int
    budget: int
    popsize: int = 20
    iterations: int | None = None
    config: Mapping[str, Any] = field(default_factory=dict)
    scenario_overrides: Mapping[str, Any] = field(default_factory=dict)
    scenario_hash: str | None = None
    root: str | None = field(default=None, compare=False, repr=False)

    def __post_init__(self) -> None:
        if not isinstance(self.label, str) or not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9_.+:-]*", self.label):
            raise ValueError(f"label must be letters, digits and _.+-: (a file name, ':' written '_'); "
                             f"got {self.label!r}")
        for name, low, high, why in (("seed", 0, MAX_SEED, SEED_WHY), ("budget", 1, MAX_BUDGET, BUDGET_WHY),
                                     ("popsize", 1, MAX_POPSIZE, POPSIZE_WHY)):
            check_study_int(name, getattr(self, name), low, high, why)

    @property
    def scenario_slug(self) -> str:
        """The scenario as a file-name part: a built-in name, or a TOML file's stem."""
        name = Path(self.scenario).stem if self.scenario.endswith(".toml") else self.scenario
        return re.sub(r"[^A-Za-z0-9_.+-]", "_", name)

    @property
    def key(self) -> str:
        """The run's file name in the store: ``<scenario>__<label>__seed<seed>`` (a ``:`` of the label,
        as in ``ng:NGOpt``, written ``_``)."""
        return f"{self.scenario_slug}__{self.label.replace(':', '_')}__seed{self.seed}"

    @property
    def scenario_source(self) -> str:
        """What loads the scenario: ``scenario``, or for a relative TOML path with a ``root``, that path in it."""
        if self.root is not None and self.scenario.endswith(".toml") and not Path(self.scenario).is_absolute():
            return str(Path(self.root) / self.scenario)
        return self.scenario

    def to_dict(self) -> dict[str, Any]:
        return {f.name: (dict(v) if isinstance(v := getattr(self, f.name), Mapping) else v)
                for f in dataclasses.fields(self) if f.name != "root"}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> RunSpec:
        return cls(**{f.name: data[f.name] for f in dataclasses.fields(cls) if f.name in data})


@functools.lru_cache(maxsize=8)
def _problem(scenario):
    # Built once per process and scenario content (evaluate is pure, nothing cached), and evaluated once: the
    # compiled kernels load (or, in a fresh install, compile) here, not inside the first run's timed loop.
    from nurbs_env.problem import PathProblem

    problem = PathProblem(scenario)
    problem.evaluate(np.ones((1, problem.dim)))
    return problem


def build_problem(scenario: str, overrides: Mapping[str, Any] | None = None, scenario_hash: str | None = None):
    """The :class:`~nurbs_env.PathProblem` of ``scenario`` with ``overrides`` applied.

    The scenario is read again at every call (a file edited since is noticed); ``scenario_hash``:
    when given, its :func:`~nurbs_env.scenarios.content_hash` must equal it (else ``ValueError``).
    """
    from nurbs_env import scenarios

    scn = scenarios.load(scenario)
    if scenario_hash is not None and scenarios.content_hash(scn) != scenario_hash:
        raise ValueError(f"scenario {scenario!r} changed since the study started (its content hash differs "
                         "from the manifest's); restore it or start a new study")
    return _problem(scenarios.apply_overrides(scn, overrides))


def execute_run(spec: RunSpec) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """Run ``spec`` to its end; return its record (:meth:`RunRecord.to_dict`, JSON-able; the fields
    are documented on :class:`~nurbs_env.study.record.RunRecord`) and the best path's arrays.
    """
    import optimizers
    import torch
    from nurbs_env.envs.objective import PathObjective

    t0 = time.perf_counter()
    problem = build_problem(spec.scenario_source, spec.scenario_overrides, spec.scenario_hash)
    objective = PopulationLog(PathObjective(problem))
    config = dict(spec.config)
    if spec.iterations is not None:
        config["iterations"] = spec.iterations
    opt = optimizers.make(spec.optimizer, dim=problem.dim, bounds=problem.bounds,
                          popsize=spec.popsize, seed=spec.seed, **config)
    result = optimizers.minimize(objective, opt, budget=spec.budget)
    hist = result.history
    best = problem.evaluate(np.asarray(result.x_best, dtype=np.float64)[None, :], details=True)

    arrays = path_arrays(best, problem)
    laws, topp_arrays = time_laws(problem, result.x_best)
    arrays.update(topp_arrays)
    pos_err, rot_err = via_errors(best, problem)
    fitness_pop = objective.aligned(len(hist))
    clearance = scalar(best.clearance)
    record = RunRecord(
        key=spec.key,
        status="ok",
        spec=spec.to_dict(),
        best_weights=np.asarray(result.x_best, dtype=np.float64),
        best_fitness=scalar(best.fitness),
        best_cost=scalar(best.cost),
        optimizer_best_cost=float(result.f_best),
        terms={k: scalar(v) for k, v in best.terms.items()},
        collisions=int(scalar(best.collisions)),
        clearance=clearance if np.isfinite(clearance) else None,
        collision_free=bool(scalar(best.collisions) == 0),
        ik_success=bool(scalar(best.ik_converged.to(torch.float64)) == 1.0),
        via_position_error=pos_err,
        via_orientation_error=rot_err,
        time_laws=laws,
        objective_version=OBJECTIVE_VERSION,
        fitness_bound=float(problem.fitness_bound()),
        baseline_cost=baseline_cost(problem),
        evaluations=int(result.evaluations),
        iterations=int(result.iterations),
        wall_time=float(hist.wall_time[-1]) if len(hist) else 0.0,
        total_time=time.perf_counter() - t0,
        can_switch="switch_iteration" in result.info,
        switch_iteration=result.info.get("switch_iteration"),
        stop=dict(result.stop),
        history={
            "iteration": np.arange(1, len(hist) + 1),
            "evaluations": hist.evaluations,
            "best_cost": hist.f_best,
            "best_fitness": 1.0 / (1.0 + hist.f_best),
            "mean_cost": hist.f_mean,
            "median_cost": hist.f_median,
            "mean_fitness": fitness_pop[:, 0],
            "median_fitness": fitness_pop[:, 1],
            "wall_time": hist.wall_time,
        },
    )
    return record.to_dict(), arrays


def scalar(t) -> float:
    """The first value of a tensor or array, as a Python float."""
    return float(_numpy(t).reshape(-1)[0])


def path_arrays(result, problem, index: int = 0) -> dict[str, np.ndarray]:
    """Path ``index`` of a detailed :class:`~nurbs_env.PathResult` as float64 numpy arrays, the
    figures' input: :data:`PATH_ARRAYS` (``u`` (n,), ``times`` (n,), ``poses`` (n, 7), ...,
    ``control_points`` (16, 7)) plus the problem's ``via_poses`` (K, 7) and ``obstacles`` (M, 5).
    """
    arrays = {name: _numpy(result.u) if name == "u" else _numpy(getattr(result, name))[index]
              for name in PATH_ARRAYS}
    arrays["via_poses"] = _numpy(problem.via_poses)
    arrays["obstacles"] = _numpy(problem.obstacles).reshape(-1, 5)
    return arrays


def baseline_cost(problem) -> float:
    """The cost of equal weights, the plain B-spline through the via points: the baseline of the
    anytime targets (:mod:`nurbs_env.study.anytime`)."""
    lower, upper = (np.asarray(b, dtype=np.float64) for b in problem.bounds)
    weights = np.full((1, problem.dim), float(np.max(lower) + np.min(upper)) / 2.0)  # (1, D) inside the bounds
    return float(problem.evaluate(weights).cost.detach().cpu().double().reshape(-1)[0])


def time_laws(problem, weights) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """The best path under both time laws (the scenario's limits; ``"topp"`` with its defaults).

    Returns a record part: per law ``time`` f_t [s] and ``max_torque`` (6,) largest |torque| per joint
    [N m] at the samples (``"topp"``: on its whole grid), and ``limits``: ``velocity``,
    ``acceleration`` (of ``"topp"``), ``torque`` (or None); and arrays of the ``"topp"`` trajectory on
    its grid: ``topp_times`` (G,), ``topp_velocities``, ``topp_accelerations``, ``topp_torques`` (G, 6).
    """
    import dataclasses

    from nurbs_env.problem import PathProblem

    w = np.asarray(weights, dtype=np.float64)[None, :]
    out: dict[str, Any] = {}
    arrays: dict[str, np.ndarray] = {}
    for law in ("speed", "topp"):
        p = problem if problem.scenario.time_law == law else PathProblem(
            dataclasses.replace(problem.scenario, time_law=law), robot=problem.robot, dtype=problem.dtype,
            device=problem.device)
        r = p.evaluate(w, details=True)
        torques = r.trajectory_torques if law == "topp" else r.torques
        out[law] = {"time": float(r.terms["time"][0]), "max_torque": np.abs(_numpy(torques)[0]).max(0)}
        if law == "topp":
            arrays.update(topp_times=_numpy(r.trajectory_times)[0], topp_velocities=_numpy(r.trajectory_velocities)[0],
                          topp_accelerations=_numpy(r.trajectory_accelerations)[0], topp_torques=_numpy(torques)[0])
            tl = p.time_law
            out["limits"] = {"velocity": _numpy(tl.velocity_limits), "acceleration": _numpy(tl.acceleration_limits),
                             "torque": None if tl.torque_limits is None else _numpy(tl.torque_limits)}
    return out, arrays


def via_errors(best, problem) -> tuple[float, float]:
    """Largest deviation of the best curve from the via poses at their parameters u_k.

    Returns (position error [m], quaternion component error [-]), from the NURBS evaluated
    at the chord-length parameters with the result's control points and weights.
    """
    from nurbs_env import nurbs

    via = problem.via_poses  # (K, 7)
    u_via = nurbs.chord_length_parameters(via)  # (K,)
    basis = nurbs.bspline_basis(best.knots, u_via, nurbs.DEGREE, 2)  # (3, K, m)
    weights = best.weights.to(via.dtype)  # (1, m)
    curve = nurbs.evaluate(best.control_points, weights, basis).points[0]  # (K, 7)
    pos = (curve[:, :3] - via[:, :3]).norm(dim=-1).max()
    rot = (curve[:, 3:] - via[:, 3:]).abs().max()
    return float(pos), float(rot)


def run_safely(spec: RunSpec, run: Callable[[RunSpec], tuple[dict, dict]] = execute_run):
    """:func:`execute_run`, with an exception recorded as a failed run instead of raised.

    The failed record has ``status="failed"``, ``error`` (type and message) and ``traceback``.
    ``KeyboardInterrupt`` and ``SystemExit`` propagate (a stopped study is not a failed run), also a
    ``KeyboardInterrupt`` that reached here wrapped in another error (Ctrl-C inside a compiled kernel,
    :mod:`nurbs_env._interrupts`).
    """
    t0 = time.perf_counter()
    try:
        return run(spec)
    except Exception as exc:  # noqa: BLE001 - every failure of a run is recorded, the study goes on
        reraise_interrupt(exc)
        record = {"key": spec.key, "status": "failed", "spec": spec.to_dict(),
                  "error": f"{type(exc).__name__}: {exc}", "traceback": traceback.format_exc(),
                  "total_time": time.perf_counter() - t0}
        return record, {}


def _numpy(t) -> np.ndarray:
    if hasattr(t, "detach"):
        import torch

        return t.detach().to("cpu", torch.float64).numpy()
    return np.asarray(t, dtype=np.float64)
