"""Throughput of the closed-form IK: poses/s of ik_candidates and nearest_solution.

    python examples/bench_analytic_ik.py [--threads 2] [--dtype float64] [--batches 2000 100000]

Poses are FK images of random joints within KUKA-like limits; after one warm-up call each figure
is given for the best and the median wall time of several timed calls (the best is the one to
trust on a machine that other jobs share) and, as "cpu", for the process CPU time per call (with
one thread the work itself, whatever the load; with several it also counts threads that wait).
"""

from __future__ import annotations

import argparse
import math
import statistics
import time

import torch

from nurbs_env.robots.analytic_ik import ik_candidates, nearest_solution
from nurbs_env.robots.kr15 import MDH_TABLE

LIMITS_DEG = ((-185.0, -155.0, -130.0, -350.0, -130.0, -350.0), (185.0, 35.0, 154.0, 350.0, 130.0, 350.0))


def fk(q: torch.Tensor) -> torch.Tensor:
    """(B, 6) -> (B, 4, 4), the MDH product (only to make benchmark inputs)."""
    out = torch.eye(4, dtype=q.dtype).expand(q.shape[0], 4, 4)
    for j, (alpha, a, d) in enumerate(MDH_TABLE):
        c, s = torch.cos(q[:, j]), torch.sin(q[:, j])
        ca, sa = math.cos(alpha), math.sin(alpha)
        t = torch.zeros(q.shape[0], 4, 4, dtype=q.dtype)
        t[:, 0, 0], t[:, 0, 1], t[:, 0, 3] = c, -s, a
        t[:, 1, 0], t[:, 1, 1], t[:, 1, 2], t[:, 1, 3] = s * ca, c * ca, -sa, -sa * d
        t[:, 2, 0], t[:, 2, 1], t[:, 2, 2], t[:, 2, 3] = s * sa, c * sa, ca, ca * d
        t[:, 3, 3] = 1.0
        out = out @ t
    return out


def timed(fn, repeats: int) -> tuple[float, float, float]:
    """(best, median wall time, mean process CPU time) [s] of ``repeats`` calls after a warm-up call."""
    fn()
    times = []
    c0 = time.process_time()
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times), statistics.median(times), (time.process_time() - c0) / repeats


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--dtype", choices=("float64", "float32"), default="float64")
    parser.add_argument("--batches", type=int, nargs="+", default=[2000, 100000])
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    dtype = getattr(torch, args.dtype)
    gen = torch.Generator().manual_seed(0)
    limits = torch.tensor(LIMITS_DEG, dtype=dtype).deg2rad()
    print(f"torch {torch.__version__}, {args.threads} threads, {args.dtype}")
    print(f"{'':>8} {'ik_candidates [poses/s]':>38} {'nearest_solution [poses/s]':>39}")
    print(f"{'batch':>8}" + f" {'best':>12} {'median':>12} {'cpu':>12}" * 2)
    for batch in args.batches:
        q = limits[0] + (limits[1] - limits[0]) * torch.rand(batch, 6, generator=gen, dtype=dtype)
        pose = fk(q)
        q_ref = q + 0.01 * torch.randn(batch, 6, generator=gen, dtype=dtype)
        repeats = max(5, min(100, 1_000_000 // batch))
        cand = timed(lambda: ik_candidates(pose, MDH_TABLE, q_ref), repeats)
        near = timed(lambda: nearest_solution(pose, q_ref, MDH_TABLE, limits), repeats)
        print(f"{batch:>8}" + "".join(f" {batch / t:>12,.0f}" for t in (*cand, *near)))


if __name__ == "__main__":
    main()
