"""The joint path of a curve: the continuous IK solution, refined in u where the arm moves fast.

The paper (Section 3.2) solves the IK at the n samples. Chained sample by sample, a wrist that turns
by more than pi between two samples (near q5 = 0) is followed the wrong way round, and the joint
values depend on n. Here the joint path is the continuous IK solution of the curve
(:func:`track_joint_path`), batched over paths:

1. Grid: the n samples and, at every *singular via point* (``|sin q5| <= tol`` of the closed form, see
   :mod:`nurbs_env.robots.analytic_ik`; every via point of the paper), an arrival and a departure entry
   at its parameter u_v plus two points at ``u_v -+ delta`` (:class:`TrackingGrid`).
2. Every point is solved by the closed form of the spherical wrist (the via points' shoulder/elbow
   branch; the wrist flip and 2 pi turns are left to the chaining).
3. The points are chained (:func:`~nurbs_env.path.continuous_joint_path`); every segment over which
   some joint moves more than ``max_step`` is bisected in u, its midpoint solved and inserted, and the
   chain redone, until every step is within the bound. Only flagged segments are refined.
   Why the bound makes the chain that of the continuous solution: the candidates the chaining chooses
   from differ by 2 pi in one joint or by the flip (pi, 2 q5, pi) on the wrist, so with every step
   below ``MAX_STEP`` = 0.2 rad the nearest candidate is the only one within pi - 0.2 of the
   previous point. It assumes that no joint makes a whole turn between two neighbouring samples,
   which the tests check against a tracking at 50x the samples.
4. Singular via points: only q4 + q6 (q4 - q6 at q5 = pi) is defined there. The arrival entry takes
   q4 from the point at ``u_v - delta``, the departure entry from ``u_v + delta`` (the one-sided limits
   to O(delta), the same for every n); the chain then gives the departure the flip and turns nearest
   the arrival: **the split with the smallest wrist motion**. Where the two differ by more than
   ``SELF_MOTION_TOL`` the arm stops there and counter-rotates q4 and q6 with the flange fixed: a
   *self-motion* segment (equal u, nonzero joint change), whose travel counts in f_q and whose
   duration counts in f_t. Where they agree (a curve that crosses q5 = 0 transversally, followed
   through the flip) the two entries are one configuration.

The result (:class:`JointPath`) holds the joints at the n samples and the refined path
(:class:`RefinedPath`: padded rows, batch first), from which the cost terms are summed.

This module is torch code only (any device and dtype, autograd). The compiled counterpart of the stage (one
compiled loop per path, CPU float64: the same points and verdicts, the joints equal to rounding) is
:mod:`nurbs_env.backend.joint_tables`, run by the compiled backend (:mod:`nurbs_env.backend`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple

import torch
from torch import Tensor

from .path import WRIST, continuous_joint_path, interpolate_joints, resplit_singular_wrists, wrap_into_limits
from .robots.analytic_ik import branch_solution, ik_candidates, mdh_geometry, nearest_solution, wrist_singular_tol
from .rotations import quaternion_to_matrix

__all__ = [
    "MAX_STEP", "SELF_MOTION_TOL", "SWING_RATIO", "Curves", "JointPath", "RefinedPath", "TrackingGrid", "closed_form",
    "refined_joint_path", "robot_mdh", "solve_joint_path", "track_joint_path", "via_branch",
]

TWO_PI = 2.0 * math.pi

#: Largest single-joint change [rad] between neighbouring points of the refined path. Measured: 0.1
#: and 0.2 give the same joints (n = 100 against 4,951, 1e-12 rad) and f_q, f_t within 0.2 % (median);
#: 0.2 takes 200 points per paper path instead of 290 and 60 % of the time.
MAX_STEP = 0.2
#: Wrist change [rad] at a singular via point above which the arm stops and reorients there.
SELF_MOTION_TOL = 1e-3
#: A segment whose wrist axis v departs from the straight continuation of a neighbouring segment by more
#: than this fraction of its distance to the pole is refined (:func:`_swings_near_wrist_pole`).
SWING_RATIO = 0.5
#: Most bisection rounds: 1/99 / 2^40 ~ 1e-14 in u, the resolution of float64 parameters.
MAX_ROUNDS = 40

#: How a singular wrist at a point takes its q4: the usual rule, from the previous or the next point.
AUTO, ARRIVAL, DEPARTURE = 0, 1, 2

PoseFunction = Callable[[Tensor, Tensor], Tensor]  # (rows (K,), u (K,)) -> poses (K, 7)


class Curves(NamedTuple):
    """B rational B-spline curves of poses (xyz, quaternion), for the compiled joint path
    (:func:`nurbs_env.backend.joint_tables.compiled_joint_path`)."""

    control_points: Tensor  # (B, m, 7)
    weights: Tensor  # (B, m) positive
    knots: Tensor  # (m + degree + 1,) clamped
    degree: int


class RefinedPath(NamedTuple):
    """The refined joint path of B curves: m points per row, rows padded with their last point.

    Padding points repeat the row's last point (u = 1), so sums over segments (joint travel, time,
    length) and minima over points ignore them.
    """

    u: Tensor  # (B, m) curve parameter, non-decreasing
    joints: Tensor  # (B, m, dof) [rad], continuous, inside the joint ranges where the path fits
    positions: Tensor  # (B, m, 3) [m] flange positions C(u)
    count: Tensor  # (B,) int64 points before the padding
    sample_index: Tensor  # (B, n) int64 position of each sample in the row
    self_motion: Tensor  # (B, m-1) bool: segment k reorients the wrist at a singular via point


class JointPath(NamedTuple):
    """IK along B paths: the joints at the n samples, the verdicts, and the refined path."""

    joints: Tensor  # (B, n, dof) [rad] at the samples (rows of ``refined.joints``)
    converged: Tensor  # (B, n) bool: the paper's iterative IK converged at that sample
    within_limits: Tensor  # (B,) bool: the refined path fits the joint ranges
    max_jump: Tensor  # (B,) [rad] largest single-joint change between neighbouring refined points
    iterations: Tensor  # (B, n) iterations the iterative IK used
    refined: RefinedPath


@dataclass(frozen=True)
class TrackingGrid:
    """The initial points of the tracking, the same for every path (built once per problem).

    Attributes:
        u: (n0,) parameters, non-decreasing (an arrival entry before its departure entry).
        side: (n0,) int8 AUTO / ARRIVAL / DEPARTURE.
        is_sample: (n0,) bool, n of them True, in the order of the samples.
    """

    u: Tensor
    side: Tensor
    is_sample: Tensor

    @classmethod
    def build(cls, u_samples: Tensor, u_via: Tensor, singular_via: Tensor, delta: float) -> "TrackingGrid":
        """Samples, every via point, and arrival/departure entries with -+ ``delta`` points at the singular ones.

        Every via parameter is a point of the grid (an ordinary entry where no sample sits on it), so the
        refined path that the cost terms are summed over passes through every via point: its length,
        joint travel and time are then at least the via-to-via chords' (the fitness bound,
        :func:`nurbs_env.cost.lower_bound`), whatever the number of samples.

        Args:
            u_samples: (n,) sample parameters, increasing, from 0 to 1.
            u_via: (K,) via parameters, increasing, from 0 to 1.
            singular_via: (K,) bool, the wrist is singular at that via point.
            delta: offset in u of the one-sided points.
        """
        entries = [(float(x), AUTO, True) for x in u_samples.tolist()]  # (u, side, is_sample)
        last = len(u_via) - 1
        for k, (uv, singular) in enumerate(zip(u_via.tolist(), singular_via.tolist())):
            hit = [i for i, e in enumerate(entries) if e[2] and e[0] == uv]
            if not singular:
                if not hit:
                    entries.append((uv, AUTO, False))
                continue
            if k > 0:  # arrival: the sample at u_v if there is one
                if hit:
                    entries[hit[0]] = (uv, ARRIVAL, True)
                else:
                    entries.append((uv, ARRIVAL, False))
                entries.append((uv - delta, AUTO, False))
            if k < last:
                if hit and k == 0:
                    entries[hit[0]] = (uv, DEPARTURE, True)
                else:
                    entries.append((uv, DEPARTURE, False))
                entries.append((uv + delta, AUTO, False))
        entries.sort(key=lambda e: (e[0], e[1] == DEPARTURE))  # arrival before departure at equal u
        like = u_samples
        return cls(
            u=torch.tensor([e[0] for e in entries], dtype=like.dtype, device=like.device),
            side=torch.tensor([e[1] for e in entries], dtype=torch.int8, device=like.device),
            is_sample=torch.tensor([e[2] for e in entries], dtype=torch.bool, device=like.device),
        )


def _chain(raw: Tensor, side: Tensor, tol: float) -> Tensor:
    """Chained joints (B, m, dof) of per-point closed-form solutions, singular wrists split by ``side``."""
    return continuous_joint_path(resplit_singular_wrists(raw, tol, take_next=side == DEPARTURE))


def _passes_near_wrist_pole(raw: Tensor, side: Tensor) -> Tensor:
    """(B, m-1) bool: the wrist pole (q5 = 0 or pi) lies beside segment k, nearer than its length.

    The wrist axis direction in the q4 plane, v = sin q5 (cos q4, sin q4), is the same for both wrist
    solutions and smooth along the curve. Where the chord from v_k to v_{k+1} passes the origin at a
    distance below its own length, the curve may go through the pole (q4 continuous, q5 changing
    sign: the flip) or around it (q4 sweeping by about pi): the end points cannot tell, so the
    segment is refined until the pole is either clearly beside it or behind an end point. Segments
    touching a singular via point's entries (exactly at the pole) are handled by the split rule.
    """
    v = _wrist_axis(raw)  # (B, m, 2)
    start, d = v[:, :-1], v[:, 1:] - v[:, :-1]  # (B, m-1, 2)
    length_sq = (d * d).sum(-1)  # (B, m-1)
    t = -(start * d).sum(-1) / length_sq.clamp_min(torch.finfo(v.dtype).tiny)  # closest point to the pole
    miss_sq = (start + t[..., None] * d).square().sum(-1)  # (B, m-1)
    ordinary = (side[:, :-1] == AUTO) & (side[:, 1:] == AUTO)
    return ordinary & (t > 0) & (t < 1) & (miss_sq < length_sq)


def _wrist_axis(raw: Tensor) -> Tensor:
    """(..., 2) the wrist axis in the q4 plane, v = sin q5 (cos q4, sin q4), of solutions (..., dof)."""
    a, b, _ = WRIST
    s5 = torch.sin(raw[..., b])
    return torch.stack([s5 * torch.cos(raw[..., a]), s5 * torch.sin(raw[..., a])], -1)


def _swings_near_wrist_pole(u0, u1, raw0, raw1, up, rawp, un, rawn) -> Tensor:
    """(F,) bool: the wrist axis may swing about the pole inside the segment (u0, u1).

    Near the pole a wrist axis that passes by at a small distance turns its direction (q4) by up to pi
    and back within a stretch shorter than the samples' spacing, while the ends differ little: neither
    the step bound nor :func:`_passes_near_wrist_pole` sees it, and the travel inside is lost. Such a
    swing bends v: the segment is refined where v at one end departs from the straight continuation of
    the neighbouring segment on the other side (through (up, u0) forward, (u1, un) backward) by more
    than :data:`SWING_RATIO` times the nearer end's distance to the pole. A straight approach to the
    pole (a singular via point) does not bend v, and far from the pole the bend is small against |v|.
    Neighbours at NaN (none) or at the same u as the end do not count.
    """
    v0, v1, vp, vn = _wrist_axis(raw0), _wrist_axis(raw1), _wrist_axis(rawp), _wrist_axis(rawn)  # (F, 2)
    near = torch.minimum(torch.sqrt((v0 * v0).sum(-1)), torch.sqrt((v1 * v1).sum(-1)))  # (F,)
    d = v1 - v0
    chord = torch.sqrt((d * d).sum(-1))
    lim_sq = (SWING_RATIO * near) ** 2
    du = u1 - u0

    def departs(end, start, before, h):  # |end - (start + (start - before) du / h)|^2 > lim^2, h > 0
        e = end - (start + (start - before) * (du / h)[:, None])
        return (h > 0) & ((e * e).sum(-1) > lim_sq)

    away = near >= SWING_RATIO * chord  # else an end is at the pole: the pole test and the split rule's case
    return away & (departs(v1, v0, vp, u0 - up) | departs(v0, v1, vn, un - u1))


def _gather_rows(x: Tensor, index: Tensor) -> Tensor:
    """x (B, m, ...) reordered along dim 1 by index (B, m')."""
    shape = index.shape + x.shape[2:]
    return torch.gather(x, 1, index.reshape(*index.shape, *([1] * (x.ndim - 2))).expand(shape))


def track_joint_path(
    solve: Callable[[Tensor, Tensor], Tensor],
    pose_at: PoseFunction,
    grid: TrackingGrid,
    grid_poses: Tensor,
    *,
    max_step: float = MAX_STEP,
    max_rounds: int = MAX_ROUNDS,
    singular_tol: float,
) -> tuple[RefinedPath, Tensor]:
    """The continuous IK solution of B curves, refined until no joint moves more than ``max_step``.

    Args:
        solve: (poses (K, 7), u (K,)) -> (K, dof) closed-form IK of one branch at those points.
        pose_at: (rows (K,), u (K,)) -> (K, 7) the curve of path ``rows[k]`` at ``u[k]``.
        grid: the initial points, shared by all B paths.
        grid_poses: (B, n0, 7) the curves at the grid's points.
        max_step: bound [rad] on every single-joint change between neighbouring points.
        max_rounds: most bisection rounds; segments still above the bound after them are left as
            they are (a discontinuity of the closed form, reported as ``max_jump``).
        singular_tol: |sin q5| below which the wrist split comes from a neighbour.

    Returns:
        the refined path (joints chained but not yet wrapped into the ranges) and the sample poses
        (B, n, 7).
    """
    (B, n0), poses = grid_poses.shape[:2], grid_poses
    device, dtype = grid.u.device, grid.u.dtype
    state = _Rows(
        U=grid.u.expand(B, n0).clone(),  # (B, m)
        raw=solve(poses.reshape(B * n0, 7), grid.u.repeat(B)).reshape(B, n0, -1),  # (B, m, dof)
        X=poses[..., :3].clone(),  # (B, m, 3)
        side=grid.side.expand(B, n0).clone(),  # (B, m)
        sample=grid.is_sample.expand(B, n0).clone(),  # (B, m)
        count=torch.full((B,), n0, dtype=torch.int64, device=device),  # (B,)
    )
    # The chain decides each pair of neighbours from their own two solutions, so a flagged segment
    # is refined on its own: a work list of intervals (row, end points) bisected until every piece
    # passes, and the new points are sorted into the rows once at the end.
    fb, fk = _flagged(state.U, state.raw, state.side, max_step, singular_tol)  # (F,), (F,)
    Up, rawp, Un, rawn = _neighbours(state.U, state.raw)
    work = _Interval(fb, state.U[fb, fk], state.U[fb, fk + 1], state.raw[fb, fk], state.raw[fb, fk + 1],
                     state.side[fb, fk], state.side[fb, fk + 1],
                     ((state.raw[fb, fk + 1] - state.raw[fb, fk]).abs().amax(-1)),
                     Up[fb, fk], rawp[fb, fk], Un[fb, fk], rawn[fb, fk])
    new_rows, new_u, new_raw, new_x = [], [], [], []
    for _ in range(max_rounds):
        if work.row.numel() == 0:
            break
        pieces = work.pieces(max_step)  # (F,) new points per interval, >= 1
        seg = torch.repeat_interleave(torch.arange(pieces.numel(), device=device), pieces)  # (T,)
        first = torch.cumsum(pieces, 0) - pieces  # (F,)
        j = (torch.arange(seg.numel(), device=device) - first[seg] + 1).to(dtype)  # (T,) 1..pieces
        um = work.u0[seg] + (work.u1[seg] - work.u0[seg]) * (j / (pieces[seg] + 1).to(dtype))  # (T,)
        pm = pose_at(work.row[seg], um)  # (T, 7)
        qm = solve(pm, um)  # (T, dof)
        new_rows.append(work.row[seg]), new_u.append(um), new_raw.append(qm), new_x.append(pm[:, :3])
        work = work.split(seg, um, qm, pieces, max_step, singular_tol, min_du=64.0 * torch.finfo(dtype).eps)
    if new_rows:
        state = state.insert(torch.cat(new_rows), torch.cat(new_u), torch.cat(new_raw), torch.cat(new_x))
    joints = _chain(state.raw, state.side, singular_tol)  # (B, m, dof)
    U, X, count, width = state.U, state.X, state.count, state.U.shape[1]
    # the padding repeats each row's last point
    last = torch.minimum(torch.arange(width, device=device), (count - 1)[:, None])  # (B, m)
    U, joints, X = torch.gather(U, 1, last), _gather_rows(joints, last), _gather_rows(X, last)
    sample = state.sample & valid_points(count, width)
    n = int(grid.is_sample.sum())
    sample_index = sample.nonzero()[:, 1].reshape(B, n)  # row-major: the samples in order
    du = U[:, 1:] - U[:, :-1]
    wrist = (joints[:, 1:] - joints[:, :-1]).abs().amax(-1)  # (B, m-1)
    self_motion = (du == 0) & (wrist > SELF_MOTION_TOL)
    refined = RefinedPath(U, joints, X, count, sample_index, self_motion)
    return refined, _gather_rows(poses, _grid_sample_positions(grid).expand(B, -1))


def _ambiguous(u0, u1, raw0, raw1, side0, side1, up, rawp, un, rawn, max_step: float, tol: float,
               min_du: float) -> tuple[Tensor, Tensor]:
    """Which of F neighbour pairs need refining, and their chained step [rad]: (F,) bool, (F,).
    up, rawp / un, rawn: the points before u0 and after u1 (NaN: none), for :func:`_swings_near_wrist_pole`."""
    raw = torch.stack([raw0, raw1], 1)  # (F, 2, dof)
    side = torch.stack([side0, side1], 1)  # (F, 2)
    pair = resplit_singular_wrists(raw, tol, take_next=side == DEPARTURE)  # (F, 2, dof)
    step = _nearest_step(pair[:, 0], pair[:, 1])  # (F,)
    ordinary = (side0 == AUTO) & (side1 == AUTO)
    pole = _passes_near_wrist_pole(raw, side)[:, 0] | (ordinary & _swings_near_wrist_pole(u0, u1, raw0, raw1, up, rawp,
                                                                                           un, rawn))
    flag = ((step > max_step) | pole) & (u1 - u0 > min_du)
    return flag, step


def _nearest_equivalent(q0: Tensor, q1: Tensor) -> Tensor:
    """(F, dof): the equivalent of q1 (wrist flip, 2 pi turns) nearest q0 (F, dof) in L1, the choice
    :func:`~nurbs_env.path.continuous_joint_path` makes between neighbours."""
    a, b, c = WRIST
    keep = torch.ones(q0.shape[-1], dtype=q0.dtype, device=q0.device)
    keep[b] = 0.0  # joint 5 is never turned
    flip = torch.zeros_like(keep)
    flip[a] = flip[c] = math.pi

    def reduced(d: Tensor) -> Tensor:  # d minus its nearest whole turns
        return d - TWO_PI * torch.round(d / TWO_PI) * keep

    same = reduced(q1 - q0)  # (F, dof)
    q1f = q1 + flip
    q1f[:, b] = -q1[:, b]
    flipped = reduced(q1f - q0)
    use_flip = (flipped.abs().sum(-1) < same.abs().sum(-1))[:, None]
    return q0 + torch.where(use_flip, flipped, same)


def _nearest_step(q0: Tensor, q1: Tensor) -> Tensor:
    """(F,) [rad] the largest joint change from q0 to the nearest equivalent of q1."""
    return (_nearest_equivalent(q0, q1) - q0).abs().amax(-1)


def continuous_extremes(refined: RefinedPath, solve_at: Callable[[Tensor, Tensor], Tensor], joint_limits: Tensor,
                        *, margin: float = 0.05, iterations: int = 40) -> tuple[Tensor, Tensor]:
    """Each joint's smallest and largest value along the continuous path, (B, dof) each, exact where it
    decides the joint-range verdict.

    The extreme point of a refined row is off the continuous extreme by O(h^2) (4e-4 rad seen on
    joint 5). Where a point extreme lies within ``margin`` of a value that would change the verdict
    of :func:`~nurbs_env.path.wrap_into_limits` (a limit minus whole turns), a golden-section search
    over the bracket of its two neighbours, the IK solved at each step and chained to the extreme
    point, gives the continuous extreme (``iterations`` = 40 steps: 0.618^40 = 5e-9 of the bracket).
    Every interior local extreme within ``margin`` of the row's extreme point is searched (the
    polyline cuts a peak by up to ~0.04 rad at steps of 0.2 rad), except beside the wrist pole
    (|sin q5| <= 0.01), where q4 and q6 are ill-conditioned; there the point value stands.

    Args:
        refined: the refined path (joints chained, before wrapping into the ranges).
        solve_at: (rows (K,), u (K,)) -> (K, dof) closed-form IK of the curve of path ``rows`` at ``u``.
        joint_limits: (2, dof) [rad].
    """
    q, u, count = refined.joints, refined.u, refined.count
    B, m, dof = q.shape
    invphi = (math.sqrt(5.0) - 1.0) / 2.0
    inner = (torch.arange(m, device=q.device)[None, :] >= 1) & (torch.arange(m, device=q.device)[None, :] <= (count - 2)[:, None])
    # near the wrist pole q4 and q6 are ill-conditioned and the search could pick another solution
    away = torch.sin(q[..., WRIST[1]]).abs() > 0.01  # (B, m)
    bounds = []
    for sign, limit in ((1.0, joint_limits[1]), (-1.0, -joint_limits[0])):
        y = sign * q  # (B, m, dof): find the largest
        best = y.amax(dim=1)  # (B, dof)
        gap = torch.remainder(limit - best, TWO_PI)  # distance to the next verdict boundary above
        near = torch.minimum(gap, TWO_PI - gap) < margin  # (B, dof)
        # every interior local maximum within the polyline's peak error (a step of 0.2 rad cuts a
        # peak by ~0.04) of the row's largest point is a candidate for the continuous maximum
        y_prev, y_next = torch.roll(y, 1, 1), torch.roll(y, -1, 1)
        u3 = u[..., None].expand_as(y)
        peak = (inner[..., None] & (y >= y_prev) & (y >= y_next) & (y >= best[:, None] - margin) & near[:, None]
                & (torch.roll(u3, 1, 1) < torch.roll(u3, -1, 1)) & away[..., None])
        cb, ck, cj = peak.nonzero(as_tuple=True)  # (K,) each
        if cb.numel():
            ref = q[cb, ck]  # (K, dof) the chained configuration at the candidate point
            pick = torch.arange(cb.numel(), device=q.device)
            f = lambda x: sign * _nearest_equivalent(ref, solve_at(cb, x))[pick, cj]  # noqa: E731
            a, b = u[cb, ck - 1], u[cb, ck + 1]
            c, d = b - invphi * (b - a), a + invphi * (b - a)
            fc, fd = f(c), f(d)
            top = torch.maximum(fc, fd)
            for _ in range(iterations):
                right = fd > fc  # the maximum lies in [c, b]
                a, b = torch.where(right, c, a), torch.where(right, b, d)
                c_new = torch.where(right, d, b - invphi * (b - a))
                d_new = torch.where(right, a + invphi * (b - a), c)
                x = torch.where(right, d_new, c_new)  # the one new point
                fx = f(x)
                fc, fd = torch.where(right, fd, fx), torch.where(right, fx, fc)
                c, d = c_new, d_new
                top = torch.maximum(top, fx)
            flat = best.flatten().clone()
            flat.scatter_reduce_(0, cb * dof + cj, top, reduce="amax")
            best = flat.reshape(B, dof)
        bounds.append(sign * best)
    hi, lo = bounds
    return lo, hi


def _flagged(U: Tensor, raw: Tensor, side: Tensor, max_step: float, tol: float) -> tuple[Tensor, Tensor]:
    """(row, k) of the grid segments that need refining, each (F,)."""
    m = U.shape[1]
    f = lambda x: x[:, :-1].reshape(-1, *x.shape[2:])  # noqa: E731
    g = lambda x: x[:, 1:].reshape(-1, *x.shape[2:])  # noqa: E731
    Up, rawp, Un, rawn = _neighbours(U, raw)
    flag, _ = _ambiguous(f(U), g(U), f(raw), g(raw), f(side), g(side), Up.reshape(-1), rawp.reshape(-1, raw.shape[-1]),
                         Un.reshape(-1), rawn.reshape(-1, raw.shape[-1]), max_step, tol,
                         64.0 * torch.finfo(U.dtype).eps)
    index = flag.nonzero().flatten()  # (F,)
    return index // (m - 1), index % (m - 1)


def _neighbours(U: Tensor, raw: Tensor) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    """The point before each segment's start and after its end, (B, m-1) and (B, m-1, dof) each (NaN: none)."""
    nan_u = torch.full_like(U[:, :1], math.nan)
    nan_q = torch.full_like(raw[:, :1], math.nan)
    return (torch.cat([nan_u, U[:, :-2]], 1), torch.cat([nan_q, raw[:, :-2]], 1),
            torch.cat([U[:, 2:], nan_u], 1), torch.cat([raw[:, 2:], nan_q], 1))


class _Interval(NamedTuple):
    """F segments still to refine: their row, end parameters and closed-form solutions, last step."""

    row: Tensor  # (F,)
    u0: Tensor
    u1: Tensor
    raw0: Tensor  # (F, dof)
    raw1: Tensor
    side0: Tensor  # (F,) int8
    side1: Tensor
    step: Tensor  # (F,) [rad] chained step between the end points
    up: Tensor  # (F,) the point before u0 (NaN: none) and its solution (F, dof)
    rawp: Tensor
    un: Tensor  # (F,) the point after u1 (NaN: none) and its solution (F, dof)
    rawn: Tensor

    def pieces(self, max_step: float) -> Tensor:
        """New points per interval: evenly spaced for steps of 0.6 max_step if the motion were even
        (the margin saves rounds where it is not, near the wrist pole)."""
        return (self.step / (0.6 * max_step)).ceil().clamp(2, 17).to(torch.int64) - 1

    def split(self, seg: Tensor, u: Tensor, raw: Tensor, pieces: Tensor, max_step: float, tol: float,
              min_du: float) -> "_Interval":
        """The sub-intervals between the new points (seg (T,) interval of each, u (T,), raw (T, dof)) that
        still need refining."""
        F, T = pieces.numel(), seg.numel()
        # per interval: end points u0, the new points, u1 -> (pieces + 1) sub-intervals
        end = torch.cumsum(pieces + 1, 0)  # (F,) one past each interval's last sub-interval
        start = end - (pieces + 1)
        total = int(end[-1])
        owner = torch.repeat_interleave(torch.arange(F, device=u.device), pieces + 1)  # (S,)
        pos = torch.arange(total, device=u.device) - start[owner]  # (S,) 0..pieces
        first_new = torch.cumsum(pieces, 0) - pieces  # (F,) index of an interval's first new point
        left_new = (first_new[owner] + pos - 1).clamp(0, max(T - 1, 0))  # new point on the left, if pos > 0
        right_new = (first_new[owner] + pos).clamp(0, max(T - 1, 0))  # new point on the right, if pos < pieces
        is_first, is_last = pos == 0, pos == pieces[owner]
        pick = lambda at_end, end_value, new_value: torch.where(  # noqa: E731
            at_end.reshape(-1, *([1] * (end_value.ndim - 1))), end_value, new_value)
        u0 = pick(is_first, self.u0[owner], u[left_new])
        u1 = pick(is_last, self.u1[owner], u[right_new])
        raw0 = pick(is_first, self.raw0[owner], raw[left_new])
        raw1 = pick(is_last, self.raw1[owner], raw[right_new])
        side0 = torch.where(is_first, self.side0[owner], AUTO)
        side1 = torch.where(is_last, self.side1[owner], AUTO)
        # the neighbours: before u0 the interval's own neighbour, its start or the new point before; after u1
        # the interval's own neighbour, its end or the new point after
        second, second_last = pos == 1, pos == pieces[owner] - 1
        before_new = (first_new[owner] + pos - 2).clamp(0, max(T - 1, 0))
        after_new = (first_new[owner] + pos + 1).clamp(0, max(T - 1, 0))
        up = pick(is_first, self.up[owner], pick(second, self.u0[owner], u[before_new]))
        rawp = pick(is_first, self.rawp[owner], pick(second, self.raw0[owner], raw[before_new]))
        un = pick(is_last, self.un[owner], pick(second_last, self.u1[owner], u[after_new]))
        rawn = pick(is_last, self.rawn[owner], pick(second_last, self.raw1[owner], raw[after_new]))
        flag, step = _ambiguous(u0, u1, raw0, raw1, side0, side1, up, rawp, un, rawn, max_step, tol, min_du)
        row = self.row[owner]
        return _Interval(row[flag], u0[flag], u1[flag], raw0[flag], raw1[flag], side0[flag], side1[flag], step[flag],
                         up[flag], rawp[flag], un[flag], rawn[flag])


class _Rows(NamedTuple):
    """The points of the rows still being refined (A rows of width m; past ``count``: padding)."""

    U: Tensor  # (A, m) parameters; 2.0 past count
    raw: Tensor  # (A, m, dof) closed-form solutions, unchained
    X: Tensor  # (A, m, 3) positions
    side: Tensor  # (A, m) int8
    sample: Tensor  # (A, m) bool
    count: Tensor  # (A,)

    def insert(self, rows: Tensor, u: Tensor, raw: Tensor, X: Tensor) -> "_Rows":
        """The rows with new points (rows (T,) into this state, u (T,), raw (T, dof), X (T, 3)) sorted in."""
        A, m = self.U.shape
        by_row = torch.argsort(rows, stable=True)
        rows, u, raw, X = rows[by_row], u[by_row], raw[by_row], X[by_row]
        new = torch.bincount(rows, minlength=A)  # (A,)
        width = int(new.max())
        col = torch.arange(rows.numel(), device=rows.device) - (torch.cumsum(new, 0) - new)[rows]  # (T,)
        def block(x: Tensor, values, fill) -> Tensor:  # the new points of each row, (A, width, ...)
            out = x.new_full((A, width, *x.shape[2:]), fill)
            out[rows, col] = values
            return torch.cat([x, out], 1)
        U = block(torch.where(valid_points(self.count, m), self.U, 2.0), u, 2.0)  # 2.0: sorts last
        order = torch.sort(U, dim=1, stable=True).indices  # (A, m + width)
        return _Rows(
            U=torch.gather(U, 1, order),
            raw=_gather_rows(block(self.raw, raw, 0.0), order),
            X=_gather_rows(block(self.X, X, 0.0), order),
            side=torch.gather(block(self.side, AUTO, AUTO), 1, order),
            sample=torch.gather(block(self.sample, False, False), 1, order),
            count=self.count + new,
        )


def valid_points(count: Tensor, m: int) -> Tensor:
    """(B, m) bool: point k of each row is before the padding."""
    return torch.arange(m, device=count.device) < count[:, None]


def _grid_sample_positions(grid: TrackingGrid) -> Tensor:
    return grid.is_sample.nonzero().flatten()[None]  # (1, n)


def solve_joint_path(
    robot,
    poses: Tensor,
    q_ref: Tensor,
    *,
    method: str = "analytic",
    max_iterations: int = 100,
    pos_tol: float = 1e-5,
    rot_tol: float = 1e-4,
    damping: float = 1e-4,
    branch: int | None = None,
) -> tuple[Tensor, Tensor]:
    """Inverse kinematics of every sample of B paths at once, chained sample to sample (no refinement).

    The paper's sampled joint path; :func:`track_joint_path` refines it into the continuous one.

    Args:
        robot: :class:`nurbs_env.robots.Robot` (the closed form assumes the KR15 MDH layout).
        poses: (B, n, 7) sample poses: xyz [m] + unit quaternion (w, x, y, z).
        q_ref: (n, dof) [rad] reference joints per sample (interpolated via-point joints).
        method: "analytic" (closed form nearest q_ref) or "iterative" (the damped pseudo-inverse IK
            alone, started at q_ref, as the paper does).
        max_iterations, pos_tol, rot_tol, damping: settings of the iterative IK (Section 3.2).
        branch: the closed-form branch (see :func:`via_branch`); None: per sample the candidate
            nearest ``q_ref`` (8 branches, 4x the work).

    Returns:
        joints (B, n, dof) [rad], chained but not wrapped into the ranges, and the iterative IK's
        :class:`~nurbs_env.robots.IKResult`-like (converged, iterations) of the samples.
    """
    B, n = poses.shape[:2]
    start = q_ref.expand(B, n, q_ref.shape[-1])  # (B, n, dof)
    if method == "analytic":
        guess = closed_form(robot_mdh(robot), robot.joint_limits, branch)(poses, start)
        guess = continuous_joint_path(resplit_singular_wrists(guess))
    elif method == "iterative":
        guess = start
    else:
        raise ValueError(f"ik method must be 'analytic' or 'iterative'; got {method!r}")
    ik = robot.ik(poses, guess, max_iterations=max_iterations, pos_tol=pos_tol, rot_tol=rot_tol, damping=damping)
    joints = continuous_joint_path(resplit_singular_wrists(ik.q)) if method == "iterative" else ik.q
    return joints, ik


def closed_form(mdh, joint_limits: Tensor, branch: int | None) -> Callable[[Tensor, Tensor], Tensor]:
    """(poses (..., 7), q_ref (..., dof)) -> (..., dof): one branch of the closed form, or the nearest one."""

    def solve(poses: Tensor, q_ref: Tensor) -> Tensor:
        pose = torch.zeros(*poses.shape[:-1], 4, 4, dtype=poses.dtype, device=poses.device)
        pose[..., :3, :3] = quaternion_to_matrix(poses[..., 3:])
        pose[..., :3, 3] = poses[..., :3]
        pose[..., 3, 3] = 1.0
        if branch is None:
            return nearest_solution(pose, q_ref, mdh, joint_limits)[0]
        return branch_solution(pose, mdh, branch, q_ref)[0]

    return solve


def refined_joint_path(
    robot,
    pose_at: PoseFunction,
    grid: TrackingGrid,
    grid_poses: Tensor,
    u_via: Tensor,
    via_joints: Tensor,
    *,
    branch: int | None,
    max_iterations: int = 100,
    pos_tol: float = 1e-5,
    rot_tol: float = 1e-4,
    damping: float = 1e-4,
    max_step: float = MAX_STEP,
) -> tuple[JointPath, Tensor]:
    """The continuous joint path of B curves (:func:`track_joint_path`), wrapped into the joint ranges,
    with the paper's iterative pseudo-inverse IK run at the n samples from it to decide f_s.

    Args:
        robot: the arm (KR15 MDH layout).
        pose_at, grid, grid_poses: see :func:`track_joint_path`.
        u_via: (K,) via parameters; via_joints: (K, dof) [rad]: the reference that fixes the free
            angles of the closed form at singularities (interpolated in u).
        branch: closed-form branch shared by the via points (:func:`via_branch`), or None.
        max_iterations, pos_tol, rot_tol, damping: the iterative IK's settings.
        max_step: see :func:`track_joint_path`.

    Returns:
        :class:`JointPath` and the sample poses (B, n, 7).
    """
    mdh = robot_mdh(robot)
    solve_ref = closed_form(mdh, robot.joint_limits, branch)
    solve = lambda poses, u: solve_ref(poses, interpolate_joints(u, u_via, via_joints))  # noqa: E731
    tol = wrist_singular_tol(u_via.dtype)  # the closed form's singular band
    refined, poses = track_joint_path(solve, pose_at, grid, grid_poses, max_step=max_step, singular_tol=tol)
    solve_at = lambda rows, u: solve(pose_at(rows, u), u)  # noqa: E731
    extremes = continuous_extremes(refined, solve_at, robot.joint_limits)
    joints, within = wrap_into_limits(refined.joints, robot.joint_limits, extremes=extremes)
    refined = refined._replace(joints=joints)
    at_samples = _gather_rows(joints, refined.sample_index)  # (B, n, dof)
    ik = robot.ik(poses, at_samples, max_iterations=max_iterations, pos_tol=pos_tol, rot_tol=rot_tol, damping=damping)
    step = (joints[:, 1:] - joints[:, :-1]).abs().amax(-1).masked_fill(refined.self_motion, 0.0)  # (B, m-1)
    return JointPath(at_samples, ik.converged, within, step.amax(-1), ik.iterations, refined), poses


def sampled_joint_path(joints: Tensor, u: Tensor, positions: Tensor, converged: Tensor, iterations: Tensor,
                       joint_limits: Tensor, is_sample: Tensor | None = None) -> JointPath:
    """A :class:`JointPath` whose refined path is the IK's own points (the ``iterative`` IK method).

    Args:
        joints: (B, m, dof) [rad] chained IK solutions at the m points; positions (B, m, 3) [m] there.
        u: (m,) their parameters, increasing. converged, iterations: (B, m) the IK's verdicts.
        joint_limits: (2, dof) [rad] lower and upper.
        is_sample: (m,) bool, which points are the n samples (default: all). A point between samples
            (a via point) counts for the next sample's verdict: ``converged`` (B, n) is False at a sample
            where the IK failed at it or at a point after the previous sample.
    """
    joints, within = wrap_into_limits(joints, joint_limits)
    B, m = joints.shape[:2]
    if is_sample is None:
        is_sample = torch.ones(m, dtype=torch.bool, device=joints.device)
    index = is_sample.nonzero().flatten()  # (n,)
    owner = torch.cumsum(is_sample.flip(0).to(torch.int64), 0).flip(0)  # samples at or after each point
    owner = index.shape[0] - owner  # (m,) the sample each point's verdict goes to
    failed = torch.zeros(B, index.shape[0], dtype=torch.int64, device=joints.device)
    failed = failed.index_add(1, owner, (~converged).to(torch.int64))
    refined = RefinedPath(u.expand(B, m), joints, positions, torch.full((B,), m, device=joints.device),
                          index.expand(B, -1), torch.zeros(B, m - 1, dtype=torch.bool, device=joints.device))
    jump = (joints[:, 1:] - joints[:, :-1]).abs().amax(dim=(1, 2))  # (B,)
    return JointPath(joints[:, index], failed == 0, within, jump, iterations[:, index], refined)


def via_branch(robot, via_joints: Tensor) -> int | None:
    """The closed-form branch (wrist unflipped) that every via joint vector lies on, or None.

    Args:
        robot: :class:`nurbs_env.robots.Robot` with the KR15 MDH layout.
        via_joints: (K, dof) [rad].
    """
    T = robot.fk(via_joints)  # (K, 4, 4)
    cand, valid = ik_candidates(T, robot_mdh(robot), via_joints)  # (K, 8, 6), (K, 8)
    d = torch.remainder(cand[..., :3] - via_joints[:, None, :3] + math.pi, TWO_PI) - math.pi  # (K, 8, 3)
    match = valid & (d.abs().amax(-1) < 1e-6)  # (K, 8) the arm joints agree
    shared = match.all(dim=0)  # (8,)
    return int(shared.nonzero()[0]) if bool(shared.any()) else None


def singular_via_points(via_joints: Tensor) -> Tensor:
    """(K,) bool: the wrist is singular at the via point (|sin q5| within the closed form's band)."""
    tol = wrist_singular_tol(via_joints.dtype)
    return torch.sin(via_joints[:, WRIST[1]]).abs() <= tol


def robot_mdh(robot):
    """The modified-DH table (alpha_{j-1}, a_{j-1}, d_j) read back from a Robot's fixed joint transforms.

    Each fixed part is RotX(alpha) TransX(a) TransZ(d): rotation RotX(alpha), translation
    (a, -d sin alpha, d cos alpha). :func:`~nurbs_env.robots.analytic_ik.mdh_geometry` then checks that the
    table has the KR15's structure (ValueError otherwise), so the closed form serves any such arm.
    """
    rot = robot.joint_rotations.detach().to("cpu", torch.float64)  # (dof, 3, 3)
    t = robot.joint_translations.detach().to("cpu", torch.float64)  # (dof, 3)
    alpha = torch.atan2(rot[:, 2, 1], rot[:, 1, 1])  # (dof,)
    d = t[:, 2] * torch.cos(alpha) - t[:, 1] * torch.sin(alpha)
    return mdh_geometry(tuple(zip(alpha.tolist(), t[:, 0].tolist(), d.tolist())))
