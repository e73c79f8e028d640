"""The SB3 baselines beside PSO-WC, CMA-ES and random search on the paper's two scenarios.

For every budget, scenario, method and seed (in that order): one :func:`optimizers.minimize` run on
``PathObjective(scenario, reward=...)`` (popsize 20, the SB3 agents on 20 parallel envs of the
objective's own batched VecEnv, with ``--reward``, ``"shaped"`` by default: the reward the defaults
of ``optimizers.sb3.one_step_defaults`` were chosen for; the best fitness is the paper's whatever
the reward). Prints, per method, scenario and
budget, the best fitness found (mean and median over the seeds), and for the SB3 agents the
fitness of the trained policy's deterministic action, in how many seeds it is feasible
(collision-free with the IK converged) and the share of its action components at +-1.

    python examples/bench_sb3.py                                  # 5 seeds, budgets 800 and 20000
    python examples/bench_sb3.py --budgets 800 --seeds 2 --methods sb3-sac \\
        --config '{"algo_kwargs": {"ent_coef": 0.01}}'            # one sweep point

Figures from this machine depend on its load only through the time column. Measured with the
defaults of ``optimizers.sb3.one_step_defaults`` and ``--reward shaped`` (the defaults), seeds 0-4, 2
shared cores at ``nice 19`` (loaded: s/run 0.3-1 for the black-box methods at 800, 5-19 for the SB3
agents at 800; at 20,000 random 5-24 s, CMA 8-56, PSO-WC 2-70, PPO 62-178, SAC 166-348, TD3 160-632).
Every row was measured on main at 924a042 (session 4) and re-run on b628dbc (session 5) except SAC
and TD3 at 20,000 (3-10 minutes a run); every re-run row came out the same to the digits shown except
PPO's. The PPO rows are those of PPO's session-5 default (its learning rate decays 3e-3 -> 3e-4 over
the budget, ``optimizers.sb3.one_step_defaults``), adopted because on b628dbc the constant rate's
policy collided on paper-obstacle in 2 of 5 seeds at 20,000: constant rate on b628dbc, 800: 0.0274
(0.0274), policy 0.0273, 5/5 | 0.0255 (0.0256), policy 0.0195, 4/5; 20,000: 0.0276 (0.0276), policy
0.0270, 5/5 | 0.0261 (0.0261), policy 0.0153, 3/5 (924a042: policy 5/5 on paper-obstacle at both).
The paper-free rows were re-run on 2214e3c (session 6, after the wrist singular band fix, see below;
idle machine: s/run at 20,000 random 1.8, CMA 3.3, PSO-WC 2.0, PPO 33, SAC 44, TD3 109; at 800 all under
2 s): the rows at 800 came out the same, at 20,000 random search's and TD3's changed (TD3's previous
row was of 924a042). The paper-obstacle rows were re-run too: the same except PPO's median at 20,000
(per seed 0.02601-0.02623, was 0.02600-0.02624) and TD3's at 20,000 (per seed 0.02517-0.02555; its
previous row was of 924a042). Best found: mean over the seeds (median); for the SB3 agents the deterministic policy's mean
and in how many seeds it is feasible:

=======  ======  ====================================  ====================================
method   budget  paper-free                            paper-obstacle
=======  ======  ====================================  ====================================
sb3-ppo     800  0.0273 (0.0273); policy 0.0269, 5/5   0.0255 (0.0255); policy 0.0243, 5/5
sb3-sac     800  0.0272 (0.0272); policy 0.0262, 5/5   0.0201 (0.0251); policy 0.0000, 0/5
sb3-td3     800  0.0271 (0.0271); policy 0.0260, 5/5   0.0244 (0.0244); policy 0.0000, 0/5
pso-wc      800  0.0275 (0.0275)                       0.0208 (0.0259)
cma         800  0.0275 (0.0275)                       0.0104 (0.0000)
random      800  0.0270 (0.0270)                       0.0245 (0.0246)
sb3-ppo   20000  0.0276 (0.0276); policy 0.0276, 5/5   0.0261 (0.0261); policy 0.0260, 5/5
sb3-sac   20000  0.0273 (0.0273); policy 0.0264, 5/5   0.0257 (0.0257); policy 0.0245, 5/5
sb3-td3   20000  0.0271 (0.0272); policy 0.0263, 5/5   0.0253 (0.0253); policy 0.0244, 5/5
pso-wc    20000  0.0275 (0.0276)                       0.0209 (0.0261)
cma       20000  0.0276 (0.0276)                       0.0105 (0.0000)
random    20000  0.0273 (0.0273)                       0.0254 (0.0254)
=======  ======  ====================================  ====================================

On paper-obstacle the means are set by the seeds that found no collision-free path (fitness ~1e-5):
at 800 SAC 1 of 5, PSO-WC 1, CMA 3; at 20,000 PSO-WC 1 (seed 3), CMA 3 (seeds 0, 3, 4). TD3's best
at 800 is one of its 400 random warm-up evaluations, and SAC's policy mean at 800 stays in the
collisions with ``ent_coef=0.3`` (it spreads the samples, which find the paths): both defaults are
chosen for 20,000. Random search's paper-free mean at 20,000 was 0.0282 before 2214e3c: seeds 0 and
1 drew paths of fitness 0.0297 / 0.0296 (joint distance 25.0 rad against 27.6 for the next best),
about 2 in 100,000 uniform draws. Those were an artefact of the joint path, not a solution class: the
curves pass the wrist pole at 1e-9..1e-8 in sin q5, inside the closed form's singular band of the
time (sqrt(eps) = 1.5e-8), where the tracker followed them partly through the pole instead of around
it; their joint travel was 25.8-36.9 rad and changed with n, against 31.6 on either side of the band
(``tests/test_joint_path_pole.py``). With the band at eps^(2/3) they score 0.0245 like their
neighbours; of 102,400 uniform draws per scenario one changed on each paper scenario. Random search's
seeds now reach 0.02724-0.02735.

The targets of issue 11 item 4 at 20,000, from this table. *Every SB3 agent beats random search*: on
paper-obstacle PPO (0.0261) and SAC (0.0257, every seed above every random seed's 0.0252-0.0255) do;
TD3 does not (0.02534 against 0.02535 mean, 0.02528 against 0.02535 median: the best of its first
800 evaluations, 0.0232-0.0255, rises to 0.0252-0.0256 in every seed, no further than 20,000 uniform
draws go; the noise and learning-rate schedules of session 5 did not lift it, see
``optimizers.sb3.one_step_defaults``). On paper-free (random search 0.02728 mean, 0.02726 median, per
seed 0.02724-0.02735) PPO beats it (0.02760-0.02761 in every seed; one-sided Mann-Whitney p = 0.005)
and SAC does narrowly (0.02733 mean, 0.02735 median, per seed 0.02727-0.02737; p = 0.04); TD3 does
not (0.02714, per seed 0.02695-0.02729; p = 0.98). Session-6 screens on paper-free, 20,000, seeds
0-1 (best per seed): SAC ``ent_coef`` 0.03: 0.02725 / 0.0273; 0.003: 0.0269 / 0.02743; 0.1 with
``gradient_steps=10``: 0.02736 / 0.02731 (the default 0.02735 / 0.02737); TD3
``actor_learning_rate=1e-4``: 0.0270 / 0.02706; ``action_noise_std=0.3``: 0.02715 / 0.02732, policy 0.0240 / 0.0259 (the default
0.02721 / 0.02706). None is adopted. *PPO and SAC reach CMA's median*: on paper-obstacle yes (CMA's
median is a seed with no feasible path; with ``restart_below=1e-3`` it would be 0.02627, above every
agent); on paper-free no: CMA reaches 0.02762 in every seed, PPO 0.02760-0.02761 (0.04 % below),
SAC 0.0273. *The deterministic policy after 20,000 steps is collision-free on paper-obstacle in >= 4
of 5 seeds*: all three agents, 5 of 5 (PPO with the decaying rate; with the constant one 3 of 5 on
b628dbc).

Why CMA finds no collision-free path on paper-obstacle in 3 of 5 seeds (session 5, main at b628dbc,
20,000 evaluations, generation by generation): its initial mean is uniform in the bounds (not the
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

        obs = core.observe(objective.problem)
        action, _ = opt.model.predict(obs, deterministic=True)
        lower, upper = objective.bounds
        weights = lower + (np.clip(action, -1, 1) + 1.0) / 2.0 * (upper - lower)
        evaluated = objective.problem.evaluate(weights)
        feasible = int(evaluated.collisions[0]) == 0 and bool(evaluated.ik_converged[0])
        row.update(policy=float(evaluated.fitness[0]), collision_free=feasible,
                   saturated=float(np.mean(np.abs(action) >= 0.999)))
    return row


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
    for budget in args.budgets:
        for scenario in args.scenarios:
            for method in args.methods:
                rows = []
                for seed in range(args.first_seed, args.first_seed + args.seeds):
                    rows.append(run_one(method, scenario, budget, seed, args.config, args.reward))
                    if args.progress:
                        print(f"  {method} {scenario} {budget} seed {seed}: "
                              + ", ".join(f"{k} {v:.4g}" for k, v in rows[-1].items()), file=sys.stderr, flush=True)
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


if __name__ == "__main__":
    main()
