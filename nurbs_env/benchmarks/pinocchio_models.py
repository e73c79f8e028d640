"""Pinocchio models of serial arms built from the library's tables: the outside oracle of the
kinematics benchmark and of ``tests/test_dynamics.py``.

Imports pinocchio at import time, so nothing in the library imports this module except a benchmark
that has pinocchio (inside the function that uses it).
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

from ..robots.kr15 import GRAVITY, LINK_INERTIALS, MDH_TABLE

__all__ = ["chain_model", "kr15_arrays"]


def _rot_x(alpha: float) -> np.ndarray:
    c, s = math.cos(alpha), math.sin(alpha)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def kr15_arrays() -> tuple[np.ndarray, ...]:
    """The KR15 (the paper's Tables 1-2) in the Robot field convention, as numpy arrays.

    Returns:
        ``(joint_rotations (6, 3, 3), joint_translations (6, 3) [m], joint_axes (6, 3), masses (6,) [kg],
        coms (6, 3) [m], inertias (6, 3, 3) [kg m^2], gravity (3,) [m/s^2])``: the arguments of
        :func:`chain_model`, in its order.
    """
    rotations = np.stack([_rot_x(alpha) for alpha, _, _ in MDH_TABLE])
    translations = np.array([[a, -d * math.sin(alpha), d * math.cos(alpha)] for alpha, a, d in MDH_TABLE])
    axes = np.tile([0.0, 0.0, 1.0], (len(MDH_TABLE), 1))
    masses = np.array([m for m, _, _ in LINK_INERTIALS])
    coms = np.array([c for _, c, _ in LINK_INERTIALS])
    inertias = np.stack([np.diag(i) for _, _, i in LINK_INERTIALS])
    return rotations, translations, axes, masses, coms, inertias, np.array(GRAVITY)


def chain_model(rotations, translations, axes, masses, coms, inertias, gravity) -> pin.Model:
    """A pinocchio chain of revolute joints: joint ``j`` placed by ``(rotations[j], translations[j])``
    in its parent, turning about ``axes[j]``, carrying a link of ``masses[j]`` at ``coms[j]`` with
    inertia ``inertias[j]`` about the centre of mass; ``gravity`` in the base frame.
    """
    model = pin.Model()
    parent = 0
    for j in range(len(masses)):
        axis = np.asarray(axes[j], dtype=float)
        joint = pin.JointModelRZ() if np.array_equal(axis, [0.0, 0.0, 1.0]) else pin.JointModelRevoluteUnaligned(axis)
        parent = model.addJoint(parent, joint, pin.SE3(rotations[j], translations[j]), f"joint{j + 1}")
        model.appendBodyToJoint(parent, pin.Inertia(masses[j], coms[j], inertias[j]), pin.SE3.Identity())
    model.gravity.linear = np.asarray(gravity, dtype=float)
    return model
