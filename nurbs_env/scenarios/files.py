"""Scenario files (TOML): the schema, ``load`` / ``loads``, ``to_toml`` and the built-in scenarios.

Schema (every key but one of ``via_joints`` / ``via_poses`` is optional; defaults as in :class:`Scenario`)::

    name = "my-scenario"            # default: the file name without .toml; <= 200 characters,
                                    # no control characters
    description = "One line for listings.\\nMore text."   # control characters: only newline and tab
    angle_unit = "rad"              # "rad" (default) or "deg": the unit of via_joints, velocity_limits
                                    # [unit/s] and acceleration_limits [unit/s^2]; [ik] is always rad
    via_joints = [[0, -90, 0, 0, 0, 0], [60, -60, -15, 0, 0, 0]]   # K rows of 6 joint angles
    # via_poses = [[x, y, z, qw, qx, qy, qz], ...]                  # instead: K poses [m], unit quaternion
    # tangents = [[...7 numbers...], ...]     # K rows: d X / d u at the via points (default: chords)
    # end_curvatures = [[...7...], [...7...]] # d2 X / d u2 at the first and last via point (default: 0)
    n_samples = 100                 # 3 .. 100,000
    weight_bounds = [1.0, 10.0]     # 0 < lower < upper, upper / lower <= 1e10
    link_radius = 0.08              # [m], 0 .. 100
    # velocity_limits = [...6...]   # > 0 (default: the robot's)
    # acceleration_limits = [...6...]
    time_law = "speed"              # or "topp": time-optimal under velocity, acceleration (default
                                    # nurbs_env.robots.kr15.ACCELERATION_LIMITS) and torque limits
    # torque_limits = [...6...]     # [N m] > 0, "topp" only (default: none)
    # witness = [...2K + 2...]      # weights of a path known to be feasible (random scenarios carry one)

    [[obstacles]]                   # one table per vertical solid cylinder, all lengths in m
    x = 1.15                        # every obstacle value within +-100 m
    y = 0.0
    radius = 0.06                   # > 0
    z_min = -0.6                    # <= z_max
    z_max = 0.25

    [ik]                            # see IKSettings
    method = "analytic"             # or "iterative"
    max_iterations = 100
    pos_tol = 1e-5                  # [m]
    rot_tol = 1e-4                  # [rad]
    damping = 1e-4
    jump_threshold = 2.0            # [rad]

Errors (malformed TOML, an unknown key — with a "did you mean" —, a wrong type, length or range, arrays and
tables nested more than :data:`nurbs_env._untrusted.MAX_NESTING` = 32 deep) raise :class:`ScenarioError` naming
the field and the file. :func:`to_toml` writes radians with full
``repr`` precision, so ``loads(to_toml(s)) == s``.
"""

from __future__ import annotations

import difflib
import math
import os
import sys
from importlib import resources
from pathlib import Path

from .._untrusted import MAX_NESTING, nesting_depth
from .scenario import OBSTACLE_COLUMNS, IKSettings, Scenario, ScenarioError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

__all__ = ["describe", "load", "loads", "names", "to_toml"]

_TOP_KEYS = (
    "name", "description", "angle_unit", "via_joints", "via_poses", "tangents", "end_curvatures", "obstacles",
    "n_samples", "weight_bounds", "link_radius", "ik", "velocity_limits",
    "acceleration_limits", "time_law", "torque_limits", "witness",
)
_IK_KEYS = ("method", "max_iterations", "pos_tol", "rot_tol", "damping", "jump_threshold")
_ANGLE_UNITS = {"rad": 1.0, "deg": math.pi / 180.0}


def _data_dir():
    return resources.files("nurbs_env.scenarios") / "data"


def names() -> list[str]:
    """Names of the built-in scenarios, sorted (``paper-free``, ``paper-obstacle``, ...)."""
    return sorted(p.name[: -len(".toml")] for p in _data_dir().iterdir() if p.name.endswith(".toml"))


def describe() -> dict[str, str]:
    """One-line description of each built-in scenario, by name (for command-line listings)."""
    return {name: load(name).summary for name in names()}


def did_you_mean(word: str, options) -> str:
    """``"; did you mean 'x'?"`` for the closest option, or ``""``."""
    close = difflib.get_close_matches(word, list(options), n=1, cutoff=0.6)
    return f"; did you mean {close[0]!r}?" if close else ""


def load(name_or_path) -> Scenario:
    """A scenario from a built-in name (see :func:`names`) or the path of a TOML file.

    A :class:`Scenario` passes through unchanged, so callers may accept all three.

    Raises:
        ScenarioError: the file is malformed or a value is out of range (the field and file named).
        ValueError: an unknown name (the built-in names listed, with a "did you mean") or a missing file.
    """
    if isinstance(name_or_path, Scenario):
        return name_or_path
    if not isinstance(name_or_path, (str, os.PathLike)):
        raise ValueError(f"scenario must be a Scenario, a built-in name or a TOML path; got {name_or_path!r}")
    text = os.fspath(name_or_path)
    builtin = names()
    if isinstance(name_or_path, str) and text in builtin:
        entry = _data_dir() / f"{text}.toml"
        return loads(entry.read_text(encoding="utf-8"), source=str(entry), default_name=text)
    path = Path(text)
    if path.is_dir():
        raise ValueError(f"scenario {text!r} is a directory, not a TOML file (built-in scenarios: {', '.join(builtin)})")
    if path.is_file():
        try:
            content = path.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as err:
            raise ValueError(f"{path}: cannot read the scenario file: {err}") from err
        return loads(content, source=str(path), default_name=path.stem)
    listing = ", ".join(builtin)
    if not isinstance(name_or_path, str) or path.suffix == ".toml" or os.sep in text or "/" in text:
        raise ValueError(f"scenario file {text!r} does not exist (built-in scenarios: {listing})")
    raise ValueError(f"unknown scenario {text!r}{did_you_mean(text, builtin)} (built-in scenarios: {listing}; "
                     "or give the path of a .toml file)")


def loads(text: str, *, source: str = "<string>", default_name: str | None = None) -> Scenario:
    """A scenario from TOML text; ``source`` names it in error messages; ``default_name`` if no ``name``.
    Arrays and tables may nest at most :data:`nurbs_env._untrusted.MAX_NESTING` deep."""
    depth = nesting_depth(text, "toml")
    if depth > MAX_NESTING:
        raise ScenarioError("(file)", f"nests arrays/tables {depth} deep; at most {MAX_NESTING} are allowed", source)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise ScenarioError("(file)", f"is not valid TOML: {err}", source) from None
    except RecursionError:
        raise ScenarioError("(file)", f"nests arrays/tables too deep to parse (at most {MAX_NESTING} are allowed)",
                            source) from None
    try:
        return _from_mapping(data, default_name)
    except ScenarioError as err:
        raise err.with_source(source) from None


def _check_keys(table: dict, allowed, where: str) -> None:
    for key in table:
        if key not in allowed:
            field = f"{where}.{key}" if where else key
            raise ScenarioError(field, f"is not a known key{did_you_mean(key, allowed)} (known: {', '.join(allowed)})")


#: Keys of older files that are refused with a reason rather than as unknown.
_REMOVED_KEYS = {
    "collision_substeps": "was removed: collisions between samples are certified by a Lipschitz bound and "
                          "adaptive refinement (nurbs_env.collision.ArmObstacleModel), no sub-step count decides; "
                          "delete the line",
}


def _from_mapping(data: dict, default_name: str | None) -> Scenario:
    for key, why in _REMOVED_KEYS.items():
        if key in data:
            raise ScenarioError(key, why)
    _check_keys(data, _TOP_KEYS, "")
    unit = data.get("angle_unit", "rad")
    if not isinstance(unit, str) or unit not in _ANGLE_UNITS:
        hint = did_you_mean(str(unit), _ANGLE_UNITS)
        raise ScenarioError("angle_unit", f"must be \"rad\" or \"deg\"; got {unit!r}{hint}")
    kwargs = {k: v for k, v in data.items() if k not in ("angle_unit", "obstacles", "ik")}
    kwargs.setdefault("name", default_name)
    if kwargs["name"] is None:
        raise ScenarioError("name", "is missing (give name = \"...\")")
    if unit != "rad":
        from .scenario import matrix, vector  # validate before scaling, so the error names the right field

        scale = _ANGLE_UNITS[unit]
        if "via_joints" in kwargs:
            rows = matrix(kwargs["via_joints"], "via_joints", 6, unit=unit)
            kwargs["via_joints"] = [[v * scale for v in row] for row in rows]
        for key, per in (("velocity_limits", "/s"), ("acceleration_limits", "/s^2")):
            if key in kwargs:
                kwargs[key] = [v * scale for v in vector(kwargs[key], key, 6, positive=True, unit=unit + per)]
    kwargs["obstacles"] = [_obstacle_row(t, i) for i, t in enumerate(_table_list(data.get("obstacles", [])))]
    ik = data.get("ik", {})
    if not isinstance(ik, dict):
        raise ScenarioError("ik", f"must be a table ([ik]); got {ik!r}")
    _check_keys(ik, _IK_KEYS, "ik")
    kwargs["ik"] = IKSettings(**ik)
    return Scenario(**kwargs)


def _table_list(value) -> list:
    if not isinstance(value, list):
        raise ScenarioError("obstacles", f"must be an array of tables ([[obstacles]]); got {value!r}")
    return value


def _obstacle_row(table, i: int) -> list:
    if not isinstance(table, dict):
        keys = ", ".join(OBSTACLE_COLUMNS)
        raise ScenarioError(f"obstacles[{i}]", f"must be a table with keys {keys}; got {table!r}")
    _check_keys(table, OBSTACLE_COLUMNS, f"obstacles[{i}]")
    for key in OBSTACLE_COLUMNS:
        if key not in table:
            raise ScenarioError(f"obstacles[{i}].{key}", "is missing")
    return [table[k] for k in OBSTACLE_COLUMNS]


# ---------------------------------------------------------------- writing


def _str(text: str) -> str:
    """A TOML basic string: backslash, quote and control characters escaped."""
    escapes = {"\\": "\\\\", '"': '\\"', "\n": "\\n", "\t": "\\t", "\r": "\\r"}
    body = "".join(
        escapes[c] if c in escapes else f"\\u{ord(c):04x}" if ord(c) < 0x20 or ord(c) == 0x7F else c for c in text
    )
    return f'"{body}"'


def _num(x) -> str:
    return repr(int(x)) if isinstance(x, int) else repr(float(x))


def _vec(v) -> str:
    return "[" + ", ".join(_num(x) for x in v) + "]"


def _mat(m) -> str:
    return "[\n" + "".join(f"    {_vec(row)},\n" for row in m) + "]"


def to_toml(scenario: Scenario) -> str:
    """The scenario as TOML text in the schema above (radians, full precision); ``loads`` inverts it."""
    s = scenario
    out = ["# nurbs-env scenario (schema: nurbs_env.scenarios.files); angles in rad", f"name = {_str(s.name)}"]
    if s.description:
        out.append(f"description = {_str(s.description)}")
    for key in ("via_joints", "via_poses", "tangents", "end_curvatures"):
        value = getattr(s, key)
        if value is not None:
            out.append(f"{key} = {_mat(value)}")
    out += [
        f"n_samples = {s.n_samples}",
        f"weight_bounds = {_vec(s.weight_bounds)}",
        f"link_radius = {_num(s.link_radius)}",
    ]
    for key in ("velocity_limits", "acceleration_limits", "witness"):
        value = getattr(s, key)
        if value is not None:
            out.append(f"{key} = {_vec(value)}")
    if s.time_law != "speed":
        out.append(f"time_law = {_str(s.time_law)}")
    if s.torque_limits is not None:
        out.append(f"torque_limits = {_vec(s.torque_limits)}")
    for row in s.obstacles:
        out.append("\n[[obstacles]]")
        out += [f"{k} = {_num(v)}" for k, v in zip(OBSTACLE_COLUMNS, row)]
    out.append("\n[ik]")
    out += [f"{k} = {_str(v) if isinstance(v, str) else _num(v)}" for k, v in ((k, getattr(s.ik, k)) for k in _IK_KEYS)]
    return "\n".join(out) + "\n"
