"""Compare our optimisers with outside baselines on a scenario suite: ranks, Friedman test, anytime curves.

    python examples/compare_suite.py                        # short: 2 seeds x 200 evaluations, small-v1
    python examples/compare_suite.py --seeds 10 --budget 800 --suite standard-v1 --out suite-study

Same as ``nurbs-env compare --suite``. Runs pso-wc, cma, ng:NGOpt (Nevergrad), optuna:tpe (Optuna),
pyswarms (pyswarms' GlobalBestPSO with the paper's PSO-C constants), random and sb3-ppo on every
scenario of the suite (the two paper scenarios and random ones of three difficulty levels), resumably,
and writes report.md with the mean ranks, the Friedman test, Holm-corrected pairwise tests, the
critical-difference diagram, fixed-target ECDFs, ERT and fixed-budget curves, plus the IOHprofiler
export of every run (ioh/). Needs the extras nevergrad, optuna, pyswarms and sb3 (all in nurbs-env[all]).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from nurbs_env.scenarios import suite
from nurbs_env.study import compare
from nurbs_env.study.executors import LocalExecutor, default_workers

OPTIMIZERS = "pso-wc,cma,ng:NGOpt,optuna:tpe,pyswarms,random,sb3-ppo"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--optimizers", default=OPTIMIZERS)
    parser.add_argument("--suite", default="small-v1", choices=suite.names())
    parser.add_argument("--seeds", type=int, default=2)
    parser.add_argument("--budget", type=int, default=200)
    parser.add_argument("--out", default="suite-study")
    parser.add_argument("--workers", type=int, default=default_workers())
    args = parser.parse_args()

    outcome = compare.compare(args.out, optimizers=args.optimizers.split(","), suite=args.suite, seeds=args.seeds,
                              budget=args.budget, executor=LocalExecutor(args.workers), progress=True)
    out = Path(args.out)
    if outcome.complete and (out / "ranks.csv").is_file():
        print((out / "ranks.csv").read_text())
    print(f"report: {out / 'report.md'}")


if __name__ == "__main__":  # needed: worker processes are spawned and import this file
    main()
