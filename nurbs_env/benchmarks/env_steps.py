"""``nurbs-env bench env``: env steps per second, scalar vs native vector vs SyncVectorEnv.

One env step is one path evaluated (one one-step episode). Rows:

* ``scalar``: ``PathEnv.reset()`` + ``step()`` in a loop;
* ``native``: :class:`~nurbs_env.envs.vector_env.PathVectorEnv` at N, one batched evaluation per step
  (for random scenarios or a pool: every sub-env on its own scenario, drawn from its own stream);
* ``shared``: the same with ``shared_scenario=True`` (all N sub-envs on one scenario per step; only
  for random scenarios or a pool);
* ``sync``: Gymnasium's ``SyncVectorEnv`` of N scalar envs (``SAME_STEP`` autoreset, like the
  native one), N evaluations of one path per step.

``--pool P``: every env draws its scenarios from the same ``random_pool(P)`` (P seeded random scenarios,
generated once and cached on disk), e.g. ``nurbs-env bench env --env-id nurbs_env/KR15Random-v0 --pool 32
--sizes 256`` for issue 11's target: native >= 10x sync at N = 256.

The speed-up column is steps/s over the sync env's at the same N. The headline figures: the scalar env's
steps/s against the 1,500/s target (issue 15) and the native env's speed-up over the sync env.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass
from typing import Any, TextIO

import gymnasium as gym
import numpy as np
import torch
from gymnasium.vector import AutoresetMode

from ..robots import kr15  # importing nurbs_env (the parent package) registered the env ids
from .harness import Headline, headline

__all__ = ["BenchRow", "HELP", "add_arguments", "bench_env", "run"]

HELP = "env steps/s: scalar env, native vector env at N, Gymnasium SyncVectorEnv"
SCALAR_TARGET = 1500.0  # scalar env steps/s (issue 15: one evaluate <= 0.5 ms plus the step's own work)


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


def _timed(step, steps_per_call: int, min_time: float, min_calls: int, warm_up: bool = True) -> tuple[int, float]:
    if warm_up:
        step()  # first-call allocations, lazy imports
    calls, start = 0, time.perf_counter()
    while calls < min_calls or time.perf_counter() - start < min_time:
        step()
        calls += 1
    return calls * steps_per_call, time.perf_counter() - start


def bench_env(
    env_id: str = "nurbs_env/KR15Obstacle-v0",
    sizes: tuple[int, ...] = (64, 1024),
    *,
    min_time: float = 2.0,
    sync_min_time: float = 2.0,
    device: str = "cpu",
    dtype: torch.dtype = torch.float64,
    seed: int = 0,
    pool: int | None = None,
    file: TextIO | None = None,
) -> list[BenchRow]:
    """Measure env steps/s and print a table to ``file`` (default stdout).

    Args:
        env_id: the registered id to measure.
        sizes: the vector sizes N of the native and sync rows.
        min_time: seconds (at least) each scalar/native measurement runs; at least 3 calls.
        sync_min_time: the same for the sync rows (at least 1 call: N scalar steps).
        device, dtype: the problem's tensors.
        seed: of the actions and of the envs' resets.
        pool: draw every env's scenarios from ``random_pool(pool)`` (None: the id's own scenarios).
        file: where the table goes.

    Returns:
        The rows measured, in printed order.
    """
    out = sys.stdout if file is None else file
    robot = kr15(dtype=dtype, device=device)  # shared: the sync envs would each load it otherwise
    kwargs: dict[str, Any] = {"device": device, "dtype": dtype, "robot": robot}
    if pool is not None:
        from ..scenarios import random_pool

        from ..problem import PathProblem

        # built once and shared by every env (a problem is a pure function): no env builds one inside the timing
        scenarios = random_pool(pool, robot=robot.to(device="cpu", dtype=torch.float64))
        kwargs["scenario"] = [PathProblem(s, robot=robot, dtype=dtype, device=device) for s in scenarios]
    rng = np.random.default_rng(seed)
    rows: list[BenchRow] = []

    env = gym.make(env_id, **kwargs).unwrapped
    env.reset(seed=seed)
    actions = rng.uniform(-1, 1, (64, *env.action_space.shape)).astype(np.float32)
    counter = iter(range(10**9))

    def scalar_step() -> None:
        env.reset()
        env.step(actions[next(counter) % len(actions)])

    rows.append(BenchRow("scalar", 1, *_timed(scalar_step, 1, min_time, 3)))
    env.close()

    for n in sizes:
        venv = gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point", **kwargs)
        venv.reset(seed=seed)
        batch = rng.uniform(-1, 1, venv.action_space.shape).astype(np.float32)
        rows.append(BenchRow("native", n, *_timed(lambda: venv.step(batch), n, min_time, 3)))
        varied = venv.unwrapped._source.random_scenarios
        venv.close()
        if varied:
            shared = gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point", shared_scenario=True,
                                  **kwargs)
            shared.reset(seed=seed)
            rows.append(BenchRow("shared", n, *_timed(lambda: shared.step(batch), n, min_time, 3)))
            shared.close()

        sync = gym.make_vec(
            env_id, num_envs=n, vectorization_mode="sync",
            vector_kwargs={"autoreset_mode": AutoresetMode.SAME_STEP}, **kwargs,
        )
        sync.reset(seed=seed)
        rows.append(BenchRow("sync", n, *_timed(lambda: sync.step(batch), n, sync_min_time, 1, warm_up=False)))
        sync.close()

    sync_rate = {r.num_envs: r.steps_per_second for r in rows if r.mode == "sync"}
    source = f", scenarios from a pool of {pool}" if pool is not None else ""
    print(f"env steps/s on {env_id}{source} ({dtype}, {device}, torch threads {torch.get_num_threads()}); "
          f"target: scalar >= {SCALAR_TARGET:.0f}/s", file=out)
    print(f"{'mode':<8}{'N':>6}{'steps':>9}{'seconds':>10}{'steps/s':>12}{'vs sync':>10}", file=out)
    for r in rows:
        ratio = r.steps_per_second / sync_rate[r.num_envs] if r.num_envs in sync_rate else float("nan")
        ratio_text = "" if r.mode == "sync" or r.num_envs not in sync_rate else f"{ratio:9.1f}x"
        print(f"{r.mode:<8}{r.num_envs:>6}{r.steps:>9}{r.seconds:>10.2f}{r.steps_per_second:>12.1f}{ratio_text:>10}", file=out)
    return rows


def add_arguments(parser) -> None:
    """The options of ``nurbs-env bench env``."""
    parser.add_argument("--env-id", default="nurbs_env/KR15Obstacle-v0")
    parser.add_argument("--sizes", type=int, nargs="+", default=[64, 1024], help="vector sizes N")
    parser.add_argument("--min-time", type=float, default=2.0, help="seconds per scalar/native measurement")
    parser.add_argument("--sync-min-time", type=float, default=2.0, help="seconds per sync measurement (>= 1 step)")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--dtype", choices=("float64", "float32"), default="float64")
    parser.add_argument("--pool", type=int, default=None,
                        help="every env draws from random_pool(POOL), P seeded random scenarios cached on disk")


def _target(args, n: int) -> float | None:
    """The speed-up targets: 20x at N = 1,024 (issue 15); 10x at N = 256 on random scenarios (issue 11)."""
    if n == 1024:
        return 20.0
    if n == 256 and args.env_id.endswith("Random-v0"):
        return 10.0
    return None


def run(args) -> list[Headline]:
    """``nurbs-env bench env``: :func:`bench_env` with the parsed options; the headline ratios."""
    rows = bench_env(
        args.env_id, tuple(args.sizes), min_time=args.min_time, sync_min_time=args.sync_min_time,
        device=args.device, dtype=getattr(torch, args.dtype), pool=args.pool,
    )
    sync = {r.num_envs: r.steps_per_second for r in rows if r.mode == "sync"}
    scalar = [headline("env", f"scalar env steps/s ({args.env_id.split('/')[-1]})", r.steps_per_second, "1/s",
                       at_least=SCALAR_TARGET)
              for r in rows if r.mode == "scalar"]
    return scalar + [headline("env", f"native vector env N={r.num_envs} / SyncVectorEnv",
                              r.steps_per_second / sync[r.num_envs], "x", at_least=_target(args, r.num_envs))
                     for r in rows if r.mode == "native" and r.num_envs in sync]

