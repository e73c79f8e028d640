"""The paper's protocol (Section 4): PSO-W, PSO-C and PSO-WC, 20 particles, 40 iterations, R runs.

PSO-WC runs twice: with the paper's switch rule (fitness 1 / (1 + f) reaches 0.1, Section 3.3)
and with an alternative trigger, ``pso-wc-alt``. On this problem no path reaches fitness 0.1
(``PathProblem.fitness_bound()`` is about 0.069), so with the paper's rule PSO-WC never switches
and is PSO-C: same seed, same velocity rule, the very same run. The alternative switches after
:data:`ALT_STAGNATION` iterations without improvement of the best, which is what the paper's
threshold stands for (PSO-C has found its basin; continue with the stabler inertia rule) and,
unlike a fitness value, does not depend on the scale of the cost.

>>> from nurbs_env.study import reproduce
>>> progress = reproduce.reproduce("out", runs=1, iterations=3)      # doctest: +SKIP
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from typing import Any

from .executors import Executor
from .runner import StudyProgress, run_and_render, study_input
from .runs import RunSpec

KIND = "reproduce"
PAPER_SCENARIOS = ("paper-free", "paper-obstacle")
PAPER_POPSIZE = 20  # Section 4: "the swarm includes twenty particles"
PAPER_ITERATIONS = 40  # Section 4: "a forty iterations maximum"
DEFAULT_RUNS = 10

ALT_STAGNATION = 3
"""Iterations without a strict improvement of the best after which ``pso-wc-alt`` switches from
the constriction to the inertia rule.

Chosen from a pilot (seeds 0-2, both paper scenarios, 20 x 40, on the first PathProblem): with 3
the switch fired in 5 of 6 runs, at iterations 4-20, leaving most of the run to the inertia
phase; with 5 it fired at iterations 15-25 and the runs ended where PSO-C ends; with 8 it fired in
1 of 6 runs (PSO-C again). Best fitness of the free scenario with 3 / 5 / 8: 0.040 / 0.038 /
0.038, 0.045 / 0.038 / 0.038, 0.043 / 0.038 / 0.038 (obstacle: equal within 0.0005). The pilot
seeds overlap the default study's seeds 0-9; treat ``pso-wc-alt`` as one reasonable reading of
the paper's rule, not as a tuned competitor."""

# Section 3.3, Tables 3 and 4: average execution time per run [min] (MATLAB, i5-4200U, 2 cores).
PAPER_MINUTES: dict[str, dict[str, float]] = {
    "paper-free": {"pso-w": 31.0, "pso-c": 41.0, "pso-wc": 37.0},
    "paper-obstacle": {"pso-w": 28.0, "pso-c": 31.0, "pso-wc": 31.0},
}

# label -> (registry name, options); the order is the order of every table and figure.
VARIANTS: dict[str, dict[str, Any]] = {
    "pso-w": {"optimizer": "pso-w", "config": {}},
    "pso-c": {"optimizer": "pso-c", "config": {}},
    "pso-wc": {"optimizer": "pso-wc", "config": {"switch_fitness": 0.1}},
    "pso-wc-alt": {"optimizer": "pso-wc",
                   "config": {"switch_fitness": None, "switch_stagnation": ALT_STAGNATION}},
}

TITLES = {"pso-w": "PSO-W", "pso-c": "PSO-C", "pso-wc": "PSO-WC (paper rule)",
          "pso-wc-alt": f"PSO-WC-alt (switch after {ALT_STAGNATION} stagnant iterations)"}


def reproduce_config(scenarios: Sequence[str] = PAPER_SCENARIOS, runs: int = DEFAULT_RUNS, seed: int = 0,
                     popsize: int = PAPER_POPSIZE, iterations: int = PAPER_ITERATIONS,
                     variants: Mapping[str, Mapping[str, Any]] | None = None,
                     scenario_overrides: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """The configuration of a reproduction (what the manifest stores; it determines every run).

    Args:
        scenarios: scenario names or TOML paths.
        runs: R >= 1 runs per variant and scenario; run r uses seed ``seed + r``.
        seed: base seed.
        popsize, iterations: the paper's 20 and 40; the budget is their product.
        variants: label -> ``{"optimizer": name, "config": {...}}``; default :data:`VARIANTS`.
        scenario_overrides: scenario fields replaced for every run (e.g. ``{"n_samples": 40}``).
    """
    scenarios = [scenarios] if isinstance(scenarios, str) else list(scenarios)
    for name, value, low in (("runs", runs, 1), ("popsize", popsize, 2), ("iterations", iterations, 1)):
        if isinstance(value, bool) or not isinstance(value, int) or value < low:
            raise ValueError(f"{name} must be an integer >= {low}; got {value!r}")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ValueError(f"seed must be an integer >= 0; got {seed!r}")
    if not scenarios:
        raise ValueError("scenarios must name at least one scenario; got none")
    return {
        "scenarios": scenarios, "runs": runs, "seed": seed, "popsize": popsize, "iterations": iterations,
        # a list, not a mapping: the manifest is written with sorted keys and the order matters
        "variants": [{"label": k, "optimizer": v["optimizer"], "config": dict(v.get("config", {}))}
                     for k, v in (variants or VARIANTS).items()],
        "scenario_overrides": dict(scenario_overrides or {}),
    }


def reproduce_specs(config: Mapping[str, Any]) -> list[RunSpec]:
    """Every run of a reproduction, scenario-major, then run index, then variant."""
    specs = []
    for scenario in config["scenarios"]:
        for r in range(config["runs"]):
            for variant in config["variants"]:
                specs.append(RunSpec(label=variant["label"], optimizer=variant["optimizer"], scenario=scenario,
                                     seed=config["seed"] + r,
                                     budget=config["popsize"] * config["iterations"],
                                     popsize=config["popsize"], iterations=config["iterations"],
                                     config=variant["config"],
                                     scenario_overrides=config["scenario_overrides"]))
    return specs


def reproduce(out: str | os.PathLike, *, executor: Executor | None = None, progress: bool = False,
              max_runs: int | None = None, retry_failed: bool = False, render: bool = True,
              **config: Any) -> StudyProgress:
    """Run (or resume) the reproduction in folder ``out`` and write its figures, tables and report.

    ``config`` goes to :func:`reproduce_config`. A folder holding another configuration is refused
    (:class:`~nurbs_env.study.store.ConfigMismatchError`); a configuration that cannot run is refused
    before anything is written (:class:`~nurbs_env.study.store.InvalidStudyError`). Figures and the report are written once
    every run is stored (``render=False`` skips them; ``nurbs-env plot`` draws them later).
    """
    with study_input():
        cfg = reproduce_config(**config)
    return run_and_render(out, KIND, cfg, reproduce_specs(cfg), render=render, executor=executor, progress=progress,
                          max_runs=max_runs, retry_failed=retry_failed)
