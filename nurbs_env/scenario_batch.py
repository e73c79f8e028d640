"""The path problem over a batch whose rows lie on different scenarios: ``ScenarioBatch.evaluate``.

:meth:`PathProblem.evaluate <nurbs_env.problem.PathProblem.evaluate>` evaluates B weight vectors on one
scenario. A vector env whose N sub-envs each have their own scenario (different via poses, obstacles,
knots, tracking grids, IK branches) needs row i evaluated on scenario ``scenario[i]``: looping over the
problems costs one call (and its fixed overhead) per scenario. :class:`ScenarioBatch` holds S problems
and evaluates all rows together:

* on the compiled backend (CPU float64, no gradients, ``ik.method = "analytic"``; :mod:`nurbs_env.backend`):
  in ONE pass through the stages. The per-scenario data are tables with a leading scenario axis S
  (control maps (S, 16, 112), :class:`~nurbs_env.backend.joint_tables.ScenarioTables`, obstacle tables
  (S, M, 5) padded with a count per scenario) and each kernel reads row ``scenario[b]`` of them inside its
  loop over paths, so the per-path code is the single-scenario kernels' own;
* otherwise (the torch backend: CUDA, float32, autograd, kernels off; or the iterative IK): the rows are
  grouped by scenario and each group goes through the same stages on its scenario alone (one pass per
  scenario present in the batch), the results put back in row order.

Both are the one pipeline of :mod:`nurbs_env.backend.pipeline` that ``PathProblem.evaluate`` runs, with the
backend chosen once per call (:func:`nurbs_env.backend.select`). Either way row i equals
``problems[scenario[i]].evaluate(weights[i])`` (costs to rounding, identical counts and verdicts; tested row
by row in tests/test_scenario_batch.py).

What the scenarios must share (checked, ``ValueError`` naming the scenario and the setting): the robot,
dtype and device, the number of weights (K = 7 via points: 16) and their bounds, ``n_samples``, the IK
settings, the link radius and the time law with its limits (so the cost scales and the timing are one
for the batch). What may differ: via points, tangents, obstacles (any number per scenario), knots,
tracking grids (singular via points add grid points), IK branch.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import fields
from pathlib import Path

import numpy as np
import torch
from torch import Tensor

from ._interrupts import keeps_interrupts
from .backend import Scenes, pipeline
from .backend.pipeline import NO_STAGES, StageTimes
from .problem import PathProblem, PathResult
from .scenarios.scenario import Scenario

__all__ = ["ScenarioBatch", "StageTimes"]


class ScenarioBatch:
    """S path problems evaluated together: row i of a batch on scenario ``scenario[i]``.

    Args:
        problems: S >= 1 :class:`~nurbs_env.PathProblem` objects, or anything ``PathProblem`` takes
            (Scenario, built-in name, TOML path), built with ``robot``, ``dtype``, ``device``.
        robot, dtype, device: for the problems built here (default: the KR15, float64, CPU).
        kernels: as :class:`~nurbs_env.PathProblem`'s (which backend): None follows the process-wide switch,
            False always takes the torch backend (grouped by scenario), True the compiled one where it can
            run. The problems' own ``kernels`` settings are not consulted.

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
        self._scenes = Scenes(self.problems)  # the S scenarios and the compiled backend's tables of them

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
        stages = NO_STAGES if stages is None else stages
        stages.start()
        w = self.problems[0].check_weights(weights)
        scen = self._check_scenario(scenario, w.shape[0])
        stages.mark("checks")
        backend = self._scenes.backend(self.kernels, w)
        result = pipeline.evaluate(backend, self._scenes, w, scen, details, max_batch=self.max_batch, stages=stages)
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
