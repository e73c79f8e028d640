"""A CleanRL-style single-file PPO on the native vector env (torch only), beside the SB3 PPO baseline.

The agent is the one of ``sb3-ppo`` (``optimizers.sb3.one_step_defaults``), written out: a state-free
Gaussian policy and a value function, each a 64-64 tanh MLP on the env's observation (the scenario,
122 numbers), orthogonal initialisation (gains sqrt(2), 0.01 for the action mean, 1 for the value), a
state-independent log std starting at -1, Adam (eps 1e-5) with a learning rate decaying geometrically
from 3e-3 to 3e-4 over the budget, rollouts of 4 vector steps of 20 envs (80 evaluations), 10 epochs of
mini-batches of 16, clipped surrogate (0.2), advantages normalised per mini-batch, value loss weight
0.5, no entropy bonus, gradient norm clipped at 0.5.

The env is ``nurbs_env.envs.make_vec("nurbs_env/KR15-v1", num_envs=20, scenario=..., reward="shaped")``,
the native :class:`~nurbs_env.envs.PathVectorEnv`. Every episode is one step and its autoreset is
SAME_STEP: each ``step`` evaluates all 20 actions, ends the 20 episodes and already returns the next
episodes' first observations, so no step is spent on a reset (Gymnasium's NEXT_STEP would spend every
other one) and every sampled transition carries an action. The finished episodes' step infos come
batched in ``infos["final_info"]`` (each key an array over the envs, with its ``_key`` mask): the
script reads the paper's fitness of every evaluated path from ``final_info["fitness"]``, whatever the
reward. With one step per episode nothing bootstraps (gamma 0): the advantage is the reward minus the
value. One evaluation is one env step, so the budget is the number of paths evaluated, as for
``optimizers.minimize``.

At the end it prints, per seed and as the mean over the seeds, the best fitness found and the fitness
of the deterministic policy (the action mean) with whether that path is collision-free, for this PPO
and (``--baseline sb3``, the default when stable-baselines3 is installed) for ``sb3-ppo`` through
``optimizers.minimize`` on ``PathObjective(scenario, reward="shaped")`` at the same budget and seeds, as
``examples/bench_sb3.py`` runs it; ``--baseline table`` prints instead the figures of the table in
``docs/rl-baselines.md`` (nurbs-env 0.2.0's objective, seeds 0-4).

    python examples/ppo_cleanrl.py                          # paper-obstacle, 20,000 evaluations, seeds 0-4
    python examples/ppo_cleanrl.py --budget 800 --seeds 2

A seed fixes a run (torch on ``--threads`` threads, 1 by default: the networks' float reductions change
order with the thread count). Random draws come from one ``torch.Generator`` and the env's seeded
streams; nothing global is seeded. Writes no files.
"""

from __future__ import annotations

import argparse
import math
import time
from typing import NamedTuple

import numpy as np
import torch
from torch import nn

#: ``docs/rl-baselines.md``: sb3-ppo's best fitness found (mean over seeds 0-4) at each budget.
SB3_TABLE = {("paper-obstacle", 800): 0.0255, ("paper-obstacle", 20_000): 0.0261,
             ("paper-free", 800): 0.0272, ("paper-free", 20_000): 0.0276}


class Config(NamedTuple):
    """The PPO settings (the defaults are sb3-ppo's at 20 envs; see the module docstring)."""

    num_envs: int = 20
    num_steps: int = 4          # vector steps per rollout: max(1, 80 // num_envs)
    epochs: int = 10
    minibatch: int = 16         # a fifth of a rollout of 80
    learning_rate: float = 3e-3
    learning_rate_final: float = 3e-4
    clip: float = 0.2
    vf_coef: float = 0.5
    max_grad_norm: float = 0.5
    log_std_init: float = -1.0
    hidden: int = 64


def layer(n_in: int, n_out: int, gain: float, generator: torch.Generator) -> nn.Linear:
    """A linear layer, orthogonally initialised with ``gain`` (bias 0), as SB3's and CleanRL's."""
    linear = nn.Linear(n_in, n_out, dtype=torch.float32)
    nn.init.orthogonal_(linear.weight, gain, generator=generator)
    nn.init.zeros_(linear.bias)
    return linear


class Agent(nn.Module):
    """Gaussian policy and value function: obs (B, O) -> action mean (B, A), value (B,)."""

    def __init__(self, obs_dim: int, act_dim: int, cfg: Config, generator: torch.Generator) -> None:
        super().__init__()
        h, g = cfg.hidden, math.sqrt(2.0)
        self.actor = nn.Sequential(layer(obs_dim, h, g, generator), nn.Tanh(), layer(h, h, g, generator), nn.Tanh(),
                                   layer(h, act_dim, 0.01, generator))
        self.critic = nn.Sequential(layer(obs_dim, h, g, generator), nn.Tanh(), layer(h, h, g, generator), nn.Tanh(),
                                    layer(h, 1, 1.0, generator))
        self.log_std = nn.Parameter(torch.full((act_dim,), cfg.log_std_init))

    def value(self, obs: torch.Tensor) -> torch.Tensor:
        return self.critic(obs).squeeze(-1)                                     # (B,)

    def distribution(self, obs: torch.Tensor) -> torch.distributions.Normal:
        mean = self.actor(obs)                                                  # (B, A)
        return torch.distributions.Normal(mean, self.log_std.exp().expand_as(mean))


def train(scenario: str, budget: int, seed: int, cfg: Config = Config()) -> dict:
    """One PPO run of ``budget`` evaluations; returns best / policy fitness, feasibility, seconds, action share."""
    import nurbs_env  # noqa: F401  (registers the ids)
    from nurbs_env.envs import make_vec

    rollout = cfg.num_steps * cfg.num_envs
    if budget < rollout or budget % cfg.num_envs:
        raise ValueError(f"budget must be a multiple of num_envs ({cfg.num_envs}) and >= one rollout ({rollout}); "
                         f"got {budget}")
    if rollout % cfg.minibatch:
        raise ValueError(f"minibatch must divide the rollout ({rollout}); got {cfg.minibatch}")
    generator = torch.Generator().manual_seed(seed)
    env = make_vec("nurbs_env/KR15-v1", num_envs=cfg.num_envs, scenario=scenario, reward="shaped")
    obs_dim, act_dim = env.single_observation_space.shape[0], env.single_action_space.shape[0]
    low = torch.as_tensor(env.single_action_space.low, dtype=torch.float32)
    high = torch.as_tensor(env.single_action_space.high, dtype=torch.float32)
    agent = Agent(obs_dim, act_dim, cfg, generator)
    optimizer = torch.optim.Adam(agent.parameters(), lr=cfg.learning_rate, eps=1e-5)

    obs_buf = torch.zeros((cfg.num_steps, cfg.num_envs, obs_dim))               # (T, N, O)
    act_buf = torch.zeros((cfg.num_steps, cfg.num_envs, act_dim))               # (T, N, A)
    logp_buf = torch.zeros((cfg.num_steps, cfg.num_envs))                       # (T, N)
    rew_buf = torch.zeros((cfg.num_steps, cfg.num_envs))
    val_buf = torch.zeros((cfg.num_steps, cfg.num_envs))

    start = time.perf_counter()
    obs_np, _ = env.reset(seed=seed)
    obs = torch.as_tensor(obs_np)                                               # (N, O) float32
    evaluations, best, stepped_rows, acted_rows = 0, -math.inf, 0, 0
    while evaluations < budget:
        for t in range(cfg.num_steps):  # one rollout: num_steps vector steps, every one an evaluation of N paths
            with torch.no_grad():
                dist = agent.distribution(obs)
                action = dist.mean + dist.stddev * torch.randn(dist.mean.shape, generator=generator)  # (N, A)
                logp_buf[t] = dist.log_prob(action).sum(-1)
                val_buf[t] = agent.value(obs)
            obs_buf[t], act_buf[t] = obs, action
            next_obs, reward, terminated, truncated, infos = env.step(torch.clamp(action, low, high).numpy())
            final = infos["final_info"]                                         # batched, with "_fitness" masks
            done = np.logical_or(terminated, truncated)
            stepped_rows += cfg.num_envs
            acted_rows += int(final["_fitness"].sum())  # SAME_STEP: every row's action was evaluated this step
            best = max(best, float(np.max(final["fitness"][final["_fitness"]])))
            rew_buf[t] = torch.as_tensor(reward, dtype=torch.float32)
            assert done.all(), "every episode is one step"
            obs = torch.as_tensor(next_obs)
        evaluations += rollout

        # gamma 0: the return is the reward, the advantage the reward minus the value
        b_obs, b_act = obs_buf.reshape(rollout, obs_dim), act_buf.reshape(rollout, act_dim)
        b_logp, b_ret = logp_buf.reshape(rollout), rew_buf.reshape(rollout)
        b_adv = b_ret - val_buf.reshape(rollout)
        remaining = 1.0 - evaluations / budget  # SB3's progress_remaining at this update
        lr = cfg.learning_rate * (cfg.learning_rate_final / cfg.learning_rate) ** (1.0 - remaining)
        for group in optimizer.param_groups:
            group["lr"] = lr
        for _ in range(cfg.epochs):
            order = torch.randperm(rollout, generator=generator)
            for lo in range(0, rollout, cfg.minibatch):
                idx = order[lo:lo + cfg.minibatch]                               # (M,)
                dist = agent.distribution(b_obs[idx])
                ratio = torch.exp(dist.log_prob(b_act[idx]).sum(-1) - b_logp[idx])  # (M,)
                adv = b_adv[idx]
                adv = (adv - adv.mean()) / (adv.std() + 1e-8)
                pg_loss = torch.max(-adv * ratio, -adv * torch.clamp(ratio, 1 - cfg.clip, 1 + cfg.clip)).mean()
                v_loss = ((agent.value(b_obs[idx]) - b_ret[idx]) ** 2).mean()
                loss = pg_loss + cfg.vf_coef * v_loss
                optimizer.zero_grad()
                loss.backward()
                nn.utils.clip_grad_norm_(agent.parameters(), cfg.max_grad_norm)
                optimizer.step()

    # the deterministic policy: the action mean on the scenario's observation, evaluated off the budget
    with torch.no_grad():
        mean_action = torch.clamp(agent.distribution(obs[:1]).mean, low, high).numpy()  # (1, A)
    policy_fitness, feasible = policy_check(scenario, mean_action)
    env.close()
    return {"best": best, "policy": policy_fitness, "feasible": feasible, "seconds": time.perf_counter() - start,
            "evaluations": evaluations, "action_share": acted_rows / stepped_rows}


def policy_check(scenario: str, action: np.ndarray) -> tuple[float, bool]:
    """Fitness and feasibility (collision-free, IK converged) of the path of ``action`` (1, 16) in [-1, 1]."""
    from nurbs_env.envs.spaces import action_to_weights
    from nurbs_env.problem import PathProblem

    problem = PathProblem(scenario)
    weights, _ = action_to_weights(action, "normalized", *problem.bounds)  # (1, 16), the env's own map
    result = problem.evaluate(weights)
    return float(result.fitness[0]), bool(int(result.collisions[0]) == 0 and bool(result.ik_converged[0]))


def sb3_baseline(scenario: str, budget: int, seed: int) -> dict:
    """``sb3-ppo`` through ``optimizers.minimize`` at the same budget and seed (as examples/bench_sb3.py)."""
    import optimizers
    from nurbs_env.envs import core
    from nurbs_env.envs.objective import PathObjective

    objective = PathObjective(scenario, reward="shaped")
    opt = optimizers.make("sb3-ppo", dim=objective.dim, bounds=objective.bounds, popsize=20, seed=seed)
    start = time.perf_counter()
    result = optimizers.minimize(objective, opt, budget=budget)
    action, _ = opt.model.predict(core.observe(objective.problem), deterministic=True)
    policy_fitness, feasible = policy_check(scenario, np.asarray(action, dtype=np.float64).reshape(1, -1))
    return {"best": 1.0 / (1.0 + result.f_best), "policy": policy_fitness, "feasible": feasible,
            "seconds": time.perf_counter() - start}


def summary(name: str, rows: list[dict]) -> str:
    best, policy = np.array([r["best"] for r in rows]), np.array([r["policy"] for r in rows])
    ok = sum(r["feasible"] for r in rows)
    return (f"{name:<14} best mean {best.mean():.5f} (median {np.median(best):.5f}, {best.min():.5f}-"
            f"{best.max():.5f}); policy mean {policy.mean():.5f}, collision-free {ok}/{len(rows)}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scenario", default="paper-obstacle", help="built-in scenario name or TOML path")
    parser.add_argument("--budget", type=int, default=20_000, help="evaluations (env steps) per run")
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--first-seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=1, help="torch threads")
    parser.add_argument("--baseline", choices=("sb3", "table", "none"), default=None,
                        help="sb3: run sb3-ppo too (default when stable-baselines3 is installed); "
                             "table: print docs/rl-baselines.md's figure")
    args = parser.parse_args()
    if args.seeds < 1:
        parser.error(f"--seeds must be >= 1; got {args.seeds}")
    if args.threads < 1:
        parser.error(f"--threads must be >= 1; got {args.threads}")
    if args.baseline is None:
        import importlib.util

        args.baseline = "sb3" if importlib.util.find_spec("stable_baselines3") else "table"
    torch.set_num_threads(args.threads)
    seeds = range(args.first_seed, args.first_seed + args.seeds)

    ours, theirs = [], []
    for seed in seeds:
        row = train(args.scenario, args.budget, seed)
        ours.append(row)
        print(f"ppo_cleanrl seed {seed}: best {row['best']:.5f}, policy {row['policy']:.5f} "
              f"({'collision-free' if row['feasible'] else 'COLLIDES'}), {row['evaluations']} evaluations, "
              f"{100 * row['action_share']:.0f} % of the sampled steps carry an action, {row['seconds']:.1f} s",
              flush=True)
        if args.baseline == "sb3":
            base = sb3_baseline(args.scenario, args.budget, seed)
            theirs.append(base)
            print(f"sb3-ppo     seed {seed}: best {base['best']:.5f}, policy {base['policy']:.5f} "
                  f"({'collision-free' if base['feasible'] else 'COLLIDES'}), {base['seconds']:.1f} s", flush=True)

    print(f"\n{args.scenario}, budget {args.budget}, seeds {seeds.start}-{seeds.stop - 1}:")
    print(summary("ppo_cleanrl", ours))
    if theirs:
        print(summary("sb3-ppo", theirs))
    elif args.baseline == "table":
        figure = SB3_TABLE.get((args.scenario, args.budget))
        print(f"{'sb3-ppo':<14} best mean {figure:.4f} (docs/rl-baselines.md, seeds 0-4)" if figure is not None
              else f"sb3-ppo: docs/rl-baselines.md has no figure for {args.scenario} at {args.budget}")


if __name__ == "__main__":
    main()
