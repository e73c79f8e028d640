"""Seeded random scenarios that are solvable by construction: via points from a random walk in joint
space, cylinders across the all-equal-weights path beside a verified witness path.

Everything random comes from one ``numpy.random.Generator`` (or an int seed): the same seed, robot and
settings give the identical scenario. The geometry is computed in float64 on the CPU whatever the
robot's device. The checks use :mod:`nurbs_env.collision` and, for the witness, an evaluator: a callable
``(scenario, robot=robot) -> problem`` (``nurbs_env.PathProblem`` is one, the default that the root package
binds: the scenarios sit below the problem and do not import it).

Difficulty: ``n_obstacles`` and :attr:`RandomScenarioConfig.depth` (how deep [m] the all-equal arm
cuts into each obstacle, so how far a path must bend away from it: the deeper, the narrower the free
region); :data:`DIFFICULTIES` names three settings. ``python -m nurbs_env.scenarios.measure`` prints,
per difficulty, the share of generated scenarios with a verified witness and the share of uniformly
random weight vectors that are feasible.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, fields as dataclass_fields, replace

import numpy as np
import torch
from torch import Tensor

from ..collision import ArmObstacleModel, segment_cylinder_distance
from .scenario import MAX_OBSTACLES, MAX_VIA_POINTS, Scenario

__all__ = ["DIFFICULTIES", "RandomScenarioConfig", "default_evaluator", "random_scenario"]

_BATCH = 256  # joint vectors drawn per round
_PROPOSALS = 8  # obstacle proposals per round
# over (the witness is then verified by PathProblem.evaluate, which searches exactly)
_WALK_RETRIES = 3  # via walks that may find no next via point before the settings are blamed
_MAX_EXTENSION = 0.97  # |shoulder-to-wrist| / (upper arm + forearm) at most: the elbow stays bent
_INTERPOLATION_STEPS = 8  # joint-space checks between consecutive via points
_F64 = torch.float64


@dataclass(frozen=True)
class RandomScenarioConfig:
    """Geometry of :func:`random_scenario` (lengths [m], angles [rad]; pairs are (low, high)).

    Via points (a random walk in joint space):
        joint_step: largest change of each joint from one via point to the next.
        joint_margin: distance kept from the joint limits. wrist_margin: least ``|q5|`` (one sign for
            the whole scenario: no wrist flip between via points, no wrist singularity at them).
        reach: horizontal distance of the end effector from the base axis at the via points.
        height: height of every joint origin beyond the shoulder at the via points (and above
            ``height[0]`` between them).
        step: distance between consecutive via positions.
        base_keepout: least horizontal distance from the base axis of the chords between consecutive
            via positions, of the end effector along the joint interpolation between them, and of an
            obstacle's surface.

    Obstacles (vertical cylinders, each across the all-equal-weights path, beside a witness path):
        obstacle_radius: radius r. depth: penetration [m] of the all-equal arm (link capsules) into the
            obstacle, i.e. how far beyond the all-equal path a path must bend to pass it (larger is
            narrower; 0.105 m in ``paper-obstacle``). obstacle_half_height: extent above and below
            the path point. via_clearance: least clearance of the witness's arm (link capsules and end
            effector, every sample, so every via configuration too) to every obstacle.
        link_radius: capsule radius of the links for those checks, stored in the scenario.
        n_candidates: random weight vectors whose paths are tried as witnesses.
        max_rounds: rounds of draws (256 joint vectors, 8 obstacle proposals) per via point and per
            obstacle; max_attempts: fresh via sequences tried when the obstacles or the witness do not fit.
    """

    joint_step: tuple[float, ...] = (1.2, 0.8, 0.8, 1.2, 0.8, 1.2)
    joint_margin: float = 0.05
    wrist_margin: float = 0.2
    reach: tuple[float, float] = (0.6, 1.35)
    height: tuple[float, float] = (-0.3, 1.0)
    step: tuple[float, float] = (0.35, 1.0)
    base_keepout: float = 0.3
    obstacle_radius: tuple[float, float] = (0.03, 0.08)
    depth: tuple[float, float] = (0.01, 0.03)
    obstacle_half_height: tuple[float, float] = (0.05, 0.2)
    via_clearance: float = 0.005
    link_radius: float = 0.08
    n_candidates: int = 48
    max_rounds: int = 10
    max_attempts: int = 60

    def __post_init__(self) -> None:
        for f in dataclass_fields(self):
            value = getattr(self, f.name)
            if f.name == "joint_step":
                arr = np.asarray(value, dtype=np.float64)
                if arr.shape != (6,) or not np.all(np.isfinite(arr)) or np.any(arr <= 0):
                    raise ValueError(f"joint_step must be 6 finite numbers > 0 [rad]; got {value!r}")
                object.__setattr__(self, f.name, tuple(float(v) for v in arr))
            elif f.name in ("max_rounds", "max_attempts", "n_candidates"):
                if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                    raise ValueError(f"{f.name} must be an int >= 1; got {value!r}")
            elif isinstance(f.default, tuple):
                object.__setattr__(self, f.name, _pair(value, f.name, low=-math.inf if f.name == "height" else 0.0))
            elif not (isinstance(value, (int, float)) and not isinstance(value, bool)
                      and math.isfinite(value) and value >= 0):
                raise ValueError(f"{f.name} must be a finite number >= 0; got {value!r}")
        if self.obstacle_radius[0] <= 0.0:
            raise ValueError(f"obstacle_radius must be > 0; got {self.obstacle_radius!r}")
        if self.depth[0] <= 0.0:
            raise ValueError(f"depth must be > 0 [m] (the all-equal path must cut into the obstacle); got {self.depth!r}")


def _pair(value, name: str, *, low: float) -> tuple[float, float]:
    try:
        lo, hi = (float(v) for v in value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a pair (low, high); got {value!r}") from None
    if not (math.isfinite(lo) and math.isfinite(hi) and low <= lo <= hi):
        raise ValueError(f"{name} must be a finite pair with {low:g} <= low <= high; got {value!r}")
    return lo, hi


#: Named difficulties: (obstacle count range, config). "easy" obstacles leave a wide free region,
#: "hard" ones a narrow one. Measured (``python -m nurbs_env.scenarios.measure``, 12 scenarios each,
#: seeds 500-511; medium also seeds 0-249): every generated scenario carried a witness and blocked
#: the all-equal path when re-checked by ``PathProblem.evaluate``. With ``max_attempts=20``, 2 of the
#: 250 medium seeds (208, 212) and 1 of the 12 hard ones raised ``ValueError``; the medium two
#: generate with the default 60. Mean share of uniform random weight vectors that are feasible:
#: free 0.88, easy 0.25, medium 0.10 (0.075-0.081 over the 250), hard 0.022.
DIFFICULTIES: dict[str, tuple[tuple[int, int], RandomScenarioConfig]] = {
    "free": ((0, 0), RandomScenarioConfig()),
    "easy": ((1, 1), RandomScenarioConfig(depth=(0.003, 0.01))),
    "medium": ((1, 2), RandomScenarioConfig()),
    "hard": ((2, 2), RandomScenarioConfig(depth=(0.015, 0.03))),
}


def default_evaluator():
    """The evaluator :func:`random_scenario` uses when given none: ``nurbs_env.PathProblem``, bound by the root
    package (:mod:`nurbs_env._defaults`), so that this module does not import the problem."""
    from .._defaults import resolve

    return resolve("scenario evaluator")


def random_scenario(
    rng: np.random.Generator | int,
    robot,
    *,
    n_via: int = 7,
    n_obstacles: int | Sequence[int] = (0, 2),
    name: str | None = None,
    config: RandomScenarioConfig | None = None,
    evaluator=None,
    **fields,
) -> Scenario:
    """A random, reachable scenario, solvable by construction, whose obstacles block the all-equal path.

    Via points: the first joint vector uniform inside the joint limits (joints 4 and 6 within
    [-pi, pi]), each next one the previous plus a uniform step of at most ``joint_step``; kept when
    the posture constraints of :class:`RandomScenarioConfig` hold at the via point and along the
    joint-space interpolation from the previous one. So no wrist (q5 keeps its sign), elbow (stays
    bent) or shoulder (stays off the base axis) singularity separates consecutive via points: a
    continuous joint path between them exists, the straight joint interpolation is one.

    Obstacles: ``n_obstacles`` of them, or a count drawn uniformly from the inclusive range
    ``(lo, hi)``, each beside a point 30-70 % along a different via-to-via segment of the all-equal-
    weights path, so that the all-equal arm cuts into every one of them (each obstacle alone blocks the
    all-equal path), on the side away from a candidate path that keeps ``via_clearance`` from all of
    them (see :class:`RandomScenarioConfig`, ``depth``).

    Witness: the returned scenario's ``witness`` holds weights whose path ``PathProblem.evaluate``
    found collision-free and IK-feasible on it (the fittest such candidate); with obstacles, the same
    call found the all-equal path in collision. Via sequences where that fails are redrawn.

    Args:
        rng: a ``numpy.random.Generator`` or an int seed (no global randomness).
        robot: a :class:`nurbs_env.robots.Robot` with 6 joints (``joint_origins``, ``joint_limits``).
        n_via: number of via points (>= 2).
        name: the scenario name; default ``random-<seed>`` (``random`` for a Generator).
        config: geometry settings (default :class:`RandomScenarioConfig`).
        evaluator: what checks the candidate paths and the witness, ``(scenario, robot=robot) -> problem`` with
            the problem's ``dim``, ``u_via`` (K,) and ``evaluate(weights (B, 16), details=False)`` returning a
            :class:`~nurbs_env.PathResult`; default :func:`default_evaluator` (``nurbs_env.PathProblem``).
        **fields: other :class:`Scenario` fields (``n_samples``, ``ik``, ...).

    Raises:
        ValueError: bad arguments, or constraints (a verified witness included) that no draw satisfies
            within the configured rounds and attempts.
    """
    seed = None
    if isinstance(rng, (int, np.integer)) and not isinstance(rng, bool):
        seed = int(rng)
        rng = np.random.default_rng(seed)
    elif not isinstance(rng, np.random.Generator):
        raise ValueError(f"rng must be a numpy.random.Generator or an int seed; got {rng!r}")
    if isinstance(n_via, bool) or not isinstance(n_via, int) or not 2 <= n_via <= MAX_VIA_POINTS:
        raise ValueError(f"n_via must be an int in [2, {MAX_VIA_POINTS}] (the scenario's bound on via points); "
                         f"got {n_via!r}")
    if isinstance(n_obstacles, (int, np.integer)) and not isinstance(n_obstacles, bool):
        count_range = (int(n_obstacles), int(n_obstacles))
    else:
        count_range = tuple(int(v) for v in _pair(n_obstacles, "n_obstacles", low=0.0))
    if count_range[0] < 0 or count_range[1] > MAX_OBSTACLES:
        raise ValueError(f"n_obstacles must lie in [0, {MAX_OBSTACLES:,}] (the scenario's bound on obstacles); "
                         f"got {n_obstacles!r}")
    cfg = config if config is not None else RandomScenarioConfig()
    if not isinstance(cfg, RandomScenarioConfig):
        raise ValueError(f"config must be a RandomScenarioConfig; got {type(cfg).__name__}")
    if getattr(robot, "dof", None) != 6:
        raise ValueError(f"robot must have 6 joints; got dof={getattr(robot, 'dof', None)!r}")
    evaluator = default_evaluator() if evaluator is None else evaluator
    if not callable(evaluator):
        raise ValueError(f"evaluator must be a callable (scenario, robot=robot) -> problem, e.g. nurbs_env.PathProblem; "
                         f"got {evaluator!r}")
    robot = robot.to(device="cpu", dtype=_F64)
    lo, hi = _joint_box(rng, robot.joint_limits.numpy(), cfg)

    count = int(rng.integers(count_range[0], count_range[1] + 1))
    label = f" (seed {seed})" if seed is not None else ""
    walk_failures = 0
    for _ in range(cfg.max_attempts):
        try:
            via_q = _via_walk(rng, robot, n_via, lo, hi, cfg)  # (K, 6)
        except _NoViaPoint:
            walk_failures += 1
            if walk_failures >= _WALK_RETRIES:  # the via constraints, not bad luck
                raise
            continue
        scenario = Scenario(
            name=name if name is not None else (f"random-{seed}" if seed is not None else "random"),
            description=f"Random scenario{label}: {n_via} via points, {count} obstacle{'s' if count != 1 else ''}.",
            via_joints=tuple(tuple(float(v) for v in row) for row in via_q),
            link_radius=cfg.link_radius,
            **fields,
        )
        placed = _solvable_obstacles(rng, robot, scenario, count, cfg, evaluator)
        if placed is None:
            continue
        scenario = replace(scenario, obstacles=tuple(placed[0]))
        witness = _verified_witness(robot, scenario, placed[1], evaluator)
        if witness is not None:
            return replace(scenario, witness=witness)
    raise ValueError(f"could not place {count} obstacle(s) beside a verified witness path in {cfg.max_attempts} "
                     f"random via sequences (radius {cfg.obstacle_radius}, depth {cfg.depth}, "
                     f"via_clearance {cfg.via_clearance}); loosen them")


class _NoViaPoint(ValueError):
    """A via walk that found no next via point (the generator starts a new walk)."""


def _joint_box(rng: np.random.Generator, limits: np.ndarray, cfg: RandomScenarioConfig):
    """Lower and upper joint bounds (6,) of the walk: limits less the margin, wrists within [-pi, pi],
    q5 on one random side of the wrist singularity."""
    lo, hi = limits[0] + cfg.joint_margin, limits[1] - cfg.joint_margin
    lo[[3, 5]], hi[[3, 5]] = np.maximum(lo[[3, 5]], -math.pi), np.minimum(hi[[3, 5]], math.pi)
    if rng.uniform() < 0.5:
        lo[4] = max(lo[4], cfg.wrist_margin)
    else:
        hi[4] = min(hi[4], -cfg.wrist_margin)
    if np.any(lo >= hi):
        raise ValueError(f"joint_margin {cfg.joint_margin} / wrist_margin {cfg.wrist_margin} leave no joint "
                         f"range inside the robot's limits {limits.tolist()}")
    return lo, hi


def _posture_ok(origins: Tensor, reach: tuple[float, float], height: tuple[float, float]) -> Tensor:
    """(..., 7, 3) joint origins -> (...,) bool: end-effector reach, heights and a bent elbow."""
    p = origins[..., -1, :]  # (..., 3) flange = wrist centre
    rho = p[..., :2].norm(dim=-1)
    z = origins[..., 2:, 2]  # (..., 5) joint origins beyond the shoulder
    upper = (origins[..., 3, :] - origins[..., 2, :]).norm(dim=-1)
    fore = (origins[..., -1, :] - origins[..., 3, :]).norm(dim=-1)
    span = (origins[..., -1, :] - origins[..., 2, :]).norm(dim=-1)
    return ((rho >= reach[0]) & (rho <= reach[1]) & ((z >= height[0]) & (z <= height[1])).all(-1)
            & (span <= _MAX_EXTENSION * (upper + fore)))


def _via_walk(rng, robot, n_via: int, lo: np.ndarray, hi: np.ndarray, cfg: RandomScenarioConfig) -> np.ndarray:
    """(K, 6) via joint vectors satisfying the via-point constraints."""
    delta = np.asarray(cfg.joint_step)
    keepout = torch.tensor([[0.0, 0.0, cfg.base_keepout, -1e6, 1e6]], dtype=_F64)  # the base axis, widened
    s = torch.linspace(0.0, 1.0, _INTERPOLATION_STEPS + 1, dtype=_F64)[1:-1]  # (S,) interior fractions
    between = ((cfg.base_keepout, math.inf), (cfg.height[0], math.inf))  # constraints between via points
    via_q: list[np.ndarray] = []
    for k in range(n_via):
        for _ in range(cfg.max_rounds):
            q = rng.uniform(lo, hi, (_BATCH, 6)) if k == 0 else via_q[-1] + rng.uniform(-delta, delta, (_BATCH, 6))
            qt = torch.from_numpy(q)
            origins = robot.joint_origins(qt)  # (_BATCH, 7, 3)
            ok = torch.from_numpy(np.all((q >= lo) & (q <= hi), axis=1)) & _posture_ok(origins, cfg.reach, cfg.height)
            if k > 0:
                q_prev = torch.from_numpy(via_q[-1])
                prev = robot.joint_origins(q_prev)[-1].expand(_BATCH, 3)  # (_BATCH, 3)
                p = origins[:, -1, :]
                dist = (p - prev).norm(dim=-1)
                ok &= (dist >= cfg.step[0]) & (dist <= cfg.step[1])
                ok &= segment_cylinder_distance(prev, p, keepout)[:, 0] >= 0.0
                q_mid = q_prev + s[:, None, None] * (qt - q_prev)  # (S, _BATCH, 6)
                ok &= _posture_ok(robot.joint_origins(q_mid), *between).all(dim=0)
            hits = ok.nonzero()
            if len(hits):
                via_q.append(q[int(hits[0, 0])])
                break
        else:
            raise _NoViaPoint(f"no via point {k} found in {cfg.max_rounds} x {_BATCH} draws within reach={cfg.reach}, "
                             f"height={cfg.height}, step={cfg.step}, joint_step={cfg.joint_step}, "
                             f"base_keepout={cfg.base_keepout}; loosen them")
    return np.stack(via_q)


def _candidates(rng: np.random.Generator, n: int, dim: int, bounds: tuple[float, float]) -> np.ndarray:
    """(n + 1, dim) weights: all-equal first, then thirds uniform, log-uniform and at the corners of the box."""
    lo, hi = bounds
    k = n // 3
    uniform = rng.uniform(lo, hi, (n - 2 * k, dim))
    log_uniform = np.exp(rng.uniform(math.log(lo), math.log(hi), (k, dim)))
    corners = np.where(rng.uniform(size=(k, dim)) < 0.5, lo, hi)
    return np.vstack([np.full((1, dim), lo), uniform, log_uniform, corners])


def _clearance(robot, joints: Tensor, cylinders: Tensor, link_radius: float) -> Tensor:
    """(..., M) clearance [m] of the arm at joints (..., 6) to each cylinder (M, 5): the one place this
    module asks :mod:`nurbs_env.collision` about the whole arm (:class:`ArmObstacleModel`)."""
    return ArmObstacleModel.build(robot, cylinders, link_radius).obstacle_clearance(joints)


def _solvable_obstacles(rng, robot, scenario: Scenario, count: int, cfg: RandomScenarioConfig, evaluator):
    """Obstacles across the all-equal-weights path that candidate witness paths pass.

    The paths of ``cfg.n_candidates`` random weight vectors (and of all-equal weights, the first row)
    are evaluated once on the obstacle-free scenario. Each obstacle's axis lies beside a point ``c`` of
    the all-equal path 30-70 % along a via-to-via segment (a different one per obstacle while there are
    enough), ``r + link_radius - depth`` from ``c`` along the path's horizontal normal, away from the
    base axis: the all-equal arm cuts ``depth`` into it. A proposal is kept when some still-alive
    candidate keeps ``via_clearance`` from it (link capsules and end effector at every sample); the
    candidates that do stay alive.

    Returns:
        (obstacles list of (x0, y0, r, z_min, z_max), alive candidate weights (A, 16)), or None when an
        obstacle does not fit in ``cfg.max_rounds`` rounds.
    """
    problem = evaluator(scenario, robot=robot)
    weights = _candidates(rng, cfg.n_candidates, problem.dim, scenario.weight_bounds)  # (C+1, 16)
    result = problem.evaluate(weights, details=True)
    feasible = result.ik_converged.numpy()  # (C+1,)
    if count == 0 or not feasible[0]:  # no obstacle to place / the all-equal path is not IK-feasible
        return ([], weights[1:][feasible[1:]]) if count == 0 else None
    joints = result.joints  # (C+1, n, 6)
    xyz = result.poses[..., :3].numpy()  # (C+1, n, 3) end-effector path
    u, u_via = result.u.numpy(), problem.u_via.numpy()  # (n,), (K,)
    alive = feasible.copy()
    alive[0] = False
    lr, nb = cfg.link_radius, _PROPOSALS
    out: list[tuple[float, ...]] = []
    segments = rng.permutation(len(u_via) - 1)
    tangent = np.gradient(xyz[0, :, :2], axis=0)  # (n, 2) horizontal direction of the all-equal path
    normal = np.stack([-tangent[:, 1], tangent[:, 0]], axis=1)
    normal /= np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-12)
    normal *= np.where(np.sum(normal * xyz[0, :, :2], axis=1) >= 0.0, 1.0, -1.0)[:, None]  # away from the base axis
    for j in range(count):
        k = segments[j % len(segments)]
        inside = np.flatnonzero((u >= u_via[k] + 0.3 * (u_via[k + 1] - u_via[k]))
                                & (u <= u_via[k] + 0.7 * (u_via[k + 1] - u_via[k])))
        for _ in range(cfg.max_rounds):
            live = np.flatnonzero(alive)
            if not len(live) or not len(inside):
                return None
            i = inside[rng.integers(0, len(inside), nb)]  # (nb,) samples of the all-equal path
            c, r = xyz[0, i], rng.uniform(*cfg.obstacle_radius, nb)  # (nb, 3), (nb,)
            off = r + lr - rng.uniform(*cfg.depth, nb)  # (nb,) axis beyond c: the all-equal arm cuts in by depth
            cand = np.stack([c[:, 0] + off * normal[i, 0], c[:, 1] + off * normal[i, 1], r,
                             c[:, 2] - rng.uniform(*cfg.obstacle_half_height, nb),
                             c[:, 2] + rng.uniform(*cfg.obstacle_half_height, nb)], axis=1)  # (nb, 5)
            cyl = torch.from_numpy(cand)
            clear = _clearance(robot, joints[np.r_[0, live]], cyl, lr).amin(dim=1).numpy()  # (1 + A, nb)
            passes = clear[1:] >= cfg.via_clearance  # (A, nb) candidates that keep clear of each proposal
            ok = (clear[0] < 0.0) & passes.any(axis=0) & (np.hypot(cand[:, 0], cand[:, 1]) >= r + cfg.base_keepout)
            hits = np.flatnonzero(ok)
            if len(hits):
                h = int(hits[passes[:, hits].sum(axis=0).argmax()])  # the proposal most candidates pass
                out.append(tuple(float(v) for v in cand[h]))
                alive[live] = passes[:, h]
                break
        else:
            return None
    return out, weights[alive]


def _verified_witness(robot, scenario: Scenario, candidates: np.ndarray, evaluator) -> tuple[float, ...] | None:
    """The fittest of ``candidates`` (A, 16) that the evaluator's problem finds collision-free and
    IK-feasible on ``scenario``, provided the all-equal-weights path collides there (when it has
    obstacles); None otherwise."""
    if not len(candidates):
        return None
    problem = evaluator(scenario, robot=robot)
    lo = scenario.weight_bounds[0]
    result = problem.evaluate(np.vstack([np.full((1, problem.dim), lo), candidates]))
    if scenario.obstacles and int(result.collisions[0]) == 0:
        return None
    ok = ((result.collisions == 0) & result.ik_converged).numpy()[1:]  # (A,)
    if not ok.any():
        return None
    fitness = np.where(ok, result.fitness.numpy()[1:], -np.inf)
    return tuple(float(v) for v in candidates[int(np.argmax(fitness))])
