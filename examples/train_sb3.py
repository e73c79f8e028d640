"""Train an SB3 agent on random scenarios, then test it on held-out random scenarios and the paper's two.

The policy sees the scenario (via poses, tangents, obstacles: the env's observation) and answers
with the 16 NURBS weights in one step. It trains on a pool of ``--train-scenarios`` random
scenarios (``random_scenario``: solvable by construction, every obstacle blocking the all-equal
path), through the batched SB3 VecEnv with ``reward="log"``, and is then evaluated (deterministic
action) on ``--test-scenarios`` held-out random scenarios (other seeds) and on ``paper-free`` and
``paper-obstacle``, beside two baselines that do not look at the scenario:

- constant weights: all-equal weights (action 0; with obstacles it collides by construction),
- random actions: the mean fitness of ``--random-actions`` uniform random actions per scenario.

A one-sided paired Wilcoxon signed-rank test (``scipy.stats.wilcoxon``) over the held-out
scenarios says whether the policy's fitness beats each baseline.

    python examples/train_sb3.py                       # PPO, defaults: a few minutes on 2 cores
    python examples/train_sb3.py --algo sac --steps 20000

Prints the tables; writes nothing. Needs the extra ``sb3`` (and scipy).
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch


def parse_args() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--algo", choices=("ppo", "sac", "td3"), default="ppo")
    parser.add_argument("--steps", type=int, default=20_000, help="environment steps (paths evaluated) to train for")
    parser.add_argument("--num-envs", type=int, default=32, help="sub-envs evaluated per batched step")
    parser.add_argument("--train-scenarios", type=int, default=48, help="random training scenarios (seeds 10000...)")
    parser.add_argument("--test-scenarios", type=int, default=50, help="held-out random scenarios (seeds 0...)")
    parser.add_argument("--random-actions", type=int, default=32, help="random actions per scenario for the baseline")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=1, help="torch threads (1 is fastest for these small batches)")
    return parser.parse_args()


def make_model(algo: str, env, seed: int):
    """The agent with the one-step defaults of ``optimizers.sb3`` (see its module docstring)."""
    import stable_baselines3 as sb3
    from stable_baselines3.common.noise import NormalActionNoise

    from optimizers.sb3 import TD3_ACTION_NOISE_STD, one_step_defaults

    kwargs = one_step_defaults(algo, env.num_envs, budget=100_000)
    if algo == "td3":
        d = env.action_space.shape[0]
        kwargs["action_noise"] = NormalActionNoise(np.zeros(d), np.full(d, TD3_ACTION_NOISE_STD))
    cls = {"ppo": sb3.PPO, "sac": sb3.SAC, "td3": sb3.TD3}[algo]
    return cls("MlpPolicy", env, seed=seed, device="cpu", verbose=0, **kwargs)


def evaluate(model, problem, rng: np.random.Generator, n_random: int) -> tuple[float, float, float, bool]:
    """Fitness of the policy's deterministic action, of all-equal weights and the mean over random
    actions on one problem; and whether the policy's path is feasible."""
    from nurbs_env.envs import core

    lower, upper = problem.bounds
    action, _ = model.predict(core.observe(problem), deterministic=True)
    actions = np.vstack([np.clip(action, -1, 1), np.zeros(problem.dim), rng.uniform(-1, 1, (n_random, problem.dim))])
    result = problem.evaluate(lower + (actions + 1.0) / 2.0 * (upper - lower))
    fitness = result.fitness.numpy()
    feasible = int(result.collisions[0]) == 0 and bool(result.ik_converged[0])
    return float(fitness[0]), float(fitness[1]), float(fitness[2:].mean()), feasible


def main() -> None:
    args = parse_args()
    torch.set_num_threads(args.threads)
    from scipy.stats import wilcoxon

    from nurbs_env.envs.sb3_vec_env import make_sb3_vec_env
    from nurbs_env.problem import PathProblem
    from nurbs_env.robots import kr15
    from nurbs_env.scenarios import random_scenario

    robot = kr15()
    start = time.perf_counter()
    train = [random_scenario(10_000 + i, robot) for i in range(args.train_scenarios)]
    test = [random_scenario(i, robot) for i in range(args.test_scenarios)]
    generate_seconds = time.perf_counter() - start

    env = make_sb3_vec_env("nurbs_env/KR15-v0", args.num_envs, seed=args.seed, scenario=train, reward="log")
    model = make_model(args.algo, env, args.seed)
    start = time.perf_counter()
    model.learn(total_timesteps=args.steps)
    train_seconds = time.perf_counter() - start
    env.close()

    rng = np.random.default_rng(args.seed)
    held_out = np.array([evaluate(model, PathProblem(s, robot=robot), rng, args.random_actions) for s in test])
    paper = {name: evaluate(model, PathProblem(name, robot=robot), rng, args.random_actions)
             for name in ("paper-free", "paper-obstacle")}

    print(f"{args.algo.upper()}: {len(train)} training + {len(test)} held-out scenarios generated in "
          f"{generate_seconds:.0f} s; {args.steps} steps trained in {train_seconds:.0f} s ({args.num_envs} envs)")
    policy, constant, random_mean = held_out[:, 0], held_out[:, 1], held_out[:, 2]
    print(f"\nheld-out random scenarios ({len(test)}): mean fitness (median)")
    print(f"  policy            {policy.mean():.4f} ({np.median(policy):.4f}), feasible in "
          f"{int(held_out[:, 3].sum())}/{len(test)}")
    for label, baseline in (("constant weights", constant), ("random actions", random_mean)):
        p = wilcoxon(policy, baseline, alternative="greater").pvalue
        wins = int((policy > baseline).sum())
        print(f"  {label:<17} {baseline.mean():.4f} ({np.median(baseline):.4f}); policy better in "
              f"{wins}/{len(test)}, one-sided paired Wilcoxon p = {p:.2g}")
    print(f"\n{'scenario':<16}{'policy':>9}{'feasible':>10}{'constant':>10}{'random mean':>13}")
    for name, (fit, const, rand, ok) in paper.items():
        print(f"{name:<16}{fit:>9.4f}{str(ok):>10}{const:>10.4f}{rand:>13.4f}")


if __name__ == "__main__":
    main()
