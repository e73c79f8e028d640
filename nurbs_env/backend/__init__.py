"""The stages of one evaluation, implemented twice, and the one place where an evaluation picks between them.

:meth:`PathProblem.evaluate <nurbs_env.problem.PathProblem.evaluate>` runs the stages of :class:`Backend` in order
(:mod:`nurbs_env.backend.pipeline`): curve (the control points) -> joint path (the continuous IK solution, refined)
-> timing (the scenario's time law) -> collisions -> cost terms (their sum and the fitness) -> details. Two
implementations:

- ``"torch"`` (:mod:`nurbs_env.backend.reference`): the reference, torch code only, on any device and dtype, with
  autograd. Its stages take one scenario; a batch whose rows lie on several scenarios is evaluated one scenario at
  a time.
- ``"compiled"`` (:mod:`nurbs_env.backend.compiled`): numba kernels (:mod:`nurbs_env.kernels`) on the CPU in
  float64, one compiled loop per path, parallel over the batch; the same results (counts and verdicts identical,
  joints to 1e-12 rad, the time law to 1e-13..1e-9). Its stages read each row's scenario from tables with a leading
  scenario axis, so one pass evaluates rows of different scenarios.

Which one runs is decided by :func:`select` alone, called only by :meth:`Scenes.backend` (a test counts the call
sites): the compiled backend where the kernels are switched on (the problem's ``kernels`` argument, else
``NURBS_ENV_KERNELS`` and :func:`nurbs_env.kernels.enabled`), numba imports and every input tensor is float64 on
the CPU without gradients (:func:`nurbs_env.kernels.use_kernels`); the torch backend otherwise. The torch modules
(:mod:`nurbs_env.joint_path`, :mod:`nurbs_env.collision`, :mod:`nurbs_env.time_law`, :mod:`nurbs_env.cost`) never
run a kernel.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

from torch import Tensor

from .. import kernels as _kernels

__all__ = ["BACKENDS", "Backend", "Scenes", "get", "select"]

#: The backends by name, in the order of preference.
BACKENDS = ("compiled", "torch")


class Backend(Protocol):
    """The stages of an evaluation over the scenarios ``scenes`` (:class:`Scenes`); ``rows`` (B,) int64 numpy is
    each batch row's scenario index, None for scenario 0 everywhere. Shapes as in ARCHITECTURE's table: weights
    (B, 16), control_points (B, 16, 7), poses (B, n, 7); a JointPath and a Timing as in
    :mod:`nurbs_env.joint_path` and :mod:`nurbs_env.time_law`.

    Attributes:
        name: ``"torch"`` or ``"compiled"`` (one of :data:`BACKENDS`).
        topp: TOPP-RA of joint paths, :func:`nurbs_env.time_law.topp`'s signature and result (the solver of the
            ``"topp"`` time law, exposed for tests and tools).
    """

    name: str
    topp: Callable

    def per_row_scenarios(self, scenes: Scenes) -> bool:
        """Whether one pass of the stages can take rows of different scenarios of ``scenes``."""

    def curve(self, scenes: Scenes, weights: Tensor, rows) -> Tensor:
        """Control points (B, 16, 7) of the rows' NURBS (Eq. 16)."""

    def joint_path(self, scenes: Scenes, weights: Tensor, control_points: Tensor, rows):
        """(JointPath, sample poses (B, n, 7)) of the rows' curves."""

    def timing(self, scenes: Scenes, jp):
        """The time law (shared by the scenes) over the refined path: a Timing, duration f_t (B,) [s]."""

    def collisions(self, scenes: Scenes, jp, weights: Tensor, control_points: Tensor, rows):
        """(samples in collision (B,) int64, clearance (B,) [m], the MotionClearance or None)."""

    def cost_terms(self, scenes: Scenes, jp, timing, collisions: Tensor):
        """(terms: dict of (B,) keyed by ``cost.TERMS``, cost f (B,), fitness (B,), IK-feasible (B,) bool)."""

    def details(self, scenes: Scenes, jp, poses: Tensor, timing, control_points: Tensor, rows) -> dict:
        """The trajectory fields of :class:`~nurbs_env.problem.PathResult` (times, velocities, torques, ...)."""

    def curve_solver(self, scenes: Scenes, weights: Tensor, control_points: Tensor,
                     rows) -> Callable[[Tensor, Tensor, Tensor], Tensor]:
        """The IK of the rows' curves at any u, ``(rows (K,), u (K,), near (K, 6)) -> (K, 6)`` [rad]."""


_LOADED: dict[str, Backend] = {}  # name -> backend, once its module is imported


def get(name: str) -> Backend:
    """The backend called ``name`` (one of :data:`BACKENDS`); ``ValueError`` for another name. The compiled
    one is importable without numba; its stages need it."""
    backend = _LOADED.get(name)
    if backend is not None:
        return backend
    if name == "torch":
        from .reference import TORCH as backend
    elif name == "compiled":
        from .compiled import COMPILED as backend
    else:
        raise ValueError(f"backend must be one of {', '.join(map(repr, BACKENDS))}; got {name!r}")
    _LOADED[name] = backend
    return backend


def select(kernels: bool | None, *tensors: Tensor) -> Backend:
    """THE choice of the backend: compiled where ``kernels`` (None: the process-wide switch,
    :func:`nurbs_env.kernels.is_enabled`) allows it and :func:`nurbs_env.kernels.use_kernels` accepts
    ``tensors`` (numba importable, CPU float64 without gradients, a thread and process where numba may run);
    torch otherwise."""
    if kernels is None:
        compiled = _kernels.use_kernels(*tensors)
    elif kernels:
        with _kernels.enabled(True):
            compiled = _kernels.use_kernels(*tensors)
    else:
        compiled = False
    return get("compiled" if compiled else "torch")


class Scenes:
    """The S >= 1 scenarios an evaluation reads (one :class:`~nurbs_env.problem.PathProblem` each, sharing the
    robot, dtype, device, samples, IK settings and time law), with the tables a backend builds from them once.

    Args:
        problems: the S problems, in table order (row b of a batch is on ``problems[rows[b]]``).
    """

    def __init__(self, problems) -> None:
        self.problems = tuple(problems)
        self._tables: dict = {}
        self._singles: dict[int, Scenes] = {}

    def __len__(self) -> int:
        return len(self.problems)

    @property
    def first(self):
        """Problem 0: the settings every scenario shares."""
        return self.problems[0]

    def tables(self, name: str, build: Callable[[tuple], object]):
        """The table ``name`` of these scenarios, ``build(problems)`` the first time (a cache of constants)."""
        table = self._tables.get(name)
        if table is None:
            table = self._tables[name] = build(self.problems)
        return table

    def single(self, s: int) -> Scenes:
        """Scenario ``s`` alone (S = 1), built once: for backends that take one scenario per pass."""
        if len(self.problems) == 1:
            return self
        if s not in self._singles:
            self._singles[s] = Scenes((self.problems[s],))
        return self._singles[s]

    def backend(self, kernels: bool | None, *tensors: Tensor) -> Backend:
        """The backend for inputs ``tensors`` (and the scenarios' own tensors) under the switch ``kernels``:
        :func:`select`, the one call site in the package."""
        return select(kernels, *tensors, self.first.via_joints)
