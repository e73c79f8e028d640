"""The evaluation as one pipeline of a backend's stages, for one scenario or rows on several: :func:`evaluate`.

:meth:`PathProblem.evaluate <nurbs_env.problem.PathProblem.evaluate>` (one scenario, ``rows`` None) and
:meth:`ScenarioBatch.evaluate <nurbs_env.scenario_batch.ScenarioBatch.evaluate>` (row b on scenario ``rows[b]``)
both run :func:`evaluate` with the backend they selected (:func:`nurbs_env.backend.select`): the stages in order,
chunk by chunk. A backend whose stages take one scenario per pass (:meth:`Backend.per_row_scenarios
<nurbs_env.backend.Backend.per_row_scenarios>` False: the torch backend, and the compiled one with the iterative
IK) gets the rows of each scenario present as one pass, the results put back in row order.

:class:`PathResult` is what comes out; :class:`StageTimes` times the stages.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, fields

import numpy as np
import torch
from torch import Tensor

__all__ = ["PathResult", "StageTimes", "evaluate"]


@dataclass(frozen=True)
class PathResult:
    """What :meth:`PathProblem.evaluate` returns for B weight vectors (batch first).

    Always: weights (B, 16); fitness (B,) = 1 / (1 + cost); cost (B,) = sum of ``terms``;
    terms: dict of (B,) tensors keyed by :data:`nurbs_env.cost.TERMS` (``time`` [s], ``joint_distance``
    [rad], ... : units and meanings in ``cost.TERM_TABLE``); collisions (B,) int64 samples in collision; clearance (B,)
    minimum signed distance of the arm to the obstacles [m] (inf without obstacles, < 0 inside);
    ik_converged (B,) bool: the IK succeeded at every sample with a continuous joint path inside the
    joint ranges (f_s = 0).

    With ``details=True`` (else None): u (n,), knots (21,), control_points (B, 16, 7), poses (B, n, 7)
    xyz [m] + unit quaternion (w, x, y, z), joints (B, n, 6) [rad], times (B, n) [s] from 0 to f_t,
    joint_velocities (B, n, 6) [rad/s], joint_accelerations (B, n, 6) [rad/s^2], torques (B, n, 6) [N m]
    (all at the n samples); and the refined joint path that the cost terms are summed over
    (:mod:`nurbs_env.joint_path`): refined_u (B, m), refined_joints (B, m, 6) [rad], refined_times (B, m)
    [s], refined_count (B,) points per row (rows are padded with their last point), refined_sample_index
    (B, n) where each sample sits in those rows.
    Times, velocities, accelerations and torques follow the scenario's time law. Under
    ``time_law = "speed"`` velocities and accelerations are finite differences over the refined
    path's times; under ``"topp"`` they are the derivatives of the time-optimal parametrisation
    (:mod:`nurbs_env.time_law`), which also fills trajectory_times (B, G) [s], trajectory_joints
    (B, G, 6) [rad], trajectory_velocities (B, G, 6) [rad/s], trajectory_accelerations (B, G, 6)
    [rad/s^2] and trajectory_torques (B, G, 6) [N m]: the same trajectory on its TOPP-RA grid (G
    points, stops included; accelerations those of the stage that starts at each point). None under
    ``"speed"``.
    """

    weights: Tensor
    fitness: Tensor
    cost: Tensor
    terms: dict[str, Tensor]
    collisions: Tensor
    clearance: Tensor
    ik_converged: Tensor
    u: Tensor | None = None
    knots: Tensor | None = None
    control_points: Tensor | None = None
    poses: Tensor | None = None
    joints: Tensor | None = None
    times: Tensor | None = None
    joint_velocities: Tensor | None = None
    joint_accelerations: Tensor | None = None
    torques: Tensor | None = None
    refined_u: Tensor | None = None
    refined_joints: Tensor | None = None
    refined_times: Tensor | None = None
    refined_count: Tensor | None = None
    refined_sample_index: Tensor | None = None
    trajectory_times: Tensor | None = None
    trajectory_joints: Tensor | None = None
    trajectory_velocities: Tensor | None = None
    trajectory_accelerations: Tensor | None = None
    trajectory_torques: Tensor | None = None

    def __len__(self) -> int:
        return self.fitness.shape[0]

    #: fields shared by every row (not batched): the parameters and the knot vector
    SHARED = ("u", "knots")
    #: fields whose rows are padded with their last point to the batch's widest row (dim 1)
    PADDED = ("refined_u", "refined_joints", "refined_times", "trajectory_times", "trajectory_joints",
              "trajectory_velocities", "trajectory_accelerations", "trajectory_torques")

    @classmethod
    def concatenate(cls, parts: list[PathResult]) -> PathResult:
        """The results of consecutive batches as one result (rows in order; ``u``, ``knots`` of the
        first; the refined rows padded with their last point to the widest part)."""
        if not parts:
            raise ValueError("parts must hold at least one PathResult; got none")

        def pad(x: Tensor, m: int) -> Tensor:
            return torch.cat([x, x[:, -1:].expand(-1, m - x.shape[1], *x.shape[2:])], 1)

        def join(name: str, values: list):
            if values[0] is None or name in cls.SHARED:
                return values[0]
            if isinstance(values[0], dict):
                return {k: torch.cat([v[k] for v in values]) for k in values[0]}
            if name in cls.PADDED:
                m = max(v.shape[1] for v in values)
                values = [pad(v, m) for v in values]
            return torch.cat(values)

        return cls(**{f.name: join(f.name, [getattr(p, f.name) for p in parts]) for f in fields(cls)})


class StageTimes:
    """Seconds per stage of the :meth:`ScenarioBatch.evaluate <nurbs_env.scenario_batch.ScenarioBatch.evaluate>` calls it is passed to, summed over the calls.

    Args:
        clock: the clock read between the stages (default ``time.perf_counter``; ``time.process_time`` for
            the CPU time of all threads).

    Attributes:
        seconds: dict stage -> seconds, in the order the stages first ran: ``"checks"`` (the weights and
            the scenario indices), then on the kernels' path ``"curve"`` (the control points), ``"joint path"``
            (the tracking kernel and the iterative IK of the samples it leaves,
            :func:`~nurbs_env.backend.joint_tables.tabled_joint_path`), ``"time law"``, ``"collisions"``, ``"costs"`` and ``"result"`` (or
            ``"details"``); on the grouped torch path ``"grouped torch path"``.
        counts: dict name -> total: ``"IK fallback samples"``, the samples the tracking kernel left to the
            iterative IK (those with iterations > 0).
        totals: dict name -> sum over the calls of the collision stage's work (kernels' path): ``"rows"``,
            ``"rows with obstacles"``, ``"colliding rows"``, ``"depth of colliding rows"`` [m] (the sum of their
            -clearance), ``"refined points"`` (before the padding) and ``"configurations checked"`` (those points
            plus the ones the certificates' bisection and the curve refinement inserted).
        calls: the calls timed.
    """

    def __init__(self, clock=time.perf_counter) -> None:
        self.clock = clock
        self.seconds: dict[str, float] = {}
        self.counts: dict[str, int] = {}
        self.totals: dict[str, float] = {}
        self.calls = 0
        self._last = 0.0

    def start(self) -> None:
        self.calls += 1
        self._last = self.clock()

    def mark(self, stage: str) -> None:
        now = self.clock()
        self.seconds[stage] = self.seconds.get(stage, 0.0) + now - self._last
        self._last = now

    def count(self, name: str, values: Tensor) -> None:
        """Add the number of non-zero ``values`` to ``counts[name]`` (not timed)."""
        self.counts[name] = self.counts.get(name, 0) + int(torch.count_nonzero(values))
        self._last = self.clock()

    def add(self, values: dict[str, float]) -> None:
        """Add each of ``values`` (name -> number) to ``totals[name]`` (not timed)."""
        for name, value in values.items():
            self.totals[name] = self.totals.get(name, 0.0) + float(value)
        self._last = self.clock()


class _NoStages(StageTimes):
    """The default: nothing timed."""

    def start(self) -> None:
        pass

    def mark(self, stage: str) -> None:
        pass

    def count(self, name: str, values: Tensor) -> None:
        pass

    def add(self, values: dict[str, float]) -> None:
        pass


NO_STAGES = _NoStages()


def evaluate(backend, scenes, weights: Tensor, rows: Tensor | None, details: bool, *, max_batch: int,
             stages: StageTimes = NO_STAGES) -> PathResult:
    """The stages of ``backend`` over checked weights (B, 16), in chunks of at most ``max_batch`` rows.

    Args:
        backend: a :class:`~nurbs_env.backend.Backend`. scenes: the :class:`~nurbs_env.backend.Scenes` read.
        rows: (B,) int64 CPU tensor, each row's scenario in ``scenes``; None: the one scenario of ``scenes`` (then
            ``knots`` of the details is (21,), else (B, 21), each row's own).
        details: as :meth:`PathProblem.evaluate <nurbs_env.problem.PathProblem.evaluate>`'s.
        stages: the :class:`StageTimes` the call adds its seconds to (nothing timed by default).

    Returns:
        :class:`PathResult` of B rows (row b that of its scenario's problem alone).
    """
    if weights.shape[0] <= max_batch:
        return _chunk(backend, scenes, weights, rows, details, stages)
    chunks = weights.split(max_batch)
    parts = [_chunk(backend, scenes, w, r, details, stages)
             for w, r in zip(chunks, [None] * len(chunks) if rows is None else rows.split(max_batch))]
    return PathResult.concatenate(parts)


def _chunk(backend, scenes, w: Tensor, rows: Tensor | None, details: bool, stages: StageTimes) -> PathResult:
    """One pass of the stages (or one per scenario present, see the module docstring)."""
    if rows is not None and not backend.per_row_scenarios(scenes):
        result = _grouped(backend, scenes, w, rows, details)
        stages.mark("grouped torch path")
        return result
    index = None if rows is None else np.ascontiguousarray(rows.numpy())  # (B,) int64 for the kernels' tables
    control_points = backend.curve(scenes, w, index)  # (B, 16, 7)
    stages.mark("curve")
    jp, poses = backend.joint_path(scenes, w, control_points, index)
    stages.mark("joint path")
    stages.count("IK fallback samples", jp.iterations)
    timing = backend.timing(scenes, jp)  # the time law is the scenes' (shared)
    stages.mark("time law")
    collisions, clearance, motion = backend.collisions(scenes, jp, w, control_points, index)
    stages.mark("collisions")
    if stages is not NO_STAGES and motion is not None:
        refined, hit = jp.refined, collisions > 0
        counts = np.array([p.collision_model.obstacles.shape[0] for p in scenes.problems])
        stages.add({"rows": w.shape[0], "rows with obstacles": int((counts[index if index is not None else 0] > 0).sum()),
                    "colliding rows": int(hit.sum()), "depth of colliding rows": float(-clearance[hit].sum()),
                    "refined points": int(refined.count.sum()),
                    "configurations checked": int(motion.configurations.sum())})
    terms, total, fitness, feasible = backend.cost_terms(scenes, jp, timing, collisions)  # cost scales shared
    stages.mark("costs")
    out = dict(weights=w, fitness=fitness, cost=total, terms=terms,
               collisions=collisions, clearance=clearance, ik_converged=feasible)
    if details:
        out.update(backend.details(scenes, jp, poses, timing, control_points, index))
        if rows is not None:
            out["knots"] = _knots(scenes)[rows.to(w.device)]
    result = PathResult(**out)
    stages.mark("details" if details else "result")
    return result


def _knots(scenes) -> Tensor:
    """(S, m + p + 1) the scenarios' knot vectors."""
    return scenes.tables("knots", lambda problems: torch.stack([p.nurbs.knots for p in problems]))


def _grouped(backend, scenes, w: Tensor, rows: Tensor, details: bool) -> PathResult:
    """The rows of each scenario present as one pass on that scenario alone, put back in row order."""
    order = torch.argsort(rows, stable=True)
    present, counts = torch.unique_consecutive(rows[order], return_counts=True)
    groups = order.split(counts.tolist())
    parts = [_chunk(backend, scenes.single(s), w[group.to(w.device)], None, details, NO_STAGES)
             for s, group in zip(present.tolist(), groups)]  # one pass per scenario present
    joined = PathResult.concatenate(parts)
    inverse = torch.empty_like(order)
    inverse[order] = torch.arange(order.shape[0])
    inverse = inverse.to(w.device)

    def back(name: str, value):
        if value is None or name == "u":
            return value
        if name == "knots":
            return _knots(scenes)[rows.to(w.device)]
        if isinstance(value, dict):
            return {k: v[inverse] for k, v in value.items()}
        return value[inverse]

    return PathResult(**{f.name: back(f.name, getattr(joined, f.name)) for f in fields(PathResult)})
