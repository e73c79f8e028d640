"""pyswarms' GlobalBestPSO as ``pyswarms`` (extra ``[pyswarms]``): the outside reference of the
PSO family, with the paper's PSO-C constants.

The update is pyswarms' own, through the pieces ``GlobalBestPSO.optimize`` composes
(``pyswarms.backend``: ``create_swarm``, the ``Star`` topology's ``compute_velocity``,
``compute_position`` and ``compute_gbest``, ``compute_pbest``, the boundary and velocity
handlers), one iteration of its loop split into ``tell`` (costs, personal and global bests) and
the next ``ask`` (velocity and position). Seeded, the run equals ``GlobalBestPSO.optimize`` after
``numpy.random.seed`` of the same integer (tested). Two of pyswarms' habits are kept away:

- it draws from numpy's *global* generator: the adapter keeps its own ``RandomState`` state and
  swaps it in around each pyswarms call, so the caller's global state is left as it was;
- each of its objects builds a ``Reporter`` that reconfigures the root logger and opens
  ``report.log`` in the working directory: that set-up is skipped while the adapter builds them.

Paper constants (Eqs. 11-12, Section 3.3) in pyswarms' inertia form ``v = w v + c1 r1 (p - x) +
c2 r2 (g - x)``: the constriction ``chi (v + 2.05 r1 (p - x) + 2.05 r2 (g - x))`` is ``w = chi =
0.7298`` and ``c1 = c2 = 2.05 chi = 1.4962`` (Clerc and Kennedy's equivalence); the velocity clamp
``v_max = |x_max|`` (Section 3.3, the largest over the coordinates, pyswarms' clamp being one
pair); out-of-bounds positions go to the nearest bound (``bh_strategy="nearest"``), their
velocity to zero (``vh_strategy="zero"``), as Eq. 9 asks.
"""

from __future__ import annotations

import contextlib
from typing import Any

import numpy as np

from .._extras import require
from ..base import Optimizer
from ..pso import constriction_factor
from .box import seed_int

__all__ = ["CHI", "PySwarmsGlobalBest"]

CHI = constriction_factor(2.05 + 2.05)  # Eq. 12: 0.7298


@contextlib.contextmanager
def _no_reporter_setup():
    """Build pyswarms objects without their ``Reporter`` reconfiguring logging or writing files."""
    from pyswarms.utils.reporter import Reporter

    setup = Reporter._setup_logger
    Reporter._setup_logger = lambda self, path=None: None
    try:
        yield
    finally:
        Reporter._setup_logger = setup


class PySwarmsGlobalBest(Optimizer):
    """pyswarms' global-best PSO behind ask/tell (see the module docstring).

    Args (besides :class:`optimizers.Optimizer`'s):
        w, c1, c2: pyswarms' options (default the paper's PSO-C in inertia form).
        v_max: velocity clamp ``(-v_max, v_max)``; default ``max |upper|`` (Section 3.3), or the
            largest range where every upper bound is 0.
        bh_strategy, vh_strategy: pyswarms' boundary and velocity handler strategies.
    """

    name = "pyswarms"

    def __init__(self, dim: int, bounds: Any, popsize: int = 20, seed: Any = None,
                 nonfinite: str = "raise", w: float = CHI, c1: float = 2.05 * CHI,
                 c2: float = 2.05 * CHI, v_max: float | None = None, bh_strategy: str = "nearest",
                 vh_strategy: str = "zero") -> None:
        super().__init__(dim, bounds, popsize, seed, nonfinite)
        require("pyswarms", "pyswarms", "the 'pyswarms' optimiser")
        from pyswarms.backend.generators import create_swarm
        from pyswarms.backend.handlers import BoundaryHandler, VelocityHandler
        from pyswarms.backend.topology import Star

        if v_max is None:
            upper = np.abs(self.upper)
            v_max = float(upper.max()) if upper.max() > 0 else float((self.upper - self.lower).max())
        if not (np.isfinite(v_max) and v_max > 0):
            raise ValueError(f"v_max must be a finite number > 0; got {v_max!r}")
        self.options = {"w": float(w), "c1": float(c1), "c2": float(c2)}
        self.clamp = (-float(v_max), float(v_max))
        self.bounds = (self.lower.copy(), self.upper.copy())
        self._state = np.random.RandomState(seed_int(self.rng)).get_state()
        with _no_reporter_setup():
            self.top = Star()
            self.bh = BoundaryHandler(strategy=bh_strategy)
            self.vh = VelocityHandler(strategy=vh_strategy)
        with self._numpy_state():
            # GlobalBestPSO's constructor draws the swarm twice (SwarmOptimizer.__init__ and its own
            # __init__ each call reset()) and keeps the second: so does this, to be that run.
            for _ in range(2):
                self.swarm = create_swarm(n_particles=self.popsize, dimensions=self.dim, bounds=self.bounds,
                                          clamp=self.clamp, options=self.options)
        self.swarm.pbest_cost = np.full(self.popsize, np.inf)
        self.bh.memory = self.vh.memory = self.swarm.position

    @contextlib.contextmanager
    def _numpy_state(self):
        """numpy's global generator holds this optimiser's state inside, the caller's outside."""
        caller = np.random.get_state()
        np.random.set_state(self._state)
        try:
            yield
        finally:
            self._state = np.random.get_state()
            np.random.set_state(caller)

    def _ask(self) -> np.ndarray:
        if self.iterations > 0:
            with self._numpy_state():
                self.swarm.velocity = self.top.compute_velocity(self.swarm, self.clamp, self.vh, self.bounds)
                self.swarm.position = self.top.compute_position(self.swarm, self.bounds, self.bh)
        return np.clip(self.swarm.position, self.lower, self.upper)             # (P, D)

    def _tell(self, X: np.ndarray, values: np.ndarray) -> None:
        from pyswarms.backend.operators import compute_pbest

        self.swarm.position = X.copy()
        self.swarm.current_cost = values.copy()
        self.swarm.pbest_pos, self.swarm.pbest_cost = compute_pbest(self.swarm)
        self.swarm.best_pos, self.swarm.best_cost = self.top.compute_gbest(self.swarm)

    @property
    def info(self) -> dict[str, Any]:
        return dict(self.options)
