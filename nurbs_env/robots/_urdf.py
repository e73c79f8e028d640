"""Read a serial revolute arm from a URDF: the chain through pytorch-kinematics, values in float64.

pytorch-kinematics finds the serial chain (``pk.build_serial_chain_from_urdf``): which joints, in
which order, from the root link to the end link, with their types and axes. Its joint offsets,
though, are built in float32 (``pytorch_kinematics/urdf.py``, ``_convert_transform``: rpy and xyz
become float32 tensors), about 1e-7 off, too coarse for kinematics checked to 1e-9. The numbers are
therefore read again, in float64, with the URDF parser that pytorch-kinematics bundles, joint by
joint along pytorch-kinematics' chain, and checked against pytorch-kinematics' offsets to 1e-5.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import NamedTuple

import numpy as np


class SerialArmData(NamedTuple):
    """Float64 arrays of a serial arm (dof joints), in the Robot field convention."""

    name: str
    joint_names: list[str]
    rotations: np.ndarray  # (dof, 3, 3)
    translations: np.ndarray  # (dof, 3) [m]
    axes: np.ndarray  # (dof, 3) unit
    flange: np.ndarray  # (4, 4)
    masses: np.ndarray  # (dof,) [kg]
    coms: np.ndarray  # (dof, 3) [m]
    inertias: np.ndarray  # (dof, 3, 3) [kg m^2] about the centre of mass
    limits: np.ndarray  # (2, dof) [rad]
    velocity_limits: np.ndarray  # (dof,) [rad/s]


def rpy_matrix(rpy) -> np.ndarray:
    """URDF roll-pitch-yaw: R = Rz(yaw) Ry(pitch) Rx(roll). (3,) [rad] -> (3, 3)."""
    r, p, y = (float(v) for v in rpy)
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def _origin(origin) -> np.ndarray:
    out = np.eye(4)
    if origin is not None:
        out[:3, :3] = rpy_matrix(origin.rpy if origin.rpy is not None else (0.0, 0.0, 0.0))
        out[:3, 3] = origin.xyz if origin.xyz is not None else (0.0, 0.0, 0.0)
    return out


def _inertial(link) -> tuple[float, np.ndarray, np.ndarray]:
    """(mass, com (3,), inertia about the com in the link's axes (3, 3)) of a URDF link."""
    inertial = getattr(link, "inertial", None)
    if inertial is None:
        return 0.0, np.zeros(3), np.zeros((3, 3))
    frame = _origin(inertial.origin)
    i = inertial.inertia
    tensor = np.array([[i.ixx, i.ixy, i.ixz], [i.ixy, i.iyy, i.iyz], [i.ixz, i.iyz, i.izz]], dtype=float)
    rot = frame[:3, :3]
    return float(inertial.mass), frame[:3, 3].copy(), rot @ tensor @ rot.T


def _merge(body: tuple, other: tuple, pose: np.ndarray) -> tuple:
    """Rigidly attach ``other`` (in the frame ``pose`` of ``body``'s frame) to ``body``."""
    m1, c1, i1 = body
    m2, c2, i2 = other
    rot = pose[:3, :3]
    c2 = rot @ c2 + pose[:3, 3]
    i2 = rot @ i2 @ rot.T
    m = m1 + m2
    if m2 == 0.0:  # a massless (often empty) link: nothing moves, not even round-off
        return m1, c1, i1 + i2
    if m <= 0.0:
        return m, c1, i1 + i2
    c = (m1 * c1 + m2 * c2) / m

    def shift(mass, com):  # parallel-axis term
        d = com - c
        return mass * (d @ d * np.eye(3) - np.outer(d, d))

    return m, c, i1 + shift(m1, c1) + i2 + shift(m2, c2)


def _leaf_link(robot) -> str:
    parents = {j.parent for j in robot.joints}
    leaves = [link.name for link in robot.links if link.name not in parents]
    if len(leaves) != 1:
        raise ValueError(f"end_link must be given: the URDF has {len(leaves)} leaf links {leaves}")
    return leaves[0]


def read_serial_arm(urdf: str | Path, *, end_link: str | None = None, root_link: str | None = None) -> SerialArmData:
    """Parse a URDF serial chain of revolute / continuous joints into float64 arrays.

    Args:
        urdf: path to a URDF file, or URDF text (starting with ``<``).
        end_link: flange link (default: the unique leaf link).
        root_link: base link (default: the URDF root).
    Raises:
        ValueError: unreadable URDF, unknown link, a prismatic or other non-revolute moving joint,
            no moving joint.
    """
    import pytorch_kinematics as pk
    from pytorch_kinematics.urdf_parser_py.urdf import URDF

    text = urdf if isinstance(urdf, str) and urdf.lstrip().startswith("<") else Path(urdf).read_text("utf-8")
    try:
        robot = URDF.from_xml_string(text)
    except Exception as err:  # the parser raises assorted types
        raise ValueError(f"urdf could not be parsed: {err}") from err
    links = {link.name: link for link in robot.links}
    end = end_link or _leaf_link(robot)
    for label, value in (("end_link", end), ("root_link", root_link)):
        if value is not None and value not in links:
            raise ValueError(f"{label} must name a link of the URDF {sorted(links)}; got {value!r}")
    chain = pk.build_serial_chain_from_urdf(text, end, root_link or "")
    joints = {j.name: j for j in robot.joints}

    names, rotations, translations, axes, lower, upper, speeds = [], [], [], [], [], [], []
    bodies: list[tuple] = []
    pending = np.eye(4)  # fixed transforms since the last moving joint
    for frame_name in chain.get_frame_names(exclude_fixed=False)[1:]:
        frame = chain.find_frame(frame_name)
        pk_joint = frame.joint
        joint = joints[pk_joint.name]
        origin = _origin(joint.origin)
        pk_offset = pk_joint.offset.get_matrix()[0].double().numpy() if pk_joint.offset is not None else np.eye(4)
        if not np.allclose(pk_offset, origin, atol=1e-5):
            raise ValueError(f"urdf joint {joint.name!r}: pytorch-kinematics and the float64 parse disagree")
        if joint.type == "fixed":
            pending = pending @ origin
            if bodies:  # a link hung on a fixed joint moves with the last moving link
                bodies[-1] = _merge(bodies[-1], _inertial(links[joint.child]), pending)
            continue
        if joint.type not in ("revolute", "continuous"):
            raise ValueError(f"urdf joint {joint.name!r} must be revolute or continuous; got {joint.type!r}")
        fixed = pending @ origin
        # without an <axis>, follow pytorch-kinematics (z) so that the loader and the model agree
        axis = np.asarray(joint.axis if joint.axis is not None else pk_joint.axis.tolist(), dtype=float)
        axis = axis / np.linalg.norm(axis)
        if not np.allclose(pk_joint.axis.double().numpy(), axis, atol=1e-6):
            raise ValueError(f"urdf joint {joint.name!r}: pytorch-kinematics and the float64 axis disagree")
        limit = joint.limit
        bounded = joint.type == "revolute" and limit is not None
        names.append(joint.name)
        rotations.append(fixed[:3, :3])
        translations.append(fixed[:3, 3])
        axes.append(axis)
        lower.append(float(limit.lower) if bounded and limit.lower is not None else -math.inf)
        upper.append(float(limit.upper) if bounded and limit.upper is not None else math.inf)
        speeds.append(float(limit.velocity) if limit is not None and limit.velocity else math.inf)
        bodies.append(_inertial(links[joint.child]))
        pending = np.eye(4)
    if not names:
        raise ValueError(f"urdf has no revolute joint between {root_link or robot.get_root()!r} and {end!r}")
    return SerialArmData(
        name=robot.name,
        joint_names=names,
        rotations=np.stack(rotations),
        translations=np.stack(translations),
        axes=np.stack(axes),
        flange=pending,
        masses=np.array([b[0] for b in bodies]),
        coms=np.stack([b[1] for b in bodies]),
        inertias=np.stack([b[2] for b in bodies]),
        limits=np.array([lower, upper]),
        velocity_limits=np.array(speeds),
    )
