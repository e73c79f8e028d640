"""Train PPO with RLlib on ``nurbs_env/KR15Random-v1`` over a pool of random scenarios (extra ``[rllib]``).

``nurbs_env.integrations.rllib.configure`` sets RLlib's ``PPOConfig`` up for the one-step env: the
native vector env (SAME_STEP autoreset, the N sub-envs of an env runner evaluated in one batched call)
and ``SameStepEnvRunner``, which starts each sub-env's next episode from the observation the finishing
step returned, so no sampled step is a reset; ``gamma`` 0. Each sub-env draws its scenario from the pool
(``nurbs_env.scenarios.random_pool(P)``: P seeded random scenarios, generated once, seconds each, and
cached on disk) at every reset.

Every iteration prints the mean episode return (the env's reward, ``"shaped"`` by default), the
mean and best paper fitness of the iteration's paths (from the finished episodes' step infos, the
batched ``final_info``), and the share of sampled steps that carry an action: RLlib's
``num_env_steps_sampled_lifetime`` over the sub-env rows its env runners stepped (1.0 here; RLlib's
default loop, NEXT_STEP, gives 0.5 on one-step episodes: ``--default-runner`` runs that one for
comparison). At the end the deterministic policy is evaluated on every pool scenario beside the
all-equal weights (action 0).

    python examples/train_rllib.py                          # pool of 8, 20 iterations of 400 steps
    python examples/train_rllib.py --pool 2 --iterations 2 --batch 64    # a quick look
    python examples/train_rllib.py --default-runner --iterations 2       # RLlib's own loop: 50 %

Starts a local Ray instance (``--num-env-runners`` remote env runners, 0: sampling in this process).
Writes only the pool's cache files (``random_pool``'s).
"""

from __future__ import annotations

import argparse
import time

import numpy as np


def parse_args() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--pool", type=int, default=8, help="random scenarios in the pool (seeds 0...)")
    parser.add_argument("--iterations", type=int, default=20, help="training iterations")
    parser.add_argument("--batch", type=int, default=400, help="env steps (paths evaluated) per iteration")
    parser.add_argument("--num-envs", type=int, default=8, help="sub-envs per env runner")
    parser.add_argument("--num-env-runners", type=int, default=0, help="remote env runners (0: local sampling)")
    parser.add_argument("--reward", choices=("shaped", "log", "fitness"), default="shaped")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--default-runner", action="store_true",
                        help="RLlib's own SingleAgentEnvRunner on a 'sync' (NEXT_STEP) vector env, for comparison")
    args = parser.parse_args()
    for name in ("pool", "iterations", "batch", "num_envs"):
        if getattr(args, name) < 1:
            parser.error(f"--{name.replace('_', '-')} must be >= 1; got {getattr(args, name)}")
    if args.num_env_runners < 0:
        parser.error(f"--num-env-runners must be >= 0; got {args.num_env_runners}")
    return args


def fitness_callback(episode, metrics_logger, **kwargs) -> None:
    """``on_episode_end``: log the paper fitness of the episode's path (its step info's ``final_info``)."""
    infos = episode.get_infos()
    fitness = [info["final_info"]["fitness"] for info in infos if "final_info" in info]
    if not fitness:  # RLlib's default loop: the step info itself (the sync vector env's sub-env info)
        fitness = [info["fitness"] for info in infos if "fitness" in info]
    for value in fitness:
        metrics_logger.log_value("path_fitness_mean", float(value), reduce="mean", window=1000)
        metrics_logger.log_value("path_fitness_max", float(value), reduce="max", window=1000)


def main() -> None:
    args = parse_args()
    import ray
    import torch
    from ray.rllib.algorithms.ppo import PPOConfig

    import nurbs_env  # noqa: F401
    from nurbs_env.envs import core
    from nurbs_env.envs.spaces import action_to_weights
    from nurbs_env.integrations import rllib as nr
    from nurbs_env.problem import PathProblem
    from nurbs_env.scenarios import random_pool

    pool = random_pool(args.pool, seed=0)
    env_kwargs = {"scenario": pool, "reward": args.reward}
    config = PPOConfig().framework("torch").debugging(seed=args.seed)
    if args.default_runner:
        nr.register()
        config.environment(nr.ENV_NAME, env_config={"env_id": "nurbs_env/KR15Random-v1", **env_kwargs})
        config.env_runners(env_runner_cls=nr.StepCountingEnvRunner, num_envs_per_env_runner=args.num_envs)
        config.training(gamma=0.0)
    else:
        nr.configure(config, "nurbs_env/KR15Random-v1", num_envs=args.num_envs, **env_kwargs)
    runners = max(1, args.num_env_runners)
    config.env_runners(num_env_runners=args.num_env_runners,
                       rollout_fragment_length=max(1, args.batch // (runners * args.num_envs)))
    config.training(train_batch_size_per_learner=args.batch, minibatch_size=max(1, args.batch // 5), num_epochs=10,
                    lr=3e-4)
    config.callbacks(on_episode_end=fitness_callback)

    ray.init(include_dashboard=False, log_to_driver=False, num_cpus=max(1, args.num_env_runners + 1))
    algo = config.build_algo()
    try:
        start = time.perf_counter()
        for i in range(args.iterations):
            result = algo.train()
            er = result["env_runners"]
            mean, best = (er.get(key, float("nan")) for key in ("path_fitness_mean", "path_fitness_max"))
            print(f"iteration {i + 1:>3}: return {er['episode_return_mean']:9.4f}, path fitness mean "
                  f"{mean:.4g} best {best:.4g}, "
                  f"{int(er['num_env_steps_sampled_lifetime'])} steps sampled, "
                  f"{100 * nr.action_share(result):.0f} % of them carry an action, "
                  f"{time.perf_counter() - start:.0f} s", flush=True)

        module = algo.get_module()
        problems = [PathProblem(s) for s in pool]
        obs = torch.as_tensor(np.stack([core.observe(p) for p in problems]))        # (P, 122)
        with torch.no_grad():
            out = module.forward_inference({"obs": obs})
        mean = out["action_dist_inputs"][:, :problems[0].dim].numpy()               # (P, 16): the Gaussian's mean
        policy, constant = [], []
        for problem, action in zip(problems, mean):
            weights, _ = action_to_weights(action[None], "normalized", *problem.bounds)
            policy.append(float(problem.evaluate(weights).fitness[0]))
            equal, _ = action_to_weights(np.zeros((1, problem.dim)), "normalized", *problem.bounds)
            constant.append(float(problem.evaluate(equal).fitness[0]))
        print(f"\ndeterministic policy on the {len(pool)} pool scenarios: mean fitness {np.mean(policy):.4g} "
              f"(all-equal weights {np.mean(constant):.4g}); better than all-equal on "
              f"{sum(p > c for p, c in zip(policy, constant))} of {len(pool)}")
    finally:
        algo.stop()
        ray.shutdown()


if __name__ == "__main__":
    main()
