"""The paper's protocol (Section 4): PSO-W, PSO-C and PSO-WC, 20 particles, 40 iterations, R runs.

PSO-WC runs twice: with the paper's switch rule (fitness 1 / (1 + f) reaches 0.1, Section 3.3)
and with an alternative trigger, ``pso-wc-alt``. On this problem no path reaches fitness 0.1
(``PathProblem.fitness_bound()`` is about 0.069), so with the paper's rule PSO-WC never switches
and is PSO-C: same seed, same velocity rule, the very same run. The alternative switches after
:data:`optimizers.paper.ALT_STAGNATION` iterations without improvement of the best, which is what the paper's
threshold stands for (PSO-C has found its basin; continue with the stabler inertia rule) and,
unlike a fitness value, does not depend on the scale of the cost.

>>> from nurbs_env.study import reproduce
>>> progress = reproduce.reproduce("out", runs=1, iterations=3)      # doctest: +SKIP
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from typing import Any

from optimizers.paper import (  # noqa: F401  re-exported: the protocol's names, read here and by the CLI
    ALT_STAGNATION, PAPER_ITERATIONS, PAPER_MINUTES, PAPER_POPSIZE, PAPER_SCENARIOS, TITLES, VARIANTS,
)

from .executors import Executor
from .runner import StudyProgress, run_and_render, study_input
from .runs import (BUDGET_WHY, MAX_BUDGET, MAX_POPSIZE, MAX_SEED, MAX_SEEDS, POPSIZE_WHY, SEEDS_WHY, RunSpec,
                   check_study_int)

KIND = "reproduce"
DEFAULT_RUNS = 10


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
    check_study_int("runs", runs, 1, MAX_SEEDS, SEEDS_WHY)
    check_study_int("popsize", popsize, 2, MAX_POPSIZE, POPSIZE_WHY)
    check_study_int("iterations", iterations, 1, MAX_BUDGET // popsize,
                    f"popsize x iterations is the budget, at most {MAX_BUDGET:,}: {BUDGET_WHY}")
    check_study_int("seed", seed, 0, MAX_SEED - runs + 1, f"the last seed, seed + runs - 1, at most {MAX_SEED:,}")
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
