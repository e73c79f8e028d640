"""Optimiser overhead per iteration: ``python -m optimizers.bench [--dim 16] [--popsize 20]``.

For each ask/tell optimiser: the time of ``ask()`` + ``tell()`` per iteration (wall clock and
process CPU time, the latter less sensitive to a busy machine; no objective), and of a whole :func:`optimizers.minimize` iteration with a free objective
(adds the loop's checks and the history record). Beside them pyswarms' ``GlobalBestPSO`` per
iteration of its own loop, the objective's time subtracted, when pyswarms is installed.
Target: below 0.2 ms per iteration for this package's optimisers; the outside ones (``ng:*``,
``optuna:*``, ``pyswarms``) are timed over 30 iterations and shown beside it. The SB3 adapter has
no ask/tell and is not timed here.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import logging
import time

import numpy as np

import optimizers
from optimizers.functions import sphere

TARGET_US = 200.0


def time_ask_tell(name: str, dim: int, popsize: int, iterations: int) -> tuple[float, float, float]:
    """Median over 5 runs, microseconds per iteration: ask + tell (wall, CPU) and a whole
    :func:`optimizers.minimize` iteration with a free objective (wall).

    The told values are precomputed random numbers, so no objective time is included.
    """
    bounds = (-5.12, 5.12)
    wall, cpu, loop = [], [], []
    for rep in range(5):
        values = np.random.default_rng(rep).random((iterations, popsize))   # (iterations, P)
        opt = optimizers.make(name, dim=dim, bounds=bounds, popsize=popsize, seed=rep)
        opt.plan(iterations * popsize)
        t0, c0 = time.perf_counter(), time.process_time()
        for k in range(iterations):
            opt.tell(opt.ask(), values[k])
        wall.append((time.perf_counter() - t0) / iterations * 1e6)
        cpu.append((time.process_time() - c0) / iterations * 1e6)
        zeros = np.zeros(popsize)
        opt = optimizers.make(name, dim=dim, bounds=bounds, popsize=popsize, seed=rep)
        t0 = time.perf_counter()
        optimizers.minimize(lambda X: zeros, opt, budget=iterations * popsize)
        loop.append((time.perf_counter() - t0) / iterations * 1e6)
    return float(np.median(wall)), float(np.median(cpu)), float(np.median(loop))


def time_pyswarms(dim: int, popsize: int, iterations: int) -> tuple[float, float] | None:
    """pyswarms GlobalBestPSO: (wall, CPU) microseconds per iteration of ``optimize``, the
    objective's time excluded; None when pyswarms is not installed."""
    import os
    import tempfile

    here, scratch = os.getcwd(), tempfile.TemporaryDirectory()
    os.chdir(scratch.name)  # pyswarms' reporter writes report.log into the working directory
    try:
        return _time_pyswarms(dim, popsize, iterations)
    finally:
        os.chdir(here)
        scratch.cleanup()


def _time_pyswarms(dim: int, popsize: int, iterations: int) -> tuple[float, float] | None:
    try:
        from pyswarms.single import GlobalBestPSO
    except ImportError:
        return None
    logging.disable(logging.CRITICAL)  # pyswarms logs every run
    numpy_state = np.random.get_state()  # pyswarms draws from numpy's global generator; restored below
    calls: list[tuple[float, float]] = []

    def objective(X: np.ndarray) -> np.ndarray:
        t0, c0 = time.perf_counter(), time.process_time()
        f = sphere(X)
        calls.append((time.perf_counter() - t0, time.process_time() - c0))
        return f

    wall, cpu = [], []
    try:
        for rep in range(5):
            np.random.seed(rep)  # pyswarms draws from numpy's global generator
            opt = GlobalBestPSO(n_particles=popsize, dimensions=dim,
                                options={"c1": 2.05, "c2": 2.05, "w": 0.7298},
                                bounds=(np.full(dim, -5.12), np.full(dim, 5.12)))
            calls.clear()
            t0, c0 = time.perf_counter(), time.process_time()
            with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
                opt.optimize(objective, iters=iterations, verbose=False)
            w_obj, c_obj = np.sum(calls, axis=0)
            wall.append((time.perf_counter() - t0 - w_obj) / iterations * 1e6)
            cpu.append((time.process_time() - c0 - c_obj) / iterations * 1e6)
    finally:
        logging.disable(logging.NOTSET)
        np.random.set_state(numpy_state)
    return float(np.median(wall)), float(np.median(cpu))


def is_outside(name: str) -> bool:
    """An outside library's optimiser (``ng:*``, ``optuna:*``, ``pyswarms``): timed over 30
    iterations, beside the target rather than held to it."""
    return ":" in name or name == "pyswarms"


def _count(text: str) -> int:
    """An ``argparse`` type: an int >= 1."""
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be an int >= 1; got {text!r}")
    return value


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``python -m optimizers.bench`` (and ``nurbs-env bench optimizers``)."""
    parser.add_argument("--dim", type=_count, default=16)
    parser.add_argument("--popsize", type=_count, default=20)
    parser.add_argument("--iterations", type=_count, default=2000)


def run(args: argparse.Namespace) -> list[tuple[str, float]]:
    """Print the overhead table; return (optimiser, ask+tell wall us per iteration) for each one measured."""
    names = [n for n in optimizers.names() if not n.startswith("sb3-")]
    print(f"optimiser overhead per iteration in us, popsize {args.popsize}, dim {args.dim} "
          f"(median of 5 runs; target < {TARGET_US:.0f} us)")
    print(f"{'optimiser':<24}{'ask+tell wall':>14}{'ask+tell CPU':>14}{'minimize loop':>15}  target")
    measured: list[tuple[str, float]] = []
    for name in names:
        outside = is_outside(name)
        its = min(args.iterations, 30 if outside else 300) if outside or name.startswith("cma") else args.iterations
        try:
            wall, cpu, loop = time_ask_tell(name, args.dim, args.popsize, its)
        except ImportError as e:
            print(f"{name:<24}{'-':>14}{'-':>14}{'-':>15}  ({e})")
            continue
        verdict = "(outside library)" if outside else "ok" if wall < TARGET_US else "ABOVE"
        print(f"{name:<24}{wall:>14.1f}{cpu:>14.1f}{loop:>15.1f}  {verdict}")
        measured.append((name, wall))
    ps = time_pyswarms(args.dim, args.popsize, args.iterations)
    if ps is None:
        print(f"{'GlobalBestPSO.optimize':<24}  (pyswarms not installed)")
    else:
        print(f"{'GlobalBestPSO.optimize':<24}{ps[0]:>14.1f}{ps[1]:>14.1f}{'-':>15}  "
              f"{'ok' if ps[0] < TARGET_US else 'ABOVE'}")
        measured.append(("GlobalBestPSO.optimize", ps[0]))
    return measured


def main(argv: list[str] | None = None) -> list[tuple[str, float]]:
    """``python -m optimizers.bench [options]``: :func:`run` with the parsed options."""
    parser = argparse.ArgumentParser(prog="python -m optimizers.bench", description=__doc__.splitlines()[0])
    add_arguments(parser)
    return run(parser.parse_args(argv))


if __name__ == "__main__":
    main()
