"""The SB3 baselines beside PSO-WC, CMA-ES and random search on the paper's two scenarios.

For every budget, scenario, method and seed (in that order): one :func:`optimizers.minimize` run on
``PathObjective(scenario, reward=...)`` (popsize 20, the SB3 agents on 20 parallel envs of the
objective's own batched VecEnv, with ``--reward``, ``"shaped"`` by default: the reward the defaults
of ``optimizers.sb3.one_step_defaults`` were chosen for; the best fitness is the paper's whatever
the reward). Prints, per method, scenario and
budget, the best fitness found (mean and median over the seeds), and for the SB3 agents the
fitness of the trained policy's deterministic action, in how many seeds it is feasible
(collision-free with the IK converged) and the share of its action components at +-1. Then, per
budget, scenario and SB3 agent, the verdicts of the targets (:func:`target_lines`): beats random search
(one-sided Mann-Whitney, p < 0.05), reaches CMA's median, policy collision-free on paper-obstacle in 4 of 5.

    python examples/bench_sb3.py                                  # 5 seeds, budgets 800 and 20000
    python examples/bench_sb3.py --budgets 800 --seeds 2 --methods sb3-sac \\
        --config '{"algo_kwargs": {"ent_coef": 0.01}}'            # one sweep point

The figures depend on the machine only through the time column. The table of the defaults, the
verdicts and the record of the settings tried are in the documentation's page ``docs/rl-baselines.md``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np
import torch

METHODS = ("sb3-ppo", "sb3-sac", "sb3-td3", "pso-wc", "cma", "random")
SCENARIOS = ("paper-free", "paper-obstacle")


def run_one(method: str, scenario: str, budget: int, seed: int, config: dict, reward: str) -> dict:
    """One run: best fitness, and for an SB3 agent its deterministic policy's fitness and collisions."""
    import optimizers
    from nurbs_env.envs.objective import PathObjective

    objective = PathObjective(scenario, reward=reward)
    opt = optimizers.make(method, dim=objective.dim, bounds=objective.bounds, popsize=20, seed=seed,
                          **(config if method.startswith("sb3-") else {}))
    start = time.perf_counter()
    result = optimizers.minimize(objective, opt, budget=budget)
    row = {"best": 1.0 / (1.0 + result.f_best), "seconds": time.perf_counter() - start}
    if method.startswith("sb3-"):
        from nurbs_env.envs import core
        from nurbs_env.envs.spaces import action_to_weights

        obs = core.observe(objective.problem)
        action, _ = opt.model.predict(obs, deterministic=True)
        weights = action_to_weights(action, "normalized", *objective.bounds)[0]  # the env's own map
        evaluated = objective.problem.evaluate(weights)
        feasible = int(evaluated.collisions[0]) == 0 and bool(evaluated.ik_converged[0])
        row.update(policy=float(evaluated.fitness[0]), collision_free=feasible,
                   saturated=float(np.mean(np.abs(action) >= 0.999)))
    return row


def target_lines(results: dict, alpha: float = 0.05) -> list[str]:
    """The targets for the SB3 agents, from ``results[(budget, scenario, method)]`` (the runs' rows).

    Per budget, scenario and SB3 agent: the one-sided Mann-Whitney p of its best values against random
    search's (it beats random search when p < ``alpha``), its median best against CMA's (it reaches CMA's
    median when it is at least as high, 6 digits printed), and on ``paper-obstacle`` the seeds whose
    deterministic policy is collision-free (the target: 4 of 5, i.e. at least 80 %). A comparison whose other
    method was not run is left out.
    """
    from scipy.stats import mannwhitneyu

    lines = []
    for (budget, scenario, method), rows in results.items():
        if not method.startswith("sb3-"):
            continue
        best = np.array([r["best"] for r in rows])
        parts = []
        random_rows = results.get((budget, scenario, "random"))
        if random_rows:
            other = np.array([r["best"] for r in random_rows])
            p = float(mannwhitneyu(best, other, alternative="greater").pvalue)
            parts.append(f"beats random search: {'yes' if p < alpha else 'NO'} (p = {p:.3g})")
        cma_rows = results.get((budget, scenario, "cma"))
        if cma_rows:
            ours, theirs = float(np.median(best)), float(np.median([r["best"] for r in cma_rows]))
            parts.append(f"reaches CMA's median: {'yes' if ours >= theirs else 'NO'} ({ours:.6f} against "
                         f"{theirs:.6f}, {100 * (ours / theirs - 1):+.3f} %)")
        if scenario == "paper-obstacle":
            ok = sum(r["collision_free"] for r in rows)
            parts.append(f"policy collision-free: {'yes' if ok >= 0.8 * len(rows) else 'NO'} ({ok}/{len(rows)})")
        if parts:
            lines.append(f"{method:<9}{scenario:<16}{budget:>7}  " + "; ".join(parts))
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--methods", nargs="+", default=list(METHODS), choices=METHODS)
    parser.add_argument("--scenarios", nargs="+", default=list(SCENARIOS), choices=SCENARIOS)
    parser.add_argument("--budgets", nargs="+", type=int, default=[800, 20_000])
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--first-seed", type=int, default=0, help="seeds first-seed .. first-seed + seeds - 1")
    parser.add_argument("--config", type=json.loads, default={}, help="JSON keyword arguments of the SB3 optimisers")
    parser.add_argument("--reward", choices=("log", "fitness", "shaped"), default="shaped", help="the SB3 env's reward")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--progress", action="store_true", help="print every run to stderr as it ends")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)

    print(f"{'method':<9}{'scenario':<16}{'budget':>7}{'best mean':>11}{'best med':>10}"
          f"{'policy mean':>13}{'policy med':>12}{'policy ok':>10}{'saturated':>10}{'s/run':>8}")
    results: dict[tuple[int, str, str], list[dict]] = {}
    for budget in args.budgets:
        for scenario in args.scenarios:
            for method in args.methods:
                rows = results[(budget, scenario, method)] = []
                for seed in range(args.first_seed, args.first_seed + args.seeds):
                    rows.append(run_one(method, scenario, budget, seed, args.config, args.reward))
                    if args.progress:
                        print(f"  {method} {scenario} {budget} seed {seed}: "
                              + ", ".join(f"{k} {v:.6g}" for k, v in rows[-1].items()), file=sys.stderr, flush=True)
                best = np.array([r["best"] for r in rows])
                line = f"{method:<9}{scenario:<16}{budget:>7}{best.mean():>11.4f}{np.median(best):>10.4f}"
                if "policy" in rows[0]:
                    policy = np.array([r["policy"] for r in rows])
                    ok = sum(r["collision_free"] for r in rows)
                    sat = np.mean([r["saturated"] for r in rows])
                    line += f"{policy.mean():>13.4f}{np.median(policy):>12.4f}{f'{ok}/{len(rows)}':>10}{sat:>10.2f}"
                else:
                    line += f"{'':>13}{'':>12}{'':>10}{'':>10}"
                seconds = np.mean([r["seconds"] for r in rows])
                print(line + f"{seconds:>8.1f}", flush=True)
    lines = target_lines(results)
    if lines:
        print("\ntargets (one-sided Mann-Whitney against random search, p < 0.05; medians of the best):")
        print("\n".join(lines))


if __name__ == "__main__":
    main()
