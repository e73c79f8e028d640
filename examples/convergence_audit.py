"""Is the objective converged? Every cost term of uniform random weight vectors at the scenario's n against n x 4.

Travel time, joint travel and Cartesian length are integrals over the refined joint path, so they must not
depend on the number of samples n (the obstacle penalty does by definition: k of n samples). This evaluates
``--rows`` uniform weight vectors at n and at ``--factor`` x n and prints, per term, the median, 99.9 %
quantile and largest relative difference over the rows feasible at both, how many rows differ by more than
1 % and 5 %, how many change their IK or collision verdict, with obstacles the clearance's differences [mm]
and how many exceed both sides' stated accuracy (``2 max(tolerance, relative_tolerance |depth|)``,
:meth:`nurbs_env.collision.ArmObstacleModel.accuracy`), and the worst rows (their weights go to
``--save`` as a .npy for a closer look). Exits non-zero when a row differs by more than ``--fail-above`` or a
clearance by more than that accuracy.

    python examples/convergence_audit.py                                  # paper-free, 40,960 rows, seed 11
    python examples/convergence_audit.py --scenario paper-obstacle --rows 4096

Recorded results (paper-free, 40,960 rows; paper-obstacle and random scenarios with obstacles, 4,096
rows): the documentation's page ``docs/modelling.md``, section "Convergence in n".
"""

from __future__ import annotations

import argparse
import sys

import numpy as np
import torch

TERMS = ("time", "joint_distance", "cartesian_distance")


def evaluate(problem, weights: np.ndarray, chunk: int = 4096) -> dict[str, np.ndarray]:
    """The converged terms, IK verdict, collision verdict and clearance [m] of ``weights`` (N, 16), chunk by chunk."""
    parts: dict[str, list] = {k: [] for k in (*TERMS, "ik_failed", "collides", "clearance")}
    for start in range(0, len(weights), chunk):
        r = problem.evaluate(torch.as_tensor(weights[start:start + chunk]))
        for k in TERMS:
            parts[k].append(r.terms[k].numpy())
        parts["ik_failed"].append(r.terms["singularity"].numpy() > 0)
        parts["collides"].append(r.collisions.numpy() > 0)
        parts["clearance"].append(r.clearance.numpy())
    return {k: np.concatenate(v) for k, v in parts.items()}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scenario", default="paper-free")
    parser.add_argument("--rows", type=int, default=40_960)
    parser.add_argument("--factor", type=int, default=4, help="the finer evaluation's n is this times the scenario's")
    parser.add_argument("--seed", type=int, default=11)
    parser.add_argument("--save", default=None, help="write the 5 worst rows' weights here (.npy)")
    parser.add_argument("--fail-above", type=float, default=0.05, help="exit 1 when a row differs by more (relative)")
    args = parser.parse_args(argv)
    if args.rows < 1 or args.factor < 2:
        parser.error(f"--rows must be >= 1 and --factor >= 2; got {args.rows} and {args.factor}")

    from nurbs_env import scenarios
    from nurbs_env.problem import PathProblem

    base = scenarios.load(args.scenario)
    coarse_problem = PathProblem(base)
    fine_problem = PathProblem(scenarios.apply_overrides(base, {"n_samples": args.factor * int(base.n_samples)}))
    lower, upper = coarse_problem.bounds
    weights = np.random.default_rng(args.seed).uniform(lower, upper, (args.rows, len(lower)))
    coarse, fine = evaluate(coarse_problem, weights), evaluate(fine_problem, weights)

    feasible = ~coarse["ik_failed"] & ~fine["ik_failed"]
    print(f"{args.scenario}: {args.rows} uniform rows (seed {args.seed}), n = {base.n_samples} against "
          f"{args.factor * int(base.n_samples)}; {int(feasible.sum())} IK-feasible at both")
    print(f"  IK verdict changed in {int((coarse['ik_failed'] != fine['ik_failed']).sum())} rows, collision verdict in "
          f"{int((coarse['collides'] != fine['collides']).sum())}")
    worst_all = 0.0
    for k in TERMS:
        rel = np.abs(coarse[k] - fine[k])[feasible] / np.abs(fine[k])[feasible]
        if rel.size == 0:
            continue
        worst_all = max(worst_all, float(rel.max()))
        print(f"  {k:<20} median {np.median(rel):.2e}  99.9 % {np.quantile(rel, 0.999):.2e}  max {rel.max():.2e}  "
              f"> 1 %: {int((rel > 0.01).sum())}  > 5 %: {int((rel > 0.05).sum())}")
    beyond = 0
    clear = feasible & np.isfinite(coarse["clearance"]) & np.isfinite(fine["clearance"])  # rows with obstacles
    if clear.any():
        diff = np.abs(coarse["clearance"] - fine["clearance"])[clear]  # [m]
        # each side is within ArmObstacleModel.accuracy of the true minimum
        bound = 2 * coarse_problem.collision_model.accuracy(torch.as_tensor(fine["clearance"][clear])).numpy()
        beyond = int((diff > bound).sum())
        print(f"  {'clearance [mm]':<20} median {1e3 * np.median(diff):.2e}  "
              f"99.9 % {1e3 * np.quantile(diff, 0.999):.2e}  max {1e3 * diff.max():.2e}  "
              f"beyond both sides' accuracy: {beyond} of {diff.size}")
    rel_jd = np.where(feasible, np.abs(coarse["joint_distance"] - fine["joint_distance"]) / fine["joint_distance"], 0.0)
    worst = np.argsort(-rel_jd)[:5]
    print("  worst rows (joint travel, n / finer):",
          ", ".join(f"{i}: {coarse['joint_distance'][i]:.3f} / {fine['joint_distance'][i]:.3f}" for i in worst))
    if args.save:
        np.save(args.save, weights[worst])
    if worst_all > args.fail_above:
        print(f"a row differs by {worst_all:.1%}, above --fail-above {args.fail_above:.1%}", file=sys.stderr)
        return 1
    if beyond:
        print(f"{beyond} rows' clearance differs by more than both sides' stated accuracy", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
