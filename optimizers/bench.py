"""Optimiser overhead per iteration: ``python -m optimizers.bench [--dim 16] [--popsize 20]``.

For each ask/tell optimiser: the time of ``ask()`` + ``tell()`` per iteration (the objective's
time excluded), and of a whole :func:`optimizers.minimize` iteration with a free objective
(adds the loop's checks and the history record). Beside them pyswarms' ``GlobalBestPSO`` per
iteration of its own loop, the objective's time subtracted, when pyswarms is installed.
Target: below 0.2 ms per iteration. The SB3 adapter has no ask/tell and is not timed here.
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


def time_ask_tell(name: str, dim: int, popsize: int, iterations: int) -> tuple[float, float]:
    """Median over 5 repeats of (ask + tell, whole minimize loop) in microseconds/iteration."""
    bounds = (-5.12, 5.12)
    per_it, loop = [], []
    for rep in range(5):
        opt = optimizers.make(name, dim=dim, bounds=bounds, popsize=popsize, seed=rep)
        opt.plan(iterations * popsize)
        spent = 0.0
        for _ in range(iterations):
            t0 = time.perf_counter()
            X = opt.ask()
            t1 = time.perf_counter()
            f = sphere(X)
            t2 = time.perf_counter()
            opt.tell(X, f)
            spent += (t1 - t0) + (time.perf_counter() - t2)
        per_it.append(spent / iterations * 1e6)
        zeros = np.zeros(popsize)
        opt = optimizers.make(name, dim=dim, bounds=bounds, popsize=popsize, seed=rep)
        t0 = time.perf_counter()
        optimizers.minimize(lambda X: zeros, opt, budget=iterations * popsize)
        loop.append((time.perf_counter() - t0) / iterations * 1e6)
    return float(np.median(per_it)), float(np.median(loop))


def time_pyswarms(dim: int, popsize: int, iterations: int) -> float | None:
    """pyswarms GlobalBestPSO: microseconds per iteration of ``optimize``, objective excluded."""
    try:
        from pyswarms.single import GlobalBestPSO
    except ImportError:
        return None
    logging.disable(logging.CRITICAL)  # pyswarms logs every run
    calls = []

    def objective(X: np.ndarray) -> np.ndarray:
        t0 = time.perf_counter()
        f = sphere(X)
        calls.append(time.perf_counter() - t0)
        return f

    runs = []
    try:
        for rep in range(5):
            np.random.seed(rep)  # pyswarms draws from numpy's global generator
            opt = GlobalBestPSO(n_particles=popsize, dimensions=dim,
                                options={"c1": 2.05, "c2": 2.05, "w": 0.7298},
                                bounds=(np.full(dim, -5.12), np.full(dim, 5.12)))
            calls.clear()
            t0 = time.perf_counter()
            with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
                opt.optimize(objective, iters=iterations, verbose=False)
            runs.append((time.perf_counter() - t0 - sum(calls)) / iterations * 1e6)
    finally:
        logging.disable(logging.NOTSET)
    return float(np.median(runs))


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m optimizers.bench", description=__doc__.splitlines()[0])
    parser.add_argument("--dim", type=int, default=16)
    parser.add_argument("--popsize", type=int, default=20)
    parser.add_argument("--iterations", type=int, default=2000)
    args = parser.parse_args(argv)
    names = [n for n in optimizers.names() if not n.startswith("sb3-")]
    print(f"optimiser overhead per iteration, popsize {args.popsize}, dim {args.dim} "
          f"(median of 5 runs; target < {TARGET_US:.0f} us)")
    print(f"{'optimiser':<22}{'ask+tell [us]':>14}{'minimize loop [us]':>20}  target")
    for name in names:
        its = min(args.iterations, 300) if name == "cma" else args.iterations
        try:
            at, loop = time_ask_tell(name, args.dim, args.popsize, its)
        except ImportError as e:
            print(f"{name:<22}{'-':>14}{'-':>20}  ({e})")
            continue
        print(f"{name:<22}{at:>14.1f}{loop:>20.1f}  {'ok' if at < TARGET_US else 'ABOVE'}")
    ps = time_pyswarms(args.dim, args.popsize, args.iterations)
    if ps is None:
        print(f"{'pyswarms GlobalBestPSO':<22}  (not installed)")
    else:
        print(f"{'pyswarms GlobalBestPSO':<22}{ps:>14.1f}{'':>20}  {'ok' if ps < TARGET_US else 'ABOVE'}")


if __name__ == "__main__":
    main()
