"""Benchmark of :meth:`PathProblem.evaluate`: evaluations/s by batch size with a breakdown by stage,
the compiled kernels (:mod:`nurbs_env.kernels`) beside the torch path in the same run.

Run as ``nurbs-env bench problem``. For each scenario and each path (``kernels``: the default
dispatch; ``torch``: inside ``kernels.enabled(False)``) it prints:

* evaluations/s of the whole ``evaluate`` at batch 1, 20, 256 and 1024, the time of each public stage
  (``curve``: the NURBS solve; ``joint_path``: the refined continuous IK; ``timing``; ``collisions``;
  ``cost_terms``; dynamics only with ``details=True``), the refined points per path and the peak
  memory the call adds (``/proc/self/statm``, sampled every millisecond, Linux only);
* a least-squares fit of the time per call against the batch size (``--fit-batches``, relative
  errors weighted alike): the fixed per-call overhead [ms] and the cost per weight vector [us];
* the torch ops per call at batch 1 and 20: Python-level calls into torch (``TorchFunctionMode``,
  what the per-op overhead scales with) and the aten ops they dispatch, nested ones included;
* the pipeline outside the hot stages ("rest"): ``evaluate`` with the joint path, the collision
  check and a ``"topp"`` time law replaced by their precomputed outputs (:func:`hot_stages_stubbed`),
  i.e. the weights check, the curve solve, the grid poses (where the torch joint path takes them;
  the compiled one evaluates its curve inside its kernel), the speed time law, the cost terms, the
  PathResult and the chunking (target: <= 0.15 ms at batch 1);
* the paper's protocol: 40 batches of 20 (800 evaluations per PSO run);
* per scenario, the headline figures of both paths side by side with their targets.

Before the tables, the first-call cost of the kernels: the first ``evaluate`` of each scenario in a
fresh process with an empty numba cache (everything compiled) and again with that cache written
(``--first-call``), and in this process (which uses the user's cache). Every timed loop runs after
a warm-up, so no compilation is timed. ``--set FIELD=VALUE`` overrides a scenario field, e.g.
``--set time_law=topp``. A last row evaluates a batch of 20,000 (``--large``) to show that chunking
(``PathProblem.max_batch``) bounds the memory.

Targets (float64, 2 threads, the kernels' path): the protocol <= 0.1 s on both paper
scenarios; >= 25,000 evaluations/s at batch 1,024 on ``paper-free``, >= 12,000 on ``paper-obstacle``
(``"topp"``: >= 5,000 on ``paper-free``); batch 1 <= 0.5 ms (so the scalar env steps >= 1,500/s).
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import itertools
import json
import os
import subprocess
import sys
import tempfile
import threading
import time

import numpy as np
import torch

from .. import kernels
from .._untrusted import check_nesting
from ..backend.reference import unit_quaternions
from ..problem import PathProblem
from ..scenarios import load
from .harness import Headline, InputError, count, count_or_zero, headline, seconds, timeit

HELP = "PathProblem.evaluate: evaluations/s by batch, stages, fixed overhead, ops, kernels vs torch"
BATCHES = (1, 20, 256, 1024)
FIT_BATCHES = (1, 2, 5, 20, 100, 1024)
STAGES = ("nurbs", "ik", "timing", "collision", "cost", "dynamics*")
OVERHEAD_TARGET_MS = 0.15  # [ms] the pipeline outside the hot stages at batch 1
BATCH1_TARGET_MS = 0.5


def _path_switch(path: str):
    """The context of one path: the default dispatch ("kernels") or the torch path."""
    return kernels.enabled(False) if path == "torch" else contextlib.nullcontext()


def _paths() -> tuple[str, ...]:
    return ("kernels", "torch") if kernels.available() and kernels.is_enabled() else ("torch",)


def peak_memory(fn) -> tuple[float, object]:
    """(peak resident memory added while ``fn()`` ran [bytes], its result); NaN where
    ``/proc/self/statm`` does not exist (not Linux)."""
    statm = "/proc/self/statm"
    if not os.path.exists(statm):
        return float("nan"), fn()
    page = os.sysconf("SC_PAGE_SIZE")

    def rss() -> int:
        with open(statm) as fh:
            return int(fh.read().split()[1]) * page

    _release_free_memory()  # else memory freed by an earlier call hides this call's footprint
    base, peak, stop = rss(), [0], threading.Event()

    def sample() -> None:
        while not stop.is_set():
            peak[0] = max(peak[0], rss())
            time.sleep(0.001)

    thread = threading.Thread(target=sample, daemon=True)
    thread.start()
    try:
        out = fn()
    finally:
        stop.set()
        thread.join()
    return max(peak[0], rss()) - base, out


def _release_free_memory() -> None:
    try:
        import ctypes

        ctypes.CDLL(None).malloc_trim(0)  # glibc: return the free heap to the system
    except (OSError, AttributeError):  # not glibc
        pass


def stage_times(problem: PathProblem, weights: torch.Tensor, min_time: float = 0.05,
                repeats: int = 3) -> dict[str, float]:
    """Seconds per call of each public stage of ``evaluate`` for one batch (best of ``repeats``), and
    the refined points per path (median, max)."""
    w = problem.check_weights(weights)
    control_points = problem.curve(w)
    jp, poses = problem.joint_path(w, control_points)
    durations = problem.timing(jp)
    collisions, _ = problem.collisions(jp, w, control_points)
    count = jp.refined.count.double()
    best = lambda fn: timeit(fn, min_time=min_time, repeats=repeats)  # noqa: E731
    return {
        "nurbs": best(lambda: problem.curve(w)),
        "ik": best(lambda: problem.joint_path(w, control_points)),
        "timing": best(lambda: problem.timing(jp)),
        "collision": best(lambda: problem.collisions(jp, w, control_points)),
        "cost": best(lambda: problem.cost_terms(jp, durations, collisions)),
        "dynamics*": best(lambda: problem.details(jp, poses, durations, control_points)),
        "points": (float(count.median()), float(count.max())),
    }


@contextlib.contextmanager
def hot_stages_stubbed(problem: PathProblem, weights: torch.Tensor):
    """``problem`` with its hot stages replaced by their outputs for ``weights`` (its backend wrapped): the
    joint path, the collision check and a ``"topp"`` time law, for each chunk
    of ``max_batch`` rows. What ``evaluate(weights)`` then spends is the rest of the pipeline: the
    weights check, the curve solve, the grid poses where the joint path takes them from torch (the
    torch path's analytic IK; the compiled joint path evaluates its curve points inside its kernel),
    the speed time law, the cost terms, the PathResult and the chunking."""
    w = problem.check_weights(weights)
    outputs = []  # the hot stages' outputs of each chunk, in the order evaluate takes them
    for chunk in w.split(problem.max_batch):
        control_points = problem.curve(chunk)
        jp, poses = problem.joint_path(chunk, control_points)
        timing = problem.timing(jp) if problem.time_law.name != "speed" else None
        outputs.append(((jp, poses), problem.collisions(jp, chunk, control_points), timing))
    current, calls = [None], itertools.count()

    class Stubbed:
        """The backend ``problem`` selects, its hot stages returning the outputs above."""

        def __init__(self, backend) -> None:
            self._backend = backend

        def __getattr__(self, name):
            return getattr(self._backend, name)

        def joint_path(self, scenes, chunk, control_points, rows=None):
            if problem.ik.method == "analytic" and self._backend.name == "torch":
                unit_quaternions(problem.nurbs.points_on(control_points, chunk, problem.grid_basis))  # grid poses
            current[0] = outputs[next(calls) % len(outputs)]
            return current[0][0]

        def collisions(self, scenes, jp, *curve):
            return (*current[0][1], None)

        def timing(self, scenes, jp):
            if problem.time_law.name == "speed":
                return self._backend.timing(scenes, jp)
            return current[0][2]

    chosen = problem.backend
    problem.backend = lambda *tensors: Stubbed(chosen(*tensors))  # an instance attribute shadows the method
    try:
        yield problem
    finally:
        del problem.backend


class _FunctionCounter(torch.overrides.TorchFunctionMode):
    """Counts the Python-level calls into torch (functions, methods, operators, properties)."""

    def __init__(self) -> None:
        super().__init__()
        self.count = 0

    def __torch_function__(self, func, types, args=(), kwargs=None):
        self.count += 1
        return func(*args, **(kwargs or {}))


def count_ops(fn) -> tuple[int, int]:
    """(Python-level torch calls, aten ops dispatched, nested included) of one call of ``fn``."""
    from torch.utils._python_dispatch import TorchDispatchMode

    class AtenCounter(TorchDispatchMode):
        def __init__(self) -> None:
            super().__init__()
            self.count = 0

        def __torch_dispatch__(self, func, types, args=(), kwargs=None):
            self.count += 1
            return func(*args, **(kwargs or {}))

    with _FunctionCounter() as top:
        fn()
    with AtenCounter() as aten:
        fn()
    return top.count, aten.count


def fit_overhead(batches, seconds) -> tuple[float, float]:
    """Least-squares (fixed [s], per vector [s]) of ``seconds = fixed + per_vector * batch``, each
    point's relative error weighted alike (so batch 1 decides the fixed part, not batch 1,024)."""
    b, t = np.asarray(batches, dtype=float), np.asarray(seconds, dtype=float)
    A = np.stack([np.ones_like(b), b], 1) / t[:, None]
    (fixed, per_vector), *_ = np.linalg.lstsq(A, np.ones_like(t), rcond=None)
    return float(fixed), float(per_vector)


# ------------------------------------------------------------------------ first call (compile cost)

_FIRST_CALL = r"""
import json, sys, time
t0 = time.perf_counter()
import torch
torch.set_num_threads({threads})
from nurbs_env import kernels
from nurbs_env.problem import PathProblem
from nurbs_env.scenarios import load
import dataclasses, numpy as np
out = {{"import_s": time.perf_counter() - t0, "available": kernels.available()}}
for name in {scenarios!r}:
    problem = PathProblem(dataclasses.replace(load(name), **{overrides!r}))
    w = torch.as_tensor(np.random.default_rng(0).uniform(1.0, 10.0, (20, problem.dim)))
    t = time.perf_counter(); problem.evaluate(w); first = time.perf_counter() - t
    t = time.perf_counter(); problem.evaluate(w); second = time.perf_counter() - t
    out[name] = (first, second)
print("FIRST-CALL " + json.dumps(out))
"""


def first_call_costs(scenarios, overrides, threads: int, cache_dir: str) -> dict | None:
    """The first and second ``evaluate`` (batch 20) of each scenario [s] in a fresh process whose numba
    cache is ``cache_dir``; None if the process failed."""
    code = _FIRST_CALL.format(threads=threads, scenarios=list(scenarios), overrides=overrides)
    env = {**os.environ, "NUMBA_CACHE_DIR": cache_dir}
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=1800)
    for line in done.stdout.splitlines():
        if line.startswith("FIRST-CALL "):
            return json.loads(line.removeprefix("FIRST-CALL "))
    print(f"  (the first-call process failed: {done.stderr.strip().splitlines()[-1:]})")
    return None


def _print_first_calls(scenarios, overrides) -> None:
    print("\nfirst evaluate (batch 20) in a fresh process [s]: compile (empty numba cache) / cached / the next call")
    with tempfile.TemporaryDirectory(prefix="nurbs-env-numba-") as cache:
        cold = first_call_costs(scenarios, overrides, torch.get_num_threads(), cache)
        warm = first_call_costs(scenarios, overrides, torch.get_num_threads(), cache)
    if cold is None or warm is None:
        return
    print(f"  import nurbs_env + torch: {warm['import_s']:.2f} s; kernels available: {warm['available']}")
    for name in scenarios:
        print(f"  {name:<16} empty cache {cold[name][0]:7.2f}   cached {warm[name][0]:7.3f}   next call {warm[name][1]:7.4f}")


# ------------------------------------------------------------------------ the tables


@dataclasses.dataclass
class _Figures:
    """One path's figures on one scenario."""

    rate: dict[int, float] = dataclasses.field(default_factory=dict)  # batch -> evaluations/s
    seconds: dict[int, float] = dataclasses.field(default_factory=dict)  # batch -> s per call
    fit: tuple[float, float] = (float("nan"), float("nan"))
    ops: dict[int, tuple[int, int]] = dataclasses.field(default_factory=dict)
    overhead: dict[int, float] = dataclasses.field(default_factory=dict)  # batch -> s per call
    protocol: float = float("nan")


def _scenario(name: str, overrides: dict, args: argparse.Namespace, rng: np.random.Generator,
              rows: list[Headline], topp: bool) -> None:
    problem = PathProblem(dataclasses.replace(load(name), **overrides))
    paths = _paths()
    print(f"\n== {name}: evaluate(weights (B, 16)), n = {problem.n_samples} samples, time law "
          f"{problem.time_law.name!r}; paths: {', '.join(paths)}")
    w20 = torch.as_tensor(rng.uniform(1.0, 10.0, (20, problem.dim)))
    t = time.perf_counter()
    problem.evaluate(w20)
    print(f"first evaluate in this process (batch 20, kernels loaded from the cache or compiled): "
          f"{time.perf_counter() - t:.3f} s")
    batches = sorted(set(args.batches) | set(args.fit_batches))
    weights = {b: torch.as_tensor(rng.uniform(1.0, 10.0, (b, problem.dim))) for b in batches}
    figures = {path: _Figures() for path in paths}
    header = (f"{'path':<8}{'batch':>6} {'eval/s':>9} {'ms/call':>9} {'peak MB':>8} | "
              + " ".join(f"{s:>10}" for s in STAGES))
    print(header + " | refined points per path (median, max)   (stage columns: ms per call)")
    for batch in batches:
        for path in paths:
            with _path_switch(path):
                w = weights[batch]
                total = timeit(lambda: problem.evaluate(w), min_time=args.min_time, repeats=args.repeats)
                fig = figures[path]
                fig.seconds[batch], fig.rate[batch] = total, batch / total
                if batch not in args.batches:
                    continue
                peak, _ = peak_memory(lambda: problem.evaluate(w))
                stages = stage_times(problem, w, args.min_time / 4, args.repeats)
            cols = " ".join(f"{1e3 * stages[s]:>10.3f}" for s in STAGES)
            med, most = stages["points"]
            print(f"{path:<8}{batch:>6} {batch / total:>9.0f} {1e3 * total:>9.3f} {peak / 2**20:>8.1f} | {cols} | "
                  f"{med:>6.0f} {most:>6.0f}")

    for path in paths:
        fig = figures[path]
        with _path_switch(path):
            fig.fit = fit_overhead(args.fit_batches, [fig.seconds[b] for b in args.fit_batches])
            for batch in (1, 20):
                w = weights.get(batch, torch.as_tensor(rng.uniform(1.0, 10.0, (batch, problem.dim))))
                fig.ops[batch] = count_ops(lambda: problem.evaluate(w))
            for batch in (1, 20, 1024):
                w = weights.get(batch, torch.as_tensor(rng.uniform(1.0, 10.0, (batch, problem.dim))))
                with hot_stages_stubbed(problem, w):
                    fig.overhead[batch] = timeit(lambda: problem.evaluate(w), min_time=args.min_time,
                                                 repeats=args.repeats)
            protocol = rng.uniform(1.0, 10.0, (40, 20, problem.dim))
            problem.evaluate(protocol[0])  # warm
            t = time.perf_counter()
            for it in range(40):  # the paper's protocol: 40 iterations of 20 particles, one batch each
                problem.evaluate(protocol[it])
            fig.protocol = time.perf_counter() - t

    fit_label = ", ".join(map(str, args.fit_batches))
    print(f"\n{'path':<8} {'fixed ms':>9} {'us/vector':>10} | {'ops/call b=1':>13} {'b=20':>6} {'aten b=1':>9} "
          f"{'b=20':>6} | {'rest ms b=1':>11} {'b=20':>7} {'b=1024':>7} | {'40x20 s':>8}")
    for path in paths:
        fig = figures[path]
        (top1, aten1), (top20, aten20) = fig.ops[1], fig.ops[20]
        rest = fig.overhead
        print(f"{path:<8} {1e3 * fig.fit[0]:>9.3f} {1e6 * fig.fit[1]:>10.2f} | {top1:>13d} {top20:>6d} {aten1:>9d} "
              f"{aten20:>6d} | {1e3 * rest[1]:>11.3f} {1e3 * rest[20]:>7.3f} {1e3 * rest[1024]:>7.2f} | "
              f"{fig.protocol:>8.3f}")
    print(f"(fixed + per vector: least squares over batches {fit_label}; ops: Python-level torch calls and the "
          f"aten ops they dispatch; rest: evaluate with the joint path, collisions and a topp law stubbed)")

    if args.large:
        w = torch.as_tensor(rng.uniform(1.0, 10.0, (args.large, problem.dim)))
        t = time.perf_counter()
        peak, _ = peak_memory(lambda: problem.evaluate(w))
        seconds = time.perf_counter() - t
        print(f"batch {args.large}: {args.large / seconds:.0f} eval/s, {seconds:.2f} s, peak {peak / 2**20:.1f} MB "
              f"in chunks of max_batch = {problem.max_batch} ({paths[0]} path)")
        rows.append(headline("problem", f"{name}: peak memory of evaluate, batch {args.large}", peak / 2**20, "MB",
                             at_most=512))

    specs = _headline_specs(name, topp, figures[paths[0]])
    print(f"\n{name}: headline figures, {' beside '.join(paths)} (targets on the {paths[0]} path)")
    print(f"  {'figure':<38}" + "".join(f"{path:>12}" for path in paths) + f"{'target':>12}  met")
    for label, unit, value, bound, goal in specs:
        values = [value(figures[path]) for path in paths]
        met = "" if goal is None else ("yes" if (values[0] >= goal if bound == "at_least" else values[0] <= goal)
                                       else "NO")
        target = "" if goal is None else f"{'>=' if bound == 'at_least' else '<='} {goal:g}"
        print(f"  {label + ' [' + unit + ']':<38}" + "".join(f"{v:>12.4g}" for v in values) + f"{target:>12}  {met}")
        for path, v in zip(paths, values):
            rows.append(headline("problem", f"{name}: {label} ({path})", v, unit,
                                 **({bound: goal} if path == paths[0] and goal is not None else {})))


def _headline_specs(name: str, topp: bool, fig: _Figures) -> list[tuple]:
    """The headline figures of one scenario: (label, unit, value of a path's :class:`_Figures`, "at_least" or
    "at_most", the goal or None)."""
    rate_goal = (5000 if name == "paper-free" else None) if topp else \
        25000 if name == "paper-free" else 12000 if name == "paper-obstacle" else None
    specs = []
    if 1024 in fig.rate:
        specs.append(("eval/s, batch 1024", "1/s", lambda f: f.rate[1024], "at_least", rate_goal))
    specs.append(("800 evaluations (40 x 20)", "s", lambda f: f.protocol, "at_most", None if topp else 0.1))
    if 1 in fig.seconds:
        specs.append(("per call, batch 1", "ms", lambda f: 1e3 * f.seconds[1], "at_most",
                      None if topp else BATCH1_TARGET_MS))
    specs += [
        ("fixed overhead per call", "ms", lambda f: 1e3 * f.fit[0], "at_most", None),
        ("per weight vector", "us", lambda f: 1e6 * f.fit[1], "at_most", None),
        ("outside hot stages, batch 1", "ms", lambda f: 1e3 * f.overhead[1], "at_most", OVERHEAD_TARGET_MS),
        ("outside hot stages, batch 20", "ms", lambda f: 1e3 * f.overhead[20], "at_most", None),
        ("torch calls per evaluate, batch 1", "-", lambda f: f.ops[1][0], "at_most", None),
    ]
    return specs


def run(args: argparse.Namespace) -> list[Headline]:
    """``nurbs-env bench problem``: print the tables; the headline figures beside their targets."""
    rows: list[Headline] = []
    rng = np.random.default_rng(0)
    layer = ""
    if kernels.available():
        import numba

        layer = f", numba {numba.__version__}"
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, float64, CPU{layer}; kernels "
          f"{'available' if kernels.available() else 'unavailable (numba does not import)'}, "
          f"{'on' if kernels.is_enabled() else 'off (NURBS_ENV_KERNELS=0)'}")
    overrides = {}
    for item in args.overrides:
        key, sep, value = item.partition("=")
        if not key.strip() or not sep:
            raise InputError(f"--set expects FIELD=VALUE; got {item!r}")
        try:
            check_nesting(value, f"--set {key.strip()}: the value")
        except ValueError as exc:
            raise InputError(str(exc)) from None
        try:
            overrides[key.strip()] = json.loads(value)
        except json.JSONDecodeError:
            overrides[key.strip()] = value
    for name in args.scenarios:  # every input checked before anything is measured
        try:
            dataclasses.replace(load(name), **overrides)
        except (TypeError, ValueError) as exc:
            raise InputError(f"--scenarios {name!r} with --set {overrides}: {exc}") from None
    topp = overrides.get("time_law") == "topp"
    if args.first_call and kernels.available():
        _print_first_calls(args.scenarios, overrides)
    for name in args.scenarios:
        _scenario(name, overrides, args, rng, rows, topp)
    if kernels.available():
        from .._openmp import torch_runtime_policy

        print(f"\nnumba threading layer: {kernels.threading_layer()}; torch's OpenMP wait policy: "
              f"{torch_runtime_policy()}")
    print("\n* dynamics (velocities, accelerations and RNEA torques) runs only with details=True.")
    return rows


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``nurbs-env bench problem``."""
    parser.add_argument("--scenarios", nargs="+", default=["paper-free", "paper-obstacle"])
    parser.add_argument("--batches", nargs="+", type=count, default=list(BATCHES))
    parser.add_argument("--fit-batches", nargs="+", type=count, default=list(FIT_BATCHES),
                        help="batches of the fit of time against batch size (fixed overhead, cost per vector)")
    parser.add_argument("--repeats", type=count, default=3)
    parser.add_argument("--min-time", type=seconds, default=0.1, help="seconds (at least) of each timed round")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="FIELD=VALUE",
                        help="override a scenario field, e.g. --set time_law=topp (value as JSON)")
    parser.add_argument("--large", type=count_or_zero, default=20_000,
                        help="batch of the last row, evaluated in chunks (0: skip; default 20,000)")
    parser.add_argument("--first-call", action=argparse.BooleanOptionalAction, default=True,
                        help="time the kernels' first call in fresh processes (empty and written numba cache)")
