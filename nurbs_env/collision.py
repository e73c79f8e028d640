"""Batched signed distances between points, segments, arm capsules and vertical solid cylinders.

Pure torch, no robot knowledge. An obstacle is a vertical solid (capped) cylinder, a row
``(x0, y0, r, z_min, z_max)`` [m] of a tensor ``cylinders`` (M, 5): axis through ``(x0, y0)``, radius
``r >= 0``, extent ``z_min <= z <= z_max``. Every distance is *signed*: positive outside (the exact
Euclidean distance to the solid), negative inside (minus the distance to the surface, i.e. minus the
penetration depth), zero on the surface. ``M = 0`` is allowed: the obstacle dimension is then empty and
every minimum over it is ``+inf``.

Along a segment ``p(t) = a + t (b - a)``, ``t`` in [0, 1], the signed distance to a convex set is a convex
function of ``t`` (the distance outside, the negated distance to the boundary inside, and both glue
convexly), and it is ``|b - a|``-Lipschitz in ``t``. :func:`segment_cylinder_distance` minimises it by a
golden-section search of a fixed number of steps (no data-dependent control flow, all segments and
obstacles at once); the bracket that holds the minimiser shrinks by 0.618 per step, so after ``k`` steps
the returned value exceeds the true minimum by at most ``|b - a| * 0.618**k`` (``k = 45``: 4e-10 per metre
of segment). The end points are always candidates, so a minimum at an end point is exact. There is no
cheap closed form: the closest point of a line to the rim circle of a cap is a root of a quartic.

Dtype and device follow the points; ``cylinders`` may be a tensor or any array-like and is converted
to the points' dtype and device. The kernels do not check the points for NaN (a NaN point gives NaN in
its own entries only); shapes and the obstacle table are validated.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import torch
from torch import Tensor

__all__ = [
    "DEFAULT_ITERATIONS",
    "ArmClearance",
    "arm_clearance",
    "as_cylinders",
    "capsule_clearance",
    "moving_links",
    "point_cylinder_distance",
    "segment_cylinder_distance",
]

#: Bisection steps of :func:`segment_cylinder_distance`: error <= |b - a| * 2**-33 = 1.2e-10 |b - a|.
DEFAULT_ITERATIONS = 32
_CHUNK = 32768  # elements per chunk of the CPU bisection loop (cache-sized working set)


def as_cylinders(cylinders, like: Tensor) -> Tensor:
    """Validate an obstacle table and return it as a tensor (M, 5) with ``like``'s dtype and device.

    Args:
        cylinders: (M, 5) rows ``(x0, y0, r, z_min, z_max)`` [m]; tensor or array-like; M may be 0.
        like: a floating tensor whose dtype and device the result takes.

    Raises:
        ValueError: wrong shape, non-finite entries, ``r < 0`` or ``z_min > z_max`` (row named).
    """
    c = torch.as_tensor(cylinders, dtype=like.dtype, device=like.device)
    if c.numel() == 0 and c.shape in ((0,), (0, 5)):
        return c.reshape(0, 5)
    if c.ndim != 2 or c.shape[-1] != 5:
        raise ValueError(
            f"cylinders must have shape (M, 5) with rows (x0, y0, r, z_min, z_max); got shape {tuple(c.shape)}"
        )
    bad = ~torch.isfinite(c).all(dim=-1)  # (M,)
    if bad.any():
        i = int(bad.nonzero()[0, 0])
        raise ValueError(f"cylinders[{i}] must be finite; got {c[i].tolist()}")
    neg = c[:, 2] < 0
    if neg.any():
        i = int(neg.nonzero()[0, 0])
        raise ValueError(f"cylinders[{i}] radius (column 2) must be >= 0; got {c[i, 2].item()}")
    flipped = c[:, 3] > c[:, 4]
    if flipped.any():
        i = int(flipped.nonzero()[0, 0])
        raise ValueError(
            f"cylinders[{i}] needs z_min <= z_max (columns 3, 4); got z_min={c[i, 3].item()}, z_max={c[i, 4].item()}"
        )
    return c


def _check_points(name: str, p: Tensor) -> None:
    if not isinstance(p, Tensor) or not p.is_floating_point():
        raise ValueError(f"{name} must be a floating-point torch tensor of shape (..., 3); got {type(p).__name__}"
                         + (f" of dtype {p.dtype}" if isinstance(p, Tensor) else ""))
    if p.ndim < 1 or p.shape[-1] != 3:
        raise ValueError(f"{name} must have shape (..., 3); got shape {tuple(p.shape)}")


def _norm2(x: Tensor, y: Tensor) -> Tensor:
    """sqrt(x^2 + y^2), clamped below at sqrt(tiny) so that the gradient at the origin is 0, not NaN."""
    return torch.sqrt(torch.addcmul(x * x, y, y).clamp_(min=torch.finfo(x.dtype).tiny))


def _sdf(px: Tensor, py: Tensor, pz: Tensor, r: Tensor, hz: Tensor) -> Tensor:
    """Signed distance of points given relative to each cylinder's centre (x0, y0, (z_min + z_max) / 2)."""
    radial = _norm2(px, py) - r  # > 0 outside the infinite cylinder
    axial = pz.abs() - hz  # > 0 above or below the slab
    inside = torch.clamp(torch.maximum(radial, axial), max=0.0)
    return inside + _norm2(radial.clamp(min=0.0), axial.clamp(min=0.0))


def _centred(cyl: Tensor) -> tuple[Tensor, Tensor, Tensor, Tensor, Tensor]:
    x0, y0, r, zlo, zhi = cyl.unbind(-1)  # each (M,)
    return x0, y0, 0.5 * (zlo + zhi), r, 0.5 * (zhi - zlo)


def point_cylinder_distance(p: Tensor, cylinders) -> Tensor:
    """Signed distance [m] from points to solid vertical cylinders.

    Args:
        p: (..., 3) points [m].
        cylinders: (M, 5) rows ``(x0, y0, r, z_min, z_max)`` [m].

    Returns:
        (..., M): per point and cylinder; negative inside (minus the depth), positive outside (exact:
        the radial and the axial excess combined as ``sqrt(dr^2 + dz^2)`` beside a rim).
    """
    _check_points("p", p)
    cyl = as_cylinders(cylinders, p)
    x0, y0, zc, r, hz = _centred(cyl)
    px, py, pz = p.unsqueeze(-2).unbind(-1)  # each (..., 1)
    return _sdf(px - x0, py - y0, pz - zc, r, hz)  # (..., M)


def segment_cylinder_distance(a: Tensor, b: Tensor, cylinders, iterations: int = DEFAULT_ITERATIONS) -> Tensor:
    """Minimum over the segment a-b of the signed distance [m] to each solid vertical cylinder.

    Method: bisection on the sign of a subgradient of the convex ``f(t) = sdf(a + t (b - a))``, then
    the minimum of ``f`` at the final point and at both end points.

    Args:
        a, b: (..., 3) segment end points [m], the same shape (no broadcasting).
        cylinders: (M, 5) rows ``(x0, y0, r, z_min, z_max)`` [m].
        iterations: bisection steps; the result exceeds the exact minimum by at most
            ``|b - a| * 2**-(iterations + 1)`` [m] (float64) and is exact where the minimum lies at an
            end point.

    Returns:
        (..., M): ``min_t sdf(a + t (b - a))``, negative where the segment enters the cylinder.
        Differentiable in a, b and the cylinders (the minimiser is found without gradient).
    """
    _check_points("a", a)
    _check_points("b", b)
    if a.shape != b.shape:
        raise ValueError(f"a and b must have the same shape (..., 3); got {tuple(a.shape)} and {tuple(b.shape)}")
    if a.dtype != b.dtype or a.device != b.device:
        raise ValueError(f"a and b must share dtype and device; got {a.dtype}/{a.device} and {b.dtype}/{b.device}")
    if isinstance(iterations, bool) or not isinstance(iterations, int) or iterations < 0:
        raise ValueError(f"iterations must be an int >= 0; got {iterations!r}")
    cyl = as_cylinders(cylinders, a)
    x0, y0, zc, r, hz = _centred(cyl)
    d = (b - a).unsqueeze(-2)  # (..., 1, 3)
    ar = a.unsqueeze(-2) - torch.stack((x0, y0, zc), dim=-1)  # (..., M, 3): a relative to each centre
    ax, ay, az = (c.contiguous() for c in ar.unbind(-1))  # each (..., M); contiguous: 10x faster kernels
    dx, dy, dz = (c.contiguous() for c in d.unbind(-1))  # each (..., 1)

    def f(t: Tensor | float) -> Tensor:  # (..., M) signed distance at p(t)
        return _sdf(ax + t * dx, ay + t * dy, az + t * dz, r, hz)

    with torch.no_grad():
        t = _bisect(ax, ay, az, dx, dy, dz, r, hz, iterations)  # (..., M)
    return torch.minimum(f(t), torch.minimum(f(0.0), f(1.0)))  # (..., M), with gradient


def _bisect(ax, ay, az, dx, dy, dz, r, hz, iterations: int) -> Tensor:
    """Minimiser of the convex f(t) = sdf(a + t d) on [0, 1] to within 2**-(iterations + 1), (..., M).

    A subgradient of the signed distance at p, dotted with d, has the sign of
    ``g = c_r (q . d_xy) / rho + c_a sign(z) d_z`` with weights ``c_r, c_a >= 0``: outside, the positive
    parts of the radial and the axial excess (the gradient of the distance to the solid, up to a
    positive factor); inside, the indicator of the larger of the two (the active piece of the max).
    Both cases are ``c_r = relu(radial - min(axial, 0))``, ``c_a = relu(axial - min(radial, 0))``. A tiny
    ``delta`` added to ``c_r`` picks the radial piece at an exact tie inside. The loop has no
    data-dependent control flow and keeps the bracket ``[t - h, t + h]`` around the minimiser.

    On the CPU the work runs in chunks of ``_CHUNK`` elements with preallocated buffers: the ~20
    elementwise kernels of a step then stay in cache (3x faster at a million segments than whole-tensor
    ops, which are memory-bound there).
    """
    shape = ax.shape  # (..., M)
    flat = [x.expand(shape).reshape(-1) for x in (ax, ay, az, dx, dy, dz, r, hz)]  # each (N,)
    ax, ay, az, dx, dy, dz, r, hz = (x.contiguous() for x in flat)
    k0 = torch.addcmul(ax * dx, ay, dy)  # (N,): q(t) . d_xy = k0 + t k1
    k1 = torch.addcmul(dx * dx, dy, dy)  # (N,)
    t = torch.full_like(ax, 0.5)
    n = t.numel()
    chunk = n if t.device.type != "cpu" else _CHUNK
    delta = torch.finfo(ax.dtype).tiny ** 0.5
    buf = [torch.empty(min(chunk, n), dtype=t.dtype, device=t.device) for _ in range(8)]
    for lo in range(0, n, chunk):
        sl = slice(lo, min(lo + chunk, n))
        m = sl.stop - sl.start
        _bisect_chunk(*(x[sl] for x in (ax, ay, az, dx, dy, dz, r, hz, k0, k1, t)), [b[:m] for b in buf],
                      iterations, delta)
    return t.reshape(shape)


def _bisect_chunk(ax, ay, az, dx, dy, dz, r, hz, k0, k1, t, buf, iterations: int, delta: float) -> None:
    """The bisection steps on one chunk, in place on ``t``; all arguments (C,), ``buf`` 8 scratch (C,)."""
    qx, qy, z, rho, kk, radial, axial, g = buf
    h = 0.5
    for _ in range(iterations):
        torch.addcmul(ax, t, dx, out=qx)
        torch.addcmul(ay, t, dy, out=qy)
        torch.addcmul(az, t, dz, out=z)
        torch.mul(qx, qx, out=rho).addcmul_(qy, qy).sqrt_()
        torch.addcmul(k0, t, k1, out=kk)  # q . d_xy
        torch.sub(rho, r, out=radial)
        torch.abs(z, out=axial).sub_(hz)
        torch.clamp(axial, max=0.0, out=g)
        torch.sub(radial, g, out=g).clamp_(min=0.0).add_(delta).mul_(kk)  # c_r (q . d_xy)
        torch.clamp(radial, max=0.0, out=qx)
        torch.sub(axial, qx, out=qx).clamp_(min=0.0)  # c_a
        z.sign_().mul_(dz).mul_(rho).mul_(qx)  # c_a rho sign(z) d_z
        g.add_(z).sign_()  # sign of f'(t) * rho
        h *= 0.5
        t.sub_(g, alpha=h)


def capsule_clearance(a: Tensor, b: Tensor, radius: float, cylinders, iterations: int = DEFAULT_ITERATIONS) -> Tensor:
    """Signed clearance [m] of capsules (segment a-b swept by a ball of ``radius``) to the cylinders.

    ``segment distance - radius``: exact distance between capsule and cylinder where positive; where
    negative, minus the depth of the segment's deepest point plus the radius (the sign is exact).

    Args:
        a, b: (..., 3) capsule axis end points [m], the same shape.
        radius: capsule radius [m], >= 0.
        cylinders: (M, 5). iterations: see :func:`segment_cylinder_distance`.

    Returns:
        (..., M).
    """
    _check_radius("radius", radius)
    return segment_cylinder_distance(a, b, cylinders, iterations) - float(radius)


def _check_radius(name: str, radius) -> None:
    if isinstance(radius, bool) or not isinstance(radius, (int, float)) or not math.isfinite(radius) or radius < 0:
        raise ValueError(f"{name} must be a finite number >= 0 [m]; got {radius!r}")


def moving_links(origins: Tensor, min_length: float = 1e-6) -> tuple[int, ...]:
    """Indices i of the segments origins[i] -> origins[i + 1] longer than ``min_length`` [m] in some sample.

    For the KR15 (``robot.joint_origins``: base, joints 1-6, the flange at joint 6) the base and
    joint-1 origins coincide, and so do the origins of joints 4, 5 and 6 (spherical wrist): the moving
    links are 1 (shoulder offset a_1), 2 (upper arm) and 3 (forearm to the wrist centre). A zero-length
    segment's capsule is a ball at a joint origin, already the end cap of its neighbour's capsule, so
    dropping it changes no minimum over links; it only saves work. Call it once (e.g. at q = 0) and pass
    the result as ``links`` to :func:`arm_clearance`.

    Args:
        origins: (..., K, 3) joint origins [m], K >= 1.
    """
    _check_points("origins", origins)
    if origins.ndim < 2:
        raise ValueError(f"origins must have shape (..., K, 3); got shape {tuple(origins.shape)}")
    seg = (origins[..., 1:, :] - origins[..., :-1, :]).norm(dim=-1)  # (..., K-1)
    longest = seg.reshape(-1, seg.shape[-1]).amax(dim=0) if seg.numel() else seg.new_zeros(seg.shape[-1])
    return tuple(int(i) for i in (longest > min_length).nonzero().flatten().tolist())


@dataclass(frozen=True)
class ArmClearance:
    """Signed clearances [m] of an arm's link capsules and end-effector point to M cylinders.

    Attributes:
        per_link: (..., L, M) capsule clearance of each counted link (order of ``link_indices``).
        end_effector: (..., M) signed distance of the end-effector point (the last origin).
        link_indices: the L segment indices i (origins[i] -> origins[i + 1]) that were counted.
    """

    per_link: Tensor
    end_effector: Tensor
    link_indices: tuple[int, ...]

    @property
    def links(self) -> Tensor:
        """(..., M) minimum over the counted links; +inf where none is counted."""
        if self.per_link.shape[-2] == 0:
            return torch.full_like(self.end_effector, math.inf)
        return self.per_link.amin(dim=-2)

    @property
    def combined(self) -> Tensor:
        """(..., M) minimum of links and end effector per obstacle."""
        return torch.minimum(self.links, self.end_effector)

    @property
    def minimum(self) -> Tensor:
        """(...,) clearance of the whole arm to the nearest obstacle; +inf without obstacles. < 0: collision."""
        c = self.combined
        if c.shape[-1] == 0:
            return c.new_full(c.shape[:-1], math.inf)
        return c.amin(dim=-1)


def arm_clearance(
    origins: Tensor,
    cylinders,
    *,
    link_radius: float | Sequence[float] = 0.08,
    links: Sequence[int] | None = None,
    iterations: int = DEFAULT_ITERATIONS,
) -> ArmClearance:
    """Clearance of an arm, modelled as capsules between consecutive joint origins, to the cylinders.

    Args:
        origins: (..., K, 3) [m]: base origin, each joint origin, the flange (``robot.joint_origins``).
            The last origin is the end-effector point; segment i joins origins[i] and origins[i + 1].
        cylinders: (M, 5) rows ``(x0, y0, r, z_min, z_max)`` [m].
        link_radius: capsule radius [m], one number or one per counted link (length L).
        links: segment indices to count; None = :func:`moving_links` of ``origins`` (every segment of
            non-zero length). Which segments count is a modelling choice: the base segment (base origin
            to joint 1) is zero-length for the KR15 (d_1 = 0) and so never counts; the paper's model has
            no column below the shoulder, so the floor-to-shoulder part of a real robot is not checked.
        iterations: golden-section steps per segment (see :func:`segment_cylinder_distance`).

    Returns:
        :class:`ArmClearance`; ``.minimum`` (...,) < 0 marks a configuration in collision.
    """
    _check_points("origins", origins)
    if origins.ndim < 2 or origins.shape[-2] < 1:
        raise ValueError(f"origins must have shape (..., K, 3) with K >= 1; got shape {tuple(origins.shape)}")
    k = origins.shape[-2]
    idx = moving_links(origins) if links is None else tuple(links)
    for i in idx:
        if isinstance(i, bool) or not isinstance(i, int) or not 0 <= i < k - 1:
            raise ValueError(f"links must hold segment indices in [0, {k - 2}] for {k} origins; got {tuple(links)}")
    if isinstance(link_radius, (int, float)) and not isinstance(link_radius, bool):
        _check_radius("link_radius", link_radius)
        radii = [float(link_radius)] * len(idx)
    else:
        radii = list(link_radius)
        if len(radii) != len(idx):
            raise ValueError(f"link_radius must be one number or {len(idx)} numbers (one per link {idx}); "
                             f"got {len(radii)}")
        for rr in radii:
            _check_radius("link_radius", rr)
    cyl = as_cylinders(cylinders, origins)
    ee = point_cylinder_distance(origins[..., -1, :], cyl)  # (..., M)
    if idx:
        sel = torch.tensor(idx, device=origins.device)
        a = origins.index_select(-2, sel)  # (..., L, 3)
        b = origins.index_select(-2, sel + 1)  # (..., L, 3)
        rad = torch.tensor(radii, dtype=origins.dtype, device=origins.device).unsqueeze(-1)  # (L, 1)
        per_link = segment_cylinder_distance(a, b, cyl, iterations) - rad  # (..., L, M)
    else:
        per_link = origins.new_zeros((*origins.shape[:-2], 0, cyl.shape[0]))
    return ArmClearance(per_link=per_link, end_effector=ee, link_indices=idx)
