"""Benchmark of :meth:`PathProblem.evaluate`: evaluations/s by batch size with a breakdown by stage.

Run as ``nurbs-env bench problem``. Prints, for each scenario, evaluations/s of the whole
``evaluate`` at batch 1, 20, 256 and 1024, the time of each of its public stages (``curve``: the
NURBS solve; ``joint_path``: the refined continuous IK; ``timing``; ``collisions``; ``cost_terms``;
dynamics only with ``details=True``), the refined points per path, and the wall time of the paper's
protocol: 40 batches of 20 (800 evaluations per PSO run).
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from ..problem import PathProblem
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


def stage_times(problem: PathProblem, weights: torch.Tensor, repeats: int = 3) -> dict[str, float]:
    """Seconds per call of each public stage of ``evaluate`` for one batch (best of ``repeats``), and
    the refined points per path (median, max)."""
    w = problem._check_weights(weights)
    control_points = problem.curve(w)
    jp, poses = problem.joint_path(w, control_points)
    durations = problem.timing(jp)
    collisions, _ = problem.collisions(jp)
    count = jp.refined.count.double()
    return {
        "nurbs": _best_of(lambda: problem.curve(w), repeats),
        "ik": _best_of(lambda: problem.joint_path(w, control_points), repeats),
        "timing": _best_of(lambda: problem.timing(jp), repeats),
        "collision": _best_of(lambda: problem.collisions(jp), repeats),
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
    for name in args.scenarios:
        problem = PathProblem(name)
        print(f"\n== {name}: evaluate(weights (B, 16)), n = {problem.n_samples} samples")
        header = f"{'batch':>6} {'eval/s':>9} {'ms/call':>9} | " + " ".join(f"{s:>10}" for s in STAGES)
        print(header + " | refined points per path (median, max)   (stage columns: ms per call)")
        for batch in args.batches:
            w = torch.as_tensor(rng.uniform(1.0, 10.0, (batch, problem.dim)))
            problem.evaluate(w)  # warm-up
            total = _best_of(lambda: problem.evaluate(w), args.repeats)
            stages = stage_times(problem, w, args.repeats)
            cols = " ".join(f"{1e3 * stages[s]:>10.2f}" for s in STAGES)
            med, most = stages["points"]
            print(f"{batch:>6} {batch / total:>9.0f} {1e3 * total:>9.2f} | {cols} | {med:>6.0f} {most:>6.0f}")
            if batch == 1024:
                rows.append(headline("problem", f"{name}: evaluations/s, batch 1024", batch / total, "1/s", at_least=4000 if name == "paper-free" else None))
        w = rng.uniform(1.0, 10.0, (40, 20, problem.dim))
        t = time.perf_counter()
        for it in range(40):  # the paper's protocol: 40 iterations of 20 particles, one batch each
            problem.evaluate(w[it])
        seconds = time.perf_counter() - t
        print(f"paper protocol, 40 batches of 20 (800 evaluations): {seconds:.3f} s "
              f"(paper: 28-41 min per run in MATLAB)")
        rows.append(headline("problem", f"{name}: 800 evaluations (40 x 20)", seconds, "s", at_most=0.5))
    print("\n* dynamics (velocities, accelerations and RNEA torques) runs only with details=True.")
    return rows


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``nurbs-env bench problem``."""
    parser.add_argument("--scenarios", nargs="+", default=["paper-free", "paper-obstacle"])
    parser.add_argument("--batches", nargs="+", type=int, default=list(BATCHES))
    parser.add_argument("--repeats", type=int, default=3)
