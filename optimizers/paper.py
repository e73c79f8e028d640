"""The paper's protocol (Section 4) and its reproduction's variants, in one place: the swarm size and
iteration count the optimisers default to, the scenarios, the paper's run times, and the variants
and titles the study runs and draws.

Read by :mod:`optimizers.pso` (the horizon of the inertia schedule), :mod:`nurbs_env.study.reproduce`
(the study) and :mod:`nurbs_env.study.render` (tables, figures, report). Plain data that imports
nothing of either package, so presentation reads it without the orchestration.
"""

from __future__ import annotations

from typing import Any

PAPER_SCENARIOS = ("paper-free", "paper-obstacle")
PAPER_POPSIZE = 20  # Section 4: "the swarm includes twenty particles"
PAPER_ITERATIONS = 40  # Section 4: "a forty iterations maximum"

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
