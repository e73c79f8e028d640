"""Two checkouts' ``PathProblem.evaluate`` timed against each other in alternating blocks:
``python -m nurbs_env.benchmarks.alternating OTHER [--base BASE] [options]``.

Whole runs of ``nurbs-env bench problem`` one after the other cannot tell a few percent apart on a shared
machine: the same code gives figures up to 2x apart from one minute or one process to the next. This
command times both checkouts in one window instead:

- one worker process per checkout, both alive at once (each imports its own checkout's package, started
  from an empty folder with ``PYTHONPATH`` at the checkout);
- for each configuration (scenario, batch), timed blocks of about ``--block-seconds`` each, alternated
  between the two workers so that only one runs at a time (``--blocks`` of them per worker), in the
  order base, other, other, base, ...; the ratio of each pair of neighbouring blocks;
- the median of those ratios for the pair of processes, then the median over ``--pairs`` fresh pairs of
  processes (a process's memory layout alone moves its speed by several percent).

A ratio below 1 means OTHER is faster. The workers use only the public API (``PathProblem``,
``nurbs_env.scenarios.load``), so any earlier checkout can be compared. Both run on one torch and numba
thread (``--threads``) and evaluate the same uniform random weights (seeded) per batch.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Sequence

from .harness import machine_lines

__all__ = ["main", "run_pair"]

DEFAULT_CONFIGS = ("paper-free/1", "paper-free/20", "paper-free/1024",
                   "paper-obstacle/1", "paper-obstacle/20", "paper-obstacle/1024")

# The worker: one line "scenario batch calls" in, the seconds per evaluate call out. Public API only.
_WORKER = """
import sys, time
import numpy as np, torch
torch.set_num_threads(THREADS)
from nurbs_env.problem import PathProblem
from nurbs_env.scenarios import load
problems, weights = {}, {}
for name, batch in CONFIGS:
    if name not in problems:
        problems[name] = PathProblem(load(name))
    p = problems[name]
    weights[name, batch] = w = torch.as_tensor(np.random.default_rng(batch).uniform(1.0, 10.0, (batch, p.dim)))
    p.evaluate(w)
    p.evaluate(w)
print("ready", flush=True)
for line in sys.stdin:
    name, batch, calls = line.split()
    p, w = problems[name], weights[name, int(batch)]
    t = time.perf_counter()
    for _ in range(int(calls)):
        p.evaluate(w)
    print((time.perf_counter() - t) / int(calls), flush=True)
"""


def _checkout(path: str) -> Path:
    root = Path(path).resolve()
    if not (root / "nurbs_env" / "__init__.py").is_file():
        raise argparse.ArgumentTypeError(f"not a nurbs-env checkout (no nurbs_env/__init__.py): {path!r}")
    return root


def _config(text: str) -> tuple[str, int]:
    name, _, batch = text.partition("/")
    if not name or not batch.isdigit() or int(batch) < 1:
        raise argparse.ArgumentTypeError(f"a configuration is SCENARIO/BATCH with BATCH >= 1; got {text!r}")
    return name, int(batch)


class _Worker:
    """One checkout's worker process (see the module docstring)."""

    def __init__(self, root: Path, configs: Sequence[tuple[str, int]], threads: int, folder: str) -> None:
        code = _WORKER.replace("THREADS", str(threads)).replace("CONFIGS", repr(list(configs)))
        env = dict(os.environ, PYTHONPATH=str(root), OMP_NUM_THREADS=str(threads), NUMBA_NUM_THREADS=str(threads))
        self.root = root
        self.process = subprocess.Popen([sys.executable, "-c", code], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                        text=True, env=env, cwd=folder)
        if self.process.stdout.readline().strip() != "ready":
            self.close()
            raise RuntimeError(f"the worker of {root} did not start (its error is above)")

    def block(self, name: str, batch: int, calls: int) -> float:
        """Seconds per ``evaluate`` call over ``calls`` calls."""
        self.process.stdin.write(f"{name} {batch} {calls}\n")
        self.process.stdin.flush()
        answer = self.process.stdout.readline()
        if not answer:
            raise RuntimeError(f"the worker of {self.root} stopped (its error is above)")
        return float(answer)

    def close(self) -> None:
        if self.process.stdin:
            self.process.stdin.close()
        self.process.wait()


def run_pair(base: Path, other: Path, configs: Sequence[tuple[str, int]], *, blocks: int, block_seconds: float,
             threads: int = 1) -> dict[str, float]:
    """One pair of fresh worker processes: per configuration ``"scenario/batch"``, the median over ``blocks``
    alternations of the time ratio other / base of neighbouring blocks."""
    with tempfile.TemporaryDirectory() as folder:
        workers = [_Worker(base, configs, threads, folder), _Worker(other, configs, threads, folder)]
        try:
            ratios = {}
            for name, batch in configs:
                calls = max(1, int(block_seconds / workers[0].block(name, batch, 1)))
                pairs = []
                for i in range(blocks):
                    order = (0, 1) if i % 2 == 0 else (1, 0)
                    seconds = {k: workers[k].block(name, batch, calls) for k in order}
                    pairs.append(seconds[1] / seconds[0])
                ratios[f"{name}/{batch}"] = statistics.median(pairs)
            return ratios
        finally:
            for w in workers:
                w.close()


def main(argv: Sequence[str] | None = None) -> int:
    """The command line (see the module docstring); returns the exit status."""
    parser = argparse.ArgumentParser(prog="python -m nurbs_env.benchmarks.alternating",
                                     description="Time two checkouts' PathProblem.evaluate in alternating blocks.")
    parser.add_argument("other", type=_checkout, help="the checkout to time against the base (its root folder)")
    parser.add_argument("--base", type=_checkout, default=Path(__file__).resolve().parents[2],
                        help="the reference checkout (default: this one)")
    parser.add_argument("--configs", type=_config, nargs="+", default=[_config(c) for c in DEFAULT_CONFIGS],
                        metavar="SCENARIO/BATCH", help="default: both paper scenarios at batches 1, 20 and 1024")
    parser.add_argument("--pairs", type=int, default=4, help="fresh pairs of worker processes (default 4)")
    parser.add_argument("--blocks", type=int, default=60, help="timed blocks per worker and configuration (60)")
    parser.add_argument("--block-seconds", type=float, default=0.04, help="length of a block (0.04 s)")
    parser.add_argument("--threads", type=int, default=1, help="torch and numba threads of the workers (1)")
    parser.add_argument("--json", action="store_true", help="also print each pair's ratios as a JSON line")
    args = parser.parse_args(argv)
    for option in ("pairs", "blocks", "threads"):
        if getattr(args, option) < 1:
            parser.error(f"--{option} must be >= 1; got {getattr(args, option)}")
    if not args.block_seconds > 0:
        parser.error(f"--block-seconds must be > 0; got {args.block_seconds}")
    print("\n".join(machine_lines()))
    print(f"base: {args.base}\nother: {args.other}\n{args.pairs} pairs of processes, {args.blocks} blocks of "
          f"{args.block_seconds} s per worker and configuration, {args.threads} thread(s)", flush=True)
    runs = []
    for i in range(args.pairs):
        runs.append(run_pair(args.base, args.other, args.configs, blocks=args.blocks,
                             block_seconds=args.block_seconds, threads=args.threads))
        print(f"pair {i + 1}/{args.pairs}: " + ", ".join(f"{k} {v:.3f}" for k, v in runs[-1].items()), flush=True)
        if args.json:
            print(json.dumps(runs[-1]), flush=True)
    print(f"\n{'configuration':<22}{'ratio other/base':>18}{'range over pairs':>20}")
    for key in runs[0]:
        values = sorted(r[key] for r in runs)
        print(f"{key:<22}{statistics.median(values):>18.3f}{values[0]:>12.3f} - {values[-1]:.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
