"""Plug a custom optimiser into nurbs-env through the registry, then compare it with PSO-WC.

    python examples/custom_optimizer.py --seeds 3 --budget 400

An optimiser is an ``optimizers.Optimizer`` subclass (ask/tell, minimising) registered under a
name with ``optimizers.register``; the study layer then runs it like any built-in. To ship it in
another package instead, declare it as an entry point of the group ``nurbs_env.optimizers``:

    [project.entry-points."nurbs_env.optimizers"]
    de = "my_package.de:DifferentialEvolution"
"""

from __future__ import annotations

import argparse

import numpy as np

import optimizers
from nurbs_env.problem import PathProblem
from nurbs_env.envs.objective import PathObjective
from nurbs_env.study import compare
from nurbs_env.study.executors import LocalExecutor


class DifferentialEvolution(optimizers.Optimizer):
    """DE/rand/1/bin (Storn and Price): trial u = x_r1 + F (x_r2 - x_r3), binomial crossover CR.

    ``ask`` returns the initial population first, then one trial vector per member; ``tell``
    keeps each trial that is no worse than its parent.
    """

    name = "de"

    def __init__(self, dim, bounds, popsize=20, seed=None, nonfinite="raise", F=0.7, CR=0.9):
        super().__init__(dim, bounds, popsize, seed, nonfinite)
        self.F, self.CR = float(F), float(CR)
        self.x = self.lower + (self.upper - self.lower) * self.rng.random((self.popsize, self.dim))  # (P, D)
        self.f = np.full(self.popsize, np.inf)  # (P,) parents' values
        self.trial = self.x

    def _ask(self) -> np.ndarray:
        if not np.isfinite(self.f).any():
            self.trial = self.x.copy()  # evaluate the initial population
            return self.trial.copy()
        P, D = self.x.shape
        r = np.argsort(self.rng.random((P, P - 1)), axis=1)[:, :3]  # (P, 3) distinct picks among P - 1 others
        r += r >= np.arange(P)[:, None]  # skip member i itself
        mutant = self.x[r[:, 0]] + self.F * (self.x[r[:, 1]] - self.x[r[:, 2]])  # (P, D)
        cross = self.rng.random((P, D)) < self.CR  # (P, D)
        cross[np.arange(P), self.rng.integers(D, size=P)] = True  # at least one coordinate from the mutant
        self.trial = np.clip(np.where(cross, mutant, self.x), self.lower, self.upper)  # (P, D)
        return self.trial.copy()

    def _tell(self, X: np.ndarray, values: np.ndarray) -> None:
        better = values <= self.f  # (P,)
        self.x[better], self.f[better] = X[better], values[better]


# Module level: spawned worker processes import this file, so they register it too.
if "de" not in optimizers.names():
    optimizers.register("de", DifferentialEvolution)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="paper-free")
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--budget", type=int, default=400)
    parser.add_argument("--out", default="custom-optimizer-study")
    args = parser.parse_args()

    # 1. directly: the one minimize loop against the path problem's batched cost
    objective = PathObjective(PathProblem(args.scenario))
    opt = optimizers.make("de", dim=objective.dim, bounds=objective.bounds, popsize=20, seed=0)
    result = optimizers.minimize(objective, opt, budget=args.budget)
    print(f"de alone: best fitness {1 / (1 + result.f_best):.4f} after {result.evaluations} evaluations")

    # 2. in a study, beside PSO-WC (in this process: the registration above is this process's)
    compare.compare(args.out, optimizers=["pso-wc", "de"], scenario=args.scenario, seeds=args.seeds,
                    budget=args.budget, executor=LocalExecutor(1), progress=True)
    print(open(f"{args.out}/summary.md").read())


if __name__ == "__main__":
    main()
