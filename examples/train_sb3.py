"""Train an SB3 agent on random scenarios, then test it on held-out random scenarios and the paper's two.

The policy sees the scenario (via poses, tangents, obstacles: the env's observation, normalised
by SB3's ``VecNormalize``) and answers with the 16 NURBS weights in one step. It trains on a pool
of ``--train-scenarios`` random scenarios (``random_scenario``: solvable by construction, every
obstacle blocking the all-equal path) through the batched SB3 VecEnv with ``reward="log"``, and is
then evaluated (deterministic action) on ``--test-scenarios`` held-out random scenarios (other
seeds) and on ``paper-free`` and ``paper-obstacle``, beside three baselines that do not look at
the scenario:

- constant weights: all-equal weights (action 0; with obstacles it collides by construction),
- best constant action: of ``--constant-candidates`` uniform random actions, the one with the
  best mean log reward over the training scenarios (what a policy that ignores its observation
  could at best learn, up to the search),
- random actions: the mean fitness of ``--random-actions`` uniform random actions per scenario.

Training signal (``--group-eps``, on by default): the native vector env gives all N sub-envs of a
step one scenario, so a step's N rewards are N actions on one scenario. :func:`group_relative`
replaces each by ``(r - mean) / (std + eps)`` over the step: a per-scenario baseline (as in GRPO),
which takes out the spread between scenarios (collisions score -11..-9, collision-free paths
-1..-0.5) that otherwise swamps the differences between actions on one scenario.

One-sided paired Wilcoxon signed-rank tests (``scipy.stats.wilcoxon``) over the held-out scenarios
say whether the policy beats each baseline, on the fitness and on its log (the reward trained on:
the fitness test ranks the differences of colliding paths, ~1e-6, below those of free ones).

    python examples/train_sb3.py                       # PPO, defaults (see the figures below)
    python examples/train_sb3.py --steps 8000 --train-scenarios 24    # a quick look

What it reaches (defaults, seed 0; 860 s wall on 2 cores shared with ~6 other jobs, 34 % of a
core: 291 s of CPU; scenario generation 601 s of that wall time): on the 50 held-out scenarios
(35 with obstacles) the policy beats constant weights in 27/50, p = 0.089 on fitness, 0.057 on log
fitness, collision-free in 3 of the 35 with obstacles (constant weights: 0); the best constant
action and the random actions are not beaten (p = 0.12, 0.76). On its training scenarios the
same policy beats constant weights in 47/50 (p = 4e-13), collision-free in 18 of 31 with
obstacles. So it learns the scenarios it sees and generalises little: the target p < 0.01 is NOT
met. Measured with the same settings (PPO, 24,000 steps): 40 training scenarios p = 0.43 / 0.14
(fitness / log); 120: 0.089 / 0.057; 120 with 48,000 steps: 0.13 / 0.030 (training scenarios 49/50).
The standardisation with eps 0.1 (weak for collision-free scenarios) at lr 3e-4: p = 0.58 / 0.41 at 8,000 steps, 0.58 / 0.21 at 24,000; at lr 1e-3: 0.26 /
0.032; exploration std 0.14 or 0.22 instead of 0.37, or 32 envs of 8 steps per rollout: p
0.22-0.35 (the example before these changes, raw rewards and observations: p = 0.65); observations
rotated about the base axis to put the first via point at azimuth 0 (the cost is invariant to that
rotation up to the joint-1 limits): 0.12 / 0.067, not adopted. More
steps do not close the gap; more training scenarios narrow it, and each costs ~1.4 s (idle) to
3 s (loaded) to generate. The paper's two scenarios are not drawn from the random generator: the
policy's path is infeasible on both (all-equal weights are feasible on paper-free).

Prints the tables; writes nothing. Needs the extra ``sb3`` (and scipy).
"""

from __future__ import annotations

import argparse
import multiprocessing
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np
import torch


def parse_args() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--algo", choices=("ppo", "sac", "td3"), default="ppo")
    parser.add_argument("--steps", type=int, default=24_000, help="environment steps (paths evaluated) to train for")
    parser.add_argument("--num-envs", type=int, default=16, help="sub-envs evaluated per batched step (one scenario)")
    parser.add_argument("--train-scenarios", type=int, default=120, help="random training scenarios (seeds 10000...)")
    parser.add_argument("--test-scenarios", type=int, default=50, help="held-out random scenarios (seeds 0...)")
    parser.add_argument("--random-actions", type=int, default=32, help="random actions per scenario for the baseline")
    parser.add_argument("--constant-candidates", type=int, default=32,
                        help="random constant actions tried on the training scenarios for the best-constant baseline")
    parser.add_argument("--group-eps", type=float, default=1e-3,
                        help="eps of the per-step reward standardisation; a negative value turns it off")
    parser.add_argument("--workers", type=int, default=2, help="processes generating the scenarios")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=1, help="torch threads (1 is fastest for these small batches)")
    return parser.parse_args()


def _scenarios(seeds: list[int]):
    torch.set_num_threads(1)
    from nurbs_env.robots import kr15
    from nurbs_env.scenarios import random_scenario

    robot = kr15()
    return [random_scenario(seed, robot) for seed in seeds]


def generate(seeds: list[int], workers: int) -> list:
    """``random_scenario(seed, kr15())`` for every seed, in ``workers`` processes, in seed order."""
    if workers <= 1:
        return _scenarios(seeds)
    chunks = [seeds[i::workers] for i in range(workers)]
    with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn")) as pool:  # no fork of torch
        parts = list(pool.map(_scenarios, chunks))
    out = [None] * len(seeds)
    for i, part in enumerate(parts):
        out[i::workers] = part
    return out


def group_relative(venv, eps: float):
    """A VecEnv wrapper: each step's rewards standardised over the step's N sub-envs (one scenario)."""
    from stable_baselines3.common.vec_env import VecEnvWrapper

    class GroupRelative(VecEnvWrapper):
        def reset(self):
            return self.venv.reset()

        def step_wait(self):
            obs, rewards, dones, infos = self.venv.step_wait()
            r = rewards.astype(np.float64)  # (N,)
            return obs, ((r - r.mean()) / (r.std() + eps)).astype(np.float32), dones, infos

    return GroupRelative(venv)


def make_model(algo: str, env, seed: int):
    """The agent with the one-step defaults of ``optimizers.sb3``, PPO with a rollout of 16 steps."""
    import stable_baselines3 as sb3
    from stable_baselines3.common.noise import NormalActionNoise

    from optimizers.sb3 import TD3_ACTION_NOISE_STD, one_step_defaults

    given = {"n_steps": 16, "learning_rate": 1e-3, "policy_kwargs": {"log_std_init": -1.0, "net_arch": [64, 64]}}
    kwargs = one_step_defaults(algo, env.num_envs, budget=100_000, given=given if algo == "ppo" else None)
    if algo == "ppo":
        kwargs["batch_size"] = kwargs["n_steps"] * env.num_envs // 4
    if algo == "td3":
        d = env.action_space.shape[0]
        kwargs["action_noise"] = NormalActionNoise(np.zeros(d), np.full(d, TD3_ACTION_NOISE_STD))
    cls = {"ppo": sb3.PPO, "sac": sb3.SAC, "td3": sb3.TD3}[algo]
    return cls("MlpPolicy", env, seed=seed, device="cpu", verbose=0, **kwargs)


def to_weights(problem, actions: np.ndarray) -> np.ndarray:
    lower, upper = (np.asarray(b, dtype=np.float64) for b in problem.bounds)
    return lower + (np.clip(actions, -1, 1) + 1.0) / 2.0 * (upper - lower)


def best_constant(problems, candidates: np.ndarray) -> np.ndarray:
    """The candidate action (D,) with the best mean log fitness over ``problems`` (C evaluations each)."""
    log_fitness = np.stack([np.log(p.evaluate(to_weights(p, candidates)).fitness.numpy()) for p in problems])
    return candidates[int(np.argmax(log_fitness.mean(axis=0)))]


def evaluate(policy, problem, constant: np.ndarray, rng: np.random.Generator, n_random: int) -> np.ndarray:
    """On one problem: fitness of the policy's action, of all-equal weights, of the best constant
    action, the mean over random actions, and whether the policy's path is feasible: (5,)."""
    from nurbs_env.envs import core

    action = policy(core.observe(problem))
    d = problem.dim
    actions = np.vstack([action, np.zeros(d), constant, rng.uniform(-1, 1, (n_random, d))])
    result = problem.evaluate(to_weights(problem, actions))
    fitness = result.fitness.numpy()
    feasible = int(result.collisions[0]) == 0 and bool(result.ik_converged[0])
    return np.array([fitness[0], fitness[1], fitness[2], fitness[3:].mean(), feasible])


def main() -> None:
    wall = time.perf_counter()
    args = parse_args()
    torch.set_num_threads(args.threads)
    from scipy.stats import wilcoxon
    from stable_baselines3.common.vec_env import VecNormalize

    from nurbs_env.envs.sb3_vec_env import make_sb3_vec_env
    from nurbs_env.problem import PathProblem
    from nurbs_env.robots import kr15

    robot = kr15()
    start = time.perf_counter()
    scenarios = generate([10_000 + i for i in range(args.train_scenarios)] + list(range(args.test_scenarios)),
                         args.workers)
    train, test = scenarios[: args.train_scenarios], scenarios[args.train_scenarios:]
    generate_seconds = time.perf_counter() - start

    env = make_sb3_vec_env("nurbs_env/KR15-v0", args.num_envs, seed=args.seed, scenario=train, reward="log",
                           robot=robot)
    venv = env if args.group_eps < 0 else group_relative(env, args.group_eps)
    venv = VecNormalize(venv, norm_obs=True, norm_reward=False, gamma=0.0)
    model = make_model(args.algo, venv, args.seed)
    start = time.perf_counter()
    model.learn(total_timesteps=args.steps)
    train_seconds = time.perf_counter() - start
    venv.training = False  # freeze the observation statistics

    def policy(obs: np.ndarray) -> np.ndarray:
        action, _ = model.predict(venv.normalize_obs(obs), deterministic=True)
        return np.clip(action, -1, 1)

    rng = np.random.default_rng(args.seed)
    start = time.perf_counter()
    train_problems = [PathProblem(s, robot=robot) for s in train]
    constant = best_constant(train_problems, rng.uniform(-1, 1, (args.constant_candidates, train_problems[0].dim)))
    held_out = np.array([evaluate(policy, PathProblem(s, robot=robot), constant, rng, args.random_actions)
                         for s in test])
    seen = np.array([evaluate(policy, p, constant, rng, args.random_actions) for p in train_problems[: len(test)]])
    paper = {name: evaluate(policy, PathProblem(name, robot=robot), constant, rng, args.random_actions)
             for name in ("paper-free", "paper-obstacle")}
    eval_seconds = time.perf_counter() - start
    env.close()

    print(f"{args.algo.upper()}: {len(train)} training + {len(test)} held-out scenarios generated in "
          f"{generate_seconds:.0f} s ({args.workers} processes); {args.steps} steps trained in {train_seconds:.0f} s "
          f"({args.num_envs} envs); baselines and tests in {eval_seconds:.0f} s; {time.perf_counter() - wall:.0f} s "
          f"in all")
    obstacles = np.array([len(s.obstacles) > 0 for s in test])
    policy_fit, ok = held_out[:, 0], held_out[:, 4] > 0
    print(f"\nheld-out random scenarios ({len(test)}, {int(obstacles.sum())} with obstacles): mean fitness (median)")
    print(f"  policy               {policy_fit.mean():.4f} ({np.median(policy_fit):.4f}); feasible in "
          f"{int(ok[obstacles].sum())}/{int(obstacles.sum())} with obstacles, {int(ok[~obstacles].sum())}/"
          f"{int((~obstacles).sum())} without")
    labels = ("constant weights", "best constant action", "random actions")
    for label, baseline in zip(labels, held_out[:, 1:4].T):
        p_fit = wilcoxon(policy_fit, baseline, alternative="greater").pvalue
        p_log = wilcoxon(np.log(policy_fit), np.log(baseline), alternative="greater").pvalue
        wins = policy_fit > baseline
        print(f"  {label:<20} {baseline.mean():.4f} ({np.median(baseline):.4f}); policy better in "
              f"{int(wins.sum())}/{len(test)} ({int(wins[obstacles].sum())}/{int(obstacles.sum())} with obstacles); "
              f"one-sided paired Wilcoxon p = {p_fit:.2g} on fitness, {p_log:.2g} on log fitness")
    obstacles = np.array([len(s.obstacles) > 0 for s in train[: len(seen)]])
    wins = seen[:, 0] > seen[:, 1]
    print(f"\ntraining scenarios (the first {len(seen)}, {int(obstacles.sum())} with obstacles), to tell learning from "
          f"generalising: policy {seen[:, 0].mean():.4f}, feasible in {int(seen[obstacles, 4].sum())}/"
          f"{int(obstacles.sum())} with obstacles; better than constant weights in {int(wins.sum())}/{len(seen)}, "
          f"p = {wilcoxon(seen[:, 0], seen[:, 1], alternative='greater').pvalue:.2g} on fitness")
    print(f"\n{'scenario':<16}{'policy':>9}{'feasible':>10}{'constant':>10}{'best const':>12}{'random mean':>13}")
    for name, (fit, const, best, rand, feasible) in paper.items():
        print(f"{name:<16}{fit:>9.4f}{str(bool(feasible)):>10}{const:>10.4f}{best:>12.4f}{rand:>13.4f}")


if __name__ == "__main__":
    main()
