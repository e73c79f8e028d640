"""Compare optimisers on one scenario and one evaluation budget: PSO-WC against CMA-ES and random search.

    python examples/compare_optimizers.py --seeds 5 --budget 800 --out compare-study

Same as ``nurbs-env compare``; writes results.csv (one row per run), history.csv, summary.md /
summary.csv (median, IQR, success rates, evaluations to target, Mann-Whitney U vs PSO-WC),
figures and report.md.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from nurbs_env.study import compare
from nurbs_env.study.executors import LocalExecutor, default_workers


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--optimizers", default="pso-wc,pso-c,cma,random")
    parser.add_argument("--scenario", default="paper-obstacle")
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--budget", type=int, default=800)
    parser.add_argument("--out", default="compare-study")
    parser.add_argument("--workers", type=int, default=default_workers())
    args = parser.parse_args()

    compare.compare(args.out, optimizers=args.optimizers.split(","), scenario=args.scenario,
                    seeds=args.seeds, budget=args.budget, executor=LocalExecutor(args.workers), progress=True)
    print((Path(args.out) / "summary.md").read_text())
    print(f"report: {Path(args.out) / 'report.md'}")


if __name__ == "__main__":  # needed: worker processes are spawned and import this file
    main()
