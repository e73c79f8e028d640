"""Action and observation spaces of the path envs, and the one map from actions to weights.

Actions. ``action_space="normalized"`` (default) is ``Box(-1, 1, (16,), float32)``, mapped affinely
onto the weight bounds [lower, upper] by :func:`action_to_weights` (a = -1 -> lower, a = +1 ->
upper); ``action_space="weights"`` is the raw ``Box(lower, upper, (16,), float32)``, mapped by the
identity. Either way an action outside its box is clipped into it (and reported), and a non-finite
action is a ``ValueError``. The scalar env, the vector env and the SB3 VecEnv all call
:func:`action_to_weights`; its affine map :func:`from_unit_box` is the same formula as
:func:`optimizers.base.from_unit_box`, the one the optimisers' SB3 adapter uses for any objective (the envs do not
import the optimizers: the tests check that the two give the same bits).

Observation: one float32 vector of :data:`OBS_SIZE` = 122 values describing the scenario,

=========  =====  ==============================================================  ==============
index      count  content                                                         bounds
=========  =====  ==============================================================  ==============
0-48       49     via poses, K = 7 rows of (x, y, z [m], qw, qx, qy, qz)          +-5 m, +-1
49-97      49     via tangents dC/du, 7 rows of 7 (same units as the poses)        +-100
98-117     20     obstacles, 4 rows of (x0, y0, r, z_min, z_max) [m], 0-padded     +-5 m, r 0..5
118-121    4      obstacle mask: 1 for a real obstacle row, 0 for padding         0..1
=========  =====  ==============================================================  ==============

Rows are row-major (pose k occupies ``7 k .. 7 k + 6``). A scenario whose values fall outside the
bounds, with K != 7 via points or more than :data:`MAX_OBSTACLES` obstacles, is refused with a
``ValueError`` (never clipped silently).
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces

from nurbs_env.validation import real_array

__all__ = [
    "ACTION_KINDS",
    "MAX_OBSTACLES",
    "NUM_VIA",
    "OBS_SIZE",
    "POSE_DIM",
    "action_space",
    "action_to_weights",
    "from_unit_box",
    "observation_space",
    "scenario_observation",
]

NUM_VIA = 7  # K: the paper's 7 via points (16 = 2K + 2 weights)
POSE_DIM = 7  # xyz + unit quaternion (w, x, y, z)
MAX_OBSTACLES = 4  # obstacle rows in the observation
OBSTACLE_DIM = 5  # (x0, y0, r, z_min, z_max)

POSITION_LIMIT = 5.0  # [m] bound on via positions and obstacle coordinates
TANGENT_LIMIT = 100.0  # [units of the pose per unit u] bound on tangent components

_VIA = slice(0, NUM_VIA * POSE_DIM)  # 0:49
_TANGENTS = slice(_VIA.stop, _VIA.stop + NUM_VIA * POSE_DIM)  # 49:98
_OBSTACLES = slice(_TANGENTS.stop, _TANGENTS.stop + MAX_OBSTACLES * OBSTACLE_DIM)  # 98:118
_MASK = slice(_OBSTACLES.stop, _OBSTACLES.stop + MAX_OBSTACLES)  # 118:122
OBS_SIZE = _MASK.stop  # 122

ACTION_KINDS = ("normalized", "weights")


def _obs_bounds() -> tuple[np.ndarray, np.ndarray]:
    pose_hi = np.array([POSITION_LIMIT] * 3 + [1.0] * 4)  # (7,)
    obstacle_lo = np.array([-POSITION_LIMIT, -POSITION_LIMIT, 0.0, -POSITION_LIMIT, -POSITION_LIMIT])
    obstacle_hi = np.full(OBSTACLE_DIM, POSITION_LIMIT)
    high = np.concatenate(
        [
            np.tile(pose_hi, NUM_VIA),  # (49,)
            np.full(NUM_VIA * POSE_DIM, TANGENT_LIMIT),  # (49,)
            np.tile(obstacle_hi, MAX_OBSTACLES),  # (20,)
            np.ones(MAX_OBSTACLES),  # (4,)
        ]
    )
    low = np.concatenate(
        [-high[_VIA], -high[_TANGENTS], np.tile(obstacle_lo, MAX_OBSTACLES), np.zeros(MAX_OBSTACLES)]
    )
    return low.astype(np.float32), high.astype(np.float32)


def observation_space() -> spaces.Box:
    """The observation space: ``Box(low, high, (122,), float32)`` with the bounds of the table above."""
    low, high = _obs_bounds()
    return spaces.Box(low, high, dtype=np.float32)


def scenario_observation(via_poses, tangents, obstacles) -> np.ndarray:
    """The observation vector of one scenario.

    Args:
        via_poses: (7, 7) via poses, xyz [m] + unit quaternion (w, x, y, z); numpy or torch.
        tangents: (7, 7) tangents dC/du at the via points.
        obstacles: (M, 5) cylinders (x0, y0, r, z_min, z_max) [m], 0 <= M <= 4.

    Returns:
        (122,) float32, laid out as in the module docstring (a new array on every call).

    Raises:
        ValueError: a wrong shape, a non-finite value, or a value outside the observation bounds.
    """
    via = _as_numpy("via_poses", via_poses, (NUM_VIA, POSE_DIM))
    tan = _as_numpy("tangents", tangents, (NUM_VIA, POSE_DIM))
    obs_rows = _as_numpy("obstacles", obstacles, None)
    if obs_rows.ndim != 2 or obs_rows.shape[1] != OBSTACLE_DIM or obs_rows.shape[0] > MAX_OBSTACLES:
        raise ValueError(
            f"obstacles must have shape (M, {OBSTACLE_DIM}) with M <= {MAX_OBSTACLES} for the env "
            f"observation; got shape {obs_rows.shape}"
        )
    m = obs_rows.shape[0]
    obs = np.zeros(OBS_SIZE, dtype=np.float64)  # (122,)
    obs[_VIA] = via.reshape(-1)
    obs[_TANGENTS] = tan.reshape(-1)
    obs[_OBSTACLES][: m * OBSTACLE_DIM] = obs_rows.reshape(-1)
    obs[_MASK][:m] = 1.0
    low, high = _obs_bounds()
    outside = (obs < low) | (obs > high)  # (122,)
    if outside.any():
        i = int(np.flatnonzero(outside)[0])
        raise ValueError(
            f"the scenario does not fit the env's observation bounds: element {i} ({_describe(i)}) "
            f"is {obs[i]:.6g}, outside [{low[i]:.6g}, {high[i]:.6g}]"
        )
    return obs.astype(np.float32)


def action_space(kind: str, lower: np.ndarray, upper: np.ndarray) -> spaces.Box:
    """The action space for ``kind`` ("normalized" or "weights") over weight bounds (16,) each."""
    if kind == "normalized":
        return spaces.Box(-1.0, 1.0, shape=lower.shape, dtype=np.float32)
    if kind == "weights":
        return spaces.Box(lower.astype(np.float32), upper.astype(np.float32), dtype=np.float32)
    raise ValueError(f"action_space must be one of {ACTION_KINDS}; got {kind!r}")


def action_to_weights(
    action, kind: str, lower: np.ndarray, upper: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Map actions to NURBS weights (checked, clipped, then :func:`from_unit_box`).

    Args:
        action: (..., D) actions (D = 16), any real dtype; in [-1, 1] for "normalized", in
            [lower, upper] for "weights". Values outside the box are clipped into it.
        kind: "normalized" (affine map a -> lower + (a + 1) / 2 (upper - lower)) or "weights".
        lower, upper: (D,) float64 weight bounds.

    Returns:
        weights (..., D) float64 in [lower, upper], and clipped (...) bool: whether any of the
        row's components lay outside the action box.

    Raises:
        ValueError: not real numbers (object, string, bool, complex: the message of
            :func:`nurbs_env.validation.real_array`), the trailing dimension is not D, or an action
            is NaN or infinite.
    """
    a = real_array(action, "action")  # the check PathProblem.evaluate makes of its weights
    a = a.detach().cpu().double().numpy() if hasattr(a, "detach") else a
    d = lower.shape[0]
    if a.ndim == 0 or a.shape[-1] != d:
        raise ValueError(f"action must have shape (..., {d}); got shape {a.shape}")
    if not np.isfinite(a).all():
        raise ValueError(f"action must be finite; got {a[~np.isfinite(a)][:4].tolist()} among its values")
    # float32 actions of the "weights" box may round just past float64 bounds: not a clip
    if kind == "normalized":
        lo, hi, tol = -1.0, 1.0, _FLOAT32_ROUNDING
    elif kind == "weights":
        lo, hi = lower, upper
        tol = _FLOAT32_ROUNDING * np.maximum(np.abs(lo), np.abs(hi))
    else:
        raise ValueError(f"action_space must be one of {ACTION_KINDS}; got {kind!r}")
    clipped = ((a < lo - tol) | (a > hi + tol)).any(axis=-1)  # (...)
    a = np.minimum(np.maximum(a, lo), hi)  # (..., D) np.clip, without its per-call overhead
    if kind == "normalized":
        a = from_unit_box(a, lower, upper)  # (..., D)
    # guard the last ulp: the affine map must never leave [lower, upper]
    return np.minimum(np.maximum(a, lower), upper), clipped


_FLOAT32_ROUNDING = 4 * float(np.finfo(np.float32).eps)  # relative rounding of a float32 action


def from_unit_box(a: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """The affine map of ``[-1, 1]^D`` onto ``[lower, upper]``: ``lower + (a + 1) / 2 (upper - lower)``, ``a``
    (..., D) not clipped here; returns (..., D) float64 (the formula of :func:`optimizers.base.from_unit_box`)."""
    return lower + (np.asarray(a, dtype=np.float64) + 1.0) * 0.5 * (upper - lower)


def _as_numpy(name: str, x, shape: tuple[int, ...] | None) -> np.ndarray:
    if hasattr(x, "detach"):
        x = x.detach().cpu().numpy()
    a = np.asarray(x, dtype=np.float64)
    if shape is not None and a.shape != shape:
        raise ValueError(f"{name} must have shape {shape} for the env observation; got shape {a.shape}")
    if not np.isfinite(a).all():
        raise ValueError(f"{name} must be finite for the env observation")
    return a


def _describe(i: int) -> str:
    if i < _TANGENTS.start:
        return f"via pose {i // POSE_DIM}, component {i % POSE_DIM}"
    if i < _OBSTACLES.start:
        j = i - _TANGENTS.start
        return f"tangent {j // POSE_DIM}, component {j % POSE_DIM}"
    if i < _MASK.start:
        j = i - _OBSTACLES.start
        return f"obstacle {j // OBSTACLE_DIM}, field {('x0', 'y0', 'r', 'z_min', 'z_max')[j % OBSTACLE_DIM]}"
    return f"obstacle mask {i - _MASK.start}"
