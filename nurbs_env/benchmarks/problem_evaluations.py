"""Benchmark of :meth:`PathProblem.evaluate`: evaluations/s by batch size with a breakdown by stage.

Run as ``nurbs-env bench problem``. Prints, for each scenario, evaluations/s of the whole
``evaluate`` at batch 1, 20, 256 and 1024, the time of each of its public stages (``curve``: the
NURBS solve; ``joint_path``: the refined continuous IK; ``timing``; ``collisions``; ``cost_terms``;
dynamics only with ``details=True``), the refined points per path, and the wall time of the paper's
protocol: 40 batches of 20 (800 evaluations per PSO run). ``--set FIELD=VALUE``
overrides a scenario field, e.g. ``--set time_law=topp`` for the time-optimal time law (targets 1,000
evaluations/s at batch 1024 and the protocol in 2 s, against 4,000/s on paper-free and 0.5 s for the
speed law). The ``peak MB`` column is the
resident memory the call adds at its peak (sampled every millisecond from ``/proc/self/statm`` on
Linux, after glibc's free memory is returned to the system); a last row evaluates a batch of 20,000
to show that chunking (``PathProblem.max_batch``) bounds it.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import threading
import time

import numpy as np
import torch

from ..problem import PathProblem
from ..scenarios import load
from .harness import Headline, headline

HELP = "PathProblem.evaluate: evaluations/s by batch, breakdown by stage, the paper's 800 evaluations"
BATCHES = (1, 20, 256, 1024)


def _best_of(fn, repeats: int) -> float:
    best = float("inf")
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return best


def peak_memory(fn) -> tuple[float, object]:
    """(peak resident memory added while ``fn()`` ran [bytes], its result); NaN where
    ``/proc/self/statm`` does not exist (not Linux)."""
    statm = "/proc/self/statm"
    if not os.path.exists(statm):
        return float("nan"), fn()
    page = os.sysconf("SC_PAGE_SIZE")

    def rss() -> int:
        with open(statm) as fh:
            return int(fh.read().split()[1]) * page

    _release_free_memory()  # else memory freed by an earlier call hides this call's footprint
    base, peak, stop = rss(), [0], threading.Event()

    def sample() -> None:
        while not stop.is_set():
            peak[0] = max(peak[0], rss())
            time.sleep(0.001)

    thread = threading.Thread(target=sample, daemon=True)
    thread.start()
    try:
        out = fn()
    finally:
        stop.set()
        thread.join()
    return max(peak[0], rss()) - base, out


def _release_free_memory() -> None:
    try:
        import ctypes

        ctypes.CDLL(None).malloc_trim(0)  # glibc: return the free heap to the system
    except (OSError, AttributeError):  # not glibc
        pass


def stage_times(problem: PathProblem, weights: torch.Tensor, repeats: int = 3) -> dict[str, float]:
    """Seconds per call of each public stage of ``evaluate`` for one batch (best of ``repeats``), and
    the refined points per path (median, max)."""
    w = problem.check_weights(weights)
    control_points = problem.curve(w)
    jp, poses = problem.joint_path(w, control_points)
    durations = problem.timing(jp)
    collisions, _ = problem.collisions(jp, w, control_points)
    count = jp.refined.count.double()
    return {
        "nurbs": _best_of(lambda: problem.curve(w), repeats),
        "ik": _best_of(lambda: problem.joint_path(w, control_points), repeats),
        "timing": _best_of(lambda: problem.timing(jp), repeats),
        "collision": _best_of(lambda: problem.collisions(jp, w, control_points), repeats),
        "cost": _best_of(lambda: problem.cost_terms(jp, durations, collisions), repeats),
        "dynamics*": _best_of(lambda: problem._details(jp, poses, durations, control_points), repeats),
        "points": (float(count.median()), float(count.max())),
    }


STAGES = ("nurbs", "ik", "timing", "collision", "cost", "dynamics*")


def run(args: argparse.Namespace) -> list[Headline]:
    """``nurbs-env bench problem``: print the tables; the headline rates and the paper protocol's time."""
    rows = []
    rng = np.random.default_rng(0)
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, float64, CPU")
    overrides = {}
    for item in args.overrides:
        key, _, value = item.partition("=")
        try:
            overrides[key.strip()] = json.loads(value)
        except json.JSONDecodeError:
            overrides[key.strip()] = value
    topp = overrides.get("time_law") == "topp"
    for name in args.scenarios:
        problem = PathProblem(dataclasses.replace(load(name), **overrides))
        print(f"\n== {name}: evaluate(weights (B, 16)), n = {problem.n_samples} samples, "
              f"time law {problem.time_law.name!r}")
        header = f"{'batch':>6} {'eval/s':>9} {'ms/call':>9} {'peak MB':>8} | " + " ".join(f"{s:>10}" for s in STAGES)
        print(header + " | refined points per path (median, max)   (stage columns: ms per call)")
        for batch in args.batches:
            w = torch.as_tensor(rng.uniform(1.0, 10.0, (batch, problem.dim)))
            problem.evaluate(w)  # warm-up
            total = _best_of(lambda: problem.evaluate(w), args.repeats)
            peak, _ = peak_memory(lambda: problem.evaluate(w))
            stages = stage_times(problem, w, args.repeats)
            cols = " ".join(f"{1e3 * stages[s]:>10.2f}" for s in STAGES)
            med, most = stages["points"]
            print(f"{batch:>6} {batch / total:>9.0f} {1e3 * total:>9.2f} {peak / 2**20:>8.1f} | {cols} | {med:>6.0f} {most:>6.0f}")
            if batch == 1024:
                rows.append(headline("problem", f"{name}: evaluations/s, batch 1024", batch / total, "1/s",
                                     at_least=1000 if topp else 4000 if name == "paper-free" else None))
        if args.large:
            w = torch.as_tensor(rng.uniform(1.0, 10.0, (args.large, problem.dim)))
            t = time.perf_counter()
            peak, _ = peak_memory(lambda: problem.evaluate(w))
            seconds = time.perf_counter() - t
            print(f"{args.large:>6} {args.large / seconds:>9.0f} {1e3 * seconds:>9.0f} {peak / 2**20:>8.1f} | "
                  f"in chunks of max_batch = {problem.max_batch}")
            rows.append(headline("problem", f"{name}: peak memory of evaluate, batch {args.large}", peak / 2**20, "MB",
                                 at_most=512))
        w = rng.uniform(1.0, 10.0, (40, 20, problem.dim))
        t = time.perf_counter()
        for it in range(40):  # the paper's protocol: 40 iterations of 20 particles, one batch each
            problem.evaluate(w[it])
        seconds = time.perf_counter() - t
        print(f"paper protocol, 40 batches of 20 (800 evaluations): {seconds:.3f} s "
              f"(paper: 28-41 min per run in MATLAB)")
        rows.append(headline("problem", f"{name}: 800 evaluations (40 x 20)", seconds, "s",
                             at_most=2.0 if topp else 0.5))
    print("\n* dynamics (velocities, accelerations and RNEA torques) runs only with details=True.")
    return rows


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``nurbs-env bench problem``."""
    parser.add_argument("--scenarios", nargs="+", default=["paper-free", "paper-obstacle"])
    parser.add_argument("--batches", nargs="+", type=int, default=list(BATCHES))
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="FIELD=VALUE",
                        help="override a scenario field, e.g. --set time_law=topp (value as JSON)")
    parser.add_argument("--large", type=int, default=20_000,
                        help="batch of the last row, evaluated in chunks (0: skip; default 20,000)")
