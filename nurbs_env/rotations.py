"""Batched rotations: unit quaternions (w, x, y, z) and rotation matrices.

Every function takes any leading batch shape and keeps the input's dtype and device. Quaternions are
Hamilton quaternions in (w, x, y, z) order; ``q`` and ``-q`` are the same rotation, and the functions
that return a quaternion return the one with ``w >= 0`` unless stated otherwise.
"""

from __future__ import annotations

import torch
from torch import Tensor

from . import fixed_order

__all__ = [
    "check_quaternion",
    "normalize_quaternion",
    "matrix_to_quaternion",
    "quaternion_to_matrix",
    "quaternion_multiply",
    "quaternion_conjugate",
    "quaternion_error",
    "quaternion_angle",
    "rotation_vector",
    "make_continuous",
]


def check_quaternion(quat: Tensor, name: str = "quat", *, unit_tol: float | None = 1e-3) -> Tensor:
    """Validate a batch of quaternions at a public boundary and return it as a floating tensor.

    Args:
        quat: (..., 4) quaternions (w, x, y, z).
        name: the argument's name for the error message.
        unit_tol: largest allowed ``| |quat| - 1 |``; ``None`` only asks for a non-zero norm.

    Raises:
        ValueError: wrong last dimension, non-finite values, a zero norm, or a norm farther than
            ``unit_tol`` from 1.
    """
    if not isinstance(quat, Tensor):
        quat = torch.as_tensor(quat, dtype=torch.float64)
    if quat.ndim < 1 or quat.shape[-1] != 4:
        raise ValueError(f"{name} must have shape (..., 4) (w, x, y, z); got shape {tuple(quat.shape)}")
    if not quat.is_floating_point():
        quat = quat.to(torch.get_default_dtype())
    if not bool(torch.isfinite(quat).all()):
        bad = int((~torch.isfinite(quat)).sum())
        raise ValueError(f"{name} must be finite; got {bad} non-finite value(s)")
    norm = torch.linalg.vector_norm(quat, dim=-1)  # (...)
    if unit_tol is None:
        if quat.numel() and bool((norm <= torch.finfo(quat.dtype).tiny).any()):
            raise ValueError(f"{name} must have a non-zero norm; got a zero quaternion")
    elif quat.numel():
        worst = float((norm - 1.0).abs().max())
        if worst > unit_tol:
            raise ValueError(
                f"{name} must be unit quaternions (| |q| - 1 | <= {unit_tol}); got a norm off by {worst:.3g}"
            )
    return quat


def normalize_quaternion(quat: Tensor, name: str = "quat", *, unit_tol: float | None = None) -> Tensor:
    """``quat / |quat|`` after :func:`check_quaternion` (by default only a non-zero norm is required).

    Args:
        quat: (..., 4) quaternions (w, x, y, z), any non-zero norm.
    Returns:
        (..., 4) unit quaternions, signs unchanged.
    """
    quat = check_quaternion(quat, name, unit_tol=unit_tol)
    return quat / torch.linalg.vector_norm(quat, dim=-1, keepdim=True)


def quaternion_to_matrix(quat: Tensor) -> Tensor:
    """Rotation matrices of quaternions (w, x, y, z).

    A non-unit quaternion gives the rotation of its normalisation (the ``2 / |q|^2`` form).

    Args:
        quat: (..., 4) non-zero quaternions.
    Returns:
        (..., 3, 3) rotation matrices.
    """
    w, x, y, z = quat.unbind(-1)  # each (...)
    s = 2.0 / (quat * quat).sum(-1)  # (...)
    xx, yy, zz = s * x * x, s * y * y, s * z * z
    xy, xz, yz = s * x * y, s * x * z, s * y * z
    wx, wy, wz = s * w * x, s * w * y, s * w * z
    rows = (
        1.0 - yy - zz, xy - wz, xz + wy,
        xy + wz, 1.0 - xx - zz, yz - wx,
        xz - wy, yz + wx, 1.0 - xx - yy,
    )
    return torch.stack(rows, dim=-1).unflatten(-1, (3, 3))  # (..., 3, 3)


def matrix_to_quaternion(matrix: Tensor) -> Tensor:
    """Unit quaternions (w >= 0) of rotation matrices, robust for every angle (Shepperd's method).

    All four candidate quaternions are formed; each item keeps the one whose pivot component
    (the largest of |w|, |x|, |y|, |z|) is largest, so no division by a small number occurs.

    Args:
        matrix: (..., 3, 3) rotation matrices (slightly non-orthonormal input is tolerated).
    Returns:
        (..., 4) unit quaternions (w, x, y, z) with w >= 0.
    """
    m00, m01, m02 = matrix[..., 0, 0], matrix[..., 0, 1], matrix[..., 0, 2]
    m10, m11, m12 = matrix[..., 1, 0], matrix[..., 1, 1], matrix[..., 1, 2]
    m20, m21, m22 = matrix[..., 2, 0], matrix[..., 2, 1], matrix[..., 2, 2]
    # 4 * (w^2, x^2, y^2, z^2) for a unit quaternion; the largest picks the candidate
    pivots = torch.stack(
        (1.0 + m00 + m11 + m22, 1.0 + m00 - m11 - m22, 1.0 - m00 + m11 - m22, 1.0 - m00 - m11 + m22), dim=-1
    )  # (..., 4)
    # row k = 4 q_k * q: candidate computed from pivot k
    candidates = torch.stack(
        (
            torch.stack((pivots[..., 0], m21 - m12, m02 - m20, m10 - m01), dim=-1),
            torch.stack((m21 - m12, pivots[..., 1], m01 + m10, m02 + m20), dim=-1),
            torch.stack((m02 - m20, m01 + m10, pivots[..., 2], m12 + m21), dim=-1),
            torch.stack((m10 - m01, m02 + m20, m12 + m21, pivots[..., 3]), dim=-1),
        ),
        dim=-2,
    )  # (..., 4, 4)
    best = pivots.argmax(dim=-1, keepdim=True)  # (..., 1)
    quat = torch.gather(candidates, -2, best.unsqueeze(-1).expand(*best.shape[:-1], 1, 4)).squeeze(-2)  # (..., 4)
    quat = quat / fixed_order.norm(quat)[..., None]  # summed in a fixed order: the same bits on every CPU
    return torch.where(quat[..., :1] < 0.0, -quat, quat)


def quaternion_conjugate(quat: Tensor) -> Tensor:
    """(w, -x, -y, -z); the inverse of a unit quaternion. ``quat``: (..., 4)."""
    return quat * quat.new_tensor((1.0, -1.0, -1.0, -1.0))


def quaternion_multiply(a: Tensor, b: Tensor) -> Tensor:
    """Hamilton product ``a * b`` (rotation ``b`` first, then ``a``). ``a``, ``b``: (..., 4) -> (..., 4)."""
    aw, ax, ay, az = a.unbind(-1)
    bw, bx, by, bz = b.unbind(-1)
    return torch.stack(
        (
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ),
        dim=-1,
    )


def rotation_vector(quat: Tensor) -> Tensor:
    """Rotation vector (axis * angle, angle in [0, pi]) of unit quaternions: the quaternion logarithm.

    ``q`` and ``-q`` give the same vector. Finite for every input, also the identity.

    Args:
        quat: (..., 4) unit quaternions (w, x, y, z).
    Returns:
        (..., 3) rotation vectors [rad].
    """
    sign = torch.where(quat[..., :1] < 0.0, -1.0, 1.0).to(quat.dtype)  # (..., 1)
    w = quat[..., :1] * sign  # (..., 1), >= 0
    v = quat[..., 1:] * sign  # (..., 3)
    n = torch.linalg.vector_norm(v, dim=-1, keepdim=True)  # (..., 1) = sin(angle / 2)
    angle = 2.0 * torch.atan2(n, w)  # (..., 1)
    # angle / sin(angle / 2) -> 2 as n -> 0; the small-n branch is its Taylor series in n
    small = n < 1e-6
    scale = torch.where(small, 2.0 / w.clamp_min(0.5), angle / torch.where(small, torch.ones_like(n), n))
    return v * scale


def quaternion_error(target: Tensor, quat: Tensor) -> Tensor:
    """Rotation vector of ``target * conj(quat)``: the rotation, in the base frame, that takes ``quat``
    to ``target`` (its norm is the angle between them, in [0, pi]).

    Args:
        target, quat: (..., 4) unit quaternions (w, x, y, z); either sign of each.
    Returns:
        (..., 3) [rad].
    """
    return rotation_vector(quaternion_multiply(target, quaternion_conjugate(quat)))


def quaternion_angle(a: Tensor, b: Tensor) -> Tensor:
    """Angle of the rotation between two orientations, in [0, pi], sign-agnostic.

    Args:
        a, b: (..., 4) unit quaternions (w, x, y, z).
    Returns:
        (...) [rad].
    """
    rel = quaternion_multiply(a, quaternion_conjugate(b))  # (..., 4)
    return 2.0 * torch.atan2(torch.linalg.vector_norm(rel[..., 1:], dim=-1), rel[..., 0].abs())


def make_continuous(quat: Tensor, dim: int = -2) -> Tensor:
    """Flip signs along a sequence so that consecutive quaternions have a non-negative dot product.

    The first quaternion of each sequence keeps its sign; quaternion i is flipped when the product
    of the signs of the dot products up to i is negative (a cumulative product, no Python loop).

    Args:
        quat: (..., n, ..., 4) quaternions; ``dim`` indexes the sequence (not the last dimension).
        dim: the sequence dimension, default -2 for (..., n, 4).
    Returns:
        Tensor of the same shape: the same rotations, sign-continuous along ``dim``.
    """
    if quat.ndim < 2 or quat.shape[-1] != 4:
        raise ValueError(f"quat must have shape (..., n, 4); got shape {tuple(quat.shape)}")
    d = dim % quat.ndim
    if d == quat.ndim - 1:
        raise ValueError(f"dim must index the sequence, not the quaternion components; got dim={dim}")
    n = quat.shape[d]
    if n < 2:
        return quat
    dots = fixed_order.sum(quat.narrow(d, 1, n - 1) * quat.narrow(d, 0, n - 1))[..., None]  # (..., n-1, ..., 1)
    step = torch.where(dots < 0.0, -1.0, 1.0).to(quat.dtype)
    first = torch.ones_like(step.narrow(d, 0, 1))
    signs = torch.cumprod(torch.cat((first, step), dim=d), dim=d)  # (..., n, ..., 1)
    return quat * signs
