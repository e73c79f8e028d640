"""Train PPO or SAC on random scenarios, then compare the policy with PSO-WC on the paper's two.

The policy sees the scenario (via poses, tangents, obstacles: the env's observation) and answers
with the 16 NURBS weights in one step; it is trained on ``nurbs_env/KR15Random-v0`` through the
batched SB3 VecEnv, evaluated (deterministic action) on ``paper-free`` and ``paper-obstacle``,
and compared with one PSO-WC run per scenario (the paper's 20 particles x 40 iterations).

    python examples/train_sb3.py                       # PPO, defaults: a few minutes on 2 cores
    python examples/train_sb3.py --algo sac --steps 20000 --out runs/sac

Writes ``<out>/reward.png`` (training reward against environment steps, with the evaluation
and PSO-WC fitness marked) and prints a table. Needs the extras ``sb3`` and ``plot``.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import torch


def parse_args() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--algo", choices=("ppo", "sac"), default="ppo")
    parser.add_argument("--steps", type=int, default=30_000, help="environment steps (paths evaluated) to train for")
    parser.add_argument("--num-envs", type=int, default=32, help="sub-envs evaluated per batched step")
    parser.add_argument("--pso-budget", type=int, default=800, help="evaluations of each PSO-WC run (paper: 20 x 40)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=1, help="torch threads (1 is fastest for these small batches)")
    parser.add_argument("--out", type=Path, default=Path("train_sb3_out"))
    return parser.parse_args()


def make_model(algo: str, env, seed: int):
    from stable_baselines3 import PPO, SAC

    if algo == "ppo":
        # one-step episodes: no bootstrapping (gamma irrelevant), short rollouts, a few epochs
        return PPO("MlpPolicy", env, n_steps=16, batch_size=128, n_epochs=5, learning_rate=3e-4,
                   gamma=0.0, ent_coef=0.0, seed=seed, device="cpu", verbose=0)
    return SAC("MlpPolicy", env, learning_starts=512, batch_size=256, gamma=0.0, train_freq=1,
               gradient_steps=1, seed=seed, device="cpu", verbose=0)


def main() -> None:
    args = parse_args()
    torch.set_num_threads(args.threads)
    import gymnasium as gym
    from stable_baselines3.common.callbacks import BaseCallback

    import optimizers
    from nurbs_env.envs.objective import PathObjective
    from nurbs_env.envs.sb3_vec_env import make_sb3_vec_env

    class RewardLog(BaseCallback):
        """Mean reward of every batched step, against the environment steps taken so far."""

        def __init__(self) -> None:
            super().__init__()
            self.steps: list[int] = []
            self.rewards: list[float] = []

        def _on_step(self) -> bool:
            self.steps.append(self.num_timesteps)
            self.rewards.append(float(np.mean(self.locals["rewards"])))
            return True

    env = make_sb3_vec_env("nurbs_env/KR15Random-v0", args.num_envs, seed=args.seed)
    model = make_model(args.algo, env, args.seed)
    log = RewardLog()
    start = time.perf_counter()
    model.learn(total_timesteps=args.steps, callback=log)
    train_seconds = time.perf_counter() - start
    env.close()

    rows = []
    for scenario, env_id in (("paper-free", "nurbs_env/KR15Free-v0"), ("paper-obstacle", "nurbs_env/KR15Obstacle-v0")):
        scalar = gym.make(env_id)
        obs, _ = scalar.reset(seed=args.seed)
        action, _ = model.predict(obs, deterministic=True)
        _, policy_fitness, _, _, info = scalar.step(action)
        scalar.close()
        objective = PathObjective(scenario)
        pso = optimizers.make("pso-wc", dim=objective.dim, bounds=objective.bounds, popsize=20, seed=args.seed)
        start = time.perf_counter()
        result = optimizers.minimize(objective, pso, budget=args.pso_budget)
        pso_seconds = time.perf_counter() - start
        rows.append((scenario, policy_fitness, info["collisions"], 1.0 / (1.0 + result.f_best), result.evaluations, pso_seconds))

    print(f"{args.algo.upper()} on KR15Random-v0: {args.steps} steps in {train_seconds:.1f} s "
          f"({args.steps / train_seconds:.0f} steps/s, {args.num_envs} envs)")
    print(f"{'scenario':<16}{'policy fitness':>16}{'collisions':>12}{'PSO-WC fitness':>16}{'PSO evals':>11}{'PSO s':>8}")
    for scenario, fit, collisions, pso_fit, evals, seconds in rows:
        print(f"{scenario:<16}{fit:>16.4f}{collisions:>12d}{pso_fit:>16.4f}{evals:>11d}{seconds:>8.1f}")

    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(7, 4))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    steps, rewards = np.array(log.steps), np.array(log.rewards)
    window = max(1, len(rewards) // 25)
    smooth = np.convolve(rewards, np.ones(window) / window, mode="valid")  # moving mean
    # the N sub-envs of a step share one random scenario: a batch mean is one scenario's mean reward
    ax.plot(steps, rewards, color="0.75", linewidth=0.8, label="batch mean reward (one random scenario each)")
    ax.plot(steps[window - 1:], smooth, color="C0", label=f"moving mean ({window} batches)")
    for (scenario, fit, _, pso_fit, _, _), colour in zip(rows, ("C1", "C2")):
        ax.axhline(pso_fit, color=colour, linestyle="--", linewidth=1, label=f"PSO-WC, {scenario}")
        ax.plot(steps[-1], fit, "o", color=colour, label=f"trained policy, {scenario}")
    ax.set_xlabel("environment steps (paths evaluated)")
    ax.set_ylabel("reward = fitness 1 / (1 + f)")
    ax.set_title(f"{args.algo.upper()} on nurbs_env/KR15Random-v0")
    ax.set_ylim(bottom=0.0, top=1.35 * max(float(rewards.max()), max(r[3] for r in rows)))
    ax.legend(fontsize=7, loc="upper left", ncol=2)
    fig.tight_layout()
    args.out.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out / "reward.png", dpi=120)
    print(f"wrote {args.out / 'reward.png'}")


if __name__ == "__main__":
    main()
