"""The KUKA KR15 of the paper (Section 4, Tables 1 and 2) as data.

Kinematics: modified Denavit-Hartenberg (Craig), T_{j-1,j} = RotX(alpha_{j-1}) TransX(a_{j-1})
RotZ(theta_j) TransZ(d_j), theta offsets 0. Dynamics: centre of mass and inertia about the centre of
mass in each link's own MDH frame, products of inertia 0. Gravity 9.81 m/s^2 along -z of base frame 0.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING

import torch

if TYPE_CHECKING:
    from .robot import Robot

#: Table 1: rows (alpha_{j-1} [rad], a_{j-1} [m], d_j [m]) for joints 1..6.
MDH_TABLE: tuple[tuple[float, float, float], ...] = (
    (math.pi, 0.0, 0.0),
    (math.pi / 2, 0.30, 0.0),
    (0.0, 0.65, 0.0),
    (math.pi / 2, 0.155, -0.60),
    (-math.pi / 2, 0.0, 0.0),
    (math.pi / 2, 0.0, 0.0),
)

#: Table 2: per link (mass [kg], centre of mass (x, y, z) [m], (Ixx, Iyy, Izz) [kg m^2]).
#: Link 1's mass is not given by the paper: 0 is used, with its Izz = 4.4.
LINK_INERTIALS: tuple[tuple[float, tuple[float, float, float], tuple[float, float, float]], ...] = (
    (0.0, (0.0, 0.0, 0.0), (0.0, 0.0, 4.4)),
    (33.0, (0.245, 0.0, 0.0), (0.09, 1.98, 2.00)),
    (32.0, (0.155, -0.026, 0.0), (0.6, 0.31, 0.68)),
    (19.0, (0.0, 0.0, 0.15), (0.5, 0.46, 0.12)),
    (9.0, (0.0, 0.024, 0.0), (0.05, 0.02, 0.04)),
    (15.0, (-0.12, 0.0, -0.29), (0.225, 0.225, 0.225)),
)

#: Gravity [m/s^2] in base frame 0 (before the alpha_0 = pi rotation).
GRAVITY: tuple[float, float, float] = (0.0, 0.0, -9.81)

# --------------------------------------------------------------------------------------------------
# Joint ranges and speeds.
#
# Source: the paper gives none. KUKA's published figures for the KR 16-2 (same family and geometry
# class as the KR 15), as in KUKA's KR 16-2 data sheet and in ROS-Industrial's
# kuka_experimental/kuka_kr16_support/urdf/kr16_2_macro.xacro (joint_a1..a6 limits):
#     A1 +-185, A2 -155..+35, A3 -130..+154, A4 +-350, A5 +-130, A6 +-350 deg;
#     speeds 156, 156, 156, 330, 330, 615 deg/s.
#
# Convention mapping, KUKA axis angle A_j -> the paper's MDH joint angle theta_j (Table 1):
#     theta_j = A_j            for j = 1, 2, 4, 5, 6
#     theta_3 = A_3 - 90 deg
# Derivation (checked by evaluating the MDH chain): alpha_0 = pi makes z_1 point DOWN, and KUKA's
# A1 also turns positive about the downward vertical (kr16_2 URDF: axis 0 0 -1), so the signs agree.
# In KUKA's zero pose the link arm and the arm are stretched out horizontally; A2, A3 > 0 lower them
# (URDF axes 0 1 0). In the paper's frames theta_2 = 0 puts the link arm (a_2 = 0.65 along x_2)
# horizontal and theta_2, theta_3 > 0 lower it too (z_2 = z_3 = +y of the base at q0), so
# theta_2 = A_2. At theta_3 = 0 the arm (d_4 = -0.6 along z_4) is perpendicular to the link arm,
# i.e. KUKA's A3 = +90 deg: theta_3 = A_3 - 90 deg. The paper's q0 = (0, -pi/2, 0, 0, 0, 0) is then
# KUKA's HOME/mastering pose (A2 = -90, A3 = +90). At q0 the wrist axes z_4, z_5, z_6 are -x, +y,
# -x of the base, the directions of KUKA's A4, A5, A6 at HOME (URDF axes -1 0 0, 0 1 0, -1 0 0),
# with the same zero, so theta_4,5,6 = A_4,5,6.
# --------------------------------------------------------------------------------------------------

#: KUKA KR 16-2 axis ranges (lower, upper) [deg] in KUKA's own axis convention, axes A1..A6.
KUKA_AXIS_RANGES_DEG: tuple[tuple[float, float], ...] = (
    (-185.0, 185.0),
    (-155.0, 35.0),
    (-130.0, 154.0),
    (-350.0, 350.0),
    (-130.0, 130.0),
    (-350.0, 350.0),
)

#: KUKA KR 16-2 maximum axis speeds [deg/s], A1..A6.
KUKA_AXIS_SPEEDS_DEG: tuple[float, ...] = (156.0, 156.0, 156.0, 330.0, 330.0, 615.0)

#: theta_j = KUKA_TO_MDH_SIGN[j] * A_j + KUKA_TO_MDH_OFFSET_DEG[j] (degrees); see the derivation above.
KUKA_TO_MDH_SIGN: tuple[int, ...] = (1, 1, 1, 1, 1, 1)
KUKA_TO_MDH_OFFSET_DEG: tuple[float, ...] = (0.0, 0.0, -90.0, 0.0, 0.0, 0.0)


def _mdh_limits() -> tuple[tuple[float, float], ...]:
    out = []
    for (lo, hi), sign, off in zip(KUKA_AXIS_RANGES_DEG, KUKA_TO_MDH_SIGN, KUKA_TO_MDH_OFFSET_DEG):
        a, b = sign * lo + off, sign * hi + off
        out.append((math.radians(min(a, b)), math.radians(max(a, b))))
    return tuple(out)


#: Joint ranges (lower, upper) [rad] in the paper's MDH convention (theta_j of Table 1):
#: theta_1 +-185, theta_2 -155..+35, theta_3 -220..+64, theta_4 +-350, theta_5 +-130, theta_6 +-350 deg.
JOINT_LIMITS: tuple[tuple[float, float], ...] = _mdh_limits()

#: Maximum joint speeds [rad/s] (a sign flip or offset does not change a speed).
VELOCITY_LIMITS: tuple[float, ...] = tuple(math.radians(v) for v in KUKA_AXIS_SPEEDS_DEG)

#: Time [s] in which each axis reaches its rated speed from rest: the basis of ACCELERATION_LIMITS.
#: KUKA publishes no axis accelerations or torques for the KR 15 / KR 16 (its data sheets give ranges,
#: speeds and payload only), and the paper gives none. 0.5 s to full speed is the figure used here:
#: it is the order of what arms of this class (15-20 kg payload, 1.6 m reach) show in practice, gives
#: 312 deg/s^2 on the main axes (5.4 rad/s^2, the [5, 5, 5, 10, 10, 10] rad/s^2 of the issue that
#: measured a time-optimal reference at <= 951 N m on joint 2) and keeps the wrist's ratio of
#: acceleration to speed equal to the main axes'. Override per scenario with ``acceleration_limits``.
ACCELERATION_RAMP_TIME = 0.5

#: Default joint acceleration limits [rad/s^2] of ``time_law = "topp"``: VELOCITY_LIMITS / ACCELERATION_RAMP_TIME
#: (5.45, 5.45, 5.45, 11.5, 11.5, 21.5 rad/s^2; 312, 312, 312, 660, 660, 1230 deg/s^2).
ACCELERATION_LIMITS: tuple[float, ...] = tuple(v / ACCELERATION_RAMP_TIME for v in VELOCITY_LIMITS)

#: Default joint torque limits: none (KUKA publishes no gear or motor torques for the KR 15); give a
#: scenario ``torque_limits`` [N m] to bound them.
TORQUE_LIMITS: tuple[float, ...] | None = None

#: The paper's seven via points q0..q6 (Section 4) [rad], MDH convention, shape (7, 6).
PAPER_VIA_JOINTS: tuple[tuple[float, ...], ...] = (
    (0.0, -math.pi / 2, 0.0, 0.0, 0.0, 0.0),
    (math.pi / 3, -math.pi / 3, -math.pi / 12, 0.0, 0.0, 0.0),
    (math.pi / 3, -math.pi / 4, math.pi / 6, 0.0, 0.0, 0.0),
    (5 * math.pi / 36, -math.pi / 4, math.pi / 18, 0.0, 0.0, 0.0),
    (-5 * math.pi / 36, -math.pi / 4, math.pi / 18, 0.0, 0.0, 0.0),
    (-math.pi / 3, -math.pi / 4, math.pi / 6, 0.0, 0.0, 0.0),
    (-math.pi / 3, -math.pi / 3, -math.pi / 12, 0.0, 0.0, 0.0),
)

#: Names used in the URDF.
ROBOT_NAME = "kuka_kr15"
BASE_LINK = "base_link"
FLANGE_LINK = "flange"
JOINT_NAMES: tuple[str, ...] = tuple(f"joint_{j}" for j in range(1, 7))
LINK_NAMES: tuple[str, ...] = tuple(f"link_{j}" for j in range(1, 7))

#: The shipped URDF, the output of :func:`kr15_urdf`.
URDF_PATH = Path(__file__).parent / "data" / "kr15.urdf"


def _num(x: float) -> str:
    """Shortest round-trip text of a float, with |x| < 1e-15 (cos(pi/2) and the like) written as 0."""
    return "0" if abs(x) < 1e-15 else repr(float(x))


def _nums(xs) -> str:
    return " ".join(_num(x) for x in xs)


def kr15_urdf() -> str:
    """The KR15 as URDF text, generated from MDH_TABLE, LINK_INERTIALS, JOINT_LIMITS, VELOCITY_LIMITS.

    Joint j's origin is the fixed part RotX(alpha_{j-1}) TransX(a_{j-1}) TransZ(d_j) of the MDH
    transform (TransZ commutes with the joint's RotZ): xyz = (a_{j-1}, -d_j sin alpha_{j-1},
    d_j cos alpha_{j-1}), rpy = (alpha_{j-1}, 0, 0), axis z. Link j is MDH frame j; its inertial is
    at the centre of mass with the frame's axes. A fixed joint adds the ``flange`` link (identity,
    no tool). Effort limits are unknown and written as 0.
    """
    lines = [
        '<?xml version="1.0"?>',
        "<!-- KUKA KR15 of the NURBS-PSO paper (Section 4, Tables 1 and 2), modified DH, link j = MDH frame j.",
        "     Generated by nurbs_env.robots.kr15.kr15_urdf(); do not edit by hand.",
        "     Joint limits and speeds: KUKA KR 16-2 figures mapped to the paper's joint convention",
        "     (theta_j = A_j, theta_3 = A_3 - 90 deg); link 1 mass unknown (0). -->",
        f'<robot name="{ROBOT_NAME}">',
        f'  <link name="{BASE_LINK}"/>',
    ]
    for name, (mass, com, (ixx, iyy, izz)) in zip(LINK_NAMES, LINK_INERTIALS):
        lines += [
            f'  <link name="{name}">',
            "    <inertial>",
            f'      <origin xyz="{_nums(com)}" rpy="0 0 0"/>',
            f'      <mass value="{_num(mass)}"/>',
            f'      <inertia ixx="{_num(ixx)}" ixy="0" ixz="0" iyy="{_num(iyy)}" iyz="0" izz="{_num(izz)}"/>',
            "    </inertial>",
            "  </link>",
        ]
    lines.append(f'  <link name="{FLANGE_LINK}"/>')
    parents = (BASE_LINK,) + LINK_NAMES[:-1]
    for name, parent, child, (alpha, a, d), (lo, hi), vel in zip(
        JOINT_NAMES, parents, LINK_NAMES, MDH_TABLE, JOINT_LIMITS, VELOCITY_LIMITS
    ):
        xyz = (a, -d * math.sin(alpha), d * math.cos(alpha))
        lines += [
            f'  <joint name="{name}" type="revolute">',
            f'    <parent link="{parent}"/>',
            f'    <child link="{child}"/>',
            f'    <origin xyz="{_nums(xyz)}" rpy="{_num(alpha)} 0 0"/>',
            '    <axis xyz="0 0 1"/>',
            f'    <limit lower="{_num(lo)}" upper="{_num(hi)}" velocity="{_num(vel)}" effort="0"/>',
            "  </joint>",
        ]
    lines += [
        '  <joint name="flange_joint" type="fixed">',
        f'    <parent link="{LINK_NAMES[-1]}"/>',
        f'    <child link="{FLANGE_LINK}"/>',
        '    <origin xyz="0 0 0" rpy="0 0 0"/>',
        "  </joint>",
        "</robot>",
        "",
    ]
    return "\n".join(lines)


def write_kr15_urdf(path: str | Path = URDF_PATH) -> Path:
    """Write :func:`kr15_urdf` to ``path`` (default: the shipped ``data/kr15.urdf``), atomically, and return it;
    only a missing path or a regular file is replaced (:func:`nurbs_env._safe_files.atomic_write_bytes`)."""
    from .._safe_files import atomic_write_bytes

    path = Path(path)
    atomic_write_bytes(path, kr15_urdf().encode("utf-8"))
    return path


def kr15(dtype: torch.dtype = torch.float64, device: torch.device | str = "cpu") -> Robot:
    """The paper's KR15, loaded from the shipped URDF through pytorch-kinematics.

    Args:
        dtype: floating dtype of every tensor of the model.
        device: device of every tensor of the model.
    Returns:
        Robot with dof 6, gravity (0, 0, -9.81) m/s^2 in base frame 0, identity flange.
    """
    from .robot import Robot

    return Robot.from_urdf(
        URDF_PATH, end_link=FLANGE_LINK, root_link=BASE_LINK, gravity=GRAVITY, dtype=dtype, device=device
    )
