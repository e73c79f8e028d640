"""Reproduce the paper programmatically: PSO-W, PSO-C, PSO-WC (paper rule and alternative trigger).

    python examples/reproduce_paper.py --runs 3 --out paper-study

Same as ``nurbs-env reproduce``: 20 particles x 40 iterations per run, both paper scenarios,
figures, tables and a report in the output folder. Rerunning resumes where it stopped.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from nurbs_env.study import reproduce
from nurbs_env.study.executors import LocalExecutor, default_workers


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=3, help="runs per variant and scenario")
    parser.add_argument("--iterations", type=int, default=reproduce.PAPER_ITERATIONS)
    parser.add_argument("--out", default="paper-study")
    parser.add_argument("--workers", type=int, default=default_workers())
    args = parser.parse_args()

    progress = reproduce.reproduce(args.out, runs=args.runs, iterations=args.iterations,
                                   executor=LocalExecutor(args.workers), progress=True)
    print(f"{len(progress.executed)} runs now, {len(progress.skipped)} already stored")
    out = Path(args.out)
    for table in sorted(out.glob("table_*.md")):
        print(f"\n{table.stem}\n{table.read_text()}")
    print(f"report: {out / 'report.md'}")


if __name__ == "__main__":  # needed: worker processes are spawned and import this file
    main()
