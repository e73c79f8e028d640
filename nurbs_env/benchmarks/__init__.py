"""Benchmarks that print figures: ``nurbs-env bench [NAME [options]]``, the same as
``python -m nurbs_env.benchmarks [NAME [options]]``.

Without a name every benchmark runs with its default options; each prints its own table, then one
table gathers the headline figures beside their targets. Speed targets are shown here, never asserted
by timed tests. One module per benchmark (``run``, ``HELP``, ``add_arguments``), listed in
:data:`BENCHMARKS`; the shared timer and headline table are in :mod:`.harness`.
"""

from __future__ import annotations

import argparse
import sys
import time
from typing import Sequence

from . import env_steps, kinematics_rates, optimizer_overhead, problem_evaluations
from .harness import (Benchmark, Headline, InputError, add_common_arguments, apply_common_arguments, headline,
                      machine_lines,
                      print_headlines)

__all__ = ["BENCHMARKS", "Benchmark", "Headline", "InputError", "add_arguments", "headline", "main", "run"]

#: name -> Benchmark, in the order ``nurbs-env bench`` runs them.
BENCHMARKS: dict[str, Benchmark] = {
    name: Benchmark(module.run, module.HELP, module.add_arguments)
    for name, module in (("kinematics", kinematics_rates), ("problem", problem_evaluations),
                         ("env", env_steps), ("optimizers", optimizer_overhead))
}


def _add_benchmark_arguments(parser: argparse.ArgumentParser, bench: Benchmark) -> None:
    add_common_arguments(parser)
    if bench.add_arguments:
        bench.add_arguments(parser)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """One optional sub-command per benchmark, with its options, on ``parser`` (``nurbs-env bench``
    and ``python -m nurbs_env.benchmarks`` both call this)."""
    sub = parser.add_subparsers(dest="benchmark", required=False, metavar="NAME",
                                help="one benchmark (default: all, with their default options): "
                                + ", ".join(BENCHMARKS))
    for name, bench in BENCHMARKS.items():
        _add_benchmark_arguments(sub.add_parser(name, help=bench.help, description=bench.help), bench)


def _default_arguments(name: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog=name)
    _add_benchmark_arguments(parser, BENCHMARKS[name])
    return parser.parse_args([])


def run(args: argparse.Namespace) -> int:
    """Run the benchmark ``args.benchmark`` with ``args`` (all of them when it is None); print a
    summary and the headline table. Returns the exit status: 0 when every one ran, 1 otherwise.

    Raises:
        InputError: an option the user can fix (exit status 2 from the command line), raised before that
            benchmark measures anything; it is not reported as a failed benchmark.
    """
    chosen = [args.benchmark] if getattr(args, "benchmark", None) else list(BENCHMARKS)
    summary, headlines = [], []
    for name in chosen:
        bench = BENCHMARKS[name]
        options = args if getattr(args, "benchmark", None) else _default_arguments(name)
        print(f"== {name}: {bench.help} ==", flush=True)
        t0 = time.perf_counter()
        try:
            apply_common_arguments(options)
            print("\n".join(machine_lines()), flush=True)  # after --threads, so it shows the count used
            headlines.extend(bench.run(options) or [])
            status = "ok"
        except InputError:
            raise
        except Exception as exc:  # noqa: BLE001 - one broken benchmark must not hide the others
            status = f"failed: {type(exc).__name__}: {exc}"
            print(status, flush=True)
        summary.append((name, status, time.perf_counter() - t0))
        print(flush=True)
    width = max(len(n) for n, _, _ in summary)
    print(f"{'benchmark':<{width}}  {'seconds':>8}  status")
    for name, status, seconds in summary:
        print(f"{name:<{width}}  {seconds:>8.1f}  {status}")
    if headlines:
        print("\n== headline figures and their targets ==")
        print_headlines(headlines)
    return 0 if all(s == "ok" for _, s, _ in summary) else 1


def main(argv: Sequence[str] | None = None, prog: str = "python -m nurbs_env.benchmarks") -> int:
    """``python -m nurbs_env.benchmarks [NAME [options]]``; returns the exit status."""
    parser = argparse.ArgumentParser(prog=prog, description="Benchmarks that print figures beside their targets.")
    add_arguments(parser)
    args = parser.parse_args(argv)
    try:
        return run(args)
    except InputError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 2
