"""The :class:`Scenario` data of one path-planning task, validated on construction.

A scenario holds numbers only (tuples of floats, no tensors, no robot): the problem converts them to
tensors and computes via poses by forward kinematics where via joints are given. Units: joint angles
[rad], joint speeds [rad/s], accelerations [rad/s^2], lengths [m], quaternions (w, x, y, z) unit norm.
Every check raises :class:`ScenarioError` (a ``ValueError``) naming the field in the TOML spelling
(``obstacles[1].radius``, ``ik.damping``, ``via_joints[3]``); the TOML loader adds the file.
"""

from __future__ import annotations

import math
import numbers
import unicodedata
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

__all__ = [
    "DOF", "IK_METHODS", "IK_POS_TOL_RANGE", "IK_ROT_TOL_RANGE", "LENGTH_LIMIT", "MAX_IK_ITERATIONS",
    "MAX_OBSTACLES", "MAX_VIA_POINTS", "VELOCITY_LIMIT_RANGE", "ACCELERATION_LIMIT_RANGE", "TORQUE_LIMIT_RANGE",
    "CURVE_DERIVATIVE_LIMIT", "MAX_DESCRIPTION_LENGTH", "MAX_NAME_LENGTH", "MAX_SAMPLES", "MAX_WEIGHT_RATIO",
    "MIN_SAMPLES", "OBSTACLE_COLUMNS",
    "POSE_DIM", "WEIGHT_RANGE", "IKSettings", "Scenario", "ScenarioError",
]

DOF = 6  #: joints of the arm (the KR15)
POSE_DIM = 7  #: x, y, z [m], qw, qx, qy, qz
OBSTACLE_COLUMNS = ("x", "y", "radius", "z_min", "z_max")  #: one obstacle row (x0, y0, r, z_min, z_max) [m]
IK_METHODS = ("analytic", "iterative")
#: Time laws of the path problem (:mod:`nurbs_env.time_law`).
TIME_LAWS = ("speed", "topp")
_QUAT_TOL = 1e-3  # how far from unit norm a given quaternion may be; it is normalised on construction

MIN_SAMPLES = 3
"""Fewest curve samples: the joint velocities (a central difference) need an interior sample, and with
2 samples the path is the chord between the end points (the via points in between are not sampled)."""
MAX_SAMPLES = 100_000
"""Most curve samples. Building a PathProblem takes about 2.2 kB per sample (221 MB measured at
n = 100,000) and evaluating one weight vector about 1.8 kB per sample at large n (measured at
n = 1,000 and 10,000), so 100,000 samples need about 220 MB to build and 200 MB per weight vector,
which one evaluation chunk still holds (:data:`nurbs_env.problem.MEMORY_BUDGET`, 256 MB); 10 million
took 7.9 GB before failing."""
MAX_WEIGHT_RATIO = 1e10
"""Largest upper / lower weight bound. The 16 x 16 interpolation solve loses accuracy in proportion to
the weight ratio R: at the via points the curve misses the via poses by about 6e-18 R m (float64,
paper-obstacle, weights at the bounds: 6e-10 m at R = 1e8, 6e-8 m at 1e10, 5e-6 m at 1e12, 2e-4 m at
1e14); 1e10 keeps that miss 100 times below the IK's position tolerance."""
WEIGHT_RANGE = (1e-100, 1e100)
"""Weights (and so their bounds) stay inside this range, where their powers in the rational basis
stay finite in float64 (the curve depends only on the ratios of the weights)."""
LENGTH_LIMIT = 100.0
"""Largest absolute obstacle coordinate and largest obstacle or link radius [m]. The KR15 reaches 1.6 m;
anything beyond 100 m is a unit mistake (mm for m), and values near the float64 range turn the
clearance into inf and break the figures."""
MAX_VIA_POINTS = 100
"""Most via points K. Building a PathProblem grows about quadratically in K (measured, one core,
n = 100: 0.46 s at K = 50, 1.4 s and 19 MB at K = 100, 6.6 s and 107 MB at K = 200; about 14 ms per via
point at K = 100) and each weight vector then costs about 6 ms at K = 100. The paper's scenarios and
the suites use 7."""
MAX_OBSTACLES = 1_000
"""Most obstacles M. Each obstacle costs about 18 us and 19 kB per weight vector at n = 100 samples
(measured, one core: 8 weight vectors in 0.14 s and 150 MB at M = 1,000, 0.47 s and 450 MB at M = 3,000;
both grow in proportion to n). The paper uses 1 obstacle, the suites at most 2."""
MAX_IK_ITERATIONS = 1_000
"""Most iterations of the iterative IK per sample. A sample that never converges costs about 0.8 us
per iteration (measured, one core), so 1,000 iterations bound it to 0.8 ms: 80 ms per weight vector at
n = 100. The default is 100; the damped least squares converges in a few iterations near a solution."""
IK_POS_TOL_RANGE = (1e-10, 1e-2)
"""Allowed ``ik.pos_tol`` [m]. Below 1e-10 m the test is lost in rounding (float64 forward kinematics
of a 1.6 m arm is accurate to about 1e-15 m, and the joint tracking's test allows 1e-12 m of rounding);
above 1 cm the tracked arm may leave the planned curve by more than an eighth of the link radius."""
IK_ROT_TOL_RANGE = (1e-10, 1e-1)
"""Allowed ``ik.rot_tol`` [rad]: the same rounding floor as the position; above 0.1 rad (5.7 degrees)
the IK's orientation no longer follows the planned curve's."""
VELOCITY_LIMIT_RANGE = (1e-3, 1e3)
"""Allowed ``velocity_limits`` [rad/s]. The KR15's rated speeds are 2.7-10.7 rad/s; 1e-3..1e3 covers every
arm (a limit given in deg/s for rad/s is still inside) and keeps the time law finite: at 1e-300 rad/s the
TOPP time law's s'^2 overflows and the cost is NaN."""
ACCELERATION_LIMIT_RANGE = (1e-3, 1e5)
"""Allowed ``acceleration_limits`` [rad/s^2]. The KR15's defaults are 5.4-21.5 rad/s^2
(:data:`nurbs_env.robots.kr15.ACCELERATION_LIMITS`); outside 1e-3..1e5 a path of one radian takes more than
an hour or less than 10 ms, a unit mistake rather than an arm."""
TORQUE_LIMIT_RANGE = (1e-3, 1e6)
"""Allowed ``torque_limits`` [N m]. The KR15 holds at most about 1,300 N m of gravity torque on a joint;
1e6 N m is beyond any industrial arm. Torque limits must also hold the arm against gravity at every via point
(:class:`nurbs_env.PathProblem` checks it with the robot's dynamics): a path through a via point where gravity
alone exceeds a limit cannot be followed, its time and cost are inf."""
CURVE_DERIVATIVE_LIMIT = 1e4
"""Largest absolute component of ``tangents`` (per unit of u) and ``end_curvatures`` (per unit of u^2). The
default tangents are at most the total chord length of the via points per unit of u (chord-length
parameters): a few units for the paper's, at most about 300 for 100 via points the KR15 reaches (1.6 m);
beyond 1e4 the curve leaves every arm's reach by orders of magnitude, and at 1e300 it overflows to NaN."""
MAX_NAME_LENGTH = 200
"""Longest scenario name, in characters (a name is printed in listings, tables and figure titles)."""
MAX_DESCRIPTION_LENGTH = 100_000
"""Longest description, in characters."""

Matrix = tuple[tuple[float, ...], ...]
_VIA_WHY = "building the problem grows about quadratically in K: 1.4 s at 100, 6.6 s at 200"


class ScenarioError(ValueError):
    """A malformed or out-of-range scenario value: ``field`` names it, ``source`` the file (or None)."""

    def __init__(self, field: str, message: str, source: str | None = None) -> None:
        self.field, self.message, self.source = field, message, source
        super().__init__((f"{source}: " if source else "") + f"{field} {message}")

    def with_source(self, source: str) -> ScenarioError:
        return ScenarioError(self.field, self.message, source)


# ---------------------------------------------------------------- value checks (shared with the TOML loader)


def _is_number(x) -> bool:
    return isinstance(x, numbers.Real) and not isinstance(x, (bool, np.bool_))


def real(value, name: str, *, low: float | None = None, high: float | None = None, strict: bool = False,
         unit: str = "", why: str = "") -> float:
    """A finite float, optionally bounded below (``> low`` if strict else ``>= low``) and above; ``why``
    (the reason for the bounds) is appended to the message."""
    u = f" [{unit}]" if unit else ""
    if why:
        u += f" ({why})"
    if not _is_number(value) or not math.isfinite(float(value)):
        raise ScenarioError(name, f"must be a finite number{u}; got {value!r}")
    v = float(value)
    if low is not None and (v <= low if strict else v < low):
        raise ScenarioError(name, f"must be {'>' if strict else '>='} {low:g}{u}; got {v!r}")
    if high is not None and v > high:
        raise ScenarioError(name, f"must be <= {high:g}{u}; got {v!r}")
    return v


def integer(value, name: str, *, low: int, high: int | None = None, why: str = "") -> int:
    """An integer >= ``low`` (and <= ``high`` when given); ``why`` is appended to the message."""
    expect = f">= {low}" if high is None else f"in [{low}, {high:,}]"
    if why:
        expect += f" ({why})"
    if not isinstance(value, (numbers.Integral,)) or isinstance(value, (bool, np.bool_)):
        raise ScenarioError(name, f"must be an integer {expect}; got {value!r}")
    if int(value) < low or (high is not None and int(value) > high):
        raise ScenarioError(name, f"must be an integer {expect}; got {int(value)}")
    return int(value)


def vector(value, name: str, length: int, *, positive: bool = False, unit: str = "",
           within: tuple[float, float] | None = None, why: str = "") -> tuple[float, ...]:
    """``length`` finite floats (> 0 if ``positive``; inside the closed range ``within`` when given, ``why``
    its reason)."""
    if isinstance(value, (str, bytes)) or not isinstance(value, (Sequence, np.ndarray)):
        raise ScenarioError(name, f"must be a list of {length} numbers; got {value!r}")
    if len(value) != length:
        raise ScenarioError(name, f"must have {length} numbers; got {len(value)}: {_short(value)}")
    out = tuple(real(v, f"{name}[{j}]", low=0.0 if positive else None, strict=positive, unit=unit)
                for j, v in enumerate(value))
    if within is not None:
        lo, hi = within
        for j, v in enumerate(out):
            if not lo <= v <= hi:
                u = f" [{unit}]" if unit else ""
                raise ScenarioError(f"{name}[{j}]", f"must lie in [{lo:g}, {hi:g}]{u} ({why}); got {v!r}")
    return out


def matrix(value, name: str, cols: int, *, rows: int | None = None, min_rows: int = 0, unit: str = "",
           max_rows: int | None = None, why: str = "", within: tuple[float, float] | None = None,
           within_why: str = "") -> Matrix:
    if isinstance(value, (str, bytes)) or not isinstance(value, (Sequence, np.ndarray)):
        raise ScenarioError(name, f"must be a list of rows of {cols} numbers; got {value!r}")
    if max_rows is not None and len(value) > max_rows:
        raise ScenarioError(name, f"must have at most {max_rows:,} rows ({why}); got {len(value)!r} rows")
    if rows is not None and len(value) != rows:
        raise ScenarioError(name, f"must have {rows} rows of {cols} numbers; got {len(value)} rows")
    if len(value) < min_rows:
        raise ScenarioError(name, f"must have at least {min_rows} rows; got {len(value)}")
    return tuple(vector(row, f"{name}[{i}]", cols, unit=unit, within=within, why=within_why)
                 for i, row in enumerate(value))


def _short(value, limit: int = 80) -> str:
    s = repr(list(value) if isinstance(value, (tuple, np.ndarray)) else value)
    return s if len(s) <= limit else s[: limit - 3] + "..."


# ---------------------------------------------------------------- the data


@dataclass(frozen=True)
class IKSettings:
    """Inverse-kinematics settings of the path problem (Section 3.2; defaults may be retuned).

    Attributes:
        method: "analytic" (closed form near the interpolated via joints, checked and refined by the
            iterative IK) or "iterative" (the damped pseudo-inverse alone).
        max_iterations: iteration limit of the iterative IK; also sets f_s = 10 n max_iterations.
        pos_tol: position tolerance [m]. rot_tol: orientation tolerance [rad].
        damping: damped-least-squares floor lambda > 0 of the iterative IK. Measured on 1,000 random
            weight vectors of paper-free with method "iterative": 1e-4 fails 0.8 % of paths, 1e-3 4.1 %,
            1e-2 all of them (the samples near q5 = 0 run to the iteration limit); "analytic" 0.5 %
            (all joint-range violations of the wrist's whole-turn spin), at a third of the time.
        jump_threshold: largest joint change between consecutive samples [rad] before the joint path
            counts as an IK failure. Default 2.0: above every single-sample change measured on 2,000
            random weight vectors of the paper's scenarios (at most 1.57 rad, the wrist spinning near
            q5 = 0 with the flip branch chosen) and below pi, the size of a wrist-branch switch.
    """

    method: str = "analytic"
    max_iterations: int = 100
    pos_tol: float = 1e-5
    rot_tol: float = 1e-4
    damping: float = 1e-4
    jump_threshold: float = 2.0

    def __post_init__(self) -> None:
        if self.method not in IK_METHODS:
            raise ScenarioError("ik.method", f"must be one of {', '.join(map(repr, IK_METHODS))}; got {self.method!r}")
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731
        set_("max_iterations", integer(self.max_iterations, "ik.max_iterations", low=1, high=MAX_IK_ITERATIONS,
                                       why="about 0.8 us per sample and iteration where the IK fails"))
        set_("pos_tol", real(self.pos_tol, "ik.pos_tol", low=IK_POS_TOL_RANGE[0], high=IK_POS_TOL_RANGE[1], unit="m",
                             why="below, float64 rounding; above, the arm leaves the planned curve"))
        set_("rot_tol", real(self.rot_tol, "ik.rot_tol", low=IK_ROT_TOL_RANGE[0], high=IK_ROT_TOL_RANGE[1],
                             unit="rad", why="below, float64 rounding; above, the arm leaves the planned curve"))
        set_("damping", real(self.damping, "ik.damping", low=0.0, strict=True))
        set_("jump_threshold", real(self.jump_threshold, "ik.jump_threshold", low=0.0, strict=True, unit="rad"))


@dataclass(frozen=True)
class Scenario:
    """One path-planning task: via points, obstacles and the settings of the path problem.

    Attributes:
        name: identifier (a built-in's file stem). description: free text; its first line is the summary.
        via_joints: (K, 6) joint vectors [rad] of the via points, or None. Exactly one of via_joints /
            via_poses is given; the problem maps joints to poses by forward kinematics.
        via_poses: (K, 7) via poses (x, y, z [m] within +-:data:`LENGTH_LIMIT`, qw, qx, qy, qz), or None;
            quaternions are normalised.
        tangents: (K, 7) assigned curve derivatives d X / d u at the via points (components within
            +-:data:`CURVE_DERIVATIVE_LIMIT`), or None for the default
            (X_{k+1} - X_{k-1}) / (u_{k+1} - u_{k-1}), one-sided at the ends.
        end_curvatures: (2, 7) second derivatives at u_0 and u_{K-1} (components within
            +-:data:`CURVE_DERIVATIVE_LIMIT`), or None for zeros.
        obstacles: (M, 5) vertical solid cylinders (x0, y0, r, z_min, z_max) [m], M >= 0.
        n_samples: samples along the curve, in [:data:`MIN_SAMPLES`, :data:`MAX_SAMPLES`] = [3, 100,000].
        weight_bounds: (lower, upper), 0 < lower < upper, upper / lower <= :data:`MAX_WEIGHT_RATIO`, both
            inside :data:`WEIGHT_RANGE`.
        link_radius: radius [m] of the link capsules (in [0, :data:`LENGTH_LIMIT`]); the motion between
            samples is certified collision-free or not by :class:`nurbs_env.collision.ArmObstacleModel`
            (no sub-step count).
        ik: :class:`IKSettings`.
        velocity_limits: (6,) joint speed limits [rad/s] in :data:`VELOCITY_LIMIT_RANGE`, or None for the robot's.
        acceleration_limits: (6,) joint acceleration limits [rad/s^2] in :data:`ACCELERATION_LIMIT_RANGE`, or None (``time_law = "speed"``:
            speed limits only; ``"topp"``: the robot's defaults, :data:`nurbs_env.robots.kr15.ACCELERATION_LIMITS`).
        time_law: ``"speed"`` (the paper's f_t, Eq. 18) or ``"topp"`` (time-optimal under velocity,
            acceleration and torque limits, :mod:`nurbs_env.time_law`).
        torque_limits: (6,) joint torque limits [N m] in :data:`TORQUE_LIMIT_RANGE` for ``time_law = "topp"``, or
            None (none); they must hold the arm against gravity at the via points (checked by the problem).
        witness: (2K + 2,) NURBS weights inside ``weight_bounds`` of a path known to be collision-free
            and IK-feasible (``PathProblem.evaluate`` verified it when the scenario was made, as
            :func:`~nurbs_env.scenarios.random_scenario` does), or None where none is known.

    Arrays may be given as lists or numpy arrays; they are stored as tuples of floats.
    """

    name: str
    via_joints: Matrix | None = None
    via_poses: Matrix | None = None
    description: str = ""
    tangents: Matrix | None = None
    end_curvatures: Matrix | None = None
    obstacles: Matrix = ()
    n_samples: int = 100
    weight_bounds: tuple[float, float] = (1.0, 10.0)
    link_radius: float = 0.08
    ik: IKSettings = field(default_factory=IKSettings)
    velocity_limits: tuple[float, ...] | None = None
    acceleration_limits: tuple[float, ...] | None = None
    time_law: str = "speed"
    torque_limits: tuple[float, ...] | None = None
    witness: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731
        if not isinstance(self.name, str) or not self.name.strip():
            raise ScenarioError("name", f"must be a non-empty string; got {self.name!r}")
        _check_text(self.name, "name", MAX_NAME_LENGTH, allowed="")
        if not isinstance(self.description, str):
            raise ScenarioError("description", f"must be a string; got {self.description!r}")
        _check_text(self.description, "description", MAX_DESCRIPTION_LENGTH, allowed="\n\t")
        if (self.via_joints is None) == (self.via_poses is None):
            both = "both are given" if self.via_joints is not None else "neither is given"
            raise ScenarioError("via_joints", f"or via_poses must be given, exactly one of them; {both}")
        if self.via_joints is not None:
            q = matrix(self.via_joints, "via_joints", DOF, min_rows=2, unit="rad", max_rows=MAX_VIA_POINTS,
                       why=_VIA_WHY)
            _distinct_rows(q, "via_joints")
            set_("via_joints", q)
            k = len(q)
        else:
            poses = tuple(_unit_pose(row, i) for i, row in enumerate(
                matrix(self.via_poses, "via_poses", POSE_DIM, min_rows=2, max_rows=MAX_VIA_POINTS, why=_VIA_WHY)))
            for i, row in enumerate(poses):
                for c, v in zip("xyz", row[:3]):
                    if abs(v) > LENGTH_LIMIT:
                        raise ScenarioError(f"via_poses[{i}].{c}", f"must lie in [{-LENGTH_LIMIT:g}, {LENGTH_LIMIT:g}]"
                                            f" [m] (beyond every arm's reach: a unit mistake); got {v!r}")
            _distinct_rows(tuple(p[:3] for p in poses), "via_poses", what="position")
            set_("via_poses", poses)
            k = len(poses)
        bound = (-CURVE_DERIVATIVE_LIMIT, CURVE_DERIVATIVE_LIMIT)
        if self.tangents is not None:
            set_("tangents", matrix(self.tangents, "tangents", POSE_DIM, rows=k, within=bound,
                                    within_why="per unit of u; beyond, the curve leaves every arm's reach"))
        if self.end_curvatures is not None:
            set_("end_curvatures", matrix(self.end_curvatures, "end_curvatures", POSE_DIM, rows=2, within=bound,
                                          within_why="per unit of u^2; beyond, the curve leaves every arm's reach"))
        obstacles = _rows(self.obstacles, "obstacles")
        if len(obstacles) > MAX_OBSTACLES:
            raise ScenarioError("obstacles", f"must have at most {MAX_OBSTACLES:,} rows (about 18 us and 19 kB per "
                                f"obstacle and weight vector at n = 100); got {len(obstacles)!r} rows")
        set_("obstacles", tuple(_obstacle(row, i) for i, row in enumerate(obstacles)))
        set_("n_samples", integer(self.n_samples, "n_samples", low=MIN_SAMPLES, high=MAX_SAMPLES))
        set_("weight_bounds", _weight_bounds(self.weight_bounds))
        set_("link_radius", real(self.link_radius, "link_radius", low=0.0, high=LENGTH_LIMIT, unit="m"))
        if not isinstance(self.ik, IKSettings):
            raise ScenarioError("ik", f"must be an IKSettings; got {type(self.ik).__name__}")
        if self.velocity_limits is not None:
            set_("velocity_limits", vector(self.velocity_limits, "velocity_limits", DOF, positive=True, unit="rad/s",
                                           within=VELOCITY_LIMIT_RANGE,
                                           why="an arm's joint speeds; near 0 the time law overflows"))
        if self.acceleration_limits is not None:
            set_("acceleration_limits",
                 vector(self.acceleration_limits, "acceleration_limits", DOF, positive=True, unit="rad/s^2",
                        within=ACCELERATION_LIMIT_RANGE, why="an arm's joint accelerations"))
        if self.time_law not in TIME_LAWS:
            raise ScenarioError("time_law", f"must be one of {', '.join(map(repr, TIME_LAWS))}; got {self.time_law!r}")
        if self.torque_limits is not None:
            set_("torque_limits", vector(self.torque_limits, "torque_limits", DOF, positive=True, unit="N m",
                                         within=TORQUE_LIMIT_RANGE, why="an arm's joint torques"))
        if self.witness is not None:
            w = vector(self.witness, "witness", 2 * k + 2)
            lo, hi = self.weight_bounds
            if not all(lo <= v <= hi for v in w):
                raise ScenarioError("witness", f"must lie in weight_bounds [{lo!r}, {hi!r}]; got {list(w)}")
            set_("witness", w)

    @property
    def n_via(self) -> int:
        """Number K of via points."""
        return len(self.via_joints if self.via_joints is not None else self.via_poses)

    @property
    def summary(self) -> str:
        """First line of the description (the one-line description for listings)."""
        return self.description.strip().splitlines()[0] if self.description.strip() else ""

    def obstacle_array(self) -> np.ndarray:
        """(M, 5) float64 copy of ``obstacles`` (shape (0, 5) without obstacles)."""
        return np.asarray(self.obstacles, dtype=np.float64).reshape(-1, 5)


def _check_text(text: str, name: str, limit: int, allowed: str) -> None:
    """Refuse text longer than ``limit`` characters or holding a control character (Unicode categories Cc and
    Cf: ESC would drive the terminal it is printed on, a right-to-left override disguise it) other than those
    in ``allowed``."""
    if len(text) > limit:
        raise ScenarioError(name, f"must have at most {limit} characters; got {len(text)}: {_short(text)}")
    if not text.isprintable():
        bad = next((c for c in text if c not in allowed and unicodedata.category(c) in ("Cc", "Cf")), None)
        if bad is not None:
            raise ScenarioError(name, f"must not hold control characters; got {bad!r} in {_short(text)}")


def _rows(value, name: str):
    if isinstance(value, np.ndarray) and value.size == 0:
        return ()
    if isinstance(value, (str, bytes)) or not isinstance(value, (Sequence, np.ndarray)):
        raise ScenarioError(name, f"must be a list of rows (x0, y0, r, z_min, z_max); got {value!r}")
    return value


def _obstacle(row, i: int) -> tuple[float, ...]:
    name = f"obstacles[{i}]"
    if isinstance(row, (str, bytes)) or not isinstance(row, (Sequence, np.ndarray)) or len(row) != 5:
        raise ScenarioError(name, f"must have the 5 values (x, y, radius, z_min, z_max) [m]; got {row!r}")
    x, y, r, z_lo, z_hi = (real(v, f"{name}.{c}", low=-LENGTH_LIMIT, high=LENGTH_LIMIT, unit="m")
                           for v, c in zip(row, OBSTACLE_COLUMNS))
    if r <= 0.0:
        raise ScenarioError(f"{name}.radius", f"must be > 0 [m]; got {r!r}")
    if z_lo > z_hi:
        raise ScenarioError(f"{name}.z_min", f"must be <= {name}.z_max; got z_min={z_lo!r}, z_max={z_hi!r}")
    return (x, y, r, z_lo, z_hi)


def _weight_bounds(value) -> tuple[float, float]:
    lo, hi = vector(value, "weight_bounds", 2)
    if not 0.0 < lo < hi:
        raise ScenarioError("weight_bounds", f"must satisfy 0 < lower < upper; got [{lo!r}, {hi!r}]")
    if lo < WEIGHT_RANGE[0] or hi > WEIGHT_RANGE[1]:
        raise ScenarioError("weight_bounds", f"must lie inside [{WEIGHT_RANGE[0]:g}, {WEIGHT_RANGE[1]:g}] "
                            f"(float64 range of the rational basis); got [{lo!r}, {hi!r}]")
    if hi / lo > MAX_WEIGHT_RATIO:
        raise ScenarioError("weight_bounds", f"must have upper / lower <= {MAX_WEIGHT_RATIO:g} (the interpolation "
                            f"solve's accuracy); got [{lo!r}, {hi!r}], ratio {hi / lo:.3g}")
    return (lo, hi)


def _unit_pose(row: tuple[float, ...], i: int) -> tuple[float, ...]:
    n = math.sqrt(sum(c * c for c in row[3:]))
    if abs(n - 1.0) > _QUAT_TOL:
        raise ScenarioError(f"via_poses[{i}]", f"quaternion (qw, qx, qy, qz) must have unit norm (within "
                            f"{_QUAT_TOL:g}); got norm {n!r}")
    return row if abs(n - 1.0) <= 1e-12 else row[:3] + tuple(c / n for c in row[3:])


def _distinct_rows(rows: Matrix, name: str, what: str = "row") -> None:
    for i in range(1, len(rows)):
        if rows[i] == rows[i - 1]:
            raise ScenarioError(f"{name}[{i}]", f"repeats the {what} of {name}[{i - 1}] (consecutive via points "
                                f"must differ); got {list(rows[i])}")
