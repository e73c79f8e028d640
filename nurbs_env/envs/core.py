"""What the scalar env, the native vector env and the SB3 adapter share: where the problem comes
from, the observation of a problem, and the step infos of a :class:`~nurbs_env.PathResult`.

Nothing here computes physics: every number comes from ``PathProblem.evaluate``.
"""

from __future__ import annotations

import os
import weakref
from typing import Any

import numpy as np
import torch

from nurbs_env.cost import TERMS
from nurbs_env.envs import spaces as _spaces

__all__ = ["REWARDS", "ProblemSource", "observe", "result_infos", "reward"]

#: The reward options of every env id (``reward=``), see :func:`reward`.
REWARDS = ("fitness", "log", "shaped")

#: The cost terms that only penalise (the obstacle and singularity terms, 0 on a feasible path).
PENALTY_TERMS = ("obstacle", "singularity")

#: Penetration depth [m] that costs the ``"shaped"`` reward one unit (see :func:`reward`).
SHAPED_DEPTH_SCALE = 0.1


def check_reward(kind: str) -> str:
    """``kind`` if it is one of :data:`REWARDS`, else ``ValueError`` naming the argument."""
    if kind not in REWARDS:
        raise ValueError(f"reward must be one of {REWARDS}; got {kind!r}")
    return kind


_TINY = float(np.finfo(np.float64).tiny)  # the smallest fitness "log" and "shaped" take the log of
_HUGE = float(np.finfo(np.float64).max)  # the largest f_0 "shaped" takes the log of


def reward(infos: dict[str, np.ndarray], kind: str) -> np.ndarray:
    """The (B,) float64 rewards of batched step infos.

    ``"fitness"``: the paper's ``1 / (1 + f)``, in (0, b] with b = ``info["fitness_bound"]``
    (``PathProblem.fitness_bound()``, no path through the via points does better). Collisions
    score 1e-7..1e-5, collision-free paths of the paper's scenarios about 0.02-0.04.

    Every reward is finite: a path that cannot be followed (``time_law = "topp"``, gravity above a torque
    limit: time and cost inf, fitness 0) scores fitness 0 and, in ``"log"`` and ``"shaped"``, the log of the
    smallest positive float64 (2.2e-308, about -708 - log b) in place of log 0.

    ``"log"``: ``log(fitness / b) = log(1 + f_min) - log(1 + f)``, in [-708 - log b, 0], 0 only for a path
    as good as the bound. The same order as the fitness, on a scale an agent can learn from: on 500
    uniform random actions (seed 0), the feasible ones (54 % of ``paper-free``'s, none of
    ``paper-obstacle``'s) score -1.33..-0.94 (fitness 0.018-0.027), the infeasible ones -11.0..-8.8
    (fitness ~1e-5). Inside the infeasible region it is flat: ``-log(k + s)`` plus ~1e-4, for k
    samples in collision and s = 1 where the IK failed, since each costs the same 1e5 (n = 100).

    ``"shaped"``: ``"log"`` on feasible paths (no sample in collision, IK converged); on an
    infeasible one, ``"log"`` plus two slopes that tell a nearer-to-feasible path from a farther one:
    ``min(0, log(1 + f_min) - log(1 + f_0))``, the log reward the path would have without its
    penalties (f_0: its travel time + joint distance + Cartesian length, the terms outside
    :data:`PENALTY_TERMS`), minus ``d / SHAPED_DEPTH_SCALE``, its penetration depth
    ``d = max(0, -info["clearance"])`` [m] per 0.1 m. Range: finite, at most 0. Every infeasible path scores at
    most ``log(1 + f_min) - log(1 + P)``, P = the smaller penalty (1000 n for one sample in collision,
    10 n max_iterations for an IK failure; 1e5 on the paper's scenarios, so -8.85 there), below every
    feasible path of cost below P (every one the paper's fitness ranks above all infeasible paths);
    among infeasible paths with the same samples in collision, IK verdict and f_0 it increases with the
    clearance. On the same 500 actions the infeasible ones score -13.7..-9.9 on ``paper-obstacle``
    (``"log"``: -11.0..-8.8) and -10.1..-9.8 on ``paper-free``, where they all fail the IK (``"log"``:
    -8.85 for all); the depth saturates near 0.14 m (half the colliding paths of ``paper-obstacle``
    are deeper than 0.137 m), so there the count of samples and f_0 carry most of the slope.
    """
    if kind == "fitness":
        return infos["fitness"].copy()
    fitness = np.maximum(infos["fitness"], _TINY)  # fitness 0 (a path that cannot be followed): log stays finite
    log_reward = np.log(fitness) - np.log(infos["fitness_bound"])
    if kind == "log":
        return log_reward
    base = np.minimum(sum(infos[term] for term in TERMS if term not in PENALTY_TERMS), _HUGE)  # (B,) f_0, finite
    infeasible = (infos["collisions"] > 0) | ~infos["ik_converged"]
    unpenalised = np.minimum(0.0, -np.log(infos["fitness_bound"]) - np.log1p(base))
    depth = np.maximum(0.0, -infos["clearance"])  # 0 without obstacles (clearance +inf)
    return np.where(infeasible, log_reward + unpenalised - depth / SHAPED_DEPTH_SCALE, log_reward)


class ProblemSource:
    """The :class:`~nurbs_env.PathProblem` an env evaluates, for a fixed or a random scenario.

    Args:
        scenario: a Scenario, a built-in name ("paper-free", "paper-obstacle"), a TOML path, or a
            PathProblem to evaluate as it is (its robot, dtype and device; then ``robot`` must be
            None and ``dtype``/``device`` are ignored); or a list/tuple of Scenarios, names, paths or
            PathProblems (used as they are, so several envs can share them), a pool from which every
            :meth:`draw` picks one uniformly (each problem built once, on its first draw);
            None when ``random_scenarios`` is True.
        random_scenarios: draw a new scenario, ``random_scenario(rng, robot)``, at every :meth:`draw`.
        dtype, device: of the problem's tensors (default float64 on the CPU).
        robot: the Robot (default ``nurbs_env.robots.kr15``), built once and shared by every problem.
    """

    def __init__(
        self,
        scenario: Any = None,
        *,
        random_scenarios: bool = False,
        dtype: torch.dtype = torch.float64,
        device: str | torch.device = "cpu",
        robot: Any = None,
    ) -> None:
        from nurbs_env.problem import PathProblem  # lazy: registering the ids must stay cheap

        if not isinstance(random_scenarios, bool):
            raise ValueError(f"random_scenarios must be a bool; got {random_scenarios!r}")
        if random_scenarios and scenario is not None and not isinstance(scenario, (list, tuple)):
            raise ValueError(
                f"scenario must be None when random_scenarios=True (a new one is drawn at every reset); got {scenario!r}"
            )
        if not random_scenarios and scenario is None and not isinstance(scenario, (list, tuple)):
            raise ValueError(
                "scenario is required: a Scenario, a built-in name (see nurbs_env.scenarios.names()) "
                "or the path of a TOML file; got None (or make nurbs_env/KR15Random-v1 for random scenarios)"
            )
        if dtype not in (torch.float32, torch.float64):
            raise ValueError(f"dtype must be torch.float32 or torch.float64; got {dtype!r}")
        self._PathProblem = PathProblem
        self._pool: list | None = None
        if isinstance(scenario, (list, tuple)):
            if not scenario:
                raise ValueError("scenario must not be an empty list (a pool needs at least one scenario)")
            self._pool, scenario = list(scenario), None
            random_scenarios = True
        self.random_scenarios = random_scenarios
        self._random_bounds: tuple[np.ndarray, np.ndarray] | None = None
        if isinstance(scenario, PathProblem):  # evaluate this very problem (its robot, dtype, device)
            if robot is not None:
                raise ValueError("robot must be None when scenario is a PathProblem (the problem has its robot)")
            observe(scenario)
            self._fixed = scenario
            self.robot = scenario.robot
            self.dtype = scenario.via_poses.dtype
            self.device = scenario.via_poses.device
            return
        if not isinstance(scenario, (str, os.PathLike, type(None))) and not hasattr(scenario, "via_poses"):
            raise ValueError(
                f"scenario must be a Scenario, a built-in name, a TOML path or a PathProblem; got {type(scenario).__name__}"
            )
        if robot is None:
            from nurbs_env.robots import kr15

            robot = kr15(dtype=dtype, device=device)
        self.robot = robot
        self.dtype = dtype
        self.device = torch.device(device)
        self._fixed = None if random_scenarios else self._build(scenario)

    def _build(self, scenario: Any):
        problem = self._PathProblem(scenario, robot=self.robot, dtype=self.dtype, device=self.device)
        observe(problem)  # refuse, now, a scenario that the observation cannot hold
        return problem

    @property
    def fixed(self):
        """The problem of a fixed scenario; None for random scenarios."""
        return self._fixed

    def draw(self, rng: np.random.Generator):
        """The problem for a new episode: the fixed one, or one on ``random_scenario(rng, robot)``."""
        return self.pick(rng)[1]

    def pick(self, rng: np.random.Generator) -> tuple[int, Any]:
        """(index, problem) for a new episode: index 0 for a fixed scenario, the pool index for a pool
        (``rng.integers(len(pool))``), -1 for a newly generated random scenario. ``draw`` is ``pick``'s problem:
        the same draws from ``rng``."""
        if self._fixed is not None:
            return 0, self._fixed
        if self._pool is not None:
            i = int(rng.integers(len(self._pool)))
            return i, self._pool_problem(i)
        from nurbs_env.scenarios import random_scenario

        return -1, self._build(random_scenario(rng, self.robot))

    def _pool_problem(self, i: int):
        if not hasattr(self._pool[i], "evaluate"):
            self._pool[i] = self._build(self._pool[i])
        return self._pool[i]

    @property
    def finite(self) -> bool:
        """Whether every problem drawn is one of :meth:`problems` (a fixed scenario or a pool)."""
        return self._fixed is not None or self._pool is not None

    def problems(self) -> list:
        """Every problem :meth:`pick` can return, in index order (the pool's built on the first call); [] when
        scenarios are generated at random."""
        if self._fixed is not None:
            return [self._fixed]
        if self._pool is not None:
            return [self._pool_problem(i) for i in range(len(self._pool))]
        return []

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """The weight bounds ((16,), (16,)) float64 that the action space maps onto.

        For random scenarios: those of a scenario drawn from a fixed generator (the generator's
        scenarios all share them; :meth:`check_bounds` asserts it at every draw); for a pool, those
        of its first scenario (the others must share them).
        """
        if self._fixed is not None:
            return _bounds(self._fixed)
        if self._random_bounds is None:
            if self._pool is not None:
                if not hasattr(self._pool[0], "evaluate"):
                    self._pool[0] = self._build(self._pool[0])
                self._random_bounds = _bounds(self._pool[0])
            else:
                self._random_bounds = _bounds(self.draw(np.random.default_rng(0)))
        return self._random_bounds[0].copy(), self._random_bounds[1].copy()

    def check_bounds(self, problem, bounds: tuple[np.ndarray, np.ndarray]) -> None:
        """Raise ``ValueError`` if ``problem``'s weight bounds differ from the env's action bounds."""
        lower, upper = _bounds(problem)
        if not (np.array_equal(lower, bounds[0]) and np.array_equal(upper, bounds[1])):
            raise ValueError(
                f"the drawn scenario's weight bounds [{lower.tolist()}, {upper.tolist()}] differ from the "
                f"env's action bounds [{bounds[0].tolist()}, {bounds[1].tolist()}]"
            )


def check_arguments(render_mode: str | None, render_modes, action_space: str) -> None:
    """The constructor checks the scalar and the vector env share: ``ValueError`` naming the argument."""
    if render_mode is not None and render_mode not in render_modes:
        raise ValueError(f"render_mode must be None or one of {render_modes}; got {render_mode!r}")
    if action_space not in _spaces.ACTION_KINDS:
        raise ValueError(f"action_space must be one of {_spaces.ACTION_KINDS}; got {action_space!r}")


def new_random_episode(source: ProblemSource, rng: np.random.Generator, bounds) -> tuple[Any, np.ndarray]:
    """A problem on a freshly drawn random scenario (its bounds checked against the env's) and its observation."""
    problem = source.draw(rng)
    source.check_bounds(problem, bounds)
    return problem, observe(problem)


def reset_info(problem) -> dict[str, Any]:
    """A reset's info: ``"scenario"`` (its name) and ``"witness"`` ((16,) float64 weights of a path
    known to be feasible, ``Scenario.witness``; all NaN where the scenario has none)."""
    witness = problem.scenario.witness
    return {
        "scenario": str(problem.scenario.name),
        "witness": np.full(problem.dim, np.nan) if witness is None else np.array(witness, dtype=np.float64),
    }


def _bounds(problem) -> tuple[np.ndarray, np.ndarray]:
    lower, upper = problem.bounds
    return np.asarray(lower, dtype=np.float64).copy(), np.asarray(upper, dtype=np.float64).copy()


def observe(problem) -> np.ndarray:
    """The (122,) float32 observation of ``problem``'s scenario (layout: :mod:`nurbs_env.envs.spaces`), a new
    array on every call (computed once per problem: a problem does not change)."""
    obs = _OBSERVATIONS.get(problem)
    if obs is None:
        obs = _OBSERVATIONS[problem] = _spaces.scenario_observation(problem.via_poses, _tangents(problem),
                                                                    problem.obstacles)
    return obs.copy()


_OBSERVATIONS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()  # problem -> its observation (122,)


def _tangents(problem):
    """The (K, 7) tangents the problem's NURBS interpolates (the scenario's, or their defaults)."""
    tangents = getattr(problem, "tangents", None)
    if tangents is None:  # until PathProblem exposes them: its NurbsPath holds the ones in use
        tangents = problem.tangents
    return tangents


def result_infos(
    result, weights: np.ndarray, clipped: np.ndarray, details: bool, fitness_bound: float
) -> dict[str, np.ndarray]:
    """Batched step infos of a PathResult, every value a new numpy array with the batch first.

    Args:
        result: the PathResult of B weight vectors.
        weights: (B, 16) float64, the weights that were evaluated.
        clipped: (B,) bool, whether each action was clipped into the action box.
        details: add "path" (B, n, 7) poses, "joints" (B, n, 6) [rad], "torques" (B, n, 6) [N m],
            "times" (B, n) [s] (the result must have been evaluated with details=True).
        fitness_bound: ``PathProblem.fitness_bound()`` of the problem evaluated, or (B,) each row's.

    Returns:
        dict of arrays: each cost term of :data:`nurbs_env.cost.TERMS` (B,) float64, "cost" (B,) (= "value",
        the minimised f), "fitness" (B,), "fitness_bound" (B,), "travel_time" (B,) [s] (= the "time"
        term), "collisions" (B,) int64, "clearance" (B,) [m], "ik_converged" (B,) bool,
        "weights" (B, 16), "clipped" (B,) bool, and the details when asked.
    """
    def np64(t: torch.Tensor) -> np.ndarray:
        return t.detach().to("cpu", torch.float64).numpy().copy()

    # the (B,) float figures in one conversion (one device copy, a row each), then the rest
    keys = (*TERMS, "cost", "fitness", "clearance")
    table = torch.stack([*(result.terms[key] for key in TERMS), result.cost, result.fitness, result.clearance])
    table = table.detach().to("cpu", torch.float64).numpy()  # (len(keys), B), a new array
    infos: dict[str, np.ndarray] = dict(zip(keys, table))
    infos["value"] = infos["cost"].copy()
    infos["fitness_bound"] = np.array(np.broadcast_to(np.asarray(fitness_bound, dtype=np.float64), table.shape[1:]))
    infos["travel_time"] = infos["time"].copy()
    infos["collisions"] = result.collisions.detach().cpu().numpy().astype(np.int64)
    infos["ik_converged"] = result.ik_converged.detach().cpu().numpy().astype(bool)
    infos["weights"] = np.array(weights, dtype=np.float64)
    infos["clipped"] = np.array(clipped, dtype=bool)
    if details:
        infos["path"] = np64(result.poses)
        infos["joints"] = np64(result.joints)
        infos["torques"] = np64(result.torques)
        infos["times"] = np64(result.times)
    return infos


def row(infos: dict[str, np.ndarray], i: int) -> dict[str, Any]:
    """Row ``i`` of batched infos as one env's info: scalars as Python numbers, arrays copied."""
    out: dict[str, Any] = {}
    for key, value in infos.items():
        item = value[i]
        out[key] = item.copy() if isinstance(item, np.ndarray) else item.item()
    return out
