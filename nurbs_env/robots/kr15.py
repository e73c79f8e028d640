"""The KUKA KR15 of the paper (Section 4, Tables 1 and 2) as data.

Kinematics: modified Denavit-Hartenberg (Craig), T_{j-1,j} = RotX(alpha_{j-1}) TransX(a_{j-1})
RotZ(theta_j) TransZ(d_j), theta offsets 0. Dynamics: centre of mass and inertia about the centre of
mass in each link's own MDH frame, products of inertia 0. Gravity 9.81 m/s^2 along -z of base frame 0.
"""

from __future__ import annotations

import math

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
