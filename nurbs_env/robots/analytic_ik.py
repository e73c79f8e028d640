"""Closed-form inverse kinematics of a KR15-like arm with a spherical wrist, batched in torch.

Geometry (modified DH, Craig: ``T_{j-1,j} = RotX(alpha_{j-1}) TransX(a_{j-1}) RotZ(theta_j) TransZ(d_j)``,
theta offsets 0). The solver takes the MDH table ``(alpha_{j-1}, a_{j-1}, d_j)`` as input and assumes only
this structure, checked by :func:`mdh_geometry`:

* alphas ``(alpha_0, pi/2, 0, pi/2, -pi/2, pi/2)`` with ``alpha_0`` any angle (pi for the KR15),
* ``d_2 = d_3 = d_5 = d_6 = 0`` and ``a_4 = a_5 = 0`` (spherical wrist, flange origin at the wrist
  centre); ``a_0``, ``d_1``, ``a_1``, ``a_2``, ``a_3``, ``d_4`` free, ``a_2 != 0``, ``(a_3, d_4) != 0``.

Derivation. The flange position p is the wrist centre and depends on q1..q3 only. With the base part
removed, ``p' = RotX(alpha_0)^T p - (a_0, 0, d_1) = (r cos q1, r sin q1, z)``, where in the arm plane
``(r - a_1, z) = Rot2(q2) (a_2 + L cos beta, L sin beta)``, ``L = |(a_3, d_4)|``,
``beta = q3 + phi``, ``phi = atan2(-d_4 sin alpha_3, a_3)``. Hence

* shoulder: ``q1 = atan2(p'_y, p'_x)`` (front, ``r = +rho``) or that ``+ pi`` (back, ``r = -rho``),
* elbow:    ``cos beta = ((r - a_1)^2 + z^2 - a_2^2 - L^2) / (2 a_2 L)``, ``beta = +-acos(.)``,
  ``q3 = beta - phi``, ``q2 = atan2(z, r - a_1) - atan2(L sin beta, a_2 + L cos beta)``,
* wrist: ``M = RotX(alpha_3)^T R_03^T R = RotZ(q4) RotY(q5) RotZ(q6)`` (because
  ``RotX(-pi/2) RotZ(q5) RotX(pi/2) = RotY(q5)``), a ZYZ Euler split:
  ``q4 = atan2(M_12, M_02)``, ``q5 = atan2(|(M_02, M_12)|, M_22)``, and ``q6`` from the well-conditioned
  sum ``q4 + q6 = atan2(M_10 - M_01, M_00 + M_11)`` (``M_22 >= 0``) or difference
  ``q4 - q6 = atan2(-M_10 - M_01, M_11 - M_00)`` (``M_22 < 0``), so that the pose is reproduced to
  rounding even where q4 itself is ill-conditioned. Wrist flip: ``(q4 + pi, -q5, q6 + pi)``.

Candidate order (the 8 branches of :func:`ik_candidates`): index ``4 * shoulder + 2 * elbow + wrist``
with shoulder 0 = front (``r > 0``), 1 = back; elbow 0 = ``beta >= 0`` (the elbow of the paper's via
points), 1 = ``beta <= 0``; wrist 0 = ``q5 >= 0``, 1 = flipped. See :data:`BRANCHES`.

Singularities. Wrist (``|sin q5| <= singular_tol``): only ``q4 + q6`` (``q5 ~ 0``) or ``q4 - q6``
(``q5 ~ pi``) is determined; q4 is set to ``q_ref[..., 3]`` (0 without ``q_ref``) in the unflipped branch
(``+ pi`` in the flipped one) and q6 takes the rest; q5 is the signed angle in that q4-plane, so the
orientation error is at most ``|sin q5| <= singular_tol`` [rad]; outside that band the pose is
reproduced to rounding, while q4 and q6 carry errors of about ``eps / |sin q5|``. Shoulder (wrist
centre numerically on axis 1, within ``16 eps (|a_1| + |a_2| + L)``): q1 = ``q_ref[..., 0]`` (0); off
the axis, q1 comes from the normalised ``(p'_x, p'_y) / rho``, exact in pose however small rho is.
Unreachable wrist centre (``|cos beta| > 1``): the branch is invalid, its values are
computed from the clamped cosine and stay finite.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import torch
from torch import Tensor

__all__ = ["BRANCHES", "MDHGeometry", "branch_solution", "ik_candidates", "mdh_geometry", "nearest_solution",
           "wrist_singular_tol"]

#: (shoulder, elbow, wrist) of candidate k = 4 * shoulder + 2 * elbow + wrist.
BRANCHES: tuple[tuple[str, str, str], ...] = tuple(
    (s, e, w) for s in ("front", "back") for e in ("beta+", "beta-") for w in ("q5+", "flip")
)

_TWO_PI = 2.0 * math.pi
_ALPHA_PATTERN = (None, math.pi / 2, 0.0, math.pi / 2, -math.pi / 2, math.pi / 2)  # alpha_0 free
_STRUCT_TOL = 1e-9  # [rad] and [m]: how far a "zero" or a pattern alpha may be off in the table


@dataclass(frozen=True)
class MDHGeometry:
    """The free parameters of the supported MDH structure, as Python floats [rad] / [m]."""

    alpha0: float
    a0: float
    d1: float
    a1: float
    a2: float
    a3: float
    d4: float
    alpha3: float

    @property
    def forearm(self) -> tuple[float, float]:
        """``(L, phi)``: length [m] and angle [rad] of the wrist centre in the elbow frame's x-y plane."""
        y = -self.d4 * math.sin(self.alpha3)  # wrist centre in frame 3: (a3, -d4 sin alpha3, d4 cos alpha3)
        return math.hypot(self.a3, y), math.atan2(y, self.a3)


def _angle_close(x: float, target: float) -> bool:
    return abs(math.remainder(x - target, _TWO_PI)) <= _STRUCT_TOL


def mdh_geometry(mdh: Sequence[Sequence[float]] | Tensor | MDHGeometry) -> MDHGeometry:
    """Check an MDH table ``(6, 3)`` of rows ``(alpha_{j-1} [rad], a_{j-1} [m], d_j [m])`` and extract it.

    Raises ``ValueError`` when the table is not of the structure described in the module docstring.
    """
    if isinstance(mdh, MDHGeometry):
        return mdh
    try:
        rows = [[float(v) for v in row] for row in (mdh.tolist() if hasattr(mdh, "tolist") else mdh)]
    except (TypeError, ValueError) as err:
        raise ValueError(f"mdh must be a (6, 3) table of (alpha, a, d) numbers; got {mdh!r}") from err
    if len(rows) != 6 or any(len(r) != 3 for r in rows):
        shape = (len(rows), sorted({len(r) for r in rows}))
        raise ValueError(f"mdh must have shape (6, 3) (rows alpha_{{j-1}}, a_{{j-1}}, d_j); got {shape}")
    if not all(math.isfinite(v) for r in rows for v in r):
        raise ValueError(f"mdh must be finite; got {rows}")
    for j, want in enumerate(_ALPHA_PATTERN):
        if want is not None and not _angle_close(rows[j][0], want):
            raise ValueError(
                f"mdh alpha_{j} (row {j}) must be {want:.6g} rad for this closed form "
                f"(alpha pattern (any, pi/2, 0, pi/2, -pi/2, pi/2)); got {rows[j][0]!r}"
            )
    for name, value in (("d_2", rows[1][2]), ("d_3", rows[2][2]), ("d_5", rows[4][2]),
                        ("d_6", rows[5][2]), ("a_4", rows[4][1]), ("a_5", rows[5][1])):
        if abs(value) > _STRUCT_TOL:
            raise ValueError(f"mdh {name} must be 0 (spherical wrist, no offsets); got {value!r}")
    geo = MDHGeometry(alpha0=rows[0][0], a0=rows[0][1], d1=rows[0][2], a1=rows[1][1], a2=rows[2][1],
                      a3=rows[3][1], d4=rows[3][2], alpha3=rows[3][0])
    if abs(geo.a2) <= _STRUCT_TOL or geo.forearm[0] <= _STRUCT_TOL:
        raise ValueError(f"mdh a_2 and |(a_3, d_4)| must be nonzero; got a_2={geo.a2}, (a_3, d_4)=({geo.a3}, {geo.d4})")
    return geo


def _check_pose(pose: Tensor) -> None:
    if not isinstance(pose, Tensor) or pose.ndim < 2 or tuple(pose.shape[-2:]) != (4, 4):
        got = tuple(pose.shape) if isinstance(pose, Tensor) else type(pose).__name__
        raise ValueError(f"pose must be a tensor of shape (..., 4, 4); got {got}")
    if not pose.is_floating_point():
        raise ValueError(f"pose must be a floating-point tensor; got dtype {pose.dtype}")
    if not bool(torch.isfinite(pose).all()):
        raise ValueError("pose must be finite; got NaN or inf entries")


def _check_joint_tensor(name: str, x: Tensor, shape: tuple[int, ...], like: Tensor) -> None:
    if not isinstance(x, Tensor) or tuple(x.shape) != shape:
        got = tuple(x.shape) if isinstance(x, Tensor) else type(x).__name__
        raise ValueError(f"{name} must be a tensor of shape {shape}; got {got}")
    if x.dtype != like.dtype or x.device != like.device:
        raise ValueError(f"{name} must have pose's dtype and device ({like.dtype}, {like.device}); "
                         f"got ({x.dtype}, {x.device})")
    if not bool(torch.isfinite(x).all()):
        raise ValueError(f"{name} must be finite; got NaN or inf entries")


def _wrap(x: Tensor) -> Tensor:
    """Angles [rad] into [-pi, pi] ([-pi, pi) but for rounding); floor is ~3x faster than remainder."""
    return x - _TWO_PI * torch.floor((x + math.pi) * (1.0 / _TWO_PI))


def wrist_singular_tol(dtype: torch.dtype) -> float:
    """The wrist singularity band of the closed form, ``|sin q5| <= eps ** (2/3)`` of ``dtype``
    (3.7e-11 for float64, 2.4e-5 for float32).

    Outside the band q4 carries a rounding error of about ``250 eps / |sin q5|`` (measured on random
    poses), at most 1.5e-3 rad in float64 at the band's edge, far below the tracking's
    :data:`~nurbs_env.joint_path.MAX_STEP`; so a curve that passes the pole at a distance above the band
    is followed around it (q4 and q6 sweeping by about pi: the continuous solution), and one within
    the band through it (the flip). The band must be narrow for that verdict to be the curve's and
    not the threshold's: with a band of ``sqrt(eps)`` (1.5e-8), paper-free curves that pass the
    pole at 1e-9..1e-8 (a band about 1e-3 wide in the weights, 2 in 100,000 uniform draws) would be
    followed partly through and partly around it, their joint travel 25.8-36.9 rad against 31.6 on
    either side and changing with n (``tests/test_joint_path_pole.py``). Via points that are
    singular by their joints (q5 = 0) are met by the curve to rounding (|sin q5| ~ 1e-15), well
    inside the band.
    """
    return torch.finfo(dtype).eps ** (2.0 / 3.0)


_default_tol = wrist_singular_tol


def ik_candidates(
    pose: Tensor,
    mdh: Sequence[Sequence[float]] | Tensor | MDHGeometry,
    q_ref: Tensor | None = None,
    *,
    singular_tol: float | None = None,
) -> tuple[Tensor, Tensor]:
    """All 8 closed-form IK branches of flange poses.

    Args:
        pose: (..., 4, 4) homogeneous flange poses in the base frame [m], rotation part orthonormal.
        mdh: (6, 3) MDH table ``(alpha_{j-1} [rad], a_{j-1} [m], d_j [m])`` (e.g. ``kr15.MDH_TABLE``)
            or an :class:`MDHGeometry`; structure as in the module docstring, else ``ValueError``.
        q_ref: optional (..., 6) [rad] reference joints (pose's dtype and device); only used to fix the
            free angle at singularities (q4 at the wrist one, q1 at the shoulder one). Default zeros.
        singular_tol: threshold on ``|sin q5|`` of the wrist singularity band; default
            :func:`wrist_singular_tol` of pose's dtype (``eps ** (2/3)``: 3.7e-11 for float64), which
            also catches poses a rounding error off an exact singularity (e.g. path samples at the
            paper's via points, q5 = 0).

    Returns:
        q: (..., 8, 6) [rad], every angle in [-pi, pi] (q4 at a singularity: wrapped q_ref), order :data:`BRANCHES`; always finite.
        valid: (..., 8) bool, False where the wrist centre is out of reach for that shoulder branch.
    """
    geo = mdh_geometry(mdh)
    _check_pose(pose)
    batch = tuple(pose.shape[:-2])
    if q_ref is not None:
        _check_joint_tensor("q_ref", q_ref, (*batch, 6), pose)
        ref1, ref4 = q_ref[..., 0], q_ref[..., 3]  # (...,)
    else:
        ref1 = ref4 = pose.new_zeros(batch)
    tol = _default_tol(pose.dtype) if singular_tol is None else float(singular_tol)
    if not tol >= 0.0:
        raise ValueError(f"singular_tol must be a number >= 0; got {singular_tol!r}")
    q, reach = _solve(pose, geo, ref1, ref4, tol, shoulders=(1.0, -1.0), elbows=(1.0, -1.0))  # (..., 2, 2, 2, 6)
    q = q.reshape(*batch, 8, 6)  # (..., 8, 6)
    valid = reach[..., :, None, None].expand(*batch, 2, 2, 2).reshape(*batch, 8)  # (..., 8)
    return q, valid


def branch_solution(
    pose: Tensor,
    mdh: Sequence[Sequence[float]] | Tensor | MDHGeometry,
    branch: int,
    q_ref: Tensor | None = None,
    *,
    singular_tol: float | None = None,
) -> tuple[Tensor, Tensor]:
    """One closed-form branch only: the cheap path when the branch is known (e.g. along a path).

    Args:
        pose: (..., 4, 4) flange poses [m].
        mdh: as in :func:`ik_candidates`.
        branch: candidate index k = 4 shoulder + 2 elbow + wrist (see :data:`BRANCHES`).
        q_ref: optional (..., 6) [rad]; fixes the free angles at singularities as in :func:`ik_candidates`.
        singular_tol: as in :func:`ik_candidates`.

    Returns:
        q (..., 6) [rad] equal to ``ik_candidates(...)[0][..., branch, :]``, and valid (...,) bool.
    """
    if not isinstance(branch, int) or not 0 <= branch < 8:
        raise ValueError(f"branch must be an int in [0, 8) (see BRANCHES); got {branch!r}")
    geo = mdh_geometry(mdh)
    _check_pose(pose)
    batch = tuple(pose.shape[:-2])
    if q_ref is not None:
        _check_joint_tensor("q_ref", q_ref, (*batch, 6), pose)
        ref1, ref4 = q_ref[..., 0], q_ref[..., 3]
    else:
        ref1 = ref4 = pose.new_zeros(batch)
    tol = _default_tol(pose.dtype) if singular_tol is None else float(singular_tol)
    shoulder, elbow, wrist = branch // 4, (branch // 2) % 2, branch % 2
    q, reach = _solve(pose, geo, ref1, ref4, tol, shoulders=(-1.0 if shoulder else 1.0,), elbows=(-1.0 if elbow else 1.0,))
    return q[..., 0, 0, wrist, :], reach[..., 0]


def _solve(pose, geo, ref1, ref4, tol, shoulders, elbows) -> tuple[Tensor, Tensor]:
    """The branches ``shoulders`` (+1 front, -1 back) x ``elbows`` (+1: beta >= 0, -1) x 2 wrists.

    Returns q (..., S, E, 2, 6) and reach (..., S) (the elbow circle reaches the wrist centre)."""
    batch = tuple(pose.shape[:-2])
    length, phi = geo.forearm
    eps = torch.finfo(pose.dtype).eps
    shoulder = torch.tensor(shoulders, dtype=pose.dtype, device=pose.device)  # (S,)
    elbow = torch.tensor(elbows, dtype=pose.dtype, device=pose.device)  # (E,)

    # --- position: wrist centre = flange origin -> q1, q2, q3 ---
    ca0, sa0 = math.cos(geo.alpha0), math.sin(geo.alpha0)
    p = pose[..., :3, 3]  # (..., 3)
    px = p[..., 0] - geo.a0
    py = ca0 * p[..., 1] + sa0 * p[..., 2]
    pz = -sa0 * p[..., 1] + ca0 * p[..., 2] - geo.d1  # (...,)  p' = RotX(alpha0)^T p - (a0, 0, d1)
    rho = torch.hypot(px, py)  # (...,)
    on_axis = rho <= 16.0 * eps * (abs(geo.a1) + abs(geo.a2) + length)  # (...,)
    ref1 = _wrap(ref1)
    q1_front = torch.where(on_axis, ref1, torch.atan2(py, px))  # (...,)
    rho_safe = torch.where(on_axis, torch.ones_like(rho), rho)
    c1 = torch.where(on_axis, torch.cos(ref1), px / rho_safe)  # (...,)
    s1 = torch.where(on_axis, torch.sin(ref1), py / rho_safe)
    q1 = _wrap(q1_front[..., None] + (1.0 - shoulder) * (math.pi / 2))  # (..., S): + pi for the back shoulder
    u = shoulder * rho[..., None] - geo.a1  # (..., S)  r - a1
    z = pz.unsqueeze(-1).expand_as(u)  # (..., S)
    cos_beta = (u * u + z * z - geo.a2**2 - length**2) / (2.0 * geo.a2 * length)  # (..., S)
    reach = cos_beta.abs() <= 1.0 + 64.0 * eps  # (..., S)
    beta = torch.acos(cos_beta.clamp(-1.0, 1.0))[..., None] * elbow  # (..., S, E)
    q3 = beta - phi
    q2 = torch.atan2(z, u).unsqueeze(-1) - torch.atan2(length * torch.sin(beta), geo.a2 + length * torch.cos(beta))
    q23 = q2 + q3  # (..., S, E)

    # --- orientation: M = RotX(alpha3)^T Rz(q23)^T RotX(pi/2)^T Rz(q1)^T RotX(alpha0)^T R, row by row ---
    rot = pose[..., :3, :3]  # (..., 3, 3)
    g0, g1, g2 = rot[..., 0, :], ca0 * rot[..., 1, :] + sa0 * rot[..., 2, :], -sa0 * rot[..., 1, :] + ca0 * rot[..., 2, :]
    h0 = c1[..., None] * g0 + s1[..., None] * g1  # (..., 3)  rows of Rz(q1)^T G (front shoulder)
    h1 = -s1[..., None] * g0 + c1[..., None] * g1
    sign = shoulder[:, None]  # (S, 1): back = q1 + pi
    k0 = sign * h0.unsqueeze(-2)  # (..., S, 3)  rows of RotX(pi/2)^T Rz(q1)^T G: (h0, h2, -h1)
    k1 = g2.unsqueeze(-2).expand_as(k0)
    k2 = -sign * h1.unsqueeze(-2)
    c23, s23 = torch.cos(q23)[..., None], torch.sin(q23)[..., None]  # (..., S, E, 1)
    l0 = c23 * k0.unsqueeze(-2) + s23 * k1.unsqueeze(-2)  # (..., S, E, 3)  rows of Rz(q23)^T K
    l1 = -s23 * k0.unsqueeze(-2) + c23 * k1.unsqueeze(-2)
    l2 = k2.unsqueeze(-2)  # (..., S, 1, 3)
    ca3, sa3 = math.cos(geo.alpha3), math.sin(geo.alpha3)
    m0 = l0  # rows of M = RotX(alpha3)^T L
    m1 = ca3 * l1 + sa3 * l2  # (..., S, E, 3)
    m00, m01, m02 = m0.unbind(-1)
    m10, m11, m12 = m1.unbind(-1)
    m22 = -sa3 * l1[..., 2] + ca3 * l2[..., 2]  # (..., S, E)

    sin_q5 = torch.hypot(m02, m12)  # (..., S, E)  |sin q5|
    singular = sin_q5 <= tol
    ref4 = _wrap(ref4)[..., None, None]  # (..., 1, 1)
    q4 = torch.where(singular, ref4, torch.atan2(m12, m02))  # (..., S, E)
    # at the singularity q5 is the signed angle in the plane that q4 = ref4 fixes
    sin_q5 = torch.where(singular, torch.cos(ref4) * m02 + torch.sin(ref4) * m12, sin_q5)
    q5 = torch.atan2(sin_q5, m22)
    q4_plus_q6 = torch.atan2(m10 - m01, m00 + m11)
    q4_minus_q6 = torch.atan2(-m10 - m01, m11 - m00)
    q6 = torch.where(m22 >= 0.0, q4_plus_q6 - q4, q4 - q4_minus_q6)  # (..., S, E)

    q1 = q1.unsqueeze(-1).expand_as(q2)  # (..., S, E)
    arm = torch.stack([q1, _wrap(q2), _wrap(q3)], dim=-1)  # (..., S, E, 3)
    unflipped = torch.stack([q4, q5, _wrap(q6)], dim=-1)  # (..., S, E, 3)
    flipped = torch.stack([_wrap(q4 + math.pi), -q5, _wrap(q6 + math.pi)], dim=-1)
    q = torch.stack([torch.cat([arm, unflipped], -1), torch.cat([arm, flipped], -1)], dim=-2)  # (..., S, E, 2, 6)
    return q, reach


def nearest_solution(
    pose: Tensor,
    q_ref: Tensor,
    mdh: Sequence[Sequence[float]] | Tensor | MDHGeometry,
    joint_limits: Tensor,
    *,
    weights: Tensor | None = None,
    singular_tol: float | None = None,
) -> tuple[Tensor, Tensor]:
    """The closed-form IK solution nearest a reference, within joint limits.

    Every candidate of :func:`ik_candidates` (called with ``q_ref``) has each angle shifted by a
    multiple of 2 pi to the value inside ``joint_limits`` nearest ``q_ref``; among the valid candidates
    whose six angles all fit, the one with the smallest ``sum_j weights_j |q_j - q_ref_j|`` wins (the
    L1 norm of the paper's joint-distance term f_q; ties go to the lower branch index).

    Args:
        pose: (..., 4, 4) flange poses [m].
        q_ref: (..., 6) [rad] reference joints, pose's dtype and device (may lie outside the limits).
        mdh: (6, 3) MDH table or :class:`MDHGeometry` (see :func:`ik_candidates`).
        joint_limits: (2, 6) [rad], row 0 lower, row 1 upper, lower <= upper.
        weights: optional (6,) positive per-joint weights of the distance; default ones.
        singular_tol: see :func:`ik_candidates`.

    Returns:
        q: (..., 6) [rad] the chosen solution; ``q_ref`` itself where none is valid.
        valid: (...,) bool, False where no candidate is reachable within the limits.
    """
    q, valid = ik_candidates(pose, mdh, q_ref, singular_tol=singular_tol)  # (..., 8, 6), (..., 8)
    batch_shape = tuple(pose.shape[:-2])
    _check_joint_tensor("joint_limits", joint_limits, (2, 6), pose)
    if not bool((joint_limits[0] <= joint_limits[1]).all()):
        raise ValueError(f"joint_limits must have lower <= upper per joint; got {joint_limits.tolist()}")
    if weights is None:
        weights = pose.new_ones(6)
    else:
        _check_joint_tensor("weights", weights, (6,), pose)
        if not bool((weights > 0).all()):
            raise ValueError(f"weights must be positive; got {weights.tolist()}")
    lower, upper = joint_limits[0], joint_limits[1]  # (6,)
    target = torch.minimum(torch.maximum(q_ref, lower), upper).unsqueeze(-2)  # (..., 1, 6) ref clamped
    # The in-limit shift nearest the reference is one of the two shifts bracketing the clamped
    # reference: low = target - rem <= target < high = low + 2 pi, rem in [0, 2 pi].
    rem = target - q  # (..., 8, 6)
    rem -= _TWO_PI * torch.floor(rem * (1.0 / _TWO_PI))  # mod 2 pi, in [0, 2 pi]
    low_ok = rem <= target - lower  # (..., 8, 6)  low >= lower
    high_ok = rem >= _TWO_PI - (upper - target)  # high <= upper
    excess = rem - (target - q_ref.unsqueeze(-2))  # (..., 8, 6)  ref - low
    use_high = high_ok & (~low_ok | (excess > math.pi))  # high strictly nearer, or the only one inside
    distance = torch.where(use_high, _TWO_PI - excess, excess).abs_()  # (..., 8, 6)  |shifted - ref|
    fits = valid & (low_ok | high_ok).all(dim=-1)  # (..., 8)
    total = (distance * weights).sum(dim=-1).masked_fill_(~fits, math.inf)  # (..., 8)
    best = total.argmin(dim=-1, keepdim=True).unsqueeze(-1).expand(*batch_shape, 1, 6)  # (..., 1, 6)
    low = target - torch.gather(rem, -2, best)  # (..., 1, 6)
    chosen = torch.where(torch.gather(use_high, -2, best), low + _TWO_PI, low).squeeze(-2)  # (..., 6)
    ok = fits.any(dim=-1)  # (...,)
    return torch.where(ok.unsqueeze(-1), chosen, q_ref), ok
