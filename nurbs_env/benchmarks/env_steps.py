"""``nurbs-env bench env``: env steps per second, scalar vs native vector vs SyncVectorEnv.

One env step is one path evaluated (one one-step episode). Rows:

* ``scalar``: ``PathEnv.reset()`` + ``step()`` in a loop;
* ``native``: :class:`~nurbs_env.envs.vector_env.PathVectorEnv` at N, one batched evaluation per step
  (for random scenarios or a pool: every sub-env on its own scenario, drawn from its own stream);
* ``shared``: the same with ``shared_scenario=True`` (all N sub-envs on one scenario per step; only
  for random scenarios or a pool). Other work than the sync row's (K scenarios instead of K N draws):
  its ratio is not a like-for-like one;
* ``sync``: Gymnasium's ``SyncVectorEnv`` of N scalar envs (``SAME_STEP`` autoreset, like the
  native one), N evaluations of one path per step.

The native and sync rows evaluate the same work: each runs the same K steps (``--steps``, the same K
actions (N, 16)) from ``reset(seed)``, whose seeding gives sub-env i the scenarios of a scalar env reset with
``seed + i`` on both sides, repeated (the resets outside the timing) until the min time has passed.

``--pool P``: every env draws its scenarios from the same ``random_pool(P)`` (P seeded random scenarios,
generated once and cached on disk), e.g. ``nurbs-env bench env --env-id nurbs_env/KR15Random-v1 --pool 32
--sizes 256`` for the target: native >= 10x sync at N = 256. ``--without-obstacles`` (with ``--pool``): the
same scenarios with their obstacles removed, so the collision stage does no work on either side: the ratio's
ceiling on this machine for any collision check (measured figures: the documentation's page
``docs/benchmarks.md``).

``--stages``: also the split of a native step by stage (:func:`stage_split`: the env's own part, then each
stage of the batched evaluation) and the scalar path's cost per sub-env step, with the ratio's model
``sync / native = (fixed + per-row) / (per-row / threads)``. ``--threads 1 --clock cpu``: figures that other
processes on the cores do not inflate (a loaded machine's wall times are not).

The speed-up column is steps/s over the sync env's at the same N. The headline figures: the scalar env's
steps/s against the 1,500/s target and the native env's speed-up over the sync env.
"""

from __future__ import annotations

import dataclasses
import sys
import time
from dataclasses import dataclass
from typing import Any, TextIO

import gymnasium as gym
import numpy as np
import torch
from gymnasium.vector import AutoresetMode

from ..robots import kr15  # importing nurbs_env (the parent package) registered the env ids
from .harness import CLOCKS, Headline, count, headline, seconds

__all__ = ["BenchRow", "HELP", "add_arguments", "bench_env", "run"]

HELP = "env steps/s: scalar env, native vector env at N, Gymnasium SyncVectorEnv"
SCALAR_TARGET = 1500.0  # scalar env steps/s: one evaluate <= 0.5 ms plus the step's own work


@dataclass(frozen=True)
class BenchRow:
    """One measurement: ``steps`` env steps (paths evaluated) in ``seconds``."""

    mode: str  # "scalar", "native" or "sync"
    num_envs: int
    steps: int
    seconds: float

    @property
    def steps_per_second(self) -> float:
        return self.steps / self.seconds


def _timed(step, steps_per_call: int, min_time: float, min_calls: int, warm_up: bool = True,
           clock=time.perf_counter) -> tuple[int, float]:
    if warm_up:
        step()  # first-call allocations, lazy imports
    calls, start = 0, clock()
    while calls < min_calls or clock() - start < min_time:
        step()
        calls += 1
    return calls * steps_per_call, clock() - start


def _same_steps(venv, actions: np.ndarray, seed: int, min_time: float, clock=time.perf_counter) -> tuple[int, float]:
    """(sub-env steps, seconds) of the K steps ``actions`` (K, N, 16) from ``reset(seed=seed)``, repeated (the
    resets outside the timing) until ``min_time`` has passed: every vector env measured this way evaluates the
    same K N (scenario, action) rows. One untimed step first (lazy tables, first-call allocations)."""
    venv.reset(seed=seed)
    venv.step(actions[0])
    rounds, seconds = 0, 0.0
    while rounds < 1 or seconds < min_time:
        venv.reset(seed=seed)
        start = clock()
        for batch in actions:
            venv.step(batch)
        seconds += clock() - start
        rounds += 1
    return rounds * actions.shape[0] * actions.shape[1], seconds


def bench_env(
    env_id: str = "nurbs_env/KR15Obstacle-v1",
    sizes: tuple[int, ...] = (64, 1024),
    *,
    min_time: float = 2.0,
    sync_min_time: float = 2.0,
    steps: int = 4,
    device: str = "cpu",
    dtype: torch.dtype = torch.float64,
    seed: int = 0,
    pool: int | None = None,
    without_obstacles: bool = False,
    stages: bool = False,
    clock: str = "wall",
    file: TextIO | None = None,
) -> list[BenchRow]:
    """Measure env steps/s and print a table to ``file`` (default stdout).

    Args:
        env_id: the registered id to measure.
        sizes: the vector sizes N of the native and sync rows.
        min_time: seconds (at least) each scalar/native measurement runs; at least 3 calls (scalar).
        sync_min_time: the same for the sync rows (at least one round of ``steps`` steps).
        steps: K, the steps every vector env runs from ``reset(seed=seed)`` (the same K actions (N, 16) and, by
            the seeding, the same scenarios on every side), repeated until the min time has passed.
        device, dtype: the problem's tensors.
        seed: of the actions and of the envs' resets.
        pool: draw every env's scenarios from ``random_pool(pool)`` (None: the id's own scenarios).
        without_obstacles: remove the pool's obstacles (the same via points, tangents and settings); needs ``pool``.
        stages: also print the split of a native step by stage (:func:`stage_split`) at each N.
        clock: ``"wall"`` or ``"cpu"`` (the process's CPU time, all threads summed: with one torch thread a
            figure that other processes on the cores do not inflate; with more, it counts every thread's time).
        file: where the table goes.

    Returns:
        The rows measured, in printed order.
    """
    if isinstance(steps, bool) or not isinstance(steps, int) or steps < 1:
        raise ValueError(f"steps must be an int >= 1; got {steps!r}")
    if clock not in CLOCKS:
        raise ValueError(f"clock must be one of {tuple(CLOCKS)}; got {clock!r}")
    if without_obstacles and pool is None:
        raise ValueError("without_obstacles needs a pool (--pool P): it removes the obstacles of the pool's scenarios")
    now = CLOCKS[clock]
    out = sys.stdout if file is None else file
    robot = kr15(dtype=dtype, device=device)  # shared: the sync envs would each load it otherwise
    kwargs: dict[str, Any] = {"device": device, "dtype": dtype, "robot": robot}
    if pool is not None:
        from ..scenarios import random_pool

        from ..problem import PathProblem

        # built once and shared by every env (a problem is a pure function): no env builds one inside the timing
        scenarios = random_pool(pool, robot=robot.to(device="cpu", dtype=torch.float64))
        if without_obstacles:
            scenarios = [dataclasses.replace(s, obstacles=np.zeros((0, 5))) for s in scenarios]
        kwargs["scenario"] = [PathProblem(s, robot=robot, dtype=dtype, device=device) for s in scenarios]
    rng = np.random.default_rng(seed)
    rows: list[BenchRow] = []
    splits: list[str] = []

    env = gym.make(env_id, **kwargs).unwrapped
    env.reset(seed=seed)
    actions = rng.uniform(-1, 1, (64, *env.action_space.shape)).astype(np.float32)
    counter = iter(range(10**9))

    def scalar_step() -> None:
        env.reset()
        env.step(actions[next(counter) % len(actions)])

    rows.append(BenchRow("scalar", 1, *_timed(scalar_step, 1, min_time, 3, clock=now)))
    env.close()

    for n in sizes:
        batches = rng.uniform(-1, 1, (steps, n, *env.action_space.shape)).astype(np.float32)  # (K, N, 16)
        venv = gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point", **kwargs)
        rows.append(BenchRow("native", n, *_same_steps(venv, batches, seed, min_time, now)))
        varied = venv.unwrapped._source.random_scenarios
        if varied:
            shared = gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point", shared_scenario=True,
                                  **kwargs)
            rows.append(BenchRow("shared", n, *_same_steps(shared, batches, seed, min_time, now)))
            shared.close()

        sync = gym.make_vec(
            env_id, num_envs=n, vectorization_mode="sync",
            vector_kwargs={"autoreset_mode": AutoresetMode.SAME_STEP}, **kwargs,
        )
        rows.append(BenchRow("sync", n, *_same_steps(sync, batches, seed, sync_min_time, now)))
        if stages:
            splits.append(stage_split(venv, sync, batches, seed, now))
        sync.close()
        venv.close()

    sync_rate = {r.num_envs: r.steps_per_second for r in rows if r.mode == "sync"}
    source = f", scenarios from a pool of {pool}" if pool is not None else ""
    source += " with their obstacles removed" if without_obstacles else ""
    print(f"env steps/s on {env_id}{source} ({dtype}, {device}, torch threads {torch.get_num_threads()}, {clock} "
          "clock); "
          f"target: scalar >= {SCALAR_TARGET:.0f}/s", file=out)
    print(f"native, shared and sync: the same {steps} steps from reset(seed={seed}) (the same scenarios and actions), "
          "repeated; sync = Gymnasium's SyncVectorEnv (SAME_STEP) of N scalar envs", file=out)
    print(f"{'mode':<8}{'N':>6}{'steps':>9}{'seconds':>10}{'steps/s':>12}{'vs sync':>10}", file=out)
    for r in rows:
        ratio = r.steps_per_second / sync_rate[r.num_envs] if r.num_envs in sync_rate else float("nan")
        ratio_text = "" if r.mode == "sync" or r.num_envs not in sync_rate else f"{ratio:9.1f}x"
        ratio_text += "*" if r.mode == "shared" else ""
        print(f"{r.mode:<8}{r.num_envs:>6}{r.steps:>9}{r.seconds:>10.2f}{r.steps_per_second:>12.1f}{ratio_text:>10}", file=out)
    if any(r.mode == "shared" for r in rows):
        print("* other work than sync's: one scenario per step for all N sub-envs", file=out)
    for text in splits:
        print(text, file=out)
    return rows


def stage_split(native, sync, actions: np.ndarray, seed: int, clock=time.perf_counter) -> str:
    """The split of a native step by stage, and the scalar path's cost per sub-env step, as a printed table.

    The native env (``gym.make_vec(..., "vector_entry_point")``) runs the K steps ``actions`` (K, N, 16) from
    ``reset(seed=seed)`` with a :class:`~nurbs_env.scenario_batch.StageTimes` (its ``stage_times``): the stages
    of each step's evaluation; the env's own part (actions to weights, infos, observations, autoreset) is the
    step less its evaluation. The rows of those steps (each sub-env's weights on its scenario) are then
    evaluated one per call by their problems' ``PathProblem.evaluate`` (batch 1, what each scalar env of the
    sync env calls), and the sync env runs the same K steps, all on ``clock`` (``time.process_time`` with one
    torch thread: figures that other processes on the cores do not inflate).
    """
    from ..scenario_batch import StageTimes

    threads = torch.get_num_threads()
    v = native.unwrapped
    K, N = actions.shape[:2]
    native.reset(seed=seed)
    native.step(actions[0])  # warm-up
    native.reset(seed=seed)
    times = v.stage_times = StageTimes(clock)
    rows, step_seconds = [], 0.0
    for batch in actions:
        problems = v.problems
        start = clock()
        _, _, _, _, infos = native.step(batch)
        step_seconds += clock() - start
        rows.append((problems, infos["final_info"]["weights"]))
    v.stage_times = None
    start = clock()
    for problems, weights in rows:
        for i, problem in enumerate(problems):
            problem.evaluate(weights[i : i + 1])
    single = (clock() - start) / (K * N)  # PathProblem.evaluate at batch 1, per row
    sync.reset(seed=seed)
    start = clock()
    for batch in actions:
        sync.step(batch)
    sync_step = (clock() - start) / (K * N)  # per sub-env step

    lines = [f"native step split at N = {N} ({K} steps, {'CPU' if clock is time.process_time else 'wall'} time, "
             f"torch threads {threads})", f"  {'stage':<58}{'ms/step':>9}{'us/row':>9}{'share':>8}"]

    def line(name: str, seconds: float) -> None:
        lines.append(f"  {name:<58}{seconds / K * 1e3:>9.2f}{seconds / (K * N) * 1e6:>9.1f}"
                     f"{100 * seconds / step_seconds:>7.1f}%")

    line("env: actions, infos, observations, autoreset", step_seconds - sum(times.seconds.values()))
    fallback = times.counts.get("IK fallback samples", 0)
    for stage, seconds in times.seconds.items():
        name = f"joint path (incl. the IK of {fallback} fallback samples)" if stage == "joint path" else stage
        line(f"evaluate: {name}", seconds)
    line("native step", step_seconds)
    per_row = step_seconds / (K * N)
    lines += [
        f"  scalar path per sub-env step: sync {sync_step * 1e6:.0f} us = PathProblem.evaluate at batch 1 "
        f"{single * 1e6:.0f} us + scalar env and Gymnasium {(sync_step - single) * 1e6:.0f} us",
        f"  sync / native = (fixed + per-row) / (per-row / threads) with per-row = native step / N = "
        f"{per_row * 1e6:.0f} us, fixed = sync - per-row = {(sync_step - per_row) * 1e6:.0f} us: "
        f"{sync_step / per_row:.1f}x on this clock",
    ]
    work = times.totals
    if work.get("rows"):
        rows_n, hit = work["rows"], work["colliding rows"]
        lines.append(
            f"  collisions' work per row: {work['configurations checked'] / rows_n:.0f} arm configurations checked "
            f"({work['refined points'] / rows_n:.0f} refined points, the rest inserted by the motion certificate's "
            f"bisection and the curve refinement); {100 * work['rows with obstacles'] / rows_n:.0f} % of rows with "
            f"obstacles, {100 * hit / rows_n:.0f} % colliding"
            + (f", mean depth {1e3 * work['depth of colliding rows'] / hit:.1f} mm (their minimum is searched to "
               f"max(tolerance, 1 % of the depth): shallow collisions cost the most)" if hit else ""))
    return "\n".join(lines)


def add_arguments(parser) -> None:
    """The options of ``nurbs-env bench env``."""
    parser.add_argument("--env-id", default="nurbs_env/KR15Obstacle-v1")
    parser.add_argument("--sizes", type=count, nargs="+", default=[64, 1024], help="vector sizes N")
    parser.add_argument("--min-time", type=seconds, default=2.0, help="seconds per scalar/native measurement")
    parser.add_argument("--sync-min-time", type=seconds, default=2.0, help="seconds per sync measurement (>= 1 step)")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--dtype", choices=("float64", "float32"), default="float64")
    parser.add_argument("--pool", type=count, default=None,
                        help="every env draws from random_pool(POOL), P seeded random scenarios cached on disk")
    parser.add_argument("--without-obstacles", action="store_true",
                        help="with --pool: the pool's scenarios without their obstacles (the ratio's ceiling for any "
                             "collision check)")
    parser.add_argument("--steps", type=count, default=4,
                        help="the steps every vector env runs from one reset (the same scenarios and actions)")
    parser.add_argument("--clock", choices=tuple(CLOCKS), default="wall",
                        help="wall time, or the CPU time of all threads (with --threads 1: not inflated by other load)")
    parser.add_argument("--stages", action="store_true",
                        help="also print the split of a native step by stage (with --threads 1 --clock cpu: "
                             "not inflated by other load)")


def _target(args, n: int) -> float | None:
    """The speed-up targets: 20x at N = 1,024; 10x at N = 256 on random scenarios. None
    without obstacles (a diagnostic, not the targets' work)."""
    if args.without_obstacles:
        return None
    if n == 1024:
        return 20.0
    if n == 256 and args.env_id.endswith("Random-v1"):
        return 10.0
    return None


def run(args) -> list[Headline]:
    """``nurbs-env bench env``: :func:`bench_env` with the parsed options; the headline ratios."""
    rows = bench_env(
        args.env_id, tuple(args.sizes), min_time=args.min_time, sync_min_time=args.sync_min_time,
        steps=args.steps, device=args.device, dtype=getattr(torch, args.dtype), pool=args.pool,
        without_obstacles=args.without_obstacles, stages=args.stages, clock=args.clock,
    )
    sync = {r.num_envs: r.steps_per_second for r in rows if r.mode == "sync"}
    scalar = [headline("env", f"scalar env steps/s ({args.env_id.split('/')[-1]})", r.steps_per_second, "1/s",
                       at_least=SCALAR_TARGET)
              for r in rows if r.mode == "scalar"]
    removed = " (obstacles removed)" if args.without_obstacles else ""
    return scalar + [headline("env", f"native vector env N={r.num_envs} / SyncVectorEnv{removed}",
                              r.steps_per_second / sync[r.num_envs], "x", at_least=_target(args, r.num_envs))
                     for r in rows if r.mode == "native" and r.num_envs in sync]

