"""From sampled operational-space poses to a joint trajectory: IK along the path, timing, derivatives.

Pure batched functions (batch dimensions first). The path problem (:mod:`nurbs_env.problem`)
chains them; nothing here keeps state.

Joint path (paper Section 3.2): every sample pose is solved by the closed-form IK of the KR15's
spherical wrist (:mod:`nurbs_env.robots.analytic_ik`) nearest a reference, the piecewise-linear
interpolation of the via-point joint vectors in u; the branches are then chained for continuity
(:func:`continuous_joint_path`: the wrist flip (q4 + pi, -q5, q6 + pi) and 2 pi unwraps, chosen
per segment and composed with cumulative sums, no loop over samples); finally the paper's iterative
pseudo-inverse-Jacobian IK (:meth:`Robot.ik`), started from that solution, decides convergence
(f_s). ``ik_method="iterative"`` skips the closed form and runs the damped pseudo-inverse from the
interpolated reference, as the paper does.

Timing (Eq. 18): with speed limits alone, the segment between samples i and i+1 takes
max_j |q_{i+1,j} - q_{i,j}| / v_max,j; with acceleration limits too, a time-optimal
forward-backward pass over the samples (:func:`segment_durations`).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import torch
from torch import Tensor

from .robots.analytic_ik import branch_solution, ik_candidates, mdh_geometry, nearest_solution
from .rotations import quaternion_to_matrix

TWO_PI = 2.0 * math.pi

#: Joints (0-based) of the spherical wrist and the branch map between its two solutions.
WRIST = (3, 4, 5)


class JointPath(NamedTuple):
    """IK along a sampled path for B paths of n samples."""

    joints: Tensor  # (B, n, dof) [rad], continuous and inside the joint limits where possible
    converged: Tensor  # (B, n) bool: iterative IK converged at that sample
    within_limits: Tensor  # (B,) bool: the whole path fits the joint ranges
    max_jump: Tensor  # (B,) [rad] largest single-joint change between consecutive samples
    iterations: Tensor  # (B, n) iterations the iterative IK used


def interpolate_joints(u: Tensor, u_via: Tensor, via_joints: Tensor) -> Tensor:
    """Piecewise-linear interpolation in u of the via-point joint vectors.

    Args:
        u: (n,) sample parameters in [0, 1].
        u_via: (K,) increasing via-point parameters, u_via[0] = 0 and u_via[-1] = 1.
        via_joints: (K, dof) [rad].

    Returns:
        (n, dof) [rad]; exact at u = u_via[k].
    """
    k = torch.searchsorted(u_via, u, right=True).clamp(1, u_via.shape[0] - 1)  # (n,) segment end index
    u0, u1 = u_via[k - 1], u_via[k]  # (n,)
    t = ((u - u0) / (u1 - u0)).clamp(0.0, 1.0)[:, None]  # (n, 1)
    return via_joints[k - 1] * (1.0 - t) + via_joints[k] * t  # (n, dof)


def _wrist_flip(q: Tensor) -> Tensor:
    """The other wrist solution of the same pose: (q4 + pi, -q5, q6 + pi)."""
    a, b, c = WRIST
    return torch.cat([q[..., :a], q[..., a : a + 1] + math.pi, -q[..., b : b + 1], q[..., c : c + 1] + math.pi, q[..., c + 1 :]], -1)


def _wrist_turn(q: Tensor) -> Tensor:
    """(dof,) 1 on the two joints that F(F(x)) turns by 2 pi (4 and 6), 0 elsewhere."""
    turn = torch.zeros(q.shape[-1], dtype=q.dtype, device=q.device)
    turn[WRIST[0]] = turn[WRIST[2]] = 1.0
    return turn


def resplit_singular_wrists(q: Tensor, tol: float = 1e-6) -> Tensor:
    """At samples where the wrist is singular (|sin q5| < tol) only q4 + q6 is defined: split it with
    q4 taken from the neighbouring sample (the next for sample 0, else the previous), so the chain
    does not start or end with a spurious swing of joints 4 and 6 (the paper's via points all have
    q5 = 0, and the path's end points are via points).

    Args:
        q: (B, n, dof) [rad] per-sample IK solutions.

    Returns:
        (B, n, dof), the same poses.
    """
    a, b, c = WRIST
    singular = torch.sin(q[..., b]).abs() < tol  # (B, n)
    neighbour = torch.cat([q[:, 1:2, a], q[:, :-1, a]], 1)  # (B, n) q4 of sample 1, then of i - 1
    q4 = torch.where(singular, neighbour, q[..., a])
    keep = torch.where(torch.cos(q[..., b]) < 0, q4 - q[..., a], q[..., a] - q4)  # q4 + q6, or q6 - q4 at cos q5 = -1
    q6 = torch.where(singular, q[..., c] + keep, q[..., c])
    return torch.cat([q[..., :a], q4[..., None], q[..., a + 1 : c], q6[..., None], q[..., c + 1 :]], -1)


def continuous_joint_path(q: Tensor, wrist_flip: bool = True) -> Tensor:
    """Chain per-sample IK solutions into a continuous joint path.

    For every segment the transform of sample i (identity or wrist flip, then 2 pi shifts per joint)
    that brings it nearest sample i-1 (L1 distance) is chosen; the transforms are composed along the
    path (flip parity by cumulative sum mod 2, shifts by cumulative sum), so the result is the
    continuous chain from sample 0 without a loop over samples. Joint 5 (the flip's sign joint) is
    never shifted by 2 pi.

    Args:
        q: (B, n, dof) [rad] IK solutions of the samples.
        wrist_flip: consider the wrist flip (needs dof >= 6 and the KR15 wrist layout).

    Returns:
        (B, n, dof) [rad], equal to q at sample 0.
    """
    prev, cur = q[:, :-1], q[:, 1:]  # (B, n-1, dof)
    no_shift = torch.zeros(q.shape[-1], dtype=torch.bool, device=q.device)
    no_shift[WRIST[1]] = wrist_flip

    def nearest_shift(d: Tensor) -> tuple[Tensor, Tensor]:
        k = torch.round(d / TWO_PI).masked_fill(no_shift, 0.0)  # (B, n-1, dof)
        return k, (d - TWO_PI * k).abs().sum(-1)  # (B, n-1, dof), (B, n-1)

    k_same, cost_same = nearest_shift(cur - prev)
    if wrist_flip:
        k_flip, cost_flip = nearest_shift(_wrist_flip(cur) - prev)
        flip = cost_flip < cost_same  # (B, n-1)
        k = torch.where(flip[..., None], k_flip, k_same)
        flips = torch.cumsum(flip.to(q.dtype), dim=1)  # (B, n-1) flips composed since sample 0
        parity = torch.remainder(flips, 2.0) == 1.0
        # F(F(x)) = x + 2 pi on joints 4 and 6: every second flip leaves a whole turn there
        k = k - torch.where(flip[..., None] & ~parity[..., None], _wrist_turn(q), torch.zeros_like(k))
    else:
        k, parity = k_same, torch.zeros_like(cost_same, dtype=torch.bool)
    shifts = torch.cumsum(k, dim=1)  # (B, n-1, dof)
    chained = torch.where(parity[..., None], _wrist_flip(cur), cur) - TWO_PI * shifts
    return torch.cat([q[:, :1], chained], dim=1)


def wrap_into_limits(q: Tensor, joint_limits: Tensor) -> tuple[Tensor, Tensor]:
    """Shift each joint's whole path by a multiple of 2 pi so that it fits the joint range.

    Among the shifts that fit, the one nearest zero is used (the path stays where the IK put it
    when it already fits); a path whose span does not fit the range is shifted to fit its minimum
    and reported.

    Args:
        q: (B, n, dof) [rad] continuous joint paths.
        joint_limits: (2, dof) [rad].

    Returns:
        q shifted (B, n, dof) and within (B,) bool: every joint inside its range at every sample.
    """
    lower, upper = joint_limits[0], joint_limits[1]  # (dof,)
    tol = 1e-9
    lowest = torch.ceil((lower - tol - q.amin(dim=1)) / TWO_PI)  # (B, dof) smallest shift fitting the minimum
    highest = torch.floor((upper + tol - q.amax(dim=1)) / TWO_PI)  # (B, dof) largest fitting the maximum
    m = torch.minimum(torch.maximum(torch.zeros_like(lowest), lowest), highest.clamp_min(lowest))  # (B, dof)
    within = (lowest <= highest).all(dim=-1)  # (B,)
    return q + TWO_PI * m[:, None, :], within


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
) -> JointPath:
    """Inverse kinematics of every sample of B paths at once, chained for continuity.

    Args:
        robot: :class:`nurbs_env.robots.Robot` (the closed form assumes the KR15 MDH layout).
        poses: (B, n, 7) sample poses: xyz [m] + unit quaternion (w, x, y, z).
        q_ref: (n, dof) [rad] reference joints per sample (interpolated via-point joints).
        method: "analytic" (closed form nearest q_ref, checked and refined by the iterative IK) or
            "iterative" (the damped pseudo-inverse IK alone, started at q_ref).
        max_iterations, pos_tol, rot_tol, damping: settings of the iterative IK (Section 3.2).
        branch: the closed-form branch (shoulder and elbow, see :func:`via_branch`) shared by the
            via points; only that branch is solved and the wrist flip is left to the chaining.
            None: every sample takes the candidate nearest ``q_ref`` (8 branches, 4x the work).

    Returns:
        :class:`JointPath`.
    """
    B, n = poses.shape[:2]
    start = q_ref.expand(B, n, q_ref.shape[-1])  # (B, n, dof)
    if method == "analytic":
        pose = torch.zeros(B, n, 4, 4, dtype=poses.dtype, device=poses.device)
        pose[..., :3, :3] = quaternion_to_matrix(poses[..., 3:])
        pose[..., :3, 3] = poses[..., :3]
        pose[..., 3, 3] = 1.0
        if branch is None:
            guess, _ = nearest_solution(pose, start, robot_mdh(robot), robot.joint_limits)  # (B, n, dof)
        else:
            guess, _ = branch_solution(pose, robot_mdh(robot), branch, start)  # (B, n, dof)
        guess = continuous_joint_path(resplit_singular_wrists(guess))
    elif method == "iterative":
        guess = start
    else:
        raise ValueError(f"ik method must be 'analytic' or 'iterative'; got {method!r}")
    ik = robot.ik(
        poses, guess, max_iterations=max_iterations, pos_tol=pos_tol, rot_tol=rot_tol, damping=damping
    )
    joints = continuous_joint_path(resplit_singular_wrists(ik.q)) if method == "iterative" else ik.q
    joints, within = wrap_into_limits(joints, robot.joint_limits)
    jump = (joints[:, 1:] - joints[:, :-1]).abs().amax(dim=(1, 2))  # (B,)
    return JointPath(joints, ik.converged, within, jump, ik.iterations)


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




def segment_durations(joints: Tensor, velocity_limits: Tensor, acceleration_limits: Tensor | None = None) -> Tensor:
    """Shortest durations of the n - 1 segments of joint paths within the joint limits (Eq. 18).

    Speed limits alone: dt_i = max_j |dq_ij| / v_max,j. With acceleration limits the path is
    parameterised by s (one unit per segment) and the pseudo-speed sdot is bounded by the speed
    limits at the samples (v_max,j / |dq_j/ds| of the two adjacent segments) and by the acceleration
    limits through sdot_{i+1}^2 <= sdot_i^2 + 2 a_i, a_i = min_j a_max,j / |dq_ij| (the centripetal
    term q'' sdot^2 is neglected), forward from rest at the start and backward to rest at the end;
    both passes are closed-form min-plus recurrences solved with cumulative sums and ``cummin``.
    Segment i then takes 2 / (sdot_i + sdot_{i+1}).

    Args:
        joints: (B, n, dof) [rad].
        velocity_limits: (dof,) [rad/s] > 0.
        acceleration_limits: (dof,) [rad/s^2] > 0 or None.

    Returns:
        (B, n - 1) [s].
    """
    dq = (joints[:, 1:] - joints[:, :-1]).abs()  # (B, n-1, dof)
    speed_time = (dq / velocity_limits).amax(dim=-1)  # (B, n-1)
    if acceleration_limits is None:
        return speed_time
    tiny = torch.finfo(joints.dtype).tiny
    seg_speed = 1.0 / speed_time.clamp_min(tiny)  # (B, n-1) max sdot within each segment
    inf = torch.full_like(seg_speed[:, :1], float("inf"))
    left = torch.cat([inf, seg_speed], 1)  # (B, n)
    right = torch.cat([seg_speed, inf], 1)
    speed_sq = torch.minimum(left, right) ** 2  # (B, n) sdot^2 bound at the samples
    speed_sq[:, 0] = 0.0
    speed_sq[:, -1] = 0.0
    acc = (acceleration_limits / dq.clamp_min(tiny)).amin(dim=-1)  # (B, n-1) max sddot per segment
    gain = torch.cat([torch.zeros_like(acc[:, :1]), torch.cumsum(2.0 * acc, 1)], 1)  # (B, n)

    def forward_pass(limit_sq: Tensor, gain: Tensor) -> Tensor:
        # x_i = min(L_i, x_{i-1} + c_{i-1}) with x_0 = L_0  <=>  x_i = G_i + min_{k<=i}(L_k - G_k)
        return gain + torch.cummin(limit_sq - gain, dim=1).values

    fwd = forward_pass(speed_sq, gain)
    back_gain = torch.cat([torch.zeros_like(acc[:, :1]), torch.cumsum(2.0 * acc.flip(1), 1)], 1)
    bwd = forward_pass(speed_sq.flip(1), back_gain).flip(1)
    sdot = torch.minimum(fwd, bwd).clamp_min(0.0).sqrt()  # (B, n)
    accel_time = 2.0 / (sdot[:, 1:] + sdot[:, :-1]).clamp_min(tiny)  # (B, n-1)
    return torch.maximum(accel_time, speed_time)


def time_stamps(durations: Tensor) -> Tensor:
    """Sample times (B, n) [s] from segment durations (B, n - 1): 0 first, f_t last."""
    return torch.cat([torch.zeros_like(durations[:, :1]), torch.cumsum(durations, 1)], 1)


def time_derivatives(joints: Tensor, times: Tensor) -> tuple[Tensor, Tensor]:
    """Joint velocities and accelerations along the sample time stamps.

    At an interior sample: the derivatives of the quadratic through it and its two neighbours (the
    second-order non-uniform central difference, as ``numpy.gradient``). The velocity is then a convex
    combination of the two adjacent segment velocities, so it never exceeds a joint's speed limit when
    the segments do not; at the two ends it is the adjacent segment's velocity. (A cubic spline
    through all samples was tried first: it overshot the speed limits by up to 1.5x.) The speed-limited
    time law (Eq. 18) changes velocities abruptly between segments, so accelerations, and the torques
    computed from them, show spikes there; acceleration limits in the scenario remove them.
    Segments shorter than 1e-9 s are treated as 1e-9 s.

    Args:
        joints: (B, n, dof) [rad], n >= 3.
        times: (B, n) [s] non-decreasing.

    Returns:
        velocities (B, n, dof) [rad/s] and accelerations (B, n, dof) [rad/s^2].
    """
    h = (times[:, 1:] - times[:, :-1]).clamp_min(1e-9)[..., None]  # (B, n-1, 1)
    slope = (joints[:, 1:] - joints[:, :-1]) / h  # (B, n-1, dof) segment velocities
    h0, h1 = h[:, :-1], h[:, 1:]  # (B, n-2, 1) the segments before / after each interior sample
    s0, s1 = slope[:, :-1], slope[:, 1:]  # (B, n-2, dof)
    vel_mid = (s0 * h1 + s1 * h0) / (h0 + h1)  # (B, n-2, dof)
    acc = 2.0 * (s1 - s0) / (h0 + h1)  # (B, n-2, dof)
    velocities = torch.cat([slope[:, :1], vel_mid, slope[:, -1:]], 1)
    accelerations = torch.cat([acc[:, :1], acc, acc[:, -1:]], 1)
    return velocities, accelerations
