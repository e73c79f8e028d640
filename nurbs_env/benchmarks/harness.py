"""The timing harness every benchmark shares: a timer, headline figures beside their targets, and the
registry entry a benchmark is listed with.

Every run starts with :func:`machine_lines` (machine, CPU model, threads, date, versions), so a
figure copied from its output says where it was measured.

A benchmark is a :class:`Benchmark`: ``run(args) -> list[Headline] | None`` prints its own table and
returns its headline figures (the ones with targets); ``add_arguments(parser)`` adds its options.
Speed targets are shown by benchmarks, never asserted by timed tests. Options are checked as they are
parsed (:func:`count`, :func:`seconds`) or, where that needs the package, by the benchmark before it measures
anything, raising :class:`InputError`: ``nurbs-env bench`` then exits 2 with one line, not as a failed
benchmark.
"""

from __future__ import annotations

import argparse
import datetime
import math
import os
import platform
import time
from typing import Callable, NamedTuple


def _cpu_model() -> str:
    """The CPU's model name (``/proc/cpuinfo`` on Linux, else :func:`platform.processor`)."""
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            for line in f:
                if line.lower().startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown"


def machine_lines() -> list[str]:
    """What a benchmark's figures depend on, one ``key: value`` per line: the machine (OS, architecture,
    cores the process may use, the load average of the last minute where the OS reports it: other work
    on the cores slows every figure), the CPU model, torch's and numba's thread counts, the date (UTC,
    to the day) and the versions of Python, nurbs-env, torch, numpy and numba."""
    import numpy
    import torch

    from .. import __version__

    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        cores = os.cpu_count() or 0
    try:
        load = f", load {os.getloadavg()[0]:.2f}"
    except (AttributeError, OSError):  # not reported on this OS
        load = ""
    try:
        import numba

        numba_version, numba_threads = numba.__version__, str(numba.get_num_threads())
    except ImportError:
        numba_version = numba_threads = "not installed"
    return [
        f"machine: {platform.system()} {platform.release()} {platform.machine()}, {cores} cores usable{load}",
        f"cpu: {_cpu_model()}",
        f"threads: torch {torch.get_num_threads()}, numba {numba_threads}",
        f"date: {datetime.datetime.now(datetime.timezone.utc).date().isoformat()}",
        f"versions: python {platform.python_version()}, nurbs-env {__version__}, torch {torch.__version__}, "
        f"numpy {numpy.__version__}, numba {numba_version}",
    ]


class InputError(ValueError):
    """A benchmark option the user can fix (an unknown scenario, a bad ``--set``); the message names it."""


def count(text: str) -> int:
    """An ``argparse`` type: an int >= 1 (batch sizes, repeats, threads...)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an int >= 1; got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be an int >= 1; got {text!r}")
    return value


def count_or_zero(text: str) -> int:
    """An ``argparse`` type: an int >= 0 (0 switches a measurement off)."""
    return 0 if text.strip() == "0" else count(text)


def seconds(text: str) -> float:
    """An ``argparse`` type: a finite float >= 0 (a time [s])."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number of seconds >= 0; got {text!r}") from None
    if not math.isfinite(value) or value < 0:
        raise argparse.ArgumentTypeError(f"must be a finite number of seconds >= 0; got {text!r}")
    return value


class Headline(NamedTuple):
    """One headline figure of a benchmark, beside its target."""

    benchmark: str
    figure: str
    value: float
    unit: str
    target: str  # e.g. ">= 2e6"; "" when there is none
    met: bool | None


def headline(benchmark: str, figure: str, value: float, unit: str, at_least: float | None = None,
             at_most: float | None = None) -> Headline:
    """A :class:`Headline` whose target is ``value >= at_least`` or ``value <= at_most``."""
    if at_least is not None:
        return Headline(benchmark, figure, value, unit, f">= {at_least:g}", value >= at_least)
    if at_most is not None:
        return Headline(benchmark, figure, value, unit, f"<= {at_most:g}", value <= at_most)
    return Headline(benchmark, figure, value, unit, "", None)


def print_headlines(rows: list[Headline]) -> None:
    """The headline figures of several benchmarks as one table."""
    print(f"{'benchmark':<12}{'figure':<46}{'value':>14}  {'unit':<10}{'target':>10}  met")
    for r in rows:
        met = "" if r.met is None else ("yes" if r.met else "NO")
        print(f"{r.benchmark:<12}{r.figure:<46}{r.value:>14.4g}  {r.unit:<10}{r.target:>10}  {met}")


class Benchmark(NamedTuple):
    """A registry entry: what ``nurbs-env bench NAME`` runs, its one-line help and its options."""

    run: Callable[[argparse.Namespace], list[Headline] | None]
    help: str
    add_arguments: Callable[[argparse.ArgumentParser], None] | None


def add_common_arguments(parser: argparse.ArgumentParser) -> None:
    """The options every benchmark takes (applied by :func:`apply_common_arguments`)."""
    parser.add_argument("--threads", type=count, default=None, help="torch threads (default: torch's)")


def apply_common_arguments(args: argparse.Namespace) -> None:
    """Set what :func:`add_common_arguments` parsed before a benchmark runs."""
    if getattr(args, "threads", None):
        import torch

        torch.set_num_threads(args.threads)


CLOCKS: dict[str, Callable[[], float]] = {"wall": time.perf_counter, "cpu": time.process_time}


def timeit(fn: Callable[[], object], *, min_time: float = 0.2, repeats: int = 3, clock: str = "wall") -> float:
    """Best time [s] of one call of ``fn``: ``repeats`` rounds, each of enough calls to last ``min_time``.

    ``clock="cpu"`` measures the process's CPU time (all threads summed) instead of wall time: with
    one thread it is a figure that other processes competing for the cores do not inflate.
    """
    now = CLOCKS[clock]
    fn()  # warm-up
    t0 = time.perf_counter()
    fn()
    once = max(time.perf_counter() - t0, 1e-9)
    calls = max(1, int(min_time / once))
    best = math.inf
    for _ in range(repeats):
        t0 = now()
        for _ in range(calls):
            fn()
        best = min(best, (now() - t0) / calls)
    return max(best, 1e-12)
