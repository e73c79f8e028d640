"""The named structures the kernels take: their arguments grouped by what they describe.

Each is a named tuple (numba types it as a ``NamedTuple``; a field is resolved at compile time, so reading one
inside compiled code costs nothing). The compiled backend's glue (:mod:`nurbs_env.backend`) builds the structures
of a robot, a model or a set of scenarios once, where it builds their tables, and the per-call ones (a batch's
curves, its outputs) per call; the kernels build the per-path views (one scenario's row of a table) inside their
loops. This module imports without numba.

Conventions: float64 and int64 numpy arrays (bool where said), C-contiguous; a leading S is the scenario axis of a
"scenario table" (row s for the paths whose ``scenario`` entry is s), a leading B the batch of paths.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

__all__ = ["Arm", "ArmModel", "Chord", "ClosedForm", "CollisionOutputs", "CollisionPaths", "CostOutputs",
           "CostRows", "CostTables", "Curves", "CylinderTables", "Dynamics", "GridTables", "IKSettings",
           "MotionOutputs", "ReferenceTables", "ToppLimits", "ToppOutputs", "ToppPaths", "ToppSettings",
           "TrackBuffers", "TrackSettings"]


# ------------------------------------------------------------------------------------------------- the robot


class Arm(NamedTuple):
    """An arm's fixed kinematic parts (every joint turning about its local +z; :func:`~nurbs_env.kernels.
    forward_kinematics.arm_constants`)."""

    rot: np.ndarray  #: (dof, 3, 3) joint j's fixed rotation F_j
    trans: np.ndarray  #: (dof, 3) [m] joint j's fixed translation t_j
    flange: np.ndarray  #: (4, 4) the flange's pose in the last joint's frame [m]


class Dynamics(NamedTuple):
    """An arm's dynamic parameters for the recursive Newton-Euler algorithm (:func:`~nurbs_env.kernels.
    reachability.dynamics_constants`)."""

    rot: np.ndarray  #: (dof, 3, 3) the joints' fixed rotations (as :class:`Arm`'s)
    trans: np.ndarray  #: (dof, 3) [m] the joints' fixed translations
    mass: np.ndarray  #: (dof,) [kg] the links' masses
    com: np.ndarray  #: (dof, 3) [m] the links' centres of mass in their frames
    inertia: np.ndarray  #: (dof, 3, 3) [kg m^2] the links' inertias about their centres of mass
    gravity: np.ndarray  #: (3,) [m/s^2] gravity in the base frame


class ClosedForm(NamedTuple):
    """The closed-form IK of a robot (:mod:`nurbs_env.kernels.wrist_ik`)."""

    g: np.ndarray  #: (17,) the geometry's constants (:func:`~nurbs_env.kernels.wrist_ik.geometry_constants`)
    limits: np.ndarray  #: (2, 6) [rad] the joint ranges (lower, upper) of the nearest solution
    tol: float  #: the band |sin q5| < tol of the wrist singularity


# ------------------------------------------------------------------------------------- curves and scenarios


class Curves(NamedTuple):
    """B rational B-spline pose curves."""

    control_points: np.ndarray  #: (B, m, 7) xyz [m] and a quaternion (w, x, y, z) per control point
    weights: np.ndarray  #: (B, m) positive
    degree: int  #: p (each scenario's knot vector has m + p + 1 knots)


class ReferenceTables(NamedTuple):
    """Per scenario (S rows), what the curves' closed-form IK reads: the knots and the references of the free
    angles."""

    knots: np.ndarray  #: (S, m + p + 1) clamped knot vectors
    u_via: np.ndarray  #: (S, K) the via points' curve parameters
    via_joints: np.ndarray  #: (S, K, 6) [rad] the via joints (references interpolated linearly in u)
    branch: np.ndarray  #: (S,) int64 the closed form's branch 0..7, -1: the solution nearest the reference


class GridTables(NamedTuple):
    """Per scenario (S rows), the tracking grid (:class:`~nurbs_env.joint_path.TrackingGrid`), row s valid up to
    ``count[s]`` points (every scenario with the same number of samples)."""

    u: np.ndarray  #: (S, G) the grid's curve parameters
    side: np.ndarray  #: (S, G) int64 AUTO 0, ARRIVAL 1, DEPARTURE 2 (the side of a via point)
    sample: np.ndarray  #: (S, G) bool whether a point is a sample
    count: np.ndarray  #: (S,) int64 the points of each row


# ----------------------------------------------------------------------------------------------- joint path


class TrackSettings(NamedTuple):
    """The refined tracking's bounds and tests (:func:`~nurbs_env.kernels.joint_tracking.track_paths`)."""

    max_step: float  #: [rad] the largest chained step between neighbouring points
    max_rounds: int  #: the depth of the refinement's splits at most
    min_du: float  #: a segment shorter in u than this is not split
    margin: float  #: [rad] a joint's extreme this close to a range end is searched for continuously
    golden_iterations: int  #: the golden-section search's iterations
    self_motion_tol: float  #: [rad] a wrist motion at one u larger than this is a self-motion
    pos_tol: float  #: [m] the iterative IK's position tolerance (its test at iteration 0)
    rot_tol: float  #: [rad] its rotation tolerance


class TrackBuffers(NamedTuple):
    """The caller's 1-D buffers of :func:`~nurbs_env.kernels.joint_tracking.track_paths`, kept from call to call
    (fresh memory costs page faults): scratch at least ``scratch_sizes`` long, outputs at least ``output_sizes``."""

    scratch_f: np.ndarray  #: float64 scratch (the rows before padding and every task's work arrays)
    scratch_i: np.ndarray  #: int64 scratch
    out_f: np.ndarray  #: float64 outputs (views of it are returned)
    out_i: np.ndarray  #: int64 outputs
    out_b: np.ndarray  #: bool outputs


class IKSettings(NamedTuple):
    """The damped-least-squares IK's iteration (:meth:`nurbs_env.robots.Robot.ik`)."""

    max_iterations: int  #: updates at most (>= 0)
    pos_tol: float  #: [m] converged where the position error is at most this
    rot_tol: float  #: [rad] and the rotation error at most this
    damping: float  #: the damping lambda (mu = lambda^2 + |e|^2)
    max_step: float  #: [rad] the largest joint update of one step


# ------------------------------------------------------------------------------------------------ collisions


class ArmModel(NamedTuple):
    """The arm as capsules and the certificate's settings (:class:`~nurbs_env.collision.ArmObstacleModel`), shared
    by every scenario of a call."""

    rot: np.ndarray  #: (k, 3, 3) the chain's fixed rotations (:class:`Arm`'s first k joints)
    trans: np.ndarray  #: (k, 3) [m] its fixed translations
    links: np.ndarray  #: (L,) int64 the capsules: link i runs from joint origin i to i + 1
    reach: np.ndarray  #: (k,) [m] each joint's reach (the motion's Lipschitz bound per radian)
    end_point: bool  #: whether the last joint origin is checked as a point
    tol: float  #: [m] the accuracy of a path's minimum
    rtol: float  #: its relative accuracy (of the depth)
    graze: float  #: [m] a sign not decided within this is a graze
    iterations: int  #: the segment-cylinder bisection's steps
    max_depth: int  #: the motion bisection's levels at most


class Chord(NamedTuple):
    """The chord refinement along the curve's IK (:meth:`~nurbs_env.collision.ArmObstacleModel.curve_clearance`)."""

    safety: float  #: the factor on the chord's deviation (collision.CHORD_SAFETY)
    pieces: int  #: the pieces a flagged motion is cut into per round
    max_rounds: int  #: rounds at most; < 0: none (the motion is the straight joint-space chord)


class CylinderTables(NamedTuple):
    """Per scenario (S rows), its vertical cylinders and link radius."""

    cylinders: np.ndarray  #: (S, M, 5) [m] centred cylinders (x0, y0, zc, r, hz), row s valid up to counts[s]
    counts: np.ndarray  #: (S,) int64 obstacles per scenario
    radius: np.ndarray  #: (S,) [m] the links' radius


class CollisionPaths(NamedTuple):
    """B refined joint paths to check (rows padded with their last point)."""

    joints: np.ndarray  #: (B, m, 6) [rad]
    u: np.ndarray  #: (B, m) their curve parameters
    count: np.ndarray  #: (B,) int64 points before the padding
    sample_index: np.ndarray  #: (B, n) int64 the samples' positions in the rows


class CollisionOutputs(NamedTuple):
    """What :func:`~nurbs_env.kernels.arm_clearance.curve_collisions` writes."""

    points: np.ndarray  #: (B, m) [m] each configuration's certified clearance
    segments: np.ndarray  #: (B, m - 1) [m] each motion's certified lower bound
    configs: np.ndarray  #: (B,) int64 configurations checked
    hits: np.ndarray  #: (B,) int64 samples in collision
    clearance: np.ndarray  #: (B,) [m] the path's clearance


class MotionOutputs(NamedTuple):
    """What :func:`~nurbs_env.kernels.arm_clearance.motion_clearance` writes."""

    points: np.ndarray  #: (B, m) [m]
    segments: np.ndarray  #: (B, m - 1) [m]
    counts: np.ndarray  #: (B,) int64 configurations checked


# ------------------------------------------------------------------------------------------------- time law


class ToppPaths(NamedTuple):
    """B joint paths for TOPP-RA (:func:`~nurbs_env.kernels.reachability.topp_paths`)."""

    knots: np.ndarray  #: (B, m) s of the joint points [s]
    joints: np.ndarray  #: (B, m, dof) [rad]
    stops: np.ndarray  #: (B, m) bool the points the path stops at


class ToppLimits(NamedTuple):
    """The joints' limits."""

    vmax: np.ndarray  #: (dof,) [rad/s]
    amax: np.ndarray  #: (dof,) [rad/s^2]
    tmax: np.ndarray  #: (dof,) [N m], read only where ``torque``
    torque: bool  #: whether the torque limits apply


class ToppSettings(NamedTuple):
    """The grid and its refinement (:func:`nurbs_env.time_law.topp`)."""

    fractions: np.ndarray  #: (N - 1,) the uniform stages' inner points as fractions of the path
    tolerance: float  #: a stage is split where a limit is exceeded by more than this (relative)
    refinements: int  #: rounds of splits at most
    max_split: int  #: pieces per split at most


class ToppOutputs(NamedTuple):
    """What :func:`~nurbs_env.kernels.reachability.topp_paths` writes (rows past a path's grid are the torch code's
    padding)."""

    s: np.ndarray  #: (B, W) [s] the grid
    x: np.ndarray  #: (B, W) [1/s^2] s'^2
    sdd: np.ndarray  #: (B, W - 1) [1/s^2] s''
    times: np.ndarray  #: (B, W) [s]
    second: np.ndarray  #: (B, m, dof) the spline's q'' at the knots
    feasible: np.ndarray  #: (B,) bool
    length: np.ndarray  #: (B,) int64 each grid's length (a row is left unwritten when it exceeds W)
    new: np.ndarray  #: (B, refinements + 1) int64 points each round added (column 0: the initial midpoints)


# ---------------------------------------------------------------------------------------------------- costs


class CostRows(NamedTuple):
    """B evaluated paths, the inputs of the cost pass (:func:`~nurbs_env.kernels.segment_costs.path_costs`)."""

    joints: np.ndarray  #: (B, m, dof) [rad] the refined joint paths
    positions: np.ndarray  #: (B, m, 3) [m] their flange positions
    travel_time: np.ndarray  #: (B,) [s] f_t
    converged: np.ndarray  #: (B, n) bool the IK at the samples
    within_limits: np.ndarray  #: (B,) bool
    max_jump: np.ndarray  #: (B,) [rad]
    collisions: np.ndarray  #: (B,) int64 samples in collision


class CostTables(NamedTuple):
    """Per scenario (S rows), the cost pass's settings."""

    jump_threshold: np.ndarray  #: (S,) [rad] f_s where max_jump exceeds it
    penalties: np.ndarray  #: (S, 2) f_ob per sample in collision and f_s (:func:`nurbs_env.cost.penalty_weights`)


class CostOutputs(NamedTuple):
    """What the cost pass writes."""

    values: np.ndarray  #: (7, B) f_t, f_q, f_dis, f_ob, f_s, f, fitness
    feasible: np.ndarray  #: (B,) bool
