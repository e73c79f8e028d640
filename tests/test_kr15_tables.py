"""The KR15 constants equal the paper's Tables 1 and 2 (Section 4), written out here by hand."""

from __future__ import annotations

import math

from nurbs_env.robots.kr15 import GRAVITY, LINK_INERTIALS, MDH_TABLE, PAPER_VIA_JOINTS

PI = math.pi

# Table 1: (alpha_{j-1} [rad], a_{j-1} [m], d_j [m]), theta offsets 0
TABLE_1 = [(PI, 0, 0), (PI / 2, 0.3, 0), (0, 0.65, 0), (PI / 2, 0.155, -0.6), (-PI / 2, 0, 0), (PI / 2, 0, 0)]

# Table 2: m [kg], (cx, cy, cz) [m], (Ixx, Iyy, Izz) [kg m^2]; link 1's mass is not given (0 used)
TABLE_2 = [
    (0, (0, 0, 0), (0, 0, 4.4)),
    (33, (0.245, 0, 0), (0.09, 1.98, 2.00)),
    (32, (0.155, -0.026, 0), (0.6, 0.31, 0.68)),
    (19, (0, 0, 0.15), (0.5, 0.46, 0.12)),
    (9, (0, 0.024, 0), (0.05, 0.02, 0.04)),
    (15, (-0.12, 0, -0.29), (0.225, 0.225, 0.225)),
]

# Section 4: the seven via points
VIA = [
    (0, -PI / 2, 0, 0, 0, 0),
    (PI / 3, -PI / 3, -PI / 12, 0, 0, 0),
    (PI / 3, -PI / 4, PI / 6, 0, 0, 0),
    (5 * PI / 36, -PI / 4, PI / 18, 0, 0, 0),
    (-5 * PI / 36, -PI / 4, PI / 18, 0, 0, 0),
    (-PI / 3, -PI / 4, PI / 6, 0, 0, 0),
    (-PI / 3, -PI / 3, -PI / 12, 0, 0, 0),
]


def _close(a, b) -> bool:
    return all(math.isclose(x, y, abs_tol=1e-15) for x, y in zip(a, b, strict=True))


def test_mdh_table_is_table_1():
    assert len(MDH_TABLE) == 6
    assert all(_close(row, ref) for row, ref in zip(MDH_TABLE, TABLE_1, strict=True))


def test_inertials_are_table_2():
    for (m, c, inertia), (m_ref, c_ref, i_ref) in zip(LINK_INERTIALS, TABLE_2, strict=True):
        assert math.isclose(m, m_ref) and _close(c, c_ref) and _close(inertia, i_ref)


def test_gravity_and_via_points():
    assert _close(GRAVITY, (0, 0, -9.81))
    assert all(_close(q, ref) for q, ref in zip(PAPER_VIA_JOINTS, VIA, strict=True))
