"""Time laws: how long the arm takes along a joint path, and the trajectory it then follows.

Two laws, picked by the scenario's ``time_law``:

- ``"speed"`` (default): the paper's f_t (Eq. 18 as interpreted in :func:`nurbs_env.path.segment_durations`):
  each segment of the sampled polyline at the speed of its bottleneck joint (with the scenario's
  acceleration limits, its forward-backward pass). Joint velocities jump between segments.
- ``"topp"``: the time-optimal parametrisation s(t) of a twice-differentiable joint path q(s) under
  joint velocity, acceleration and (optional) torque limits, by TOPP-RA (Pham and Pham, "A New
  Approach to Time-Optimal Path Parameterization based on Reachability Analysis", IEEE T-RO 2018).

The joint path (interface shared with the continuous joint path of :mod:`nurbs_env.path`): ``u (B, m)``
non-decreasing in [0, 1] and ``joints (B, m, dof)`` [rad]. Rows may end with padding (repeats of the
last point: zero-length segments, zero time). Two consecutive points with the same u and different
joints are a self-motion (at a singular wrist, q4 and q6 counter-rotating with the flange fixed): the
arm stops before it, moves along the straight joint-space segment rest to rest under the same limits,
and stops after it.

Representation of q(s) (``"topp"``). The parameter s [s] is the chord length of the joint points in
speed-normalised joint space, ds = ||dq / v_max||_2 (between the speed-limited time of the segment,
max_j |dq_j| / v_max,j, and sqrt(dof) times it: s is close to time and stages are equal joint
motion). q(s) is the natural cubic spline through the points in s, broken (second derivative 0 on
both sides, first derivative free) at the ends, around every self-motion and around every
zero-length segment; a self-motion is then the straight segment between its two points. Every break
is a stop (s' = 0).

TOPP-RA. Unknowns x = s'^2 at the grid points and u = s'' per stage (x linear in s within a stage).
Constraints per stage, at both of its ends ("interpolation" discretisation, as toppra's default):
|q' s'' + q'' s'^2| <= a_max, |m(s) s'' + c(s) s'^2 + g(s)| <= tau_max with m = M(q) q',
c = M(q) q'' + C(q, q') q' (both from the RNEA with gravity off: rnea(q, 0, q') and rnea(q, q', q'')),
g = rnea(q, 0, 0); |q' s'| <= v_max at the grid points. Every constraint is one row
lo <= a u + b x <= hi, i.e. u in an interval whose ends are lines in x, so each per-stage LP has a
closed form: the x for which all rows' intervals intersect is bounded by one line per pair of rows
(enumerated, batched), and the backward pass of controllable sets and the forward greedy pass
(largest u) are each a min over rows. Where gravity alone exceeds a torque limit the path cannot be
followed: its time is inf and it does not move.

Grid: the knots, ``stages`` stages uniform in s, and the midpoint between consecutive stops (so a
piece shorter than a stage still has a bang-bang profile). Then, up to ``refinements`` times, every
stage inside which a velocity, acceleration or torque exceeds its limit by more than ``tolerance`` / 2
is split and the problem solved again, until no stage exceeds it by more than ``tolerance``. A stage's peak comes from the quadratic through its two ends
and its midpoint: exact for the acceleration, which is quadratic in s within a stage (one spline
piece, s'' constant, x linear).

The time of the returned trajectory converges as 1 / stages (the interpolation discretisation is
conservative): about 1-2 % above the limit of a fine grid at the default 400 stages.

Pure batched functions and frozen dataclasses; the only Python loops are the backward and forward
passes over the grid stages (all paths at once), the log2(m) levels of the tridiagonal solve, the
refinement rounds and the chunks of the pair enumeration.

This module is torch code only (any device and dtype, autograd): the reference. On the CPU in float64 the
compiled backend (:mod:`nurbs_env.backend.compiled_timing`) runs :func:`topp` as the kernel
:mod:`nurbs_env.kernels.reachability`, one loop per path (its per-stage bound by Newton's method on the rows'
envelopes instead of the enumeration, the same value): the same grid, padding, x, s'' and times as this torch
code, bit for bit under velocity and acceleration limits, to round-off (1e-11 relative) with torque limits, whose
RNEA it evaluates itself.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import Tensor

from . import fixed_order
from .path import segment_durations, time_derivatives, time_stamps

__all__ = [
    "TIME_LAWS", "GRID_STAGES", "JointSpline", "Trajectory", "TimeLaw", "Timing",
    "joint_arc_length", "spline_knots", "topp", "rest_to_rest_time",
]

#: The time laws a scenario may name (``Scenario.time_law``; :mod:`nurbs_env.scenarios` keeps the same tuple,
#: checked equal by the tests, since the scenarios sit below the time law and do not import it).
TIME_LAWS = ("speed", "topp")

#: Uniform stages of the TOPP-RA grid per path (the knots and the midpoints between stops come on top).
GRID_STAGES = 400
#: |a| below this (a joint or torque row that does not depend on s'') is treated as this, which turns
#: the row's pair bounds into its own bound on x (exact in the limit).
_TINY_ROW = 1e-12
#: Allowed relative excess of a limit between grid points (the limits hold exactly at the grid points).
TOLERANCE = 0.01
#: Most stages one stage is split into per refinement.
MAX_SPLIT = 16


# ------------------------------------------------------------------------------ path representation


def joint_arc_length(joints: Tensor, velocity_limits: Tensor) -> Tensor:
    """(B, m) chord length s [s] of joint points in speed-normalised joint space, s_0 = 0.

    Args:
        joints: (B, m, dof) [rad]. velocity_limits: (dof,) [rad/s] > 0.
    """
    h = fixed_order.norm((joints[:, 1:] - joints[:, :-1]) / velocity_limits)  # (B, m-1), the same bits on any CPU
    return torch.cat([torch.zeros_like(h[:, :1]), torch.cumsum(h, 1)], 1)


def _solve_tridiagonal(lower: Tensor, diag: Tensor, upper: Tensor, rhs: Tensor) -> Tensor:
    """Batched tridiagonal solve by parallel cyclic reduction (ceil(log2 m) vectorised levels).

    Row k: lower_k x_{k-1} + diag_k x_k + upper_k x_{k+1} = rhs_k, with lower_0 = upper_{m-1} = 0.
    Stable for diagonally dominant systems (the spline's).

    Args:
        lower, diag, upper: (B, m). rhs: (B, m, D).

    Returns:
        (B, m, D).
    """
    a, b, c, d = lower, diag, upper, rhs
    m = b.shape[1]
    stride = 1
    while stride < m:
        def back(x: Tensor, fill: float) -> Tensor:  # x[k - stride], fill before the start
            pad = torch.full_like(x[:, :stride], fill)
            return torch.cat([pad, x[:, :-stride]], 1)

        def ahead(x: Tensor, fill: float) -> Tensor:  # x[k + stride], fill past the end
            pad = torch.full_like(x[:, :stride], fill)
            return torch.cat([x[:, stride:], pad], 1)

        alpha = -a / back(b, 1.0)  # (B, m)
        gamma = -c / ahead(b, 1.0)
        b = b + alpha * back(c, 0.0) + gamma * ahead(a, 0.0)
        d = d + alpha[..., None] * back(d, 0.0) + gamma[..., None] * ahead(d, 0.0)
        a = alpha * back(a, 0.0)
        c = gamma * ahead(c, 0.0)
        stride *= 2
    return d / b[..., None]


@dataclass(frozen=True)
class JointSpline:
    """Natural cubic splines q(s) through B rows of m joint points, with breaks.

    Attributes:
        s: (B, m) knots [s], non-decreasing (zero-length intervals allowed: they are breaks).
        q: (B, m, dof) [rad] the points.
        second: (B, m, dof) q''(s) at the knots [rad/s^2]; 0 at every break.
    """

    s: Tensor
    q: Tensor
    second: Tensor

    @classmethod
    def through(cls, s: Tensor, q: Tensor, breaks: Tensor) -> JointSpline:
        """The spline through (s, q), natural at the row ends and at ``breaks`` (B, m) bool.

        Knots next to a zero-length interval must be breaks (the interval has no slope).
        """
        h = s[:, 1:] - s[:, :-1]  # (B, m-1)
        safe = torch.where(h > 0, h, torch.ones_like(h))
        slope = (q[:, 1:] - q[:, :-1]) / safe[..., None]  # (B, m-1, dof)
        breaks = breaks.clone()
        breaks[:, 0] = breaks[:, -1] = True
        zero = torch.zeros_like(h[:, :1])
        h0, h1 = torch.cat([zero, h], 1), torch.cat([h, zero], 1)  # (B, m) interval before / after each knot
        lower = torch.where(breaks, torch.zeros_like(h0), h0)
        upper = torch.where(breaks, torch.zeros_like(h1), h1)
        diag = torch.where(breaks, torch.ones_like(h0), 2.0 * (h0 + h1))
        zero3 = torch.zeros_like(slope[:, :1])
        rhs = 6.0 * (torch.cat([slope, zero3], 1) - torch.cat([zero3, slope], 1))  # (B, m, dof)
        rhs = torch.where(breaks[..., None], torch.zeros_like(rhs), rhs)
        return cls(s, q, _solve_tridiagonal(lower, diag, upper, rhs))

    def interval(self, s: Tensor, side: str = "right") -> Tensor:
        """(B, Q) index k of the knot interval [s_k, s_{k+1}] (positive length) that holds s (B, Q).

        ``side="right"``: s_k <= s < s_{k+1} (the piece leaving s), except at the row's end;
        ``"left"``: s_k < s <= s_{k+1} (the piece arriving at s), except at its start.
        """
        m = self.s.shape[1]
        s = s.contiguous()
        right = torch.searchsorted(self.s, s, right=True) - 1
        left = torch.searchsorted(self.s, s, right=False) - 1
        end = self.s[:, -1:]
        k = torch.where(s < end, right, left) if side == "right" else torch.where(s > 0, left, right)
        return k.clamp(0, m - 2)

    def __call__(self, s: Tensor, side: str = "right") -> tuple[Tensor, Tensor, Tensor]:
        """q, q' = dq/ds, q'' = d2q/ds2 at s (B, Q): each (B, Q, dof) [rad, rad/s, rad/s^2].

        At a break, ``side`` picks the piece leaving s ("right") or arriving at it ("left").
        """
        k = self.interval(s, side)  # (B, Q)
        dof = self.q.shape[-1]
        c = self.coefficients.gather(1, k[..., None].expand(*k.shape, 4 * dof))  # (B, Q, 4 dof)
        c0, c1, c2, c3 = c.split(dof, -1)  # (B, Q, dof) each
        t = (s - self.s.gather(1, k))[..., None]  # (B, Q, 1) from the interval's start
        q = c0 + t * (c1 + t * (c2 + t * c3))
        dq = c1 + t * (2 * c2 + 3 * c3 * t)
        ddq = 2 * c2 + 6 * c3 * t
        return q, dq, ddq

    @property
    def coefficients(self) -> Tensor:
        """(B, m-1, 4 dof): per interval q, q', q''/2 and q'''/6 at its start (slopes 0 on zero-length ones)."""
        h = (self.s[:, 1:] - self.s[:, :-1])[..., None]  # (B, m-1, 1)
        safe = torch.where(h > 0, h, torch.ones_like(h))
        m0, m1 = self.second[:, :-1], self.second[:, 1:]  # (B, m-1, dof)
        q0, q1 = self.q[:, :-1], self.q[:, 1:]
        c1 = torch.where(h > 0, (q1 - q0) / safe - (2 * m0 + m1) * h / 6, torch.zeros_like(q0))
        return torch.cat([q0, c1, m0 / 2, (m1 - m0) / (6 * safe)], -1)


def _path_breaks(u: Tensor, joints: Tensor, s: Tensor) -> tuple[Tensor, Tensor]:
    """Stops (B, m) bool: row ends, both ends of every self-motion and of every zero-length interval;
    and the self-motion intervals (B, m-1) bool (same u, different joints)."""
    h = s[:, 1:] - s[:, :-1]  # (B, m-1)
    self_motion = (u[:, 1:] == u[:, :-1]) & (h > 0)
    cut = self_motion | (h <= 0)  # (B, m-1)
    false = torch.zeros_like(cut[:, :1])
    stops = torch.cat([false, cut], 1) | torch.cat([cut, false], 1)  # (B, m)
    stops[:, 0] = stops[:, -1] = True
    return stops, self_motion


# ------------------------------------------------------------------------------------- trajectory


@dataclass(frozen=True)
class Trajectory:
    """A joint path q(s) and its time law s(t) on a grid: what :func:`topp` returns for B paths.

    Attributes:
        spline: :class:`JointSpline` q(s).
        u_knots: (B, m) the path parameters of the spline's knots.
        s: (B, G) grid [s], non-decreasing; stops included.
        x: (B, G) s'^2 at the grid points [-] (s is in seconds, so s' is dimensionless).
        sdd: (B, G-1) s'' in each stage [1/s].
        times: (B, G) [s] at the grid points, 0 first; duration = times[:, -1].
        feasible: (B,) bool: False where gravity alone exceeds a torque limit (times inf).
    """

    spline: JointSpline
    u_knots: Tensor
    s: Tensor
    x: Tensor
    sdd: Tensor
    times: Tensor
    feasible: Tensor

    @property
    def duration(self) -> Tensor:
        """(B,) [s]: the time of the whole path (inf where infeasible)."""
        return self.times[:, -1]

    def _stage(self, key: Tensor, where: Tensor) -> Tensor:
        """(B, Q) the stage that starts at or before each value of ``where`` on the grid ``key`` (B, G); at
        or past the end, the stage that arrives there. A row padded with repeats of its last point (a batch
        of rows of different lengths) thus gets the same stage as the row alone."""
        i = torch.searchsorted(key, where.contiguous(), right=True) - 1
        end = key[:, -1:].contiguous()
        arrival = torch.searchsorted(key, end, right=False) - 1  # (B, 1) the stage into the first end point
        return torch.where(where >= end, arrival, i).clamp(0, key.shape[1] - 2)

    def at_s(self, s: Tensor) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        """Times (B, Q) [s], joints, velocities and accelerations (B, Q, dof) at path positions s (B, Q).

        Velocities q' s', accelerations q' s'' + q'' s'^2: the derivatives of the parametrisation (s''
        of the stage that starts at or before s).
        """
        i = self._stage(self.s, s)  # (B, Q)
        s0, x0, t0, a = self.s.gather(1, i), self.x.gather(1, i), self.times.gather(1, i), self.sdd.gather(1, i)
        x = (x0 + 2 * a * (s - s0)).clamp_min(0.0)  # (B, Q)
        speed = x.sqrt()
        denom = x0.sqrt() + speed
        t = t0 + torch.where(denom > 0, 2 * (s - s0) / torch.where(denom > 0, denom, torch.ones_like(denom)),
                             torch.zeros_like(denom))
        q, dq, ddq = self.spline(s)
        return t, q, dq * speed[..., None], dq * a[..., None] + ddq * x[..., None]

    def at_times(self, t: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """Joints, velocities, accelerations (B, T, dof) at times t (B, T) [s] in [0, duration]."""
        i = self._stage(self.times, t)  # (B, T)
        s0, s1 = self.s.gather(1, i), self.s.gather(1, i + 1)
        v0, a, t0 = self.x.gather(1, i).sqrt(), self.sdd.gather(1, i), self.times.gather(1, i)
        tau = (t - t0).clamp_min(0.0)
        speed = (v0 + a * tau).clamp_min(0.0)  # (B, T)
        s = torch.minimum(s0 + v0 * tau + 0.5 * a * tau**2, s1)
        q, dq, ddq = self.spline(s)
        return q, dq * speed[..., None], dq * a[..., None] + ddq * (speed**2)[..., None]

    def s_at_u(self, u: Tensor) -> Tensor:
        """(B, Q) path position of parameters u (B, Q) or (Q,): exact at knots (the first knot with
        that u, i.e. the arrival at a self-motion), linear in u between knots."""
        u = (u.expand(self.u_knots.shape[0], -1) if u.ndim == 1 else u).contiguous()
        k = torch.searchsorted(self.u_knots, u, right=False).clamp(1, self.u_knots.shape[1] - 1)  # first u_k >= u
        u0, u1 = self.u_knots.gather(1, k - 1), self.u_knots.gather(1, k)
        s0, s1 = self.spline.s.gather(1, k - 1), self.spline.s.gather(1, k)
        exact = u1 == u
        w = torch.where(u1 > u0, (u - u0) / torch.where(u1 > u0, u1 - u0, torch.ones_like(u1)), torch.ones_like(u1))
        return torch.where(exact, s1, torch.where(u <= u0, s0, s0 + w.clamp(0, 1) * (s1 - s0)))


# ----------------------------------------------------------------------------------------- TOPP-RA


def _rows(path: tuple[Tensor, ...], delta: Tensor, acceleration_limits: Tensor,
          torque_limits: Tensor | None, robot) -> tuple[Tensor, Tensor, Tensor, Tensor, Tensor, Tensor]:
    """Constraint rows of every stage, lo <= a u + b x <= hi written as centre/half-width.

    Args: path: q, q', q'' (B, G, dof) at the grid points on the piece leaving them, then on the piece
    arriving at them. delta: (B, G-1) stage lengths.

    Returns a, b, centre, half (B, G-1, R), |q'| at the grid points (B, G, dof) (either side) and,
    per path, whether gravity alone fits the torque limits (B,).
    """
    q_r, dq_r, ddq_r, q_l, dq_l, ddq_l = path
    d = delta[..., None]  # (B, G-1, 1)
    a_start, b_start = dq_r[:, :-1], ddq_r[:, :-1]  # (B, G-1, dof)
    a_end, b_end = dq_l[:, 1:] + 2 * d * ddq_l[:, 1:], ddq_l[:, 1:]
    a_rows, b_rows = [a_start, a_end], [b_start, b_end]
    half = acceleration_limits.expand_as(a_start)
    half_rows, centre_rows = [half, half], [torch.zeros_like(half)] * 2
    feasible = torch.ones(delta.shape[0], dtype=torch.bool, device=delta.device)
    if torque_limits is not None:
        terms = {}  # per side: tau = m s'' + c s'^2 + g
        for side, q, dq, ddq in (("right", q_r, dq_r, ddq_r), ("left", q_l, dq_l, ddq_l)):
            zero = torch.zeros_like(q)
            m = robot.rnea(q, zero, dq, gravity=False, check=False)  # (B, G, dof) M(q) q'
            c = robot.rnea(q, dq, ddq, gravity=False, check=False)  # M(q) q'' + C(q, q') q'
            g = robot.rnea(q, zero, zero, gravity=True, check=False)  # g(q)
            terms[side] = (m, c, g)
        m_r, c_r, g_r = terms["right"]
        m_l, c_l, g_l = terms["left"]
        a_rows += [m_r[:, :-1], m_l[:, 1:] + 2 * d * c_l[:, 1:]]
        b_rows += [c_r[:, :-1], c_l[:, 1:]]
        tau = torque_limits.expand_as(a_start)
        half_rows += [tau, tau]
        centre_rows += [-g_r[:, :-1], -g_l[:, 1:]]
        feasible = ((g_r.abs() <= torque_limits) & (g_l.abs() <= torque_limits)).all(-1).all(-1)
    speed = torch.maximum(dq_r.abs(), dq_l.abs())  # (B, G, dof) |q'| on either side
    return (torch.cat(a_rows, -1), torch.cat(b_rows, -1), torch.cat(centre_rows, -1), torch.cat(half_rows, -1),
            speed, feasible)


#: Stage rows per chunk of the pair enumeration (bounds its (chunk, R, R) temporaries to ~ 10 MB).
_PAIR_CHUNK = 8192


def _pair_bound(k: Tensor, hi: Tensor, lo: Tensor) -> Tensor:
    """Largest x at which all rows' u-intervals [lo_r - k_r x, hi_r - k_r x] still meet (x = 0 does).

    Rows p, q meet while lo_q - k_q x <= hi_p - k_p x, i.e. x <= (hi_p - lo_q) / (k_p - k_q) where
    k_p > k_q; the set of x where all pairs meet is an interval [0, min over pairs].

    Args: k, hi, lo: (B, S, R). Returns (B, S).
    """
    shape = k.shape[:-1]
    k, hi, lo = (x.reshape(-1, x.shape[-1]) for x in (k, hi, lo))  # (B S, R)
    out = torch.empty(k.shape[0], dtype=k.dtype, device=k.device)
    inf = torch.tensor(math.inf, dtype=k.dtype, device=k.device)
    for start in range(0, k.shape[0], _PAIR_CHUNK):  # chunks of stage rows, for memory
        sl = slice(start, start + _PAIR_CHUNK)
        dk = k[sl, :, None] - k[sl, None, :]  # (C, R, R)
        gap = (hi[sl, :, None] - lo[sl, None, :]).clamp_min_(0.0)
        out[sl] = torch.where(dk > 0, gap / dk, inf).amin((-2, -1))
    return out.reshape(shape)


def _controllable_sets(xh: Tensor, gain: Tensor, offset: Tensor) -> Tensor:
    """Backward pass: xmax_i = min(xh_i, min_r(gain_ir xmax_{i+1} + offset_ir)), xmax_{G-1} = xh_{G-1}.

    Args: xh (G, B); gain, offset (G-1, B, R). Returns xmax (G, B): the controllable sets [0, xmax_i].
    """
    # xh_i joins the rows as one more line (gain 0), so each stage is one addcmul and one amin
    gain = torch.cat([gain, torch.zeros_like(gain[..., :1])], -1)  # (G-1, B, R+1)
    offset = torch.cat([offset, xh[:-1, :, None]], -1)
    xmax = torch.empty_like(xh)
    xmax[-1] = xh[-1]
    rows, cols = xmax.unbind(0), xmax.unsqueeze(-1).unbind(0)  # views, so the loop does no indexing
    gain_, offset_ = gain.unbind(0), offset.unbind(0)
    for i in range(xh.shape[0] - 2, -1, -1):  # stages, all paths at once
        torch.amin(torch.addcmul(offset_[i], gain_[i], cols[i + 1]), -1, out=rows[i])
    return xmax


def _greedy(xmax: Tensor, top: Tensor, slope: Tensor) -> Tensor:
    """Forward pass from rest: x_{i+1} = min(x_i + min_r(top_ir + slope_ir x_i), xmax_{i+1}), clamped at 0.

    Args: xmax (G, B); top, slope (G-1, B, R) (2 delta times the upper end of u, as a line in x).
    Returns x (G, B).
    """
    # x_i + min_r(top + slope x_i) = min_r(top + (1 + slope) x_i); xmax_{i+1} joins as a line of slope 0
    top = torch.cat([top, xmax[1:, :, None]], -1)  # (G-1, B, R+1)
    slope = torch.cat([slope + 1.0, torch.zeros_like(slope[..., :1])], -1)
    x = torch.zeros_like(xmax)
    rows, cols = x.unbind(0), x.unsqueeze(-1).unbind(0)
    top_, slope_ = top.unbind(0), slope.unbind(0)
    for i in range(xmax.shape[0] - 1):
        torch.amin(torch.addcmul(top_[i], slope_[i], cols[i]), -1, out=rows[i + 1])
    return x.clamp_min_(0.0)  # round-off below 0


def spline_knots(u: Tensor, joints: Tensor, velocity_limits: Tensor, torque_limits: Tensor | None = None,
                 robot=None) -> tuple[Tensor, Tensor, Tensor]:
    """What :func:`topp` builds its spline on, its input checked: u (B, m) (expanded from (m,)), the knots s
    (B, m) [s] (:func:`joint_arc_length`) and the stops (B, m) bool (the spline's breaks: ends, self-motions,
    zero-length segments)."""
    B, m, dof = joints.shape
    u = (u.expand(B, m) if u.ndim == 1 else u).contiguous()
    if u.shape != (B, m):
        raise ValueError(f"u must have shape ({m},) or ({B}, {m}) to match joints {tuple(joints.shape)}; got {tuple(u.shape)}")
    if torque_limits is not None and robot is None:
        raise ValueError("torque_limits need the robot (its RNEA); got robot=None")
    knots = joint_arc_length(joints, velocity_limits)  # (B, m)
    stops, _ = _path_breaks(u, joints, knots)
    return u, knots, stops


def topp(
    u: Tensor,
    joints: Tensor,
    velocity_limits: Tensor,
    acceleration_limits: Tensor,
    torque_limits: Tensor | None = None,
    robot=None,
    stages: int = GRID_STAGES,
    tolerance: float = TOLERANCE,
    refinements: int = 3,
) -> Trajectory:
    """Time-optimal parametrisation of B joint paths by TOPP-RA (see the module docstring).

    Args:
        u: (B, m) or (m,) non-decreasing path parameters in [0, 1].
        joints: (B, m, dof) [rad]; padding and self-motions as in the module docstring.
        velocity_limits: (dof,) [rad/s] > 0. acceleration_limits: (dof,) [rad/s^2] > 0.
        torque_limits: (dof,) [N m] > 0 or None; needs ``robot`` (its ``rnea``).
        stages: uniform grid stages in s (the knots and the midpoints between stops are added).
        tolerance: relative excess of a limit allowed between grid points; while a stage exceeds it,
            the stages that exceed tolerance / 2 are split (so that their excess falls to about
            tolerance / 4) and the problem solved again, at most ``refinements`` times.

    Returns:
        :class:`Trajectory`.
    """
    u, knots, stops = spline_knots(u, joints, velocity_limits, torque_limits, robot)
    spline = JointSpline.through(knots, joints, stops)
    total = knots[:, -1:]  # (B, 1)

    # grid: the knots, uniform stages, and the midpoints between consecutive stops
    inner = stops & (knots > 0) & (knots < total)  # (B, m)
    n_inner = int(inner.sum(1).max())
    at_stop = torch.sort(torch.where(inner, knots, total.expand_as(knots)), 1).values[:, :n_inner]  # (B, nb)
    bounds = torch.cat([torch.zeros_like(total), at_stop, total], 1)  # (B, nb+2) stop positions, ends included
    mids = 0.5 * (bounds[:, 1:] + bounds[:, :-1])  # (B, nb+1)
    uniform = total * fixed_order.linspace(stages + 1, dtype=joints.dtype, device=joints.device)[1:-1]  # (B, N-1)
    flags = torch.cat([stops, torch.zeros_like(uniform, dtype=torch.bool), torch.zeros_like(mids, dtype=torch.bool)], 1)
    s, order = torch.sort(torch.cat([knots, uniform, mids], 1), dim=1, stable=True)  # (B, G)
    is_stop = flags.gather(1, order)  # (B, G)
    for _ in range(refinements + 1):
        path = _both_sides(spline, s, is_stop)  # q, q', q'' leaving and arriving at each grid point
        x, sdd, times, feasible = _solve(path, s, is_stop, velocity_limits, acceleration_limits, torque_limits, robot)
        if _ == refinements:
            break
        excess = _excess(spline, path, s, x, sdd, velocity_limits, acceleration_limits, torque_limits, robot)
        # nothing to refine where the time is inf, nor in zero-length stages (no motion happens there)
        excess = torch.where(feasible[:, None] & (s[:, 1:] > s[:, :-1]), excess, torch.zeros_like(excess))
        over = excess.amax(1, keepdim=True) > tolerance  # (B, 1) paths with a limit beyond the tolerance
        if not bool(over.any()):
            break
        split = torch.where(over & (excess > tolerance / 2), torch.ceil((excess / (tolerance / 4)).sqrt()),
                            torch.ones_like(excess)).clamp_max(MAX_SPLIT)  # per path: batch-independent
        s, is_stop = _subdivide(s, is_stop, split.to(torch.int64))
    return Trajectory(spline, u, s, x, sdd, times, feasible)


def _both_sides(spline: JointSpline, s: Tensor, is_stop: Tensor) -> tuple[Tensor, ...]:
    """q, q', q'' (B, G, dof) at the grid points on the piece leaving them, then on the piece arriving.

    The spline is C2 except at its breaks, which are stops: the arriving piece is evaluated there only.
    """
    right = spline(s, "right")
    G = s.shape[1]
    rank = torch.where(is_stop, torch.arange(G, device=s.device), G)  # (B, G)
    n = int(is_stop.sum(1).max())
    at = torch.sort(rank, 1).values[:, :n].clamp_max(G - 1)  # (B, n) the stops' grid indices (repeats pad)
    left = spline(s.gather(1, at), "left")  # (B, n, dof) each
    index = at[..., None].expand(*at.shape, right[0].shape[-1])  # (B, n, dof)
    return right + tuple(r.scatter(1, index, l) for r, l in zip(right, left))


def _solve(path: tuple[Tensor, ...], s: Tensor, is_stop: Tensor, velocity_limits: Tensor, acceleration_limits: Tensor,
           torque_limits: Tensor | None, robot) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    """TOPP-RA on the grid s (B, G) with x = 0 where ``is_stop`` (``path`` as for :func:`_rows`):
    x (B, G), s'' (B, G-1), times (B, G), feasible (B,)."""
    delta = s[:, 1:] - s[:, :-1]  # (B, G-1)

    a, b, centre, half, speed, feasible = _rows(path, delta, acceleration_limits, torque_limits, robot)
    # each row: u in [o - rho - k x, o + rho - k x]
    a = torch.where(a.abs() < _TINY_ROW, torch.where(a < 0, -_TINY_ROW, _TINY_ROW), a)
    k, o, rho = b / a, centre / a, half / a.abs()  # (B, G-1, R)
    hi, lo = o + rho, o - rho  # (B, G-1, R) ends of u at x = 0
    inf = torch.tensor(math.inf, dtype=s.dtype, device=s.device)
    pair = _pair_bound(k, hi, lo)  # (B, G-1)
    two_d = 2 * delta[..., None]  # (B, G-1, 1)
    top = two_d * hi  # (B, G-1, R) 2 delta x the upper end of u at x = 0
    # reaching x' >= 0 needs u >= -x / (2 delta): x <= 2 delta hi / (2 delta k - 1) where 2 delta k > 1
    slow = two_d * k - 1.0
    brake = torch.where(slow > 0, top.clamp_min(0.0) / slow, inf).amin(-1)
    vel = (velocity_limits**2 / speed.clamp_min(torch.finfo(s.dtype).tiny) ** 2).amin(-1)  # (B, G)
    xh = torch.minimum(vel, torch.cat([torch.minimum(pair, brake), torch.zeros_like(s[:, :1])], 1))  # (B, G)
    xh = torch.where(is_stop, torch.zeros_like(xh), xh)

    # backward: x_i <= (xmax_{i+1} - 2 delta lo) / (1 - 2 delta k) for rows with 1 - 2 delta k > 0
    grow = 1.0 - two_d * k  # (B, G-1, R)
    ok = grow > 0
    gain = torch.where(ok, 1.0 / grow, torch.zeros_like(grow))
    offset = torch.where(ok, -two_d * lo * gain, inf)
    xmax = _controllable_sets(xh.t().contiguous(), gain.transpose(0, 1).contiguous(), offset.transpose(0, 1).contiguous())
    x = _greedy(xmax, top.transpose(0, 1).contiguous(), (-two_d * k).transpose(0, 1).contiguous()).t()  # (B, G)

    moving = delta > 0
    sdd = torch.where(moving, (x[:, 1:] - x[:, :-1]) / (2 * torch.where(moving, delta, torch.ones_like(delta))),
                      torch.zeros_like(delta))
    rate = x[:, 1:].sqrt() + x[:, :-1].sqrt()
    dt = torch.where(moving, 2 * delta / rate, torch.zeros_like(delta))  # inf where a stage never starts moving
    dt = torch.where(feasible[:, None], dt, inf)
    x = torch.where(feasible[:, None], x, torch.zeros_like(x))  # a path that cannot be followed does not move
    sdd = torch.where(feasible[:, None], sdd, torch.zeros_like(sdd))
    times = torch.cat([torch.zeros_like(s[:, :1]), torch.cumsum(dt, 1)], 1)
    return x, sdd, times, feasible



def _peak(f0: Tensor, fm: Tensor, f1: Tensor) -> Tensor:
    """max |p| on [0, 1] of the quadratic p with p(0) = f0, p(1/2) = fm, p(1) = f1 (elementwise)."""
    b, c = 4 * fm - 3 * f0 - f1, 2 * (f0 + f1) - 4 * fm  # p = f0 + b t + c t^2
    vertex = (-b / torch.where(c != 0, 2 * c, torch.ones_like(c))).clamp(0.0, 1.0)
    inside = f0 + b * vertex + c * vertex**2
    return torch.maximum(torch.maximum(f0.abs(), f1.abs()), torch.where(c != 0, inside.abs(), torch.zeros_like(c)))


def _excess(spline: JointSpline, path: tuple[Tensor, ...], s: Tensor, x: Tensor, sdd: Tensor, velocity_limits: Tensor,
            acceleration_limits: Tensor, torque_limits: Tensor | None, robot) -> Tensor:
    """(B, G-1) the largest relative excess of a limit inside each stage: max over joints and kinds
    of peak |value| / limit - 1.

    Within a stage (one spline piece, constant s'', x linear in s) the acceleration q' s'' + q'' x is
    a quadratic in s, so its peak follows exactly from the stage's two ends and its midpoint; the
    velocity and the torque are smooth and taken as quadratics through the same three points. The
    excess of a stage split into n falls as 1 / n^2.
    """
    a = sdd[..., None]  # (B, G-1, 1)
    q_r, dq_r, ddq_r, q_l, dq_l, ddq_l = path
    mid = spline(0.5 * (s[:, 1:] + s[:, :-1]))
    ends = []
    for (q, dq, ddq), xx in (((q_r[:, :-1], dq_r[:, :-1], ddq_r[:, :-1]), x[:, :-1]),
                             (mid, 0.5 * (x[:, 1:] + x[:, :-1])), ((q_l[:, 1:], dq_l[:, 1:], ddq_l[:, 1:]), x[:, 1:])):
        xx = xx.clamp_min(0.0)[..., None]  # (B, G-1, 1)
        ends.append((q, dq * xx.sqrt(), dq * a + ddq * xx))
    (q0, v0, a0), (qm, vm, am), (q1, v1, a1) = ends
    ratio = torch.maximum(_peak(v0, vm, v1) / velocity_limits, _peak(a0, am, a1) / acceleration_limits)
    if torque_limits is not None:
        tau = [robot.rnea(q, v, acc, check=False) for q, v, acc in ends]
        ratio = torch.maximum(ratio, _peak(*tau) / torque_limits)
    return ratio.amax(-1) - 1.0


def _subdivide(s: Tensor, is_stop: Tensor, split: Tensor) -> tuple[Tensor, Tensor]:
    """Split stage i of every path into split[b, i] >= 1 equal stages.

    Args: s (B, G) grid, is_stop (B, G), split (B, G-1) int64.
    Returns the new grid (B, G') and its stop flags; rows with fewer new points are padded at the end
    with repeats of their last point (zero-length stages).
    """
    extra = split - 1  # (B, G-1) points inserted per stage
    ends = torch.cumsum(extra, 1)  # (B, G-1)
    n_new = int(ends[:, -1].max())
    j = torch.arange(n_new, device=s.device).expand(s.shape[0], n_new).contiguous()  # (B, E)
    stage = torch.searchsorted(ends, j, right=True).clamp_max(s.shape[1] - 2)  # (B, E) the stage of new point j
    rank = j - (ends - extra).gather(1, stage) + 1  # 1 .. extra within its stage
    s0, s1 = s.gather(1, stage), s.gather(1, stage + 1)
    new = s0 + (s1 - s0) * rank / split.gather(1, stage)
    new = torch.where(j < ends[:, -1:], new, s[:, -1:])  # (B, E)
    grid, order = torch.sort(torch.cat([s, new], 1), dim=1, stable=True)
    flags = torch.cat([is_stop, j >= ends[:, -1:]], 1).gather(1, order)  # padding sits on the end point: a stop
    return grid, flags


def rest_to_rest_time(displacement: Tensor, velocity_limits: Tensor, acceleration_limits: Tensor) -> Tensor:
    """Shortest time [s] of a straight joint-space move from rest to rest, joints synchronised.

    Along q = q_a + sigma (q_b - q_a), sigma in [0, 1], the path speed is capped at
    v = min_j v_max,j / |dq_j| and the path acceleration at a = min_j a_max,j / |dq_j|: bang-bang
    T = 2 sqrt(1 / a) when the peak speed sqrt(a) stays below v, else trapezoidal T = 1 / v + v / a.

    Args:
        displacement: (..., dof) q_b - q_a [rad]. velocity_limits, acceleration_limits: (dof,).

    Returns:
        (...,) [s].
    """
    dq = displacement.abs().clamp_min(torch.finfo(displacement.dtype).tiny)
    v = (velocity_limits / dq).amin(-1)
    a = (acceleration_limits / dq).amin(-1)
    return torch.where(a.sqrt() <= v, 2 / a.sqrt(), 1 / v + v / a)


# --------------------------------------------------------------------------------- the scenario's law


@dataclass(frozen=True)
class Timing:
    """The time of B paths under one law, and what ``details=True`` reports of it.

    Attributes:
        duration: (B,) f_t [s].
        joints: (B, m, dof) [rad] the timed path. durations: (B, m-1) [s] per segment (``"speed"``)
        or None. trajectory: :class:`Trajectory` (``"topp"``) or None.
    """

    duration: Tensor
    joints: Tensor
    durations: Tensor | None = None
    trajectory: Trajectory | None = None

    def details(self, robot, rnea=None) -> dict[str, Tensor | None]:
        """PathResult fields: times, joint_velocities, joint_accelerations, torques at the m path points,
        and (``"topp"``) trajectory_times/_joints/_velocities/_accelerations/_torques on the TOPP grid.

        ``rnea``: the inverse dynamics ``(q, qd, qdd) (..., dof) -> torques (..., dof)`` [N m]; default the
        robot's own (``robot.rnea``, unchecked)."""
        if rnea is None:
            rnea = lambda q, qd, qdd: robot.rnea(q, qd, qdd, check=False)  # noqa: E731
        if self.trajectory is None:
            times = time_stamps(self.durations)
            qd, qdd = time_derivatives(self.joints, times)
            return dict(times=times, joint_velocities=qd, joint_accelerations=qdd,
                        torques=rnea(self.joints, qd, qdd))
        traj = self.trajectory
        times, _, qd, qdd = traj.at_s(traj.spline.s)  # at every path point (both ends of a self-motion)
        out = dict(times=times, joint_velocities=qd, joint_accelerations=qdd,
                   torques=rnea(self.joints, qd, qdd))
        t, q, qd, qdd = traj.at_s(traj.s)
        out.update(trajectory_times=t, trajectory_joints=q, trajectory_velocities=qd, trajectory_accelerations=qdd,
                   trajectory_torques=rnea(q, qd, qdd))
        return out


@dataclass(frozen=True)
class TimeLaw:
    """A scenario's time law with its limits, applied by :meth:`__call__` to batches of joint paths.

    Attributes:
        name: ``"speed"`` or ``"topp"``. velocity_limits: (dof,) [rad/s]. acceleration_limits: (dof,)
        [rad/s^2] or None (``"speed"`` only: speed limits alone). torque_limits: (dof,) [N m] or None.
        robot: for the torque rows. stages: TOPP-RA grid stages.
    """

    name: str
    velocity_limits: Tensor
    acceleration_limits: Tensor | None = None
    torque_limits: Tensor | None = None
    robot: object = None
    stages: int = GRID_STAGES

    def __post_init__(self) -> None:
        if self.name not in TIME_LAWS:
            raise ValueError(f"time_law must be one of {', '.join(map(repr, TIME_LAWS))}; got {self.name!r}")
        if self.name == "topp" and self.acceleration_limits is None:
            raise ValueError("time_law 'topp' needs acceleration_limits (dof,) [rad/s^2]; got None")

    @classmethod
    def from_scenario(cls, scenario, robot, velocity_limits: Tensor) -> TimeLaw:
        """The scenario's ``time_law`` with its limits; ``"topp"`` without ``acceleration_limits`` uses
        the KR15 defaults (:data:`nurbs_env.robots.kr15.ACCELERATION_LIMITS`, rationale there)."""
        from .robots.kr15 import ACCELERATION_LIMITS

        as_tensor = lambda x: None if x is None else velocity_limits.new_tensor(x)  # noqa: E731
        acc = scenario.acceleration_limits
        if scenario.time_law == "topp" and acc is None:
            acc = ACCELERATION_LIMITS
        return cls(scenario.time_law, velocity_limits, as_tensor(acc), as_tensor(scenario.torque_limits), robot)

    def __call__(self, u: Tensor, joints: Tensor) -> Timing:
        """Time B joint paths: u (m,) or (B, m), joints (B, m, dof) [rad] -> :class:`Timing`."""
        if self.name == "speed":
            durations = segment_durations(joints, self.velocity_limits, self.acceleration_limits)  # (B, m-1)
            return Timing(durations.sum(1), joints, durations=durations)
        traj = topp(u, joints, self.velocity_limits, self.acceleration_limits, self.torque_limits, self.robot,
                    self.stages)
        return Timing(traj.duration, joints, trajectory=traj)
