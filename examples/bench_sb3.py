"""The SB3 baselines beside PSO-WC, CMA-ES and random search on the paper's two scenarios.

For every budget, scenario, method and seed (in that order): one :func:`optimizers.minimize` run on
``PathObjective(scenario, reward=...)`` (popsize 20, the SB3 agents on 20 parallel envs of the
objective's own batched VecEnv, with ``--reward``, ``"shaped"`` by default: the reward the defaults
of ``optimizers.sb3.one_step_defaults`` were chosen for; the best fitness is the paper's whatever
the reward). Prints, per method, scenario and
budget, the best fitness found (mean and median over the seeds), and for the SB3 agents the
fitness of the trained policy's deterministic action, in how many seeds it is feasible
(collision-free with the IK converged) and the share of its action components at +-1. Then, per
budget, scenario and SB3 agent, issue 11's item-4 targets (:func:`target_lines`): beats random search
(one-sided Mann-Whitney, p < 0.05), reaches CMA's median, policy collision-free on paper-obstacle in 4 of 5.

    python examples/bench_sb3.py                                  # 5 seeds, budgets 800 and 20000
    python examples/bench_sb3.py --budgets 800 --seeds 2 --methods sb3-sac \\
        --config '{"algo_kwargs": {"ent_coef": 0.01}}'            # one sweep point

Figures from this machine depend on its load only through the time column. Measured with the
defaults of ``optimizers.sb3.one_step_defaults`` and ``--reward shaped`` (the defaults), seeds 0-4.
Every row below is of main at 643561c (session 6, after the two joint-path fixes of that session, see
below), on an idle machine with two runs at once (s/run at 800 under 8 s for every method; at 20,000
random 2-3 s, CMA 3-16, PSO-WC 2-9, PPO 27-30, SAC 31-37, TD3 86). Earlier sessions' figures (loaded
machine: PPO 62-178 s, SAC 166-348, TD3 160-632 a run at 20,000) are in ``optimizers.sb3.one_step_defaults``.
The PPO rows are those of PPO's session-5 default (its learning rate decays 3e-3 -> 3e-4 over the
budget), adopted because on b628dbc the constant rate's policy collided on paper-obstacle in 2 of 5
seeds at 20,000 (constant rate on b628dbc, 800: 0.0274 (0.0274), policy 0.0273, 5/5 | 0.0255
(0.0256), policy 0.0195, 4/5; 20,000: 0.0276 (0.0276), policy 0.0270, 5/5 | 0.0261 (0.0261), policy
0.0153, 3/5). Best found: mean over the seeds (median); for the SB3 agents the deterministic policy's
mean and in how many seeds it is feasible:

=======  ======  ====================================  ====================================
method   budget  paper-free                            paper-obstacle
=======  ======  ====================================  ====================================
sb3-ppo     800  0.0272 (0.0272); policy 0.0268, 5/5   0.0255 (0.0255); policy 0.0243, 5/5
sb3-sac     800  0.0272 (0.0272); policy 0.0262, 5/5   0.0201 (0.0251); policy 0.0000, 0/5
sb3-td3     800  0.0271 (0.0271); policy 0.0260, 5/5   0.0244 (0.0244); policy 0.0000, 0/5
pso-wc      800  0.0275 (0.0275)                       0.0208 (0.0259)
cma         800  0.0275 (0.0275)                       0.0206 (0.0257)
random      800  0.0270 (0.0270)                       0.0245 (0.0246)
sb3-ppo   20000  0.0276 (0.0276); policy 0.0276, 5/5   0.0261 (0.0261); policy 0.0260, 5/5
sb3-sac   20000  0.0273 (0.0273); policy 0.0264, 5/5   0.0258 (0.0258); policy 0.0245, 5/5
sb3-td3   20000  0.0271 (0.0271); policy 0.0259, 5/5   0.0254 (0.0253); policy 0.0240, 5/5
pso-wc    20000  0.0275 (0.0276)                       0.0209 (0.0261)
cma       20000  0.0276 (0.0276)                       0.0210 (0.0263)
random    20000  0.0273 (0.0273)                       0.0254 (0.0253)
=======  ======  ====================================  ====================================

On paper-obstacle the means are set by the seeds that found no collision-free path (fitness ~1e-5):
at 800 SAC 1 of 5, PSO-WC 1, CMA 1 (seed 4); at 20,000 PSO-WC 1 (seed 3), CMA 1 (seed 4). TD3's best
at 800 is one of its 400 random warm-up evaluations, and SAC's policy mean at 800 stays in the
collisions with ``ent_coef=0.3`` (it spreads the samples, which find the paths): both defaults are
chosen for 20,000.

Two joint-path fixes of session 6 changed the objective under this table. (1) Random search's
paper-free mean at 20,000 was 0.0282 before 2214e3c: seeds 0 and 1 drew paths of fitness 0.0297 /
0.0296 (joint distance 25.0 rad against 27.6 for the next best), about 2 in 100,000 uniform draws.
Those were an artefact, not a solution class: the curves pass the wrist pole at 1e-9..1e-8 in
sin q5, inside the closed form's singular band of the time (sqrt(eps) = 1.5e-8), where the tracker
followed them partly through the pole instead of around it; their joint travel was 25.8-36.9 rad
and changed with n, against 31.6 on either side of the band (``tests/test_joint_path_pole.py``).
With the band at eps^(2/3) they score 0.0245 like their neighbours (of 102,400 uniform draws per
paper scenario one changed on each). (2) 643561c refines segments where the wrist axis swings near
the pole between two samples (2 in 40,960 paper-free draws had lost 2-8 rad of joint travel at
n = 100); it moves most paths' cost by a little (CMA's paper-free optimum 0.02762 -> 0.02760), and so
every optimiser's trajectory after its first generations: CMA on paper-obstacle now finds a free path
in 4 of 5 seeds at both budgets (before: 2 of 5), TD3's rows moved by +-0.0001.

The targets of issue 11 item 4 at 20,000, from this table (one-sided Mann-Whitney of the agent's 5
seeds against random search's 5, scipy's exact test, as the script's own verdict lines print it; session 7
re-ran the whole command on 81246f3 and got every seed's figure above again, to the digits printed). The
SB3 agents' runs depend on torch's thread count (the networks' float reductions run in another order, and
the runs diverge from there), so the adapter trains on one thread since session 7 (``torch_threads=1``),
which gives these figures; before it, PPO on 2 threads gave paper-free bests of 0.027594-0.027601 instead
of 0.027583-0.027602, seed by seed a different run:

- *Every SB3 agent beats random search.* Not met, for TD3. On paper-obstacle (random search per seed
  0.02524-0.02550, mean 0.02535, median 0.02535) PPO beats it (0.02597-0.02616), SAC too
  (0.02564-0.02594, p = 0.004); TD3 ties it (0.02515-0.02568, mean 0.02539, median 0.02529, p = 0.58:
  the best of its first 800 evaluations, 0.0232-0.0255, rises in every seed no further than 20,000
  uniform draws go; the noise and learning-rate schedules of session 5 did not lift it, see
  ``optimizers.sb3.one_step_defaults``). On paper-free (random search 0.02724-0.02735, mean 0.02728,
  median 0.02726) PPO beats it (0.027583-0.027602, p = 0.004), SAC narrowly
  (0.02726-0.02737, mean 0.02733, median 0.02733, p = 0.048; session 6 quoted 0.07, the normal
  approximation's), TD3 does not (0.02685-0.02728, mean
  0.02706, p = 0.98). Session-6 screens on paper-free (2214e3c, seeds 0-1, best per seed): SAC
  ``ent_coef`` 0.03: 0.02725 / 0.0273; 0.003: 0.0269 / 0.02743; 0.1 with ``gradient_steps=10``: 0.02736
  / 0.02731 (the default 0.02735 / 0.02737); TD3 ``actor_learning_rate=1e-4``: 0.0270 / 0.02706;
  ``action_noise_std=0.3``: 0.02715 / 0.02732, policy 0.0240 / 0.0259; ``--reward fitness``: 0.02722
  / 0.02721 (the default 0.02721 / 0.02706). None is adopted.
- *PPO and SAC reach CMA's median.* Not met. On paper-free CMA reaches 0.027603 in every seed, PPO
  0.027583-0.027602 (median 0.027599, 0.015 % below), SAC 0.0273. On paper-obstacle CMA's median is 0.0263 (4 seeds
  at 0.02625-0.02627), PPO's 0.0261, SAC's 0.0258. PPO's best paths there lie on the ridge that leads to
  CMA's (session 7, seed 0 of each): along the straight line in log-weight space from CMA's optimum
  (0.02625) to PPO's best (0.02615), 1.7 apart, the fitness falls steadily to 0.02613 by the middle and
  stays within 0.02613-0.02615 from there to PPO's point: PPO stops on a plateau beside a slope of
  0.5 % that its sampled gradient does not resolve, which CMA's adapted covariance climbs.
- *The deterministic policy after 20,000 steps is collision-free on paper-obstacle in >= 4 of 5
  seeds.* Met: all three agents, 5 of 5.

Why CMA found no collision-free path on paper-obstacle in 3 of 5 seeds (session 5, main at b628dbc,
20,000 evaluations, generation by generation; on 643561c it is seed 4 alone, the same mechanism): its initial mean is uniform in the bounds (not the
all-equal weights) and ``sigma0`` is a quarter of the range, as pycma's documentation recommends
(``cma.fmin``: "sigma0 should be about 1/4th of the search domain width"); every first population
collides (3-5 samples in collision at best), and in seeds 0, 3 and 4 the mean converges onto a
colliding path (3-4 samples in collision, sigma 0.24 -> 0.007 by generation 200 and 3e-5..3e-4 at
the end) and never leaves it: each sample in collision costs the same 1e5, so among paths with the
same count the ranking is by travel time, joint distance and length, which pull the path straight
through the obstacle; the seeds that found a free path did so by generation 2 and 8, then reach
0.02627 (above every other method). The wrapper switches pycma's termination off (it runs to the
budget), so nothing restarts it. With a restart from a new uniform mean whenever sigma falls below
1e-3 of the range (an IPOP-like restart without the population increase, pycma's documented remedy
for multimodal problems, ``cma.fmin(..., restarts=...)``), 20,000 evaluations find a collision-free
path in 4 of 5 seeds: 0.02627, 0.02627, 0.02627, 0.0 (seed 3, 2 restarts), 0.02624 (mean 0.0210,
median 0.02627, against 0.0105 (0.0000)). The defaults follow pycma's documentation, so they stay:
the restart is opt-in, ``optimizers.make("cma", ..., restart_below=1e-3)`` (which gives seeds 0, 3
and 4 a free path, 0.02626-0.02627, after one restart each), and the CMA rows above are without it.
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
    """Issue 11's targets for the SB3 agents, from ``results[(budget, scenario, method)]`` (the runs' rows).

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
        print("\nissue 11's targets (one-sided Mann-Whitney against random search, p < 0.05; medians of the best):")
        print("\n".join(lines))


if __name__ == "__main__":
    main()
