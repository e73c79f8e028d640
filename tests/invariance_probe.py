"""Evaluates fixed weight vectors in many batch arrangements and prints one digest per (case, row).

Run as a script in a fresh process, under whatever CPU settings the caller put in the environment
(``ATEN_CPU_CAPABILITY``, ``MKL_CBWR``): ``python tests/invariance_probe.py [--quick] OUT.json``. Inside the
process every arrangement of a case must give each row the same bits (batch sizes 1, 7, 23, 516 and
1,100, a shuffled order, ``max_batch`` chunks, 1 and 2 threads, :class:`ScenarioBatch` rows, a study run's
stored record re-evaluated); a difference exits 1 and names the case, the arrangement and the field. The
digests written to OUT.json let the caller compare processes run under different settings.

A row's digest covers every output of ``evaluate`` for it, ``details`` included, with the fields that a
batch pads (refined path, TOPP grid) cut back to the row's own points.
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
import sys

import numpy as np
import torch

from nurbs_env import PathProblem
from nurbs_env.problem import PathResult
from nurbs_env.scenario_batch import ScenarioBatch
from nurbs_env.scenarios import load, random_scenario
from nurbs_env.scenarios.random import DIFFICULTIES

#: acceleration limits [rad/s^2] under which the ``topp`` cases run
ACCELERATIONS = (5.0, 5.0, 5.0, 10.0, 10.0, 10.0)


def scenarios() -> dict:
    """The probed scenarios: both paper ones, a random one with obstacles, each also under ``topp``."""
    from nurbs_env.robots import kr15

    count, config = DIFFICULTIES["medium"]
    obstacle_rich = random_scenario(3, kr15(), n_obstacles=count, config=config)
    base = {"paper-free": load("paper-free"), "paper-obstacle": load("paper-obstacle"), "random-3": obstacle_rich}
    out = dict(base)
    for name in ("paper-obstacle", "random-3"):
        out[f"{name}-topp"] = dataclasses.replace(base[name], time_law="topp", acceleration_limits=ACCELERATIONS)
    return out


def weights(n: int, seed: int) -> np.ndarray:
    """(n, 16) weights: uniform in [1, 10], the all-ones vector and the upper bound among them."""
    w = np.random.default_rng(seed).uniform(1.0, 10.0, (n, 16))
    w[0], w[1] = 1.0, 10.0
    return w


def _own_length(x: np.ndarray) -> np.ndarray:
    """(B,) the points of each padded row of x (B, m, ...) without the trailing copies of its last point."""
    same = (x == x[:, -1:]).reshape(x.shape[0], x.shape[1], -1).all(-1)  # (B, m)
    differing = ~same
    last = np.where(differing.any(1), x.shape[1] - 1 - np.argmax(differing[:, ::-1], 1), -1)
    return last + 2 if x.shape[1] > 1 else np.ones(x.shape[0], dtype=np.int64)


def _strip_padding(x: np.ndarray) -> np.ndarray:
    """A padded row (m, ...) without the trailing copies of its last point."""
    return x[: int(_own_length(x[None])[0])]


def row_digests(result: PathResult) -> list[str]:
    """One SHA-256 per row over the raw bytes of every batched output of the row."""
    arrays = []
    for f in dataclasses.fields(PathResult):
        value = getattr(result, f.name)
        if value is None or f.name in PathResult.SHARED:
            continue
        for key, t in (sorted(value.items()) if isinstance(value, dict) else [(f.name, value)]):
            x = np.ascontiguousarray(t.detach().cpu().numpy())
            ends = _own_length(x) if f.name in PathResult.PADDED else None
            arrays.append((key.encode(), x, ends))
    digests = []
    for i in range(len(result)):
        h = hashlib.sha256()
        for key, x, ends in arrays:
            h.update(key)
            h.update((x[i] if ends is None else x[i, : ends[i]]).tobytes())
        digests.append(h.hexdigest())
    return digests


def field_of_difference(a: PathResult, ia: int, b: PathResult, ib: int) -> str:
    """The first output whose bits differ between row ia of a and row ib of b."""
    for f in dataclasses.fields(PathResult):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if x is None or f.name in PathResult.SHARED:
            continue
        xs = x.items() if isinstance(x, dict) else [(f.name, x)]
        for key, t in xs:
            u = t[ia].numpy()
            v = (y[key] if isinstance(y, dict) else y)[ib].numpy()
            if f.name in PathResult.PADDED:
                u, v = _strip_padding(u), _strip_padding(v)
            if u.shape != v.shape or u.tobytes() != v.tobytes():
                return key
    return "?"


class Probe:
    def __init__(self) -> None:
        self.failures: list[str] = []
        self.digests: dict[str, list[str]] = {}
        self._known: dict[int, list[str]] = {}

    def _digests_of(self, result: PathResult) -> list[str]:
        if id(result) not in self._known:
            self._known = {id(result): row_digests(result)}  # one reference at a time
        return self._known[id(result)]

    def compare(self, case: str, arrangement: str, ref: PathResult, got: PathResult, rows) -> None:
        """Row rows[j] of ref against row j of got."""
        ref_d, got_d = self._digests_of(ref), row_digests(got)
        for j, i in enumerate(rows):
            if ref_d[i] != got_d[j]:
                field = field_of_difference(ref, i, got, j)
                self.failures.append(f"{case}: {arrangement}: row {i} differs in {field}")
                return

    def run_case(self, case: str, scenario, w: np.ndarray) -> None:
        problem = PathProblem(scenario)
        n = w.shape[0]
        torch.set_num_threads(2)
        ref = problem.evaluate(w, details=True)
        self.digests[case] = row_digests(ref)

        arrangements = {"batch 1": [[i] for i in range(min(n, 12))],
                        "batch 7": [list(range(s, min(s + 7, n))) for s in range(0, min(n, 21), 7)],
                        "batch 23": [list(range(23))]}
        if n >= 516:
            arrangements["batch 516"] = [list(range(516))]
        for arrangement, batches in arrangements.items():
            for rows in batches:
                self.compare(case, arrangement, ref, problem.evaluate(w[rows], details=True), rows)

        part = min(n, 300)  # the rows re-evaluated below: the first ones, computed in the big batch above
        order = np.random.default_rng(0).permutation(part)
        self.compare(case, "shuffled", ref, problem.evaluate(w[order], details=True), order)

        chunked = PathProblem(scenario, max_batch=37)
        self.compare(case, "max_batch 37", ref, chunked.evaluate(w[:part], details=True), range(part))

        torch.set_num_threads(1)
        self.compare(case, "1 thread", ref, problem.evaluate(w[:part], details=True), range(part))
        torch.set_num_threads(2)

    def run_scenario_batch(self, problems: dict, w: np.ndarray) -> None:
        """Rows of a ScenarioBatch, each on its own scenario, against the same rows in each problem alone."""
        names = list(problems)
        batch = ScenarioBatch([problems[k] for k in names])
        rows = np.arange(w.shape[0])
        which = rows % len(names)
        got = batch.evaluate(w, which)
        for s, name in enumerate(names):
            mine = np.flatnonzero(which == s)
            alone, among = problems[name].evaluate(w[mine]), _rows(got, mine)
            self.compare(f"ScenarioBatch/{name}", "rows among other scenarios", alone, among, range(len(mine)))
            self.digests[f"ScenarioBatch/{name}"] = row_digests(among)

    def run_study_record(self, scenario_name: str) -> None:
        """A short study run on its own problem, its stored best weights re-evaluated alone."""
        from nurbs_env.study.runs import RunSpec, build_problem, execute_run

        spec = RunSpec(label="pso-w", optimizer="pso-w", scenario=scenario_name, seed=1, budget=60, popsize=20,
                       iterations=3, scenario_overrides={"n_samples": 30})
        record, _ = execute_run(spec)
        problem = build_problem(scenario_name, {"n_samples": 30})
        again = problem.evaluate(np.array([record["best_weights"]]))
        if float(again.fitness[0]) != record["best_fitness"]:
            self.failures.append(f"study record {scenario_name}: best_fitness {record['best_fitness']!r} "
                                 f"re-evaluated as {float(again.fitness[0])!r}")
        self.digests[f"study/{scenario_name}"] = [float(record["best_fitness"]).hex()]


def _rows(result: PathResult, rows) -> PathResult:
    index = torch.as_tensor(np.asarray(rows))
    out = {}
    for f in dataclasses.fields(PathResult):
        v = getattr(result, f.name)
        if v is None or f.name in PathResult.SHARED:
            out[f.name] = v
        elif isinstance(v, dict):
            out[f.name] = {k: t[index] for k, t in v.items()}
        else:
            out[f.name] = v[index]
    return PathResult(**out)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out", help="JSON file for the digests")
    parser.add_argument("--quick", action="store_true", help="60 rows per case (no batch 516 or 1,100)")
    args = parser.parse_args(argv)
    torch.set_default_dtype(torch.float64)

    probe = Probe()
    cases = scenarios()
    sizes = {"paper-obstacle": 1100, "paper-free": 520, "random-3": 520}
    for case, scenario in cases.items():
        n = 60 if args.quick else sizes.get(case, 120)
        probe.run_case(case, scenario, weights(n, seed=len(case)))
    problems = {k: PathProblem(v) for k, v in cases.items() if not k.endswith("-topp")}
    probe.run_scenario_batch(problems, weights(90, seed=5))
    probe.run_study_record("paper-obstacle")

    with open(args.out, "w") as fh:
        json.dump({"failures": probe.failures, "digests": probe.digests}, fh)
    for failure in probe.failures:
        print(failure, file=sys.stderr)
    return 1 if probe.failures else 0


if __name__ == "__main__":
    sys.exit(main())
