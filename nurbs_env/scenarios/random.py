"""Seeded random scenarios: via points from a random walk in joint space, cylinders across the chords.

Everything random comes from one ``numpy.random.Generator`` (or an int seed): the same seed, robot and
settings give the identical scenario. The geometry is computed in float64 on the CPU whatever the
robot's device. The checks use :mod:`nurbs_env.collision`, which is pure geometry (torch only).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, fields as dataclass_fields

import numpy as np
import torch
from torch import Tensor

from ..collision import ArmObstacleModel, segment_cylinder_distance
from .scenario import Scenario

__all__ = ["RandomScenarioConfig", "random_scenario"]

_BATCH = 256  # joint vectors drawn per round
_OBSTACLE_BATCH = 32  # obstacle candidates per round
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

    Obstacles (vertical cylinders, each across one chord):
        obstacle_radius: radius r. crossing: horizontal chord-to-axis distance as fractions of r (< 1,
            so the chord passes through the cylinder). obstacle_half_height: extent above and below
            the chord point. via_clearance: least clearance of every via configuration (link capsules
            and end effector) to an obstacle, and (plus ``link_radius``) of the other chords.
        link_radius: capsule radius of the links for those checks, stored in the scenario.
        max_rounds: rounds of draws (256 joint vectors, 32 obstacle candidates) per via point and per
            obstacle; max_attempts: fresh via sequences tried when the obstacles do not fit.
    """

    joint_step: tuple[float, ...] = (1.2, 0.8, 0.8, 1.2, 0.8, 1.2)
    joint_margin: float = 0.05
    wrist_margin: float = 0.2
    reach: tuple[float, float] = (0.6, 1.35)
    height: tuple[float, float] = (-0.3, 1.0)
    step: tuple[float, float] = (0.35, 1.0)
    base_keepout: float = 0.3
    obstacle_radius: tuple[float, float] = (0.03, 0.08)
    crossing: tuple[float, float] = (0.25, 0.9)
    obstacle_half_height: tuple[float, float] = (0.15, 0.5)
    via_clearance: float = 0.02
    link_radius: float = 0.08
    max_rounds: int = 50
    max_attempts: int = 20

    def __post_init__(self) -> None:
        for f in dataclass_fields(self):
            value = getattr(self, f.name)
            if f.name == "joint_step":
                arr = np.asarray(value, dtype=np.float64)
                if arr.shape != (6,) or not np.all(np.isfinite(arr)) or np.any(arr <= 0):
                    raise ValueError(f"joint_step must be 6 finite numbers > 0 [rad]; got {value!r}")
                object.__setattr__(self, f.name, tuple(float(v) for v in arr))
            elif f.name in ("max_rounds", "max_attempts"):
                if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                    raise ValueError(f"{f.name} must be an int >= 1; got {value!r}")
            elif isinstance(f.default, tuple):
                object.__setattr__(self, f.name, _pair(value, f.name, low=-math.inf if f.name == "height" else 0.0))
            elif not (isinstance(value, (int, float)) and not isinstance(value, bool)
                      and math.isfinite(value) and value >= 0):
                raise ValueError(f"{f.name} must be a finite number >= 0; got {value!r}")
        if self.obstacle_radius[0] <= 0.0:
            raise ValueError(f"obstacle_radius must be > 0; got {self.obstacle_radius!r}")
        if self.crossing[1] >= 1.0:
            raise ValueError(f"crossing must be fractions of the radius below 1; got {self.crossing!r}")


def _pair(value, name: str, *, low: float) -> tuple[float, float]:
    try:
        lo, hi = (float(v) for v in value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a pair (low, high); got {value!r}") from None
    if not (math.isfinite(lo) and math.isfinite(hi) and low <= lo <= hi):
        raise ValueError(f"{name} must be a finite pair with {low:g} <= low <= high; got {value!r}")
    return lo, hi


def random_scenario(
    rng: np.random.Generator | int,
    robot,
    *,
    n_via: int = 7,
    n_obstacles: int | Sequence[int] = (0, 2),
    name: str | None = None,
    config: RandomScenarioConfig | None = None,
    **fields,
) -> Scenario:
    """A random, reachable scenario with each obstacle across one straight via-to-via segment.

    Via points: the first joint vector uniform inside the joint limits (joints 4 and 6 within
    [-pi, pi]), each next one the previous plus a uniform step of at most ``joint_step``; kept when
    the posture constraints of :class:`RandomScenarioConfig` hold at the via point and along the
    joint-space interpolation from the previous one. So no wrist (q5 keeps its sign), elbow (stays
    bent) or shoulder (stays off the base axis) singularity separates consecutive via points: a
    continuous joint path between them exists, the straight joint interpolation is one.

    Obstacles: ``n_obstacles`` of them, or a count drawn uniformly from the inclusive range
    ``(lo, hi)``. Each axis passes beside a point 30-70 % along a random chord, ``crossing * r`` from it
    horizontally, on the side away from the base axis: a path can then pass between robot and obstacle
    with the forearm (which trails towards the base) clear, as in ``paper-obstacle``. A path must bend by
    ``r + link_radius - distance`` to get past (0.105 m in ``paper-obstacle``). Every via configuration
    is collision-free; a collision-free path need not exist (the NURBS deviates from the chords by a few
    centimetres at typical weights): where one is needed, filter scenarios by evaluating them.

    Args:
        rng: a ``numpy.random.Generator`` or an int seed (no global randomness).
        robot: a :class:`nurbs_env.robots.Robot` with 6 joints (``joint_origins``, ``joint_limits``).
        n_via: number of via points (>= 2).
        name: the scenario name; default ``random-<seed>`` (``random`` for a Generator).
        config: geometry settings (default :class:`RandomScenarioConfig`).
        **fields: other :class:`Scenario` fields (``n_samples``, ``ik``, ...).

    Raises:
        ValueError: bad arguments, or constraints that no draw satisfies within the configured rounds.
    """
    seed = None
    if isinstance(rng, (int, np.integer)) and not isinstance(rng, bool):
        seed = int(rng)
        rng = np.random.default_rng(seed)
    elif not isinstance(rng, np.random.Generator):
        raise ValueError(f"rng must be a numpy.random.Generator or an int seed; got {rng!r}")
    if isinstance(n_via, bool) or not isinstance(n_via, int) or n_via < 2:
        raise ValueError(f"n_via must be an int >= 2; got {n_via!r}")
    if isinstance(n_obstacles, (int, np.integer)) and not isinstance(n_obstacles, bool):
        count_range = (int(n_obstacles), int(n_obstacles))
    else:
        count_range = tuple(int(v) for v in _pair(n_obstacles, "n_obstacles", low=0.0))
    if count_range[0] < 0:
        raise ValueError(f"n_obstacles must be >= 0; got {n_obstacles!r}")
    cfg = config if config is not None else RandomScenarioConfig()
    if not isinstance(cfg, RandomScenarioConfig):
        raise ValueError(f"config must be a RandomScenarioConfig; got {type(cfg).__name__}")
    if getattr(robot, "dof", None) != 6:
        raise ValueError(f"robot must have 6 joints; got dof={getattr(robot, 'dof', None)!r}")
    robot = robot.to(device="cpu", dtype=_F64)
    lo, hi = _joint_box(rng, robot.joint_limits.numpy(), cfg)

    count = int(rng.integers(count_range[0], count_range[1] + 1))
    for _ in range(cfg.max_attempts):
        via_q = _via_walk(rng, robot, n_via, lo, hi, cfg)  # (K, 6)
        obstacles = _obstacles(rng, robot, via_q, count, cfg)
        if obstacles is not None:
            break
    else:
        raise ValueError(f"could not fit {count} obstacle(s) across the chords of {cfg.max_attempts} random via "
                         f"sequences (radius {cfg.obstacle_radius}, via_clearance {cfg.via_clearance}); loosen them")

    label = f" (seed {seed})" if seed is not None else ""
    return Scenario(
        name=name if name is not None else (f"random-{seed}" if seed is not None else "random"),
        description=f"Random scenario{label}: {n_via} via points, {count} obstacle{'s' if count != 1 else ''}.",
        via_joints=tuple(tuple(float(v) for v in row) for row in via_q),
        obstacles=tuple(obstacles),
        link_radius=cfg.link_radius,
        **fields,
    )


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
            raise ValueError(f"no via point {k} found in {cfg.max_rounds} x {_BATCH} draws within reach={cfg.reach}, "
                             f"height={cfg.height}, step={cfg.step}, joint_step={cfg.joint_step}, "
                             f"base_keepout={cfg.base_keepout}; loosen them")
    return np.stack(via_q)


def _obstacles(rng, robot, via_q: np.ndarray, count: int, cfg: RandomScenarioConfig) -> list | None:
    """``count`` cylinders (x0, y0, r, z_min, z_max), each across one chord; None if one does not fit."""
    via = torch.from_numpy(via_q)  # (K, 6)
    origins = robot.joint_origins(via)  # (K, 7, 3)
    p_via = origins[:, -1, :].numpy()  # (K, 3)
    chord_a, chord_b = torch.from_numpy(p_via[:-1]), torch.from_numpy(p_via[1:])  # (K-1, 3)
    nb, out, used = _OBSTACLE_BATCH, [], []
    for _ in range(count):
        free = np.array([k for k in range(len(p_via) - 1) if k not in used] or range(len(p_via) - 1))
        for _ in range(cfg.max_rounds):
            seg = free[rng.integers(0, len(free), size=nb)]  # (nb,) which chord: an unused one while any is left
            chord = p_via[seg + 1] - p_via[seg]  # (nb, 3)
            c = p_via[seg] + rng.uniform(0.3, 0.7, (nb, 1)) * chord  # (nb, 3) points on the chords
            r = rng.uniform(*cfg.obstacle_radius, nb)
            flat = np.hypot(chord[:, 0], chord[:, 1])  # (nb,) horizontal extent of the chord
            normal = np.stack([-chord[:, 1], chord[:, 0]], axis=1) / np.maximum(flat, 1e-12)[:, None]  # (nb, 2)
            outward = np.where(np.sum(normal * c[:, :2], axis=1) >= 0.0, 1.0, -1.0)  # away from the base axis
            off = outward * rng.uniform(*cfg.crossing, nb) * r  # (nb,) signed chord-to-axis distance
            cand = np.stack([c[:, 0] + off * normal[:, 0], c[:, 1] + off * normal[:, 1], r,
                             c[:, 2] - rng.uniform(*cfg.obstacle_half_height, nb),
                             c[:, 2] + rng.uniform(*cfg.obstacle_half_height, nb)], axis=1)  # (nb, 5)
            ct = torch.from_numpy(cand)
            chords = segment_cylinder_distance(chord_a, chord_b, ct)  # (K-1, nb) every chord vs every candidate
            idx = torch.arange(nb)
            ok = (chords[seg, idx] < 0.0) & torch.from_numpy(flat >= 2.0 * cfg.obstacle_radius[1])
            chords[seg, idx] = math.inf  # the others must keep away: each obstacle blocks one chord
            ok &= chords.amin(dim=0) >= cfg.link_radius + cfg.via_clearance
            clear = ArmObstacleModel.build(robot, ct, cfg.link_radius).obstacle_clearance(via)  # (K, nb)
            ok &= clear.amin(dim=0) >= cfg.via_clearance
            ok &= torch.from_numpy(np.hypot(cand[:, 0], cand[:, 1]) >= r + cfg.base_keepout)
            hits = ok.nonzero()
            if len(hits):
                out.append(tuple(float(v) for v in cand[int(hits[0, 0])]))
                used.append(int(seg[int(hits[0, 0])]))
                break
        else:
            return None
    return out
