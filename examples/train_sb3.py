"""Train an SB3 agent on random scenarios, then test it on held-out random scenarios and the paper's two.

The policy answers with the 16 NURBS weights in one step. It trains on a pool of
``--train-scenarios`` random scenarios (``random_scenario``: solvable by construction, every
obstacle blocking the all-equal path; seeds 10000...) through the batched SB3 VecEnv with
``reward="log"`` and is evaluated (deterministic action) on ``--test-scenarios`` held-out random
scenarios (seeds 0...) and on ``paper-free`` and ``paper-obstacle``, beside four baselines:

- constant weights: all-equal weights (action 0; with obstacles it collides by construction),
- best constant action: of ``--constant-candidates`` uniform random actions, the one with the
  best mean log reward over the training scenarios (the best a policy ignoring its observation
  could learn, up to the search),
- gradient step: the hand-made rule below, without learning,
- random actions: the mean fitness of ``--random-actions`` uniform random actions per scenario.

Observation (``--observation``). The env's observation says where the via points and obstacles
are (122 numbers); which weights bend the path away from an obstacle is a function of that
geometry through the curve solve, the IK and the arm's capsules, which a policy trained on ~100
scenarios does not learn to generalise. :func:`sensitivity` adds it in the action's coordinates,
the same for every scenario: the central-difference slopes (step 0.2) of the clearance and of the
log fitness along each action axis at the all-equal weights (one ``evaluate`` of 33 actions per
scenario, done once), and the all-equal path's clearance and log fitness. The gradient step
follows those slopes: ``s * slope / max|slope|``, up the clearance with obstacles, up the log
fitness without, the size s of (0.25, 0.5, 1) chosen on the training scenarios. ``--prior
gradient`` (default) makes the env evaluate ``clip(gradient step + action)``: the policy learns a
correction to the rule, starting from it.

Training signal (``--group-eps``): the native vector env gives all N sub-envs of a step one
scenario, so :func:`group_relative` standardises each step's N rewards over the step (a
per-scenario baseline, as in GRPO), which takes out the spread between scenarios.

One-sided paired Wilcoxon signed-rank tests (``scipy.stats.wilcoxon``) over the held-out scenarios
say whether the policy beats each baseline, on the fitness and on its log (the fitness test ranks
the differences of colliding paths, ~1e-6, below those of free ones).

    python examples/train_sb3.py --cache ~/.cache/nurbs_env/random --progress   # the defaults
    python examples/train_sb3.py --steps 8000 --train-scenarios 24 --test-scenarios 50  # a quick look

``--cache`` keeps the generated scenarios as TOML files (written as they come, read back on the
next run; without it nothing is written). Generating costs ~1.4 s (idle) to 3.7 s (loaded) of one
core per scenario, so the 330 of the defaults take ~14 minutes once on 2 loaded cores; a run on
cached scenarios takes 3-4 minutes.

What it reaches, with the defaults and other settings, is recorded in the documentation's page
``docs/rl-baselines.md``.

Prints the tables; writes only the ``--cache`` files. Needs the extra ``sb3`` (and scipy).
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch


def parse_args() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--algo", choices=("ppo", "sac", "td3"), default="ppo")
    parser.add_argument("--steps", type=int, default=24_000, help="environment steps (paths evaluated) to train for")
    parser.add_argument("--num-envs", type=int, default=16, help="sub-envs evaluated per batched step (one scenario)")
    parser.add_argument("--train-scenarios", type=int, default=130, help="random training scenarios (seeds 10000...)")
    parser.add_argument("--test-scenarios", type=int, default=200, help="held-out random scenarios (seeds 0...)")
    parser.add_argument("--random-actions", type=int, default=32, help="random actions per scenario for the baseline")
    parser.add_argument("--constant-candidates", type=int, default=32,
                        help="random constant actions tried on the training scenarios for the best-constant baseline")
    parser.add_argument("--group-eps", type=float, default=1e-3,
                        help="eps of the per-step reward standardisation; a negative value turns it off")
    parser.add_argument("--observation", choices=("sensitivity", "scenario"), default="sensitivity",
                        help="the env's scenario observation with (default) or without sensitivity()'s 34 numbers")
    parser.add_argument("--prior", choices=("none", "gradient"), default="gradient",
                        help="gradient: the env evaluates clip(gradient step + action) (sensitivity observation only)")
    parser.add_argument("--sensitivity-step", type=float, default=0.2, help="finite-difference step [action units]")
    parser.add_argument("--workers", type=int, default=2, help="processes generating the scenarios")
    parser.add_argument("--cache", default=None,
                        help="folder of generated scenarios (random-<seed>.toml), read and written")
    parser.add_argument("--progress", action="store_true", help="print the training progress")
    parser.add_argument("--reward", choices=("log", "shaped", "fitness"), default="log",
                        help="the env's reward (nurbs_env.envs.core.reward)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=1, help="torch threads (1 is fastest for these small batches)")
    return parser.parse_args()


def _scenario(seed: int):
    """``random_scenario(seed, kr15())`` (in a worker: one torch thread)."""
    torch.set_num_threads(1)
    from nurbs_env.robots import kr15
    from nurbs_env.scenarios import random_scenario

    return random_scenario(seed, kr15())


def generate(seeds: list[int], workers: int, cache: str | None = None, label: str = "scenarios") -> list:
    """``random_scenario(seed, kr15())`` for every seed, in seed order.

    Generated in ``workers`` spawned processes (``nurbs_env.study.executors.LocalExecutor``: no fork of an
    initialised torch, and the workers exit when this process dies), printing progress.
    With ``cache`` (a folder), each scenario is read from ``<cache>/random-<seed>.toml`` when that
    file exists (``nurbs_env.scenarios.load``; ``to_toml`` writes full precision, so the loaded
    scenario equals the generated one) and written there as soon as it is generated, so an
    interrupted run resumes and later runs generate nothing.
    """
    from pathlib import Path

    from nurbs_env.scenarios import load, to_toml
    from nurbs_env.study.executors import LocalExecutor

    folder = Path(cache) if cache else None
    if folder is not None:
        folder.mkdir(parents=True, exist_ok=True)
    out: dict[int, object] = {}
    todo = []
    for seed in seeds:
        file = folder / f"random-{seed}.toml" if folder is not None else None
        if file is not None and file.exists():
            out[seed] = load(file)
        else:
            todo.append(seed)
    if todo:
        start = time.perf_counter()
        print(f"generating {len(todo)} {label} ({len(seeds) - len(todo)} cached) in {workers} processes",
              flush=True)
        with LocalExecutor(workers) as executor:  # its workers exit with this process, even on kill -9
            for done, (seed, scenario) in enumerate(executor.map_unordered(_scenario, todo), 1):
                out[seed] = scenario
                if folder is not None:
                    (folder / f"random-{seed}.toml").write_text(to_toml(scenario))
                if done % 10 == 0 or done == len(todo):
                    print(f"  {done}/{len(todo)} {label} in {time.perf_counter() - start:.0f} s", flush=True)
    return [out[seed] for seed in seeds]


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


SENSITIVITY_SIZE = 34  # (16,) clearance slopes, (16,) log-fitness slopes, clearance, log fitness
_CLEARANCE_CAP = 1.0  # [m]: the clearance feature of a scenario without obstacles (inf there)


def sensitivity(problem, step: float) -> np.ndarray:
    """What the weights do to this scenario near the all-equal weights: (34,) float32.

    One ``evaluate`` of 2D + 1 actions (D = 16): the all-equal weights (action 0) and the action
    moved by ``+-step`` along each axis. Returns the central-difference slopes of the clearance [m
    per action unit] (zeros without obstacles, where it is inf) and of the log fitness, then the
    clearance (capped at 1 m) and log fitness of the all-equal path. The raw observation says where
    the via points and obstacles are; these say which weights bend the path away from the obstacles
    and which shorten it, in the coordinates of the action, the same for every scenario.
    """
    d = problem.dim
    axes = step * np.eye(d)
    result = problem.evaluate(to_weights(problem, np.vstack([np.zeros(d), axes, -axes])))
    clearance = np.minimum(result.clearance.numpy(), _CLEARANCE_CAP)  # (2D + 1,)
    log_fitness = np.log(result.fitness.numpy())
    free = len(problem.scenario.obstacles) == 0
    slope_c = np.zeros(d) if free else (clearance[1:d + 1] - clearance[d + 1:]) / (2 * step)
    slope_f = (log_fitness[1:d + 1] - log_fitness[d + 1:]) / (2 * step)
    return np.concatenate([slope_c, slope_f, [clearance[0], log_fitness[0]]]).astype(np.float32)


def with_sensitivity(venv, table: dict[bytes, np.ndarray], prior: dict[bytes, np.ndarray] | None = None):
    """A VecEnv wrapper appending each sub-env's :func:`sensitivity` (looked up by its raw observation);
    with ``prior`` (raw observation -> (D,) action), the env evaluates ``clip(prior + action, -1, 1)``."""
    from gymnasium import spaces
    from stable_baselines3.common.vec_env import VecEnvWrapper

    inner = venv.observation_space
    space = spaces.Box(np.concatenate([inner.low, np.full(SENSITIVITY_SIZE, -np.inf, np.float32)]),
                       np.concatenate([inner.high, np.full(SENSITIVITY_SIZE, np.inf, np.float32)]), dtype=np.float32)

    class WithSensitivity(VecEnvWrapper):
        def __init__(self, venv):
            super().__init__(venv, observation_space=space)

        def _extend(self, obs: np.ndarray) -> np.ndarray:  # (N, 122) -> (N, 156)
            self.raw = obs
            return np.hstack([obs, np.stack([table[row.tobytes()] for row in obs])])

        def reset(self):
            return self._extend(self.venv.reset())

        def step_async(self, actions: np.ndarray) -> None:
            if prior is not None:
                actions = np.clip(actions + np.stack([prior[row.tobytes()] for row in self.raw]), -1.0, 1.0)
            self.venv.step_async(actions)

        def step_wait(self):
            obs, rewards, dones, infos = self.venv.step_wait()
            for info in infos:  # one-step episodes: every sub-env is done, its terminal observation in info
                if "terminal_observation" in info:
                    info["terminal_observation"] = self._extend(info["terminal_observation"][None])[0]
            return self._extend(obs), rewards, dones, infos

    return WithSensitivity(venv)


def progress(total: int):
    """An SB3 callback printing the steps done and the mean raw reward, ten times over the run."""
    from stable_baselines3.common.callbacks import BaseCallback

    class Progress(BaseCallback):
        def _on_training_start(self) -> None:
            self.start, self.next, self.rewards = time.perf_counter(), total // 10, []

        def _on_step(self) -> bool:
            self.rewards.extend(info["fitness"] for info in self.locals["infos"])
            if self.num_timesteps >= self.next:
                print(f"  {self.num_timesteps}/{total} steps in {time.perf_counter() - self.start:.0f} s, mean "
                      f"log fitness {np.log(self.rewards).mean():.2f} since the last line", flush=True)
                self.next, self.rewards = self.next + total // 10, []
            return True

    return Progress()


def gradient_steps(features: np.ndarray, obstacles: np.ndarray, sizes) -> np.ndarray:
    """The hand-made rule the sensitivity suggests: a step of each size (in the action's inf-norm)
    up the clearance slope with obstacles, up the log-fitness slope without: (S, len(sizes), D)."""
    d = (SENSITIVITY_SIZE - 2) // 2
    slope = np.where(obstacles[:, None], features[:, :d], features[:, d:2 * d])  # (S, D)
    unit = slope / np.maximum(np.abs(slope).max(axis=1, keepdims=True), 1e-12)
    return np.asarray(sizes, dtype=np.float64)[None, :, None] * unit[:, None, :]


def make_model(algo: str, env, seed: int):
    """The agent with the one-step defaults of ``optimizers.sb3``, PPO with a rollout of 16 steps at a
    constant learning rate."""
    from optimizers.sb3 import LEARNING_RATE_FINAL, build_model, one_step_defaults

    given = {"n_steps": 16, "learning_rate": 1e-3, LEARNING_RATE_FINAL: None,
             "policy_kwargs": {"log_std_init": -1.0, "net_arch": [64, 64]}}
    kwargs = one_step_defaults(algo, env.num_envs, budget=100_000, given=given if algo == "ppo" else None)
    if algo == "ppo":
        kwargs["batch_size"] = kwargs["n_steps"] * env.num_envs // 4
    return build_model(algo, env, kwargs, seed=seed)


def to_weights(problem, actions: np.ndarray) -> np.ndarray:
    """Weights (..., D) of actions (..., D) in [-1, 1] by the envs' own map (clipped into the box)."""
    from nurbs_env.envs.spaces import action_to_weights

    lower, upper = (np.asarray(b, dtype=np.float64) for b in problem.bounds)
    return action_to_weights(actions, "normalized", lower, upper)[0]


def best_constant(problems, candidates: np.ndarray) -> np.ndarray:
    """The candidate action (D,) with the best mean log fitness over ``problems`` (C evaluations each)."""
    log_fitness = np.stack([np.log(p.evaluate(to_weights(p, candidates)).fitness.numpy()) for p in problems])
    return candidates[int(np.argmax(log_fitness.mean(axis=0)))]


BASELINES = ("constant weights", "best constant action", "gradient step", "random actions")


def evaluate(problem, action: np.ndarray, constant: np.ndarray, step: np.ndarray, rng: np.random.Generator,
             n_random: int) -> np.ndarray:
    """On one problem: fitness of the policy's ``action``, of the :data:`BASELINES` (all-equal weights,
    the best constant action, the gradient ``step``, the mean over ``n_random`` uniform random actions)
    and whether the policy's path is feasible: (6,)."""
    d = problem.dim
    actions = np.vstack([action, np.zeros(d), constant, step, rng.uniform(-1, 1, (n_random, d))])
    result = problem.evaluate(to_weights(problem, actions))
    fitness = result.fitness.numpy()
    feasible = int(result.collisions[0]) == 0 and bool(result.ik_converged[0])
    return np.array([*fitness[:4], fitness[4:].mean(), feasible])


def report(label: str, rows: np.ndarray, obstacles: np.ndarray) -> None:
    """Print the policy against each baseline over scenarios: rows (S, 6) of :func:`evaluate`."""
    from scipy.stats import wilcoxon

    fit, ok = rows[:, 0], rows[:, 5] > 0
    n, n_obs = len(rows), int(obstacles.sum())
    print(f"\n{label} ({n}, {n_obs} with obstacles): mean fitness (median)")
    print(f"  {'policy':<22}{fit.mean():.4f} ({np.median(fit):.4f}); feasible in {int(ok[obstacles].sum())}/{n_obs} "
          f"with obstacles, {int(ok[~obstacles].sum())}/{n - n_obs} without")
    for name, base in zip(BASELINES, rows[:, 1:5].T):
        wins = fit > base
        p_fit = wilcoxon(fit, base, alternative="greater").pvalue
        p_log = wilcoxon(np.log(fit), np.log(base), alternative="greater").pvalue
        print(f"  {name:<22}{base.mean():.4f} ({np.median(base):.4f}); policy better in {int(wins.sum())}/{n} "
              f"({int(wins[obstacles].sum())}/{n_obs} with obstacles); one-sided paired Wilcoxon p = {p_fit:.2g} "
              f"on fitness, {p_log:.2g} on log fitness")


def main() -> None:
    wall = time.perf_counter()
    args = parse_args()
    torch.set_num_threads(args.threads)
    from stable_baselines3.common.vec_env import VecNormalize

    from nurbs_env.envs import core
    from nurbs_env.envs.sb3_vec_env import make_sb3_vec_env
    from nurbs_env.problem import PathProblem
    from nurbs_env.robots import kr15

    robot = kr15()
    start = time.perf_counter()
    test = generate(list(range(args.test_scenarios)), args.workers, args.cache, "held-out scenarios")
    train = generate([10_000 + i for i in range(args.train_scenarios)], args.workers, args.cache, "training scenarios")
    generate_seconds = time.perf_counter() - start

    start = time.perf_counter()
    sensed = args.observation == "sensitivity"
    train_problems = [PathProblem(s, robot=robot) for s in train]
    test_problems = [PathProblem(s, robot=robot) for s in test]

    def features(problems) -> np.ndarray:  # (S, 34)
        return np.stack([sensitivity(p, args.sensitivity_step) for p in problems])

    print(f"sensitivities of {len(train) + len(test)} scenarios ({2 * train_problems[0].dim + 1} evaluations each)",
          flush=True)
    train_features, test_features = features(train_problems), features(test_problems)
    feature_seconds = time.perf_counter() - start

    def has_obstacles(problems) -> np.ndarray:
        return np.array([len(p.scenario.obstacles) > 0 for p in problems])

    sizes = (0.25, 0.5, 1.0)  # the gradient step's size: the best mean log fitness on the training scenarios,
    obstacles = has_obstacles(train_problems)  # chosen apart for those with and without obstacles
    steps = gradient_steps(train_features, obstacles, sizes)  # (S, 3, D)
    step_log = np.array([np.log(p.evaluate(to_weights(p, a)).fitness.numpy()) for p, a in zip(train_problems, steps)])
    size = {kind: sizes[int(np.argmax(step_log[obstacles == kind].mean(axis=0)))] if (obstacles == kind).any()
            else sizes[0] for kind in (True, False)}

    def rule(problems, feats) -> np.ndarray:  # (S, D) the gradient step
        kind = has_obstacles(problems)
        return gradient_steps(feats, kind, (1.0,))[:, 0] * np.where(kind, size[True], size[False])[:, None]

    env = make_sb3_vec_env("nurbs_env/KR15-v1", args.num_envs, seed=args.seed, scenario=train, reward=args.reward,
                           robot=robot)
    venv = env if args.group_eps < 0 else group_relative(env, args.group_eps)
    if sensed:
        keys = [core.observe(p).tobytes() for p in train_problems]
        prior = dict(zip(keys, rule(train_problems, train_features))) if args.prior == "gradient" else None
        venv = with_sensitivity(venv, dict(zip(keys, train_features)), prior)
    venv = VecNormalize(venv, norm_obs=True, norm_reward=False, gamma=0.0)
    model = make_model(args.algo, venv, args.seed)
    start = time.perf_counter()
    model.learn(total_timesteps=args.steps, callback=progress(args.steps) if args.progress else None)
    train_seconds = time.perf_counter() - start
    venv.training = False  # freeze the observation statistics
    env.close()

    def policy(problems, feats) -> np.ndarray:  # (S, D) deterministic actions
        obs = np.stack([core.observe(p) for p in problems])
        if sensed:
            obs = np.hstack([obs, feats])
        action, _ = model.predict(venv.normalize_obs(obs), deterministic=True)
        if sensed and args.prior == "gradient":
            action = action + rule(problems, feats)
        return np.clip(action, -1, 1)

    rng = np.random.default_rng(args.seed)
    start = time.perf_counter()
    d = train_problems[0].dim
    constant = best_constant(train_problems, rng.uniform(-1, 1, (args.constant_candidates, d)))

    def table(problems, feats) -> np.ndarray:  # (S, 6)
        step = rule(problems, feats)
        return np.array([evaluate(p, a, constant, g, rng, args.random_actions)
                         for p, a, g in zip(problems, policy(problems, feats), step)])

    held_out = table(test_problems, test_features)
    k = min(len(test), len(train))
    seen = table(train_problems[:k], train_features[:k])
    paper_problems = [PathProblem(name, robot=robot) for name in ("paper-free", "paper-obstacle")]
    paper = table(paper_problems, features(paper_problems))
    eval_seconds = time.perf_counter() - start

    print(f"\n{args.algo.upper()} ({args.observation} observation): {len(train)} training + {len(test)} held-out "
          f"scenarios ready in {generate_seconds:.0f} s ({args.workers} processes; cache {args.cache}), their "
          f"sensitivities in {feature_seconds:.0f} s; {args.steps} steps trained in {train_seconds:.0f} s "
          f"({args.num_envs} envs); baselines and tests in {eval_seconds:.0f} s; {time.perf_counter() - wall:.0f} s "
          f"in all. Gradient step size {size[True]} with obstacles, {size[False]} without (of {sizes}, "
          f"on the training scenarios).")
    report("held-out random scenarios", held_out, has_obstacles(test_problems))
    report(f"training scenarios (the first {k}, to tell learning from generalising)", seen,
           has_obstacles(train_problems[:k]))
    print(f"\n{'scenario':<16}{'policy':>9}{'feasible':>10}{'constant':>10}{'best const':>12}{'grad step':>11}"
          f"{'random mean':>13}")
    for p, (fit, const, best, grad, rand, feasible) in zip(paper_problems, paper):
        print(f"{p.scenario.name:<16}{fit:>9.4f}{str(bool(feasible)):>10}{const:>10.4f}{best:>12.4f}{grad:>11.4f}"
              f"{rand:>13.4f}")


if __name__ == "__main__":
    main()
