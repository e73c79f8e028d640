"""Measure the random scenario generator: verified witnesses and the feasible share per difficulty.

    python -m nurbs_env.scenarios.measure                       # 50 scenarios per difficulty
    python -m nurbs_env.scenarios.measure --count 1000 --difficulty medium

For each difficulty of :data:`~nurbs_env.scenarios.random.DIFFICULTIES` it generates ``--count``
scenarios (seeds ``--first-seed ...``), re-evaluates each stored witness with ``PathProblem.evaluate`` (or another evaluator)
and ``--weights`` uniform random weight vectors, and prints the share of scenarios whose witness is
verified (collision-free and IK-feasible, the all-equal path in collision when there are obstacles)
and the share of random weight vectors that are feasible (mean and quartiles over the scenarios).
Exits 1 when fewer than ``--require`` of the scenarios carry a verified witness.
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np


def measure(difficulty: str, count: int, first_seed: int, n_weights: int, robot, evaluator=None) -> dict:
    """Generate ``count`` scenarios of ``difficulty`` and return the shares described in the module; ``evaluator``
    as :func:`~nurbs_env.scenarios.random.random_scenario` takes it (default ``nurbs_env.PathProblem``)."""
    from nurbs_env.scenarios.random import DIFFICULTIES, default_evaluator, random_scenario

    evaluator = default_evaluator() if evaluator is None else evaluator

    n_obstacles, config = DIFFICULTIES[difficulty]
    rng = np.random.default_rng(first_seed)
    verified, feasible, failed, unverified = 0, [], [], []
    start = time.perf_counter()
    for seed in range(first_seed, first_seed + count):
        try:
            scenario = random_scenario(seed, robot, n_obstacles=n_obstacles, config=config, evaluator=evaluator)
        except ValueError:
            failed.append(seed)
            continue
        problem = evaluator(scenario, robot=robot)
        lower, upper = problem.bounds
        weights = np.vstack([np.asarray(scenario.witness), np.full(problem.dim, lower[0]),
                             rng.uniform(lower, upper, (n_weights, problem.dim))])
        result = problem.evaluate(weights)
        ok = ((result.collisions == 0) & result.ik_converged).numpy()
        blocked = not scenario.obstacles or int(result.collisions[1]) > 0
        verified += int(ok[0] and blocked)
        if not (ok[0] and blocked):
            unverified.append(seed)
        feasible.append(float(ok[2:].mean()))
    seconds = time.perf_counter() - start
    return {"difficulty": difficulty, "count": count, "verified": verified, "failed": failed, "unverified": unverified,
            "feasible": np.asarray(feasible), "seconds": seconds}


def main(argv=None) -> int:
    from nurbs_env.scenarios.random import DIFFICULTIES

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--count", type=int, default=50, help="scenarios per difficulty")
    parser.add_argument("--difficulty", choices=tuple(DIFFICULTIES), action="append",
                        help="difficulty to measure (repeatable; default all)")
    parser.add_argument("--first-seed", type=int, default=0)
    parser.add_argument("--weights", type=int, default=200, help="random weight vectors per scenario")
    parser.add_argument("--require", type=float, default=0.99, help="least share of verified witnesses")
    parser.add_argument("--threads", type=int, default=1, help="torch threads")
    args = parser.parse_args(argv)
    import torch

    torch.set_num_threads(args.threads)
    from nurbs_env.robots import kr15

    robot = kr15()
    print(f"{'difficulty':<11}{'obstacles':>10}{'depth [m]':>14}{'scenarios':>10}{'witness ok':>11}"
          f"{'gen+check s':>12}{'feasible random weights: mean [q25, median, q75]':>52}")
    worst = 1.0
    for difficulty in args.difficulty or tuple(DIFFICULTIES):
        n_obstacles, config = DIFFICULTIES[difficulty]
        row = measure(difficulty, args.count, args.first_seed, args.weights, robot)
        share = row["verified"] / row["count"]
        worst = min(worst, share)
        f = row["feasible"]
        q = np.percentile(f, [25, 50, 75]) if len(f) else [np.nan] * 3
        depth = f"{config.depth[0]:.3f}-{config.depth[1]:.3f}" if n_obstacles[1] else "-"
        print(f"{difficulty:<11}{f'{n_obstacles[0]}-{n_obstacles[1]}':>10}{depth:>14}{row['count']:>10}"
              f"{share:>10.1%} {row['seconds'] / row['count']:>11.2f}"
              f"{f'{f.mean():.3f} [{q[0]:.3f}, {q[1]:.3f}, {q[2]:.3f}]' if len(f) else 'n/a':>52}")
        if row["failed"] or row["unverified"]:
            print(f"  {difficulty}: no scenario (ValueError) for seeds {row['failed']}; witness or blocking "
                  f"not confirmed for seeds {row['unverified']}")
    return 0 if worst >= args.require else 1


if __name__ == "__main__":
    sys.exit(main())
