"""The path problem over a batch whose rows lie on different scenarios: ``ScenarioBatch.evaluate``.

:meth:`PathProblem.evaluate <nurbs_env.problem.PathProblem.evaluate>` evaluates B weight vectors on one
scenario. A vector env whose N sub-envs each have their own scenario (different via poses, obstacles,
knots, tracking grids, IK branches) needs row i evaluated on scenario ``scenario[i]``: looping over the
problems costs one call (and its fixed overhead) per scenario. :class:`ScenarioBatch` holds S problems
and evaluates all rows together:

* on the compiled CPU kernels (float64, no gradients, ``ik.method = "analytic"``; :mod:`nurbs_env.kernels`):
  in ONE pass through the stages. The per-scenario data are tables with a leading scenario axis S
  (control maps (S, 16, 112), :class:`~nurbs_env.joint_path.ScenarioTables`, obstacle tables (S, M, 5)
  padded with a count per scenario) and each kernel reads row ``scenario[b]`` of them inside its loop
  over paths, so the per-path code is the single-scenario kernels' own;
* otherwise (CUDA, float32, autograd, the iterative IK, kernels off): the rows are grouped by scenario
  and each group goes through its problem's own ``evaluate`` (one torch call per scenario present in the
  batch), the results put back in row order.

Either way row i equals ``problems[scenario[i]].evaluate(weights[i])`` (costs to rounding, identical
counts and verdicts; tested row by row in tests/test_scenario_batch.py).

What the scenarios must share (checked, ``ValueError`` naming the scenario and the setting): the robot,
dtype and device, the number of weights (K = 7 via points: 16) and their bounds, ``n_samples``, the IK
settings, the link radius and the time law with its limits (so the cost scales and the timing are one
for the batch). What may differ: via points, tangents, obstacles (any number per scenario), knots,
tracking grids (singular via points add grid points), IK branch.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import fields
from pathlib import Path

import numpy as np
import torch
from torch import Tensor

from . import kernels as _kernels
from ._interrupts import keeps_interrupts
from .collision import CurveTables, ObstacleTables, compiled_collisions
from .joint_path import ScenarioTables, tabled_joint_path
from .nurbs import DEGREE
from .problem import PathProblem, PathResult, compiled_control_points
from .scenarios.scenario import Scenario

__all__ = ["ScenarioBatch", "StageTimes"]


class StageTimes:
    """Seconds per stage of the :meth:`ScenarioBatch.evaluate` calls it is passed to, summed over the calls.

    Args:
        clock: the clock read between the stages (default ``time.perf_counter``; ``time.process_time`` for
            the CPU time of all threads).

    Attributes:
        seconds: dict stage -> seconds, in the order the stages first ran: ``"checks"`` (the weights and
            the scenario indices), then on the kernels' path ``"curve"`` (the control points), ``"joint path"``
            (the tracking kernel and the iterative IK of the samples it leaves, :func:`~nurbs_env.joint_path.
            tabled_joint_path`), ``"time law"``, ``"collisions"``, ``"costs"`` and ``"result"`` (or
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


_NO_STAGES = _NoStages()


class ScenarioBatch:
    """S path problems evaluated together: row i of a batch on scenario ``scenario[i]``.

    Args:
        problems: S >= 1 :class:`~nurbs_env.PathProblem` objects, or anything ``PathProblem`` takes
            (Scenario, built-in name, TOML path), built with ``robot``, ``dtype``, ``device``.
        robot, dtype, device: for the problems built here (default: the KR15, float64, CPU).
        kernels: as :class:`~nurbs_env.PathProblem`'s: None follows the process-wide switch, False always
            takes the grouped torch path, True switches the kernels on for this batch's calls. The
            problems' own ``kernels`` settings are not consulted.

    Attributes:
        problems: the S problems (a tuple), in table order. dim (16), bounds ((16,), (16,)) numpy,
        n_samples, max_batch: those of the first problem (shared by all).
    """

    def __init__(self, problems: Sequence, *, robot=None, dtype: torch.dtype = torch.float64,
                 device: str | torch.device = "cpu", kernels: bool | None = None) -> None:
        if isinstance(problems, (str, Path, Scenario, PathProblem)) or not isinstance(problems, Sequence):
            raise ValueError(f"problems must be a sequence of PathProblems or scenarios; got {type(problems).__name__}")
        if len(problems) == 0:
            raise ValueError("problems must hold at least one problem or scenario; got none")
        if kernels is not None and not isinstance(kernels, bool):
            raise ValueError(f"kernels must be None, True or False; got {kernels!r}")
        self.kernels = kernels
        built = []
        for p in problems:
            if not isinstance(p, PathProblem):
                if robot is None:
                    from .robots import kr15

                    robot = kr15()
                p = PathProblem(p, robot=robot, dtype=dtype, device=device)
            built.append(p)
        self.problems: tuple[PathProblem, ...] = tuple(built)
        self._check_shared()
        self._tables: dict | None = None

    def __len__(self) -> int:
        return len(self.problems)

    @property
    def dim(self) -> int:
        return self.problems[0].dim

    @property
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return self.problems[0].bounds

    @property
    def n_samples(self) -> int:
        return self.problems[0].n_samples

    @property
    def max_batch(self) -> int:
        return self.problems[0].max_batch

    def fitness_bounds(self) -> np.ndarray:
        """(S,) float64 ``PathProblem.fitness_bound()`` of each scenario."""
        return np.array([p.fitness_bound() for p in self.problems], dtype=np.float64)

    # ------------------------------------------------------------------ evaluation

    @keeps_interrupts
    def evaluate(self, weights, scenario, details: bool = False, *, stages: StageTimes | None = None) -> PathResult:
        """:meth:`PathProblem.evaluate` of each row on its own scenario, all rows in one call.

        Args:
            weights: (B, 16) NURBS weights inside ``bounds`` (torch tensor or numpy array; checked as
                ``PathProblem.evaluate`` checks them).
            scenario: (B,) integers in [0, S): the problem of each row (tensor, array or list).
            details: as in ``PathProblem.evaluate``; ``knots`` is then (B, 21), each row's own (the
                sample parameters ``u`` (n,) are shared).
            stages: a :class:`StageTimes` that the call adds its seconds to, stage by stage (what
                ``nurbs-env bench env --stages`` prints); the results are the same with or without it.

        Returns:
            :class:`~nurbs_env.PathResult` of B rows; row i equals
            ``problems[scenario[i]].evaluate(weights[i])``.

        Raises:
            ValueError: bad weights (:func:`nurbs_env.validation.check_weights`), or ``scenario`` not of
                shape (B,), not integers, or outside [0, S).
        """
        stages = _NO_STAGES if stages is None else stages
        stages.start()
        w = self.problems[0].check_weights(weights)
        scen = self._check_scenario(scenario, w.shape[0])
        stages.mark("checks")
        if self.kernels is not None:
            with _kernels.enabled(self.kernels):
                result = self._evaluate_chunks(w, scen, details, stages)
        else:
            result = self._evaluate_chunks(w, scen, details, stages)
        self.problems[0].check_costs(result)  # the time law (and so what may be inf) is the batch's, shared
        return result

    __call__ = evaluate

    def _check_scenario(self, scenario, B: int) -> Tensor:
        S = len(self.problems)
        if isinstance(scenario, Tensor):
            ok_dtype = not scenario.is_floating_point() and not scenario.is_complex() and scenario.dtype != torch.bool
            values = scenario.detach().cpu()
        else:
            arr = np.asarray(scenario)
            ok_dtype = arr.dtype.kind in "iu"
            values = torch.from_numpy(arr.astype(np.int64)) if ok_dtype else None
        if not ok_dtype:
            raise ValueError(f"scenario must be integers (the problem index of each row) of shape ({B},); got "
                             f"{getattr(scenario, 'dtype', type(scenario).__name__)}")
        if tuple(values.shape) != (B,):
            raise ValueError(f"scenario must have shape (B,) = ({B},), one problem index per weight vector; got "
                             f"shape {tuple(values.shape)}")
        values = values.to(torch.int64)
        if B and (int(values.min()) < 0 or int(values.max()) >= S):
            raise ValueError(f"scenario must lie in [0, {S}) (the {S} problems of the batch); got values from "
                             f"{int(values.min())} to {int(values.max())}")
        return values

    def _evaluate_chunks(self, w: Tensor, scen: Tensor, details: bool, stages: StageTimes) -> PathResult:
        size = self.max_batch
        if w.shape[0] <= size:
            return self._evaluate(w, scen, details, stages)
        return PathResult.concatenate([self._evaluate(a, b, details, stages)
                                       for a, b in zip(w.split(size), scen.split(size))])

    def _evaluate(self, w: Tensor, scen: Tensor, details: bool, stages: StageTimes) -> PathResult:
        analytic = self.problems[0].ik.method == "analytic"
        if analytic and _kernels.use_kernels(w, self.problems[0].via_joints):
            return self._evaluate_tables(w, scen, details, stages)
        result = self._evaluate_groups(w, scen, details)
        stages.mark("grouped torch path")
        return result

    def _evaluate_tables(self, w: Tensor, scen: Tensor, details: bool, stages: StageTimes) -> PathResult:
        """One pass of the stages over all rows, the kernels reading each row's scenario from the tables."""
        t = self._scenario_tables()
        first = self.problems[0]
        ik = first.ik
        B, m = w.shape
        rows = scen.numpy()
        control_points = compiled_control_points(w, t["maps"], rows)  # (B, 16, 7), each row as PathProblem.curve
        stages.mark("curve")
        jp, poses = tabled_joint_path(first.robot, control_points, w, DEGREE, t["joint_path"], rows,
                                      max_iterations=ik.max_iterations, pos_tol=ik.pos_tol, rot_tol=ik.rot_tol,
                                      damping=ik.damping)
        stages.mark("joint path")
        stages.count("IK fallback samples", jp.iterations)
        timing = first.timing(jp)  # the time law is the batch's (checked shared)
        stages.mark("time law")
        refined = jp.refined
        collisions, clearance, motion = compiled_collisions(
            t["obstacles"], refined.joints, refined.sample_index, scenario=scen, u=refined.u, count=refined.count,
            curves=t["curves"], control_points=control_points, weights=w)
        stages.mark("collisions")
        if stages is not _NO_STAGES:
            hit = collisions > 0
            stages.add({"rows": B, "rows with obstacles": int((t["obstacles"].counts[rows] > 0).sum()),
                        "colliding rows": int(hit.sum()), "depth of colliding rows": float(-clearance[hit].sum()),
                        "refined points": int(refined.count.sum()),
                        "configurations checked": int(motion.configurations.sum())})
        terms, total, fitness, feasible = first._costs(jp, timing, collisions)  # cost scales shared
        stages.mark("costs")
        out = dict(weights=w, fitness=fitness, cost=total, terms=terms,
                   collisions=collisions, clearance=clearance, ik_converged=feasible)
        if details:
            out.update(first._details(jp, poses, timing, control_points))
            out["knots"] = t["knots"][scen]
        result = PathResult(**out)
        stages.mark("details" if details else "result")
        return result

    def _evaluate_groups(self, w: Tensor, scen: Tensor, details: bool) -> PathResult:
        """The torch path: the rows of each scenario present in one ``evaluate`` of its problem, put back
        in row order (one call per distinct scenario: the torch stages take one scenario's data)."""
        order = torch.argsort(scen, stable=True)
        present, counts = torch.unique_consecutive(scen[order], return_counts=True)
        groups = order.split(counts.tolist())
        parts = [self.problems[s]._evaluate_chunks(w[rows.to(w.device)], details)
                 for s, rows in zip(present.tolist(), groups)]  # one call per scenario present
        joined = PathResult.concatenate(parts)
        inverse = torch.empty_like(order)
        inverse[order] = torch.arange(order.shape[0])
        inverse = inverse.to(w.device)

        def back(name: str, value):
            if value is None or name == "u":
                return value
            if name == "knots":
                return torch.stack([p._nurbs.knots for p in self.problems])[scen.to(w.device)]
            if isinstance(value, dict):
                return {k: v[inverse] for k, v in value.items()}
            return value[inverse]

        return PathResult(**{f.name: back(f.name, getattr(joined, f.name)) for f in fields(PathResult)})

    # ------------------------------------------------------------------ tables

    def _scenario_tables(self) -> dict:
        """The kernels' tables of the S scenarios (built once)."""
        if self._tables is None:
            ps = self.problems
            self._tables = dict(
                maps=np.ascontiguousarray(torch.stack([p._nurbs.control_map for p in ps]).numpy()),  # (S, m, m D)
                knots=torch.stack([p._nurbs.knots for p in ps]),  # (S, m + p + 1)
                joint_path=ScenarioTables.stack([p._nurbs.knots for p in ps], [p._grid for p in ps],
                                                [p.u_via for p in ps], [p.via_joints for p in ps],
                                                [p._branch for p in ps]),
                obstacles=ObstacleTables.build([p.collision_model for p in ps]),
                curves=CurveTables.build(ps[0].robot, [p._nurbs.knots for p in ps], DEGREE, [p.u_via for p in ps],
                                         [p.via_joints for p in ps], [p._branch for p in ps]),
            )
        return self._tables

    def _check_shared(self) -> None:
        """``ValueError`` naming the first problem whose shared settings differ from problem 0's."""
        first = self.problems[0]

        def same(a, b) -> bool:
            if isinstance(a, Tensor) or isinstance(b, Tensor):
                return (isinstance(a, Tensor) and isinstance(b, Tensor) and a.shape == b.shape
                        and bool(torch.equal(a.cpu(), b.cpu())))
            if isinstance(a, tuple) and isinstance(b, tuple):
                return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b))
            if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
                return np.array_equal(a, b)
            return a == b

        def settings(p: PathProblem) -> dict:
            law = p.time_law
            return {
                "dtype": p.dtype, "device": p.device, "dim": p.dim, "n_samples": p.n_samples,
                "weight bounds": tuple(p.bounds), "sample parameters u": p._nurbs.u, "ik settings": p.ik,
                "link_radius": float(p.scenario.link_radius),
                "robot": (p.robot.joint_rotations, p.robot.joint_translations, p.robot.joint_limits, p.robot.flange),
                "collision tolerance/graze": (p.collision_model.tolerance, p.collision_model.graze),
                "time law": tuple(getattr(law, f.name) for f in fields(law) if f.name != "robot"),
            }

        want = settings(first)
        for i, p in enumerate(self.problems[1:], start=1):
            for key, value in settings(p).items():
                if not same(value, want[key]):
                    raise ValueError(f"problems[{i}] ({p.scenario.name!r}) differs from problems[0] "
                                     f"({first.scenario.name!r}) in its {key}: a ScenarioBatch's scenarios must "
                                     "share it (see nurbs_env.scenario_batch)")
