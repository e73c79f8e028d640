"""Arm-versus-obstacle clearance: signed distances to vertical cylinders, link capsules, certified motion.

Obstacles. A vertical solid (capped) cylinder is a row ``(x0, y0, r, z_min, z_max)`` [m] of a tensor
``cylinders`` (M, 5): axis through ``(x0, y0)``, radius ``r >= 0``, extent ``z_min <= z <= z_max``. Every
distance is *signed*: positive outside (the exact Euclidean distance to the solid), negative inside
(minus the distance to the surface, i.e. minus the penetration depth), zero on the surface. ``M = 0``
is allowed: every minimum over obstacles is then ``+inf``.

Segments. Along ``p(t) = a + t (b - a)``, ``t`` in [0, 1], the signed distance ``f(t)`` to a convex set is
convex in ``t``. :func:`segment_cylinder_distance` minimises it in closed form where that is exact:
``f >= radial(t) = |p_xy(t) - (x0, y0)| - r`` everywhere, and ``radial`` is minimised at
``t_r = clamp(-q . d_xy / |d_xy|^2, 0, 1)``; where the point ``p(t_r)`` lies within the cylinder's height
and ``f(t_r) = radial(t_r)`` (beside the side, or inside nearer the side than the caps), ``t_r`` minimises
``f`` exactly. The same holds for a vertical segment (``radial`` constant: ``t`` nearest mid-height) and a
horizontal one (the axial excess constant). Elsewhere (the minimiser near a cap or a rim, 0-0.3 % of
the arm's pairs in ``paper-obstacle``) a bisection on the sign of a subgradient of ``f`` runs,
``iterations`` steps, result within ``|b - a| * 2**-(iterations + 1)`` of the minimum and exact at the end
points. The closest point of a line to a rim circle is a root of a quartic; the bisection avoids it.

Arm. :class:`ArmObstacleModel` is the one home of the arm's clearance: capsules of radius
``link_radius`` around the segments between consecutive joint origins of non-zero length, plus the
end-effector point (the last joint origin) where it is not already the end of a capsule's axis. Its
:meth:`~ArmObstacleModel.configuration_clearance` is exact; its
:meth:`~ArmObstacleModel.motion_clearance` certifies the straight joint-space motion between
consecutive configurations by adaptive bisection under a Lipschitz bound (see there), and
:func:`samples_in_collision` turns the result into the per-sample collision verdicts of the paper's
obstacle term.

Compiled stage. This module is torch code only (any device and dtype, autograd), the reference. On the CPU in
float64 the compiled backend runs the whole check of a batch as one call of
:func:`nurbs_env.kernels.arm_clearance.curve_collisions` (:mod:`nurbs_env.backend.collision_tables`: the same
results as the torch functions here, its obstacles as scenario tables so that one batch may mix scenarios).

Dtype and device follow the points (or the model); ``cylinders`` may be a tensor or any array-like and
is converted. The compiled kernels do not check for NaN (a NaN gives NaN in its own entries only); shapes and
the obstacle table are validated at the public functions.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, fields, replace

import torch
from torch import Tensor


__all__ = [
    "CHORD_SAFETY",
    "DEFAULT_ITERATIONS",
    "DEFAULT_RELATIVE_TOLERANCE",
    "DEFAULT_TOLERANCE",
    "ArmObstacleModel",
    "CurveSolver",
    "MotionClearance",
    "as_cylinders",
    "capsule_clearance",
    "moving_links",
    "point_cylinder_distance",
    "samples_in_collision",
    "segment_cylinder_distance",
]

#: Bisection steps of the segment search where no closed form is exact: error <= |b - a| * 2**-33.
DEFAULT_ITERATIONS = 32
#: Accuracy [m] of :meth:`ArmObstacleModel.motion_clearance` for each path's minimum clearance.
DEFAULT_TOLERANCE = 1e-4
#: Accuracy of a colliding path's minimum relative to its depth: a path whose least clearance found is ``c < 0``
#: has its minimum searched to ``max(tolerance, DEFAULT_RELATIVE_TOLERANCE * |c|)`` (see
#: :meth:`ArmObstacleModel.accuracy`). The motion certificate's verdicts do not depend on it; the curve
#: refinement's (:meth:`ArmObstacleModel.curve_clearance`, whose deviation bound is an estimate) can, where a
#: coarser search splits a motion less: measured over 3,072 rows of ``random_pool(32)`` and 2,048 of
#: paper-obstacle, the same counts for every value from 0 to 0.1, one row off at 1.0 and two unbounded.
DEFAULT_RELATIVE_TOLERANCE = 0.01
#: Width [m] of the band around 0 in which a motion's sign may stay unresolved (it then counts as colliding).
DEFAULT_GRAZE = 1e-6
_FLAT = 1e-12  # [m] a segment rising (or moving sideways) this little counts as horizontal (vertical)
_MAX_DEPTH = 48  # bisection levels of a motion at most (the tolerance stops it long before)
_CHUNK = 32768  # elements per chunk of the CPU bisection loop (cache-sized working set)
#: Factor on the chord's midpoint deviation from the curve's IK taken as its bound (see
#: :meth:`ArmObstacleModel.curve_clearance`).
CHORD_SAFETY = 2.0
_CHORD_PIECES = 4  # pieces a flagged motion is cut into per round (its deviation falls ~16x)
_MAX_CHORD_ROUNDS = 20  # rounds at most (4**-20 ~ 1e-12 of a motion's width in u)

#: ``(rows (K,), u (K,), near (K, dof)) -> (K, dof)``: the IK of curve ``rows[i]`` at ``u[i]``, nearest ``near[i]``.
CurveSolver = Callable[[Tensor, Tensor, Tensor], Tensor]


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


def segment_cylinder_distance(
    a: Tensor, b: Tensor, cylinders, iterations: int = DEFAULT_ITERATIONS, *, closed_form: bool = True
) -> Tensor:
    """Minimum over the segment a-b of the signed distance [m] to each solid vertical cylinder.

    Method (module docstring): the closed-form minimiser of the radial distance where it is exact,
    else bisection on the sign of a subgradient of the convex ``f(t) = sdf(a + t (b - a))``; then the
    minimum of ``f`` at that point and at both end points.

    Args:
        a, b: (..., 3) segment end points [m], the same shape (no broadcasting).
        cylinders: (M, 5) rows ``(x0, y0, r, z_min, z_max)`` [m].
        iterations: bisection steps where the closed form is not exact; the result there exceeds the
            exact minimum by at most ``|b - a| * 2**-(iterations + 1)`` [m] (float64) and is exact
            where the minimum lies at an end point.
        closed_form: False bisects every pair (the reference the closed form is tested against).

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
    ax, ay, az, dx, dy, dz, r, hz = _relative(a, b, cyl)

    def f(t: Tensor | float) -> Tensor:  # (..., M) signed distance at p(t)
        return _sdf(ax + t * dx, ay + t * dy, az + t * dz, r, hz)

    with torch.no_grad():
        if closed_form:
            t, exact, _, _ = _closed_form(ax, ay, az, dx, dy, dz, r, hz)
            t_z = (-az / dz).nan_to_num_(0.0).clamp_(0.0, 1.0)  # nearest mid-height (vertical segments)
            t = torch.where(torch.addcmul(dx * dx, dy, dy) <= _FLAT * _FLAT, t_z, t)  # as _closed_form's vertical
            t = _bisect_where(~exact, t, (ax, ay, az, dx, dy, dz, r, hz), iterations)
        else:
            t = _bisect(ax, ay, az, dx, dy, dz, r, hz, iterations)
    return torch.minimum(f(t), torch.minimum(f(0.0), f(1.0)))  # (..., M), with gradient


def _relative(a: Tensor, b: Tensor, cyl: Tensor) -> tuple[Tensor, ...]:
    """Segment a-b relative to each cylinder's centre: ax, ay, az (..., M), dx, dy, dz (..., 1), r, hz (M,)."""
    x0, y0, zc, r, hz = _centred(cyl)
    d = (b - a).unsqueeze(-2)  # (..., 1, 3)
    ar = a.unsqueeze(-2) - torch.stack((x0, y0, zc), dim=-1)  # (..., M, 3): a relative to each centre
    ax, ay, az = (c.contiguous() for c in ar.unbind(-1))  # each (..., M); contiguous: 10x faster kernels
    dx, dy, dz = (c.contiguous() for c in d.unbind(-1))  # each (..., 1)
    return ax, ay, az, dx, dy, dz, r, hz


def _closed_form(ax, ay, az, dx, dy, dz, r, hz) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    """Closed-form minimiser of the radial distance along each segment, with what it proves, (..., M) each.

    Returns ``t`` (the minimiser of the radial excess; 0 for a vertical segment), ``exact`` (the value
    below is the minimum of f), an upper bound of the minimum (f at ``t``; for a vertical segment f at
    the height nearest mid-height) and a lower bound ``max(min radial, min axial)`` (f is at least
    either excess everywhere; equal to the upper bound where exact). ``f >= radial`` and ``f`` is
    non-decreasing in each excess, so ``t`` minimises ``f`` where ``f(t) = radial(t)`` (the axial excess
    at ``t`` <= 0 and <= the radial one), where the segment is horizontal (axial excess constant), and a
    vertical segment (radial excess constant; zero-length ones included) is minimised at its least
    axial excess. "Horizontal" and "vertical" allow ``_FLAT`` = 1e-12 m of the other direction (the
    value is then exact to that), so that rounding in the joint origins (a KR15 shoulder link is
    horizontal in every configuration) does not decide which branch runs.
    """
    k1 = torch.addcmul(dx * dx, dy, dy)  # |d_xy|^2, (..., 1)
    t = torch.addcmul(ax * dx, ay, dy).div_(k1).neg_().nan_to_num_(0.0).clamp_(0.0, 1.0)  # 0/0: vertical
    radial = _norm2(torch.addcmul(ax, t, dx), torch.addcmul(ay, t, dy)) - r  # least radial excess
    bz = az + dz
    axial_min = torch.minimum(az, bz).clamp_(min=0.0) - torch.maximum(az, bz).clamp_(max=0.0) - hz  # least |z| - hz
    vertical = k1 <= _FLAT * _FLAT  # (..., 1)
    axial = torch.where(vertical, axial_min, torch.addcmul(az, t, dz).abs_() - hz)  # at the candidate point
    upper = torch.maximum(radial, axial).clamp_(max=0.0) + _norm2(radial.clamp(min=0.0), axial.clamp(min=0.0))
    exact = ((axial <= 0.0) & (axial <= radial)) | vertical | (dz.abs() <= _FLAT)
    lower = torch.where(exact, upper, torch.maximum(radial, axial_min))
    return t, exact, upper, lower


def _bisect_where(mask: Tensor, t: Tensor, args: tuple[Tensor, ...], iterations: int) -> Tensor:
    """``t`` with the entries under ``mask`` (..., M) replaced by the bisection's minimiser (compacted)."""
    if not bool(mask.any()):
        return t
    idx = mask.reshape(-1).nonzero().squeeze(1)  # (K,)
    sub = [x.expand(t.shape).reshape(-1).index_select(0, idx) for x in args]  # each (K,)
    return t.reshape(-1).index_copy(0, idx, _bisect(*sub, iterations)).reshape(t.shape)


def _bisect(ax, ay, az, dx, dy, dz, r, hz, iterations: int) -> Tensor:
    """Minimiser of the convex f(t) = sdf(a + t d) on [0, 1] to within 2**-(iterations + 1), (..., M).

    A subgradient of the signed distance at p, dotted with d, has the sign of
    ``g = c_r (q . d_xy) / rho + c_a sign(z) d_z`` with weights ``c_r, c_a >= 0``: outside, the positive
    parts of the radial and the axial excess (the gradient of the distance to the solid, up to a
    positive factor); inside, the indicator of the larger of the two (the active piece of the max).
    Both cases are ``c_r = relu(radial - min(axial, 0))``, ``c_a = relu(axial - min(radial, 0))``. A tiny
    ``delta`` added to ``c_r`` picks the radial piece at an exact tie inside. The loop has no
    data-dependent control flow and keeps the bracket ``[t - h, t + h]`` around the minimiser. The sign
    is taken of ``rho g`` (no division); on the axis (``rho = 0``) of ``g`` itself with the radial
    piece's subgradient 0.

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
        rho.masked_fill_(rho == 0.0, 1.0)  # on the axis the radial piece's subgradient 0 is taken (q . d_xy = 0)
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
    dropping it changes no minimum over links; it only saves work.

    Args:
        origins: (..., K, 3) joint origins [m], K >= 1.
    """
    _check_points("origins", origins)
    if origins.ndim < 2:
        raise ValueError(f"origins must have shape (..., K, 3); got shape {tuple(origins.shape)}")
    seg = (origins[..., 1:, :] - origins[..., :-1, :]).norm(dim=-1)  # (..., K-1)
    longest = seg.reshape(-1, seg.shape[-1]).amax(dim=0) if seg.numel() else seg.new_zeros(seg.shape[-1])
    return tuple(int(i) for i in (longest > min_length).nonzero().flatten().tolist())


# ---------------------------------------------------------------- the arm


@dataclass(frozen=True)
class MotionClearance:
    """What :meth:`ArmObstacleModel.motion_clearance` returns for B joint paths of m configurations.

    Attributes:
        points: (B, m) clearance [m] at each configuration: exact wherever it could be the path's
            minimum or negative, else a lower bound above both (see
            :meth:`ArmObstacleModel.motion_clearance`).
        segments: (B, m-1) certified minimum [m] over the straight joint-space motion from configuration
            k to k+1, both end points included (so ``segments[:, k] <= points[:, k], points[:, k+1]``).
            Never above the true minimum; of its sign (a graze within the model's ``graze`` of 0 counts
            as < 0); within the model's accuracy of it where it is the path's minimum
            (:meth:`ArmObstacleModel.accuracy`).
        configurations: (B,) int64 configurations checked per path: the m given plus those inserted.
    """

    points: Tensor
    segments: Tensor
    configurations: Tensor

    @property
    def clearance(self) -> Tensor:
        """(B,) minimum over the whole continuous motion [m]; +inf without obstacles, < 0 in collision."""
        lowest = self.points.amin(dim=1)
        return torch.minimum(lowest, self.segments.amin(dim=1)) if self.segments.shape[1] else lowest


@dataclass(frozen=True, eq=False)
class ArmObstacleModel:
    """Clearance [m] of a serial arm to vertical cylinders: link capsules and end-effector point.

    The arm is modelled as capsules of radius ``link_radius`` around the segments between consecutive
    joint origins of non-zero length (:func:`moving_links`), plus the end-effector point (the last joint
    origin) where it lies farther than ``link_radius`` from the end of the last capsule's axis (else a
    capsule is always at least as close; for the KR15 it is the wrist centre, the forearm capsule's end).
    Build it with :meth:`build`; move it with :meth:`to`.

    Fields:
        chain: the robot's first ``len(reach)`` joints (a :class:`~nurbs_env.robots.Robot`); the later
            ones move no checked point (for the KR15 the wrist joints 4-6 move none).
        dof: joints of the full arm, the last dimension of the joint tensors it takes.
        obstacles: (M, 5) cylinders ``(x0, y0, r, z_min, z_max)`` [m], M >= 0.
        links: (L,) int64 segment indices i (origins[i] -> origins[i + 1]) that carry a capsule.
        reach: (k,) [m] R_j: no checked point is farther from joint j's axis than R_j (the sum of the
            link lengths after joint j's origin), so a motion dq moves every point by <= sum_j |dq_j| R_j.
        link_radius: capsule radius [m]. end_point: whether the end-effector point is checked.
        tolerance: accuracy [m] of each path's minimum in :meth:`motion_clearance` (default
            :data:`DEFAULT_TOLERANCE`); relative_tolerance: for a colliding path, relative to its depth where that
            is larger (default :data:`DEFAULT_RELATIVE_TOLERANCE`, see :meth:`accuracy`). graze: how close [m] to
            an obstacle a motion may come and still count as colliding because it was not proven free (default
            :data:`DEFAULT_GRAZE`).
        iterations: bisection steps where the closed-form segment distance is not exact.
    """

    chain: object
    dof: int
    obstacles: Tensor
    links: Tensor
    reach: Tensor
    link_radius: float
    end_point: bool
    tolerance: float = DEFAULT_TOLERANCE
    graze: float = DEFAULT_GRAZE
    iterations: int = DEFAULT_ITERATIONS
    relative_tolerance: float = DEFAULT_RELATIVE_TOLERANCE

    @classmethod
    def build(cls, robot, obstacles, link_radius: float, *, tolerance: float = DEFAULT_TOLERANCE,
              graze: float = DEFAULT_GRAZE, relative_tolerance: float = DEFAULT_RELATIVE_TOLERANCE) -> ArmObstacleModel:
        """The model of ``robot`` (a :class:`~nurbs_env.robots.Robot`) among ``obstacles``.

        Args:
            robot: the arm; the model takes its dtype and device.
            obstacles: (M, 5) rows ``(x0, y0, r, z_min, z_max)`` [m], tensor or array-like; M may be 0.
            link_radius: capsule radius [m], >= 0.
            tolerance, graze: [m] > 0, see :meth:`motion_clearance`. relative_tolerance: >= 0, see :meth:`accuracy`.
        """
        _check_radius("link_radius", link_radius)
        if (isinstance(relative_tolerance, bool) or not isinstance(relative_tolerance, (int, float))
                or not relative_tolerance >= 0 or not math.isfinite(relative_tolerance)):
            raise ValueError(f"relative_tolerance must be a finite number >= 0; got {relative_tolerance!r}")
        for name, value in (("tolerance", tolerance), ("graze", graze)):
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not value > 0 or not math.isfinite(value):
                raise ValueError(f"{name} must be a finite number > 0 [m]; got {value!r}")
        like = robot.joint_axes
        cyl = as_cylinders(obstacles, like)
        origins = robot.joint_origins(torch.zeros(robot.dof, dtype=like.dtype, device=like.device), check=False)
        links = moving_links(origins)  # link lengths do not depend on the configuration
        last = links[-1] + 1 if links else 0  # highest origin on a capsule axis
        end_point = not links or float((origins[-1] - origins[last]).norm()) > float(link_radius) + 1e-9
        k = robot.dof if end_point else last  # joints that move a checked point
        lengths = (origins[1 : k + 1] - origins[:k]).norm(dim=-1)  # (k,) [m]
        after = lengths.flip(0).cumsum(0).flip(0)  # (k,) sum of lengths[j:]
        reach = torch.cat([after[1:], after.new_zeros(1)])  # (k,) sum of lengths[j+1:]: beyond joint j's origin
        return cls(chain=_first_joints(robot, k), dof=robot.dof, obstacles=cyl,
                   links=torch.tensor(links, dtype=torch.int64, device=like.device), reach=reach,
                   link_radius=float(link_radius), end_point=end_point, tolerance=float(tolerance),
                   graze=float(graze), relative_tolerance=float(relative_tolerance))

    def to(self, device: torch.device | str | None = None, dtype: torch.dtype | None = None) -> ArmObstacleModel:
        """A copy with every tensor (and the chain) on ``device`` and floating tensors of ``dtype``."""
        changes = {"chain": self.chain.to(device=device, dtype=dtype)}
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, Tensor):
                changes[f.name] = value.to(device=device, dtype=dtype if value.is_floating_point() else None)
        return replace(self, **changes)

    @property
    def dtype(self) -> torch.dtype:
        return self.reach.dtype

    @property
    def device(self) -> torch.device:
        return self.reach.device

    def accuracy(self, best: Tensor) -> Tensor:
        """The accuracy [m] to which a path's minimum is searched, given its least clearance found ``best``
        (...,) [m]: ``tolerance``, or for a colliding path ``relative_tolerance * |best|`` where that is larger
        (a path's depth matters to 1 %, not to 0.1 mm; the sign search, and so every verdict, does not use it).
        As ``best`` only falls during the search, the reported minimum of a path is within the accuracy at its
        final ``best`` of the true one."""
        return (best * -self.relative_tolerance).clamp(min=self.tolerance)

    # ------------------------------------------------------------------ configurations

    def obstacle_clearance(self, joints: Tensor) -> Tensor:
        """Exact clearance [m] of the arm to each obstacle, (..., dof) -> (..., M); < 0 in collision."""
        self._check_joints(joints, min_ndim=1)
        return self._bounds(joints[..., : len(self.reach)])[0]

    def configuration_clearance(self, joints: Tensor) -> Tensor:
        """Exact clearance [m] of the arm to the nearest obstacle, (..., dof) -> (...,); +inf without any."""
        self._check_joints(joints, min_ndim=1)
        return self._clearance(joints[..., : len(self.reach)])[0]

    def _bounds(self, q: Tensor, below=None) -> tuple[Tensor, Tensor]:
        """Lower and upper bounds (..., M) of the clearance to each obstacle of chain joints q (..., k).

        Equal (exact) wherever the lower bound is below ``below`` [m]: a tensor broadcastable to
        ``q.shape[:-1]``, or a function of the configurations' upper bounds (...,) that returns one, or
        None (exact everywhere). Elsewhere the lower bound is >= ``below``. No checks.
        """
        batch = q.shape[:-1]
        origins = self.chain.joint_origins(q, check=False)  # (..., k+1, 3)
        o = origins.reshape(-1, *origins.shape[-2:]).permute(1, 2, 0).contiguous()  # (k+1, 3, N): batch last
        x0, y0, zc, r, hz = _centred(self.obstacles)  # each (M,)
        end = None
        if self.end_point or self.links.numel() == 0:
            end = _sdf(o[-1, 0, :, None] - x0, o[-1, 1, :, None] - y0, o[-1, 2, :, None] - zc, r, hz)  # (N, M)
            if self.links.numel() == 0:
                return end.reshape(*batch, -1), end.reshape(*batch, -1)
        a = o.index_select(0, self.links)  # (L, 3, N) capsule axis starts
        d = o.index_select(0, self.links + 1) - a  # (L, 3, N) axis vectors
        args = (a[:, 0, :, None] - x0, a[:, 1, :, None] - y0, a[:, 2, :, None] - zc,
                d[:, 0, :, None], d[:, 1, :, None], d[:, 2, :, None], r, hz)  # pairs (L, N, M) / (L, N, 1)
        t, exact, upper, lower = _closed_form(*args)  # (L, N, M)
        todo = ~exact
        if below is not None:
            if callable(below):
                reach = _min_over_links(upper).amin(dim=-1) - self.link_radius  # (N,)
                below = below((reach if end is None else torch.minimum(reach, end.amin(-1))).reshape(batch))
            todo &= lower < (torch.as_tensor(below).expand(batch).reshape(-1) + self.link_radius)[:, None]
        if bool(todo.any()):
            idx = todo.reshape(-1).nonzero().squeeze(1)  # (K,) compacted
            sx, sy, sz, ex, ey, ez, sr, sh = (x.expand(t.shape).reshape(-1).index_select(0, idx) for x in args)
            tb = _bisect(sx, sy, sz, ex, ey, ez, sr, sh, self.iterations)
            at = torch.minimum(_sdf(sx + tb * ex, sy + tb * ey, sz + tb * ez, sr, sh),
                               torch.minimum(_sdf(sx, sy, sz, sr, sh), _sdf(sx + ex, sy + ey, sz + ez, sr, sh)))
            lower = lower.reshape(-1).index_copy(0, idx, at).reshape(t.shape)
            upper = upper.reshape(-1).index_copy(0, idx, at).reshape(t.shape)
        lower, upper = _min_over_links(lower) - self.link_radius, _min_over_links(upper) - self.link_radius  # (N, M)
        if end is not None:
            lower, upper = torch.minimum(lower, end), torch.minimum(upper, end)
        return lower.reshape(*batch, -1), upper.reshape(*batch, -1)

    def _clearance(self, q: Tensor, below: Tensor | None = None) -> tuple[Tensor, Tensor]:
        """Lower and upper bounds (...,) of the clearance of chain joints q (..., k), see :meth:`_bounds`."""
        if self.obstacles.shape[0] == 0:
            inf = q.new_full(q.shape[:-1], math.inf)
            return inf, inf
        lower, upper = self._bounds(q, below)
        return lower.amin(dim=-1), upper.amin(dim=-1)

    def _check_joints(self, joints: Tensor, min_ndim: int, shape: str = "(..., dof)") -> None:
        want = shape.replace("dof", str(self.dof))
        if not isinstance(joints, Tensor) or not joints.is_floating_point():
            what = f"tensor of dtype {joints.dtype}" if isinstance(joints, Tensor) else type(joints).__name__
            raise ValueError(f"joints must be a floating-point torch tensor of shape {want} [rad]; got {what}")
        if joints.ndim < min_ndim or joints.shape[-1] != self.dof:
            raise ValueError(f"joints must have shape {want} [rad]; got shape {tuple(joints.shape)}")
        if joints.dtype != self.dtype or joints.device != self.device:
            raise ValueError(f"joints must have the model's dtype and device ({self.dtype}, {self.device}); got "
                             f"({joints.dtype}, {joints.device}): move the model with .to(device, dtype)")

    # ------------------------------------------------------------------ motions

    def motion_clearance(self, joints: Tensor, *, known: Tensor | None = None) -> MotionClearance:
        """Clearance of B joint paths: exact at each configuration, certified over each straight motion.

        The motion from configuration k to k+1 is ``q(t) = q_k + t (q_{k+1} - q_k)``, t in [0, 1]. Along
        it no checked point moves farther than ``L_k t`` with ``L_k = sum_j |dq_j| R_j`` (``reach``), and
        the clearance is 1-Lipschitz in the points' positions, so over a stretch [t0, t1] whose end
        clearances are c0, c1 it is at least ``(c0 + c1 - L_k (t1 - t0)) / 2`` and at most ``min(c0, c1)``.
        Stretches are halved (all flagged stretches of all paths at once, compacted each round; no fixed
        sub-step count) while that bound leaves open something that matters:

        - the sign: the lower bound is < 0, no configuration of the motion is known to collide, and the
          bounds are more than ``graze`` apart (``min(c0, c1) - lower > graze``);
        - the path's minimum: the lower bound is below the least clearance found on the path less the
          path's :meth:`accuracy` (``tolerance``; on a colliding path 1 % of its depth where that is larger),
          and the bounds are more than that apart.

        So every motion ends proven free (lower bound >= 0), or with a configuration in collision found,
        or, where it only grazes an obstacle, with its minimum pinned to within ``graze`` of 0: such a
        motion reports a value in [-graze, 0) and counts as colliding (conservative: its true clearance
        is below ``graze``). Each segment reports the least lower bound of its stretches: never above the
        true minimum, of the true sign (up to that grazing rule), within the accuracy of the true minimum
        where it is the path's minimum (so ``clearance`` is: to ``tolerance`` on a collision-free path), and
        otherwise a bound: at least the path's minimum less the accuracy, below 0 for a colliding motion. A
        zero-length motion (repeated configuration) reports its configuration's clearance and costs nothing.

        ``points`` are exact wherever they could decide something: below max(0, the least upper bound of
        the path's configurations); elsewhere (configurations far from every obstacle) they are lower
        bounds above that, which spares the bisection of the far capsule-cylinder pairs.

        Args:
            joints: (B, m, dof) [rad], m >= 1, the model's dtype and device.
            known: (B,) [m] a clearance already attained on a longer path each row is part of (default: none,
                +inf): the path's minimum search starts from it, so a motion that cannot go below it (less
                ``tolerance``) stops at a bound; the sign search does not depend on it.

        Returns:
            :class:`MotionClearance` with points (B, m), segments (B, m-1), configurations (B,).
        """
        self._check_joints(joints, min_ndim=3, shape="(B, m, dof)")
        if joints.ndim != 3 or joints.shape[1] == 0:
            raise ValueError(f"joints must have shape (B, m, {self.dof}) with m >= 1 [rad]; got shape "
                             f"{tuple(joints.shape)}")
        B, m, _ = joints.shape
        if known is None:
            known = joints.new_full((B,), math.inf)
        elif not isinstance(known, Tensor) or tuple(known.shape) != (B,) or known.dtype != joints.dtype:
            raise ValueError(f"known must be a tensor of shape (B,) = ({B},) and dtype {joints.dtype} [m]; got "
                             + (f"{known.dtype} of shape {tuple(known.shape)}" if isinstance(known, Tensor)
                                else type(known).__name__))
        q = joints[..., : len(self.reach)]  # (B, m, k)
        # exact wherever a configuration could be the path's minimum or in collision
        lower, upper = self._clearance(q, lambda up: up.amin(dim=1, keepdim=True).clamp(min=0.0).expand_as(up))
        counts = torch.full((B,), m, dtype=torch.int64, device=joints.device)
        if m == 1 or self.obstacles.shape[0] == 0:
            ends = torch.minimum(lower[:, :-1], lower[:, 1:])  # (B, m-1): +inf without obstacles
            return MotionClearance(points=lower, segments=ends, configurations=counts)
        q0 = q[:, :-1].reshape(B * (m - 1), -1)  # (F, k)
        dq = (q[:, 1:] - q[:, :-1]).reshape(B * (m - 1), -1)  # (F, k)
        lipschitz = (dq.abs() * self.reach).sum(dim=-1)  # (F,) [m]
        segments = self._refine(q0, dq, lipschitz, lower, upper, counts, known)  # (F,)
        return MotionClearance(points=lower, segments=segments.reshape(B, m - 1), configurations=counts)

    def _refine(self, q0: Tensor, dq: Tensor, lipschitz: Tensor, lower: Tensor, upper: Tensor,
                counts: Tensor, known: Tensor) -> Tensor:
        """Certified minimum (F,) of the F = B (m-1) motions q0 + t dq, by batched bisection.

        ``lower``, ``upper``: (B, m) bounds of the clearance at the configurations; ``counts`` (B,) is
        increased by the configurations inserted; ``known`` (B,) the clearance found before (+inf: none).
        """
        B, m = lower.shape
        path = torch.arange(B, device=q0.device).repeat_interleave(m - 1)  # (F,) path of each motion
        lo_a, lo_b = lower[:, :-1].reshape(-1), lower[:, 1:].reshape(-1)  # (F,) at the motions' ends
        hi_a, hi_b = upper[:, :-1].reshape(-1), upper[:, 1:].reshape(-1)
        found = torch.minimum(hi_a, hi_b)  # (F,) least clearance found on each motion (attained)
        best = torch.minimum(upper.amin(dim=1), known)  # (B,) least clearance found on each path (attained)

        def bounds(lo_a, lo_b, hi_a, hi_b, width):  # of a stretch's minimum; min(...): bound <= both ends
            return torch.minimum((lo_a + lo_b - width) / 2, torch.minimum(lo_a, lo_b)), torch.minimum(hi_a, hi_b)

        def flagged(seg: Tensor, low: Tensor, high: Tensor) -> Tensor:
            gap = high - low
            open_sign = (low < 0) & (found[seg] >= 0) & (gap > self.graze)  # may collide, none found yet
            tol = self.accuracy(best)[path[seg]]
            open_min = (low < best[path[seg]] - tol) & (gap > tol)  # may hold the path's minimum
            return open_sign | open_min

        low, high = bounds(lo_a, lo_b, hi_a, hi_b, lipschitz)
        out = low.clone()  # (F,) final: least lower bound over each motion's retired stretches
        seg = flagged(torch.arange(low.numel(), device=q0.device), low, high).nonzero().squeeze(1)  # (S,)
        out[seg] = math.inf
        t0 = torch.zeros_like(low[seg])  # (S,) start of each open stretch
        lo_a, lo_b, hi_a, hi_b = lo_a[seg], lo_b[seg], hi_a[seg], hi_b[seg]  # (S,) at its ends
        width = 1.0
        for depth in range(1, _MAX_DEPTH + 1):
            if seg.numel() == 0:
                break
            width *= 0.5  # every open stretch has width 2**-depth
            tm = t0 + width  # (S,) midpoints
            owner = path[seg]
            lo_m, hi_m = self._clearance(torch.addcmul(q0[seg], tm[:, None], dq[seg]), best[owner].clamp(min=0.0))
            found.scatter_reduce_(0, seg, hi_m, "amin")
            best.scatter_reduce_(0, owner, hi_m, "amin")
            counts.add_(torch.bincount(owner, minlength=B))
            seg, t0 = torch.cat([seg, seg]), torch.cat([t0, tm])  # (2S,) left halves, then right halves
            lo_a, lo_b = torch.cat([lo_a, lo_m]), torch.cat([lo_m, lo_b])
            hi_a, hi_b = torch.cat([hi_a, hi_m]), torch.cat([hi_m, hi_b])
            low, high = bounds(lo_a, lo_b, hi_a, hi_b, lipschitz[seg] * width)
            keep = flagged(seg, low, high) if depth < _MAX_DEPTH else torch.zeros_like(seg, dtype=torch.bool)
            done = ~keep
            out.scatter_reduce_(0, seg[done], low[done], "amin")
            idx = keep.nonzero().squeeze(1)
            seg, t0, lo_a, lo_b, hi_a, hi_b = (x[idx] for x in (seg, t0, lo_a, lo_b, hi_a, hi_b))
        return out

    # ------------------------------------------------------------------ the curve between the points

    def curve_clearance(self, joints: Tensor, u: Tensor, solve: CurveSolver, *, count: Tensor | None = None,
                        motion: MotionClearance | None = None) -> MotionClearance:
        """:meth:`motion_clearance` of joint paths that sample a curve's IK, with each motion refined in u
        until the straight chord stands for the curve's own motion.

        Between two points of a joint path the arm follows the IK of the curve, ``q(u)``, not the straight
        joint-space chord that :meth:`motion_clearance` certifies; the two differ by up to about 1 cm at
        the refined path's spacing (:data:`~nurbs_env.joint_path.MAX_STEP`). Any point of the arm moves by
        at most ``sum_j |dq_j| R_j`` between two configurations (``reach``), and the clearance is
        1-Lipschitz in the points, so the chord's certified minimum c is within ``D`` of the curve's,
        where ``D`` bounds ``sum_j R_j |q_j(u) - chord_j(u)|`` over the motion. The estimate used is
        ``D = CHORD_SAFETY x`` that sum at the midpoint ``u_m`` (``q(u_m)`` solved by ``solve``): for a
        locally quadratic ``q(u)`` the midpoint deviation of the linear interpolant is its maximum (the
        factor covers the higher-order terms; it falls 4x per halving. Measured on 7,585 motions of 40
        refined paths of paper-obstacle at 31 points each: the largest deviation is at most 1.16 times
        the midpoint's and at most 0.73 L, with L below). A motion is cut into
        ``_CHORD_PIECES`` = 4 equal pieces in u (the IK solved at their ends and midpoints, the pieces
        certified as chords, and so on, all flagged motions of all paths at once, one IK call per
        round) while

        - its sign is open: ``|c| <= D``, neither end configuration collides, and ``D > graze``;
        - it may hold the path's minimum: ``c - D`` below the least clearance of a configuration of the
          path (the points and those inserted: attained on the curve) less the path's :meth:`accuracy`
          (``tolerance``, on a colliding path up to 1 % of its depth), and ``D`` above that accuracy.

        So the reported minimum is within about twice the accuracy below and once above the curve's (the
        chord certificate's accuracy plus the deviation left).

        Motions whose clearance stays beyond their length ``L_k = sum_j |dq_j| R_j`` of 0 (and of the
        path's minimum) are not looked at: the curve's deviation from the chord is taken to be below
        the chord's own length (a curve that leaves the chord by more than the chord's length between
        two points of a path refined to joint steps of 0.2 rad is not a case the refined path allows).
        Zero-length motions in u (a self-motion at a via point, which is the straight joint motion,
        and the rows' padding) are left as chords. :func:`nurbs_env.backend.collision_tables.compiled_collisions` is the compiled counterpart
        (the same rounds, the same points inserted).

        Args:
            joints: (B, m, dof) [rad] the joint path, chained (a refined joint path).
            u: (B, m) the curve parameter of each point, non-decreasing along each row.
            solve: ``(rows (K,), u (K,), near (K, dof)) -> (K, dof)`` the curve's IK at ``u`` of path
                ``rows``, the equivalent (wrist flip, 2 pi turns) nearest ``near``.
            count: (B,) int64 points per row before the padding (default: all m).
            motion: :meth:`motion_clearance` of ``joints`` if already computed.

        Returns:
            :class:`MotionClearance`: ``points`` those of ``joints``; ``segments[:, k]`` the least
            clearance over motion k including the points inserted inside it (so the per-sample rule of
            :func:`samples_in_collision` holds unchanged); ``configurations`` counts the inserted ones.
        """
        self._check_joints(joints, min_ndim=3, shape="(B, m, dof)")
        B, m = joints.shape[:2]
        if not isinstance(u, Tensor) or tuple(u.shape) != (B, m) or u.dtype != joints.dtype:
            raise ValueError(f"u must be a tensor of shape (B, m) = ({B}, {m}) and dtype {joints.dtype}; got "
                             + (f"{u.dtype} of shape {tuple(u.shape)}" if isinstance(u, Tensor) else type(u).__name__))
        if motion is None:
            motion = self.motion_clearance(joints)
        if m == 1 or self.obstacles.shape[0] == 0:
            return motion
        k = len(self.reach)
        q = joints[..., :k]
        seg_c = motion.segments  # (B, m-1)
        ends_hit = (motion.points[:, :-1] < 0) | (motion.points[:, 1:] < 0)  # (B, m-1) the motion's sample is hit
        length = ((q[:, 1:] - q[:, :-1]).abs() * self.reach).sum(-1)  # (B, m-1) [m]
        best = motion.points.amin(dim=1)  # (B,) least clearance of a configuration on the curve (attained)
        moving = u[:, 1:] > u[:, :-1]
        if count is not None:
            moving &= torch.arange(m - 1, device=u.device) < (count - 1)[:, None]
        near_zero = (seg_c.abs() <= length) & ~ends_hit
        near_min = seg_c - length < best[:, None] - self.accuracy(best)[:, None]
        rows, cols = (moving & (near_zero | near_min)).nonzero(as_tuple=True)  # (S,) each
        segments = seg_c.clone()
        counts = motion.configurations.clone()
        if rows.numel() == 0:
            return replace(motion, segments=segments)
        segments[rows, cols] = math.inf  # rebuilt from the pieces
        owner = rows * (m - 1) + cols  # (S,) flat index of each piece's motion
        u0, u1 = u[rows, cols], u[rows, cols + 1]
        q0, q1 = joints[rows, cols], joints[rows, cols + 1]  # (S, dof)
        c, hit = seg_c[rows, cols], ends_hit[rows, cols]
        flat = segments.view(-1)
        P = _CHORD_PIECES
        frac = torch.arange(1, 2 * P, dtype=u.dtype, device=u.device) / (2 * P)  # (2P-1,) j / 2P, j = 1 .. 2P-1
        fresh = torch.tensor([j for j in range(2 * P - 1) if j != P - 1], device=u.device)  # all but the midpoint
        um = 0.5 * (u0 + u1)
        mid = 0.5 * (q0 + q1)
        qm = solve(rows, um, mid)  # (S, dof) the curve's IK at the midpoints
        for depth in range(_MAX_CHORD_ROUNDS + 1):
            deviation = CHORD_SAFETY * ((qm[:, :k] - mid[:, :k]).abs() * self.reach).sum(-1)  # (S,) D [m]
            open_sign = (c.abs() <= deviation) & ~hit & (deviation > self.graze)
            tol = self.accuracy(best)[rows]
            open_min = (c - deviation < best[rows] - tol) & (deviation > tol)
            split = (open_sign | open_min) & (um > u0) & (um < u1)
            if depth == _MAX_CHORD_ROUNDS:
                split = torch.zeros_like(split)
            done = ~split
            flat.scatter_reduce_(0, owner[done], c[done], "amin")
            idx = split.nonzero().squeeze(1)  # (S',)
            if idx.numel() == 0:
                break
            rows, owner, u0, u1, q0, qm, q1 = (x[idx] for x in (rows, owner, u0, u1, q0, qm, q1))
            # the curve at j / 2P of each motion: even j the ends of its P pieces, odd j their midpoints
            uj = torch.addcmul(u0[:, None], frac, (u1 - u0)[:, None])  # (S', 2P-1)
            chord = q0[:, None] + frac[:, None] * (q1 - q0)[:, None]  # (S', 2P-1, dof)
            qj = torch.empty_like(chord)
            qj[:, P - 1] = qm
            qj[:, fresh] = solve(rows.repeat_interleave(fresh.numel()), uj[:, fresh].reshape(-1),
                                 chord[:, fresh].reshape(-1, chord.shape[-1])).reshape(-1, fresh.numel(), chord.shape[-1])
            ends = torch.cat([q0[:, None], qj[:, 1::2], q1[:, None]], 1)  # (S', P+1, dof)
            pieces = self.motion_clearance(ends, known=best[rows])  # (S', P+1) points, (S', P) segments
            counts.add_(torch.bincount(rows, weights=(pieces.configurations - 2).to(torch.float64),
                                       minlength=B).to(counts.dtype))
            best.scatter_reduce_(0, rows, pieces.points.amin(dim=1), "amin")  # the least is exact
            struck = pieces.points < 0  # (S', P+1)
            u_ends = torch.cat([u0[:, None], uj[:, 1::2], u1[:, None]], 1)  # (S', P+1)
            rows, owner = rows.repeat_interleave(P), owner.repeat_interleave(P)  # (P S',) piece by piece
            c = pieces.segments.reshape(-1)
            hit = (struck[:, :-1] | struck[:, 1:]).reshape(-1)
            u0, u1, um = u_ends[:, :-1].reshape(-1), u_ends[:, 1:].reshape(-1), uj[:, 0::2].reshape(-1)
            q0, q1 = ends[:, :-1].reshape(-1, ends.shape[-1]), ends[:, 1:].reshape(-1, ends.shape[-1])
            qm = qj[:, 0::2].reshape(-1, ends.shape[-1])
            mid = 0.5 * (q0 + q1)
        return MotionClearance(points=motion.points, segments=segments, configurations=counts)


def _min_over_links(x: Tensor) -> Tensor:
    """(L, N, M) -> (N, M), L >= 1 (a chain of minimums over contiguous slices beats amin over dim 0)."""
    out = x[0]
    for row in x[1:]:
        out = torch.minimum(out, row)
    return out


def _first_joints(robot, k: int):
    """The robot's first k joints as a robot (identity flange), for their joint origins only."""
    if k == robot.dof:
        return robot
    return replace(
        robot, joint_rotations=robot.joint_rotations[:k], joint_translations=robot.joint_translations[:k],
        joint_axes=robot.joint_axes[:k], flange=torch.eye(4, dtype=robot.dtype, device=robot.device),
        masses=robot.masses[:k], coms=robot.coms[:k], inertias=robot.inertias[:k],
        joint_limits=robot.joint_limits[:, :k], velocity_limits=robot.velocity_limits[:k],
        joint_names=tuple(robot.joint_names[:k]),
    )


def samples_in_collision(points: Tensor, segments: Tensor, sample_index: Tensor) -> Tensor:
    """Which samples of a path are in collision, from the clearances along a finer joint path.

    Sample i is in collision when anything from it up to and including sample i + 1 collides: with
    ``s = sample_index``, a configuration ``points[:, j] < 0`` for ``s[:, i] <= j <= s[:, i + 1]`` or a
    motion ``segments[:, j] < 0`` (motion j joins configurations j and j + 1) for ``s[:, i] <= j <
    s[:, i + 1]``. The last sample covers the rest of the row: its own configuration and any padding
    after it (rows padded with their last configuration, as the refined joint path is).

    Args:
        points: (B, m) clearance [m] at the configurations of the joint path.
        segments: (B, m-1) clearance [m] over the motions between them.
        sample_index: (B, n) int64 position of each sample in the joint path, strictly increasing from 0,
            at most m - 1 (``arange(n)`` when the joint path is the samples).

    Returns:
        (B, n) bool.
    """
    if not isinstance(points, Tensor) or points.ndim != 2 or points.shape[1] < 1:
        raise ValueError(f"points must be a tensor of shape (B, m) with m >= 1; got "
                         f"{tuple(points.shape) if isinstance(points, Tensor) else type(points).__name__}")
    B, m = points.shape
    if not isinstance(segments, Tensor) or tuple(segments.shape) != (B, m - 1):
        raise ValueError(f"segments must have shape (B, m-1) = ({B}, {m - 1}); got "
                         f"{tuple(segments.shape) if isinstance(segments, Tensor) else type(segments).__name__}")
    if (not isinstance(sample_index, Tensor) or sample_index.dtype != torch.int64 or sample_index.ndim != 2
            or sample_index.shape[0] != B or sample_index.shape[1] < 1):
        raise ValueError(f"sample_index must be an int64 tensor of shape (B, n) = ({B}, n) with n >= 1; got "
                         + (f"{sample_index.dtype} of shape {tuple(sample_index.shape)}"
                            if isinstance(sample_index, Tensor) else type(sample_index).__name__))
    s = sample_index
    if not (bool((s[:, 0] == 0).all()) and bool((s[:, -1] <= m - 1).all()) and bool((s[:, 1:] > s[:, :-1]).all())):
        raise ValueError(f"sample_index must increase strictly along each row from 0 to at most m - 1 = {m - 1}; "
                         f"got rows from {s[:, 0].tolist()[:3]} to {s[:, -1].tolist()[:3]} ...")
    zero = s.new_zeros(B, 1)
    hit_pt = torch.cat([zero, (points < 0).cumsum(dim=1)], dim=1)  # (B, m+1): points hit before position j
    hit_seg = torch.cat([zero, (segments < 0).cumsum(dim=1)], dim=1)  # (B, m): motions hit before position j
    nxt = torch.cat([s[:, 1:], s.new_full((B, 1), m - 1)], dim=1)  # (B, n): the next sample's position, the last: the end
    pts = hit_pt.gather(1, nxt + 1) - hit_pt.gather(1, s)  # points in [s_i, s_{i+1}]
    segs = hit_seg.gather(1, nxt) - hit_seg.gather(1, s)  # motions in [s_i, s_{i+1})
    return (pts > 0) | (segs > 0)
