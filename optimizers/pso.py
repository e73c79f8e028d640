"""One particle swarm; PSO, PSO-W, PSO-C and PSO-WC are configurations of it.

Paper: Section 2.3 (Eqs. 8-12) and the parameters of Section 3.3. Every velocity rule has the
form

    v_i(t) = chi * (w(t) * v_i(t-1) + c1 * phi1 * (p_i - x_i) + c2 * phi2 * (g_i - x_i))

with ``phi1, phi2 ~ U[0, 1)`` drawn per particle and per coordinate, and

=================  ==========================  =========================================
rule               chi                         w(t)
=================  ==========================  =========================================
``standard``       1                           1                               (Eq. 8)
``inertia``        1                           w_start - (w_start - w_end) t / T' (Eq. 10)
``constriction``   2/|2-phi-sqrt(phi(phi-4))|  1                       (Eqs. 11-12)
=================  ==========================  =========================================

(:data:`RULES`). Then ``|v| <= v_max`` per coordinate, ``x_i(t) = x_i(t-1) + v_i(t)`` (Eq. 8),
and the boundary rule of Eq. 9: a coordinate leaving ``[x_min, x_max]`` is set to the bound and
its velocity to 0.

Iterations are counted by ``tell``: population 0 is the uniform random initial swarm (positions
in the bounds, velocities in ``[-v_max, v_max]``), population ``t >= 1`` is produced by the
``t``-th velocity update. A run of ``T`` iterations (populations) has ``T' = T - 1`` updates, so
the inertia schedule reaches ``w_end`` exactly on the last evaluated population; beyond the
horizon ``w`` stays at ``w_end``. ``T`` is ``iterations=`` when given (then ``stop()`` reports
``{"iterations": T}`` once reached), else ``budget // popsize`` from :func:`optimizers.minimize`,
else the paper's 40.

PSO-WC (Section 2.3.4 / 3.3) starts with the constriction rule and, after the ``tell`` at which
its trigger fires (iteration ``t_s``), uses the inertia rule with the same c1, c2 and the
schedule's value at the current iteration, ``w(t) = 0.9 - 0.5 t / T'`` for ``t > t_s``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from typing import Any

import numpy as np

from .base import Optimizer
from .paper import PAPER_ITERATIONS

__all__ = ["PRESETS", "RULES", "Swarm", "SwarmConfig", "constriction_factor", "make_swarm",
           "velocity_update", "apply_bounds"]

def constriction_factor(phi: float) -> float:
    """Eq. 12: ``chi = 2 / |2 - phi - sqrt(phi (phi - 4))|`` for ``phi = c1 + c2 > 4``."""
    if not phi > 4.0:
        raise ValueError(f"the constriction rule needs phi = c1 + c2 > 4 (Eq. 12); got phi={phi}")
    return 2.0 / abs(2.0 - phi - math.sqrt(phi * (phi - 4.0)))


# rule -> (uses constriction chi, uses the inertia schedule); the velocity formula is shared.
RULES: dict[str, tuple[bool, bool]] = {
    "standard": (False, False),      # Eq. 8
    "inertia": (False, True),        # Eq. 10
    "constriction": (True, False),   # Eqs. 11-12
}


@dataclass(frozen=True)
class SwarmConfig:
    """Configuration of :class:`Swarm`; the presets in :data:`PRESETS` carry the paper's values.

    Attributes:
        rule: velocity rule before any switch, a key of :data:`RULES`.
        switch_to: rule after the trigger fires (PSO-WC: ``"inertia"``), or None (no switch).
        c1, c2: cognitive and social constants (Eq. 8).
        w_start, w_end: the inertia schedule's endpoints (Section 2.3.2, Eberhart and Shi [20]).
        v_max: velocity clamp per coordinate, scalar or (D,); None -> ``|x_max|`` (Section 3.3),
            or ``x_max - x_min`` where ``x_max == 0``. ``np.inf`` disables the clamp.
        topology: ``"global"`` (g_i is the swarm's best) or ``"ring"`` (best of the particle and
            its ``neighbors`` nearest indices on each side).
        neighbors: ring half-width k (ring of 2k+1 informants).
        iterations: horizon T (populations); also stops the run there. None -> from the budget.
        switch_fitness: PSO-WC trigger on the paper's fitness ``1 / (1 + f)`` (Eq. 23, Section
            3.3: 0.1): fires when ``f_best <= 1 / switch_fitness - 1``. None disables it.
        switch_value: trigger on the minimised value itself (``f_best <= switch_value``);
            replaces ``switch_fitness`` when given.
        switch_iteration: trigger after this many iterations (tells).
        switch_stagnation: trigger after this many consecutive iterations without a strict
            improvement of ``f_best``.
    The first trigger that fires switches; triggers are checked after each ``tell``.
    """

    rule: str = "constriction"
    switch_to: str | None = None
    c1: float = 2.05
    c2: float = 2.05
    w_start: float = 0.9
    w_end: float = 0.4
    v_max: Any = None
    topology: str = "global"
    neighbors: int = 1
    iterations: int | None = None
    switch_fitness: float | None = 0.1
    switch_value: float | None = None
    switch_iteration: int | None = None
    switch_stagnation: int | None = None

    def __post_init__(self) -> None:
        for key in ("rule", "switch_to"):
            val = getattr(self, key)
            if (val is not None or key == "rule") and val not in RULES:
                raise ValueError(f"{key} must be one of {sorted(RULES)}; got {val!r}")
        for key in ("c1", "c2"):
            if not (np.isfinite(getattr(self, key)) and getattr(self, key) >= 0):
                raise ValueError(f"{key} must be a finite number >= 0; got {getattr(self, key)!r}")
        if RULES[self.rule][0] or (self.switch_to and RULES[self.switch_to][0]):
            constriction_factor(self.c1 + self.c2)  # raises for phi <= 4
        if self.topology not in ("global", "ring"):
            raise ValueError(f"topology must be 'global' or 'ring'; got {self.topology!r}")
        if not (isinstance(self.neighbors, int) and self.neighbors >= 1):
            raise ValueError(f"neighbors must be an integer >= 1; got {self.neighbors!r}")
        for key in ("iterations", "switch_iteration", "switch_stagnation"):
            val = getattr(self, key)
            if val is not None and not (isinstance(val, (int, np.integer)) and val >= 1):
                raise ValueError(f"{key} must be None or an integer >= 1; got {val!r}")
        if self.switch_fitness is not None and not 0 < self.switch_fitness <= 1:
            raise ValueError(f"switch_fitness must be in (0, 1] (fitness = 1/(1+f)); "
                             f"got {self.switch_fitness!r}")

    @property
    def chi(self) -> float:
        """Eq. 12 from phi = c1 + c2 (0.7298 for 2.05 + 2.05)."""
        return constriction_factor(self.c1 + self.c2)

    @property
    def switch_threshold(self) -> float | None:
        """The value trigger as a minimised value: ``switch_value``, else ``1/switch_fitness - 1``."""
        if self.switch_value is not None:
            return float(self.switch_value)
        if self.switch_fitness is not None:
            return 1.0 / self.switch_fitness - 1.0
        return None


PRESETS: dict[str, SwarmConfig] = {
    # Eq. 8 with Kennedy and Eberhart's c1 = c2 = 2 [18]. Without inertia or constriction the
    # velocities explode (Clerc and Kennedy [21]): the swarm saturates at +-v_max, piles up on
    # the bounds and does not converge. Kept as the reference that shows why the others exist.
    "pso": SwarmConfig(rule="standard", c1=2.0, c2=2.0),
    # Eq. 10, w 0.9 -> 0.4 linearly [20]; c1 = 0.9, c2 = 3.0 tuned in Section 3.3.
    "pso-w": SwarmConfig(rule="inertia", c1=0.9, c2=3.0),
    # Eqs. 11-12, c1 = c2 = 2.05 -> chi = 0.7298 (Section 2.3.3).
    "pso-c": SwarmConfig(rule="constriction", c1=2.05, c2=2.05),
    # Section 2.3.4 / 3.3: PSO-C until fitness 1/(1+f) reaches 0.1, then Eq. 10, same c1, c2.
    "pso-wc": SwarmConfig(rule="constriction", switch_to="inertia", c1=2.05, c2=2.05,
                          switch_fitness=0.1),
}


def velocity_update(x: np.ndarray, v: np.ndarray, p: np.ndarray, g: np.ndarray,
                    phi1: np.ndarray, phi2: np.ndarray, c1: float, c2: float,
                    chi: float = 1.0, w: float = 1.0) -> np.ndarray:
    """``chi (w v + c1 phi1 (p - x) + c2 phi2 (g - x))``; all arrays (P, D) (g may be (D,))."""
    return chi * (w * v + c1 * phi1 * (p - x) + c2 * phi2 * (g - x))  # (P, D)


def apply_bounds(x: np.ndarray, v: np.ndarray, lower: np.ndarray,
                 upper: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Eq. 9: coordinates outside [lower, upper] go to the bound, their velocity to 0.

    x, v: (P, D); lower, upper: (D,). Returns new (x, v); inputs are not modified.
    """
    clamped = np.minimum(np.maximum(x, lower), upper)                       # (P, D)
    return clamped, np.where(clamped != x, 0.0, v)  # changed by the clamp <=> was outside


class Swarm(Optimizer):
    """Particle swarm (minimisation) with a pluggable velocity rule and schedule.

    See the module docstring for the equations; :data:`PRESETS` for the named variants. Use
    :func:`optimizers.make` (``"pso"``, ``"pso-w"``, ``"pso-c"``, ``"pso-wc"``) or
    ``Swarm(dim, bounds, popsize, seed, config=SwarmConfig(...))``.

    The standard rule (``"pso"``, Eq. 8) diverges: without inertia weight or constriction the
    velocities grow until the v_max clamp (or the bound reset of Eq. 9) holds them, the
    particles bounce between the bounds and the population never contracts: on 16-D sphere its
    population median after 400 iterations is still that of a uniform random population.
    Its best-so-far, helped by the clamp, still beats random search (about 15 against 37 on
    that sphere, 8000 evaluations); without the clamp (``v_max=np.inf``) it loses to random
    search (about 64). It is kept as the baseline the paper improves on.

    State (read-only views for inspection): ``positions`` and ``velocities`` (P, D) of the
    population last asked, ``pbest_x`` (P, D), ``pbest_f`` (P,), ``w`` and ``rule`` (used for
    that population).
    """

    name = "swarm"

    def __init__(self, dim: int, bounds: Any, popsize: int = 20, seed: Any = None,
                 nonfinite: str = "raise", config: SwarmConfig | None = None) -> None:
        super().__init__(dim, bounds, popsize, seed, nonfinite)
        self.config = cfg = config if config is not None else SwarmConfig()
        span = self.upper - self.lower                                           # (D,)
        if cfg.v_max is None:
            vmax = np.where(self.upper != 0, np.abs(self.upper), span)            # (D,)
        else:
            vmax = np.asarray(cfg.v_max, dtype=np.float64)
            if vmax.ndim == 0:
                vmax = np.full(self.dim, float(vmax))
            if vmax.shape != (self.dim,) or not np.all(vmax > 0):
                raise ValueError(f"v_max must be > 0, a scalar or shape ({self.dim},); got {cfg.v_max!r}")
        self.v_max = vmax
        self._horizon = cfg.iterations
        self._rule = cfg.rule
        self._switch_iteration: int | None = None
        self._stagnation = 0
        self.w: float | None = None  # inertia weight of the last update (None: population 0)
        if cfg.topology == "ring":
            k = cfg.neighbors
            offsets = np.arange(-k, k + 1)                                        # (2k+1,)
            self._ring = (np.arange(self.popsize)[:, None] + offsets) % self.popsize  # (P, 2k+1)
        else:
            self._ring = None
        # population 0: uniform positions and velocities (Section 2.3.1)
        self.x = self.lower + span * self.rng.random((self.popsize, self.dim))   # (P, D)
        v0 = np.where(np.isfinite(self.v_max), self.v_max, span)                  # (D,)
        self.v = v0 * (2.0 * self.rng.random((self.popsize, self.dim)) - 1.0)    # (P, D)
        self.pbest_x = self.x.copy()                                              # (P, D)
        self.pbest_f = np.full(self.popsize, np.inf)                              # (P,)

    # -- schedule ---------------------------------------------------------------------------
    def plan(self, budget: int) -> None:
        if self.config.iterations is None:
            self._horizon = max(budget // self.popsize, 1)

    @property
    def horizon(self) -> int:
        """T, the number of iterations (populations) the schedule spans."""
        return self._horizon if self._horizon is not None else PAPER_ITERATIONS

    def inertia(self, t: int) -> float:
        """Eq. 10 schedule for the update that produces population t >= 1."""
        cfg = self.config
        frac = min(t / max(self.horizon - 1, 1), 1.0)
        return cfg.w_start - (cfg.w_start - cfg.w_end) * frac

    # -- ask / tell -------------------------------------------------------------------------
    def _ask(self) -> np.ndarray:
        t = self.iterations
        if t > 0:
            cfg = self.config
            use_chi, use_w = RULES[self._rule]
            chi = cfg.chi if use_chi else 1.0
            self.w = self.inertia(t) if use_w else 1.0
            phi = self.rng.random((2, self.popsize, self.dim))                   # (2, P, D)
            v = velocity_update(self.x, self.v, self.pbest_x, self._informants(),
                                phi[0], phi[1], cfg.c1, cfg.c2, chi, self.w)      # (P, D)
            np.minimum(np.maximum(v, -self.v_max, out=v), self.v_max, out=v)
            self.x, self.v = apply_bounds(self.x + v, v, self.lower, self.upper)
        return self.x.copy()

    def _informants(self) -> np.ndarray:
        """g_i: (D,) for the global topology, (P, D) for the ring."""
        if self._ring is None:
            return self.pbest_x[np.argmin(self.pbest_f)]                          # (D,)
        nbr = self._ring                                                          # (P, 2k+1)
        best = nbr[np.arange(self.popsize), np.argmin(self.pbest_f[nbr], axis=1)]  # (P,)
        return self.pbest_x[best]                                                 # (P, D)

    def _tell(self, X: np.ndarray, values: np.ndarray) -> None:
        f_best_before = float(self.pbest_f.min())
        self.x = X.copy()                                  # the told points are the positions
        better = values < self.pbest_f                                            # (P,)
        self.pbest_x[better] = X[better]
        self.pbest_f[better] = values[better]
        self._stagnation = 0 if self.pbest_f.min() < f_best_before else self._stagnation + 1
        if self.config.switch_to is not None and self._switch_iteration is None:
            if self._trigger(self.iterations + 1):
                self._switch_iteration = self.iterations + 1
                self._rule = self.config.switch_to

    def _trigger(self, t: int) -> bool:
        """Has a PSO-WC trigger fired after the tell of iteration t (1-based)?"""
        cfg = self.config
        thr = cfg.switch_threshold
        return ((thr is not None and self.pbest_f.min() <= thr)
                or (cfg.switch_iteration is not None and t >= cfg.switch_iteration)
                or (cfg.switch_stagnation is not None and self._stagnation >= cfg.switch_stagnation))

    def _stop(self) -> dict[str, Any]:
        n = self.config.iterations
        return {"iterations": n} if n is not None and self.iterations >= n else {}

    # -- inspection -------------------------------------------------------------------------
    @property
    def rule(self) -> str:
        """The rule the next update will use."""
        return self._rule

    @property
    def switch_iteration(self) -> int | None:
        return self._switch_iteration

    @property
    def positions(self) -> np.ndarray:
        return self._view(self.x)

    @property
    def velocities(self) -> np.ndarray:
        return self._view(self.v)

    @staticmethod
    def _view(a: np.ndarray) -> np.ndarray:
        out = a.view()
        out.setflags(write=False)
        return out

    @property
    def info(self) -> dict[str, Any]:
        info = {"rule": self._rule, "w": self.w, "horizon": self.horizon}
        if self.config.switch_to is not None:
            info["switch_iteration"] = self._switch_iteration
        return info

    @property
    def events(self) -> dict[str, int]:
        return {} if self._switch_iteration is None else {"switch": self._switch_iteration}


def make_swarm(preset: str):
    """Factory ``(dim, bounds, popsize=20, seed=None, nonfinite="raise", **config) -> Swarm``
    for a preset; ``config`` overrides :class:`SwarmConfig` fields."""
    base = PRESETS[preset]
    valid = {f.name for f in fields(SwarmConfig)}

    def factory(dim: int, bounds: Any, popsize: int = 20, seed: Any = None,
                nonfinite: str = "raise", **config: Any) -> Swarm:
        unknown = sorted(set(config) - valid)
        if unknown:
            raise ValueError(f"unknown option(s) {unknown} for {preset!r}; valid: {sorted(valid)}")
        opt = Swarm(dim, bounds, popsize, seed, nonfinite, replace(base, **config))
        opt.name = preset
        return opt

    factory.__name__ = f"make_{preset.replace('-', '_')}"
    factory.__doc__ = f"Make a {preset!r} swarm: {base}."
    return factory


pso = make_swarm("pso")
pso_w = make_swarm("pso-w")
pso_c = make_swarm("pso-c")
pso_wc = make_swarm("pso-wc")
