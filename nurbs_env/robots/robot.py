"""A serial revolute arm as a frozen dataclass of tensors, with fused batched kinematics and IK.

Joint j (0-based) is reached from the previous joint frame (the base frame for j = 0) by a fixed
transform, then a rotation q_j about a unit axis of the joint's own frame::

    T_{j-1, j}(q_j) = [joint_rotations[j], joint_translations[j]; 0 1] @ Rot(joint_axes[j], q_j)

and the flange is the last joint frame composed with ``flange``. The model is read from a URDF through
pytorch-kinematics (:meth:`Robot.from_urdf`); the kernels below do not call pytorch-kinematics: they
run one fused product per joint over the whole batch, with the fixed parts precomputed.

Kernel layout: internally the batch is the LAST dimension (rotations (3, 3, B), positions (3, B)),
so every per-joint step is one small GEMM against a constant and a few contiguous multiply-adds;
the public methods take and return batch-first tensors of any leading shape.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import NamedTuple

import torch
from torch import Tensor

from ..rotations import check_quaternion, matrix_to_quaternion, quaternion_to_matrix, rotation_vector
from ._urdf import SerialArmData, read_serial_arm

__all__ = ["Robot", "IKResult"]


class IKResult(NamedTuple):
    """Result of :meth:`Robot.ik`; every field has the batch shape ``...`` of the target.

    q: (..., dof) joint angles [rad] (the last iterate where not converged).
    converged: (...) bool, position and rotation error within tolerance.
    iterations: (...) int64, number of updates applied to that item.
    pos_error: (...) flange position error |p_target - p| [m] at ``q``.
    rot_error: (...) rotation angle between target and flange orientation [rad] at ``q``.
    """

    q: Tensor
    converged: Tensor
    iterations: Tensor
    pos_error: Tensor
    rot_error: Tensor


class _Kernel(NamedTuple):
    """Constants of the fused kernel for one (dtype, device)."""

    all_z: bool  # every joint axis is +z: the RotZ-specialised path
    first: Tensor  # (3, C, 1) fixed block of joint 0 (the base rotation is the identity)
    blocks_t: Tensor  # (dof, C, 3) transposed fixed blocks, M_j = blocks_t[j] @ R_{j-1}
    flange_t: Tensor | None  # (4, 3) transposed [R_f | t_f], None for an identity flange


@dataclass(frozen=True, eq=False)
class Robot:
    """Serial revolute arm (see the module docstring for the joint convention).

    Fields (``dof`` joints; every tensor shares one dtype and device):
        name: robot name.
        joint_rotations: (dof, 3, 3) fixed rotation before joint j.
        joint_translations: (dof, 3) fixed translation before joint j [m].
        joint_axes: (dof, 3) unit joint axis in joint j's own frame.
        flange: (4, 4) flange pose in the last joint frame.
        masses: (dof,) link masses [kg]; link j moves with joint j.
        coms: (dof, 3) centre of mass in link j's frame [m].
        inertias: (dof, 3, 3) inertia about the centre of mass, link j's axes [kg m^2].
        gravity: (3,) gravity in the base frame [m/s^2].
        joint_limits: (2, dof) lower row, upper row [rad].
        velocity_limits: (dof,) maximum joint speeds [rad/s].
        joint_names: names of the joints, in order.
    """

    name: str
    joint_rotations: Tensor
    joint_translations: Tensor
    joint_axes: Tensor
    flange: Tensor
    masses: Tensor
    coms: Tensor
    inertias: Tensor
    gravity: Tensor
    joint_limits: Tensor
    velocity_limits: Tensor
    joint_names: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        n = self.joint_axes.shape[0] if self.joint_axes.ndim == 2 else -1
        expected = {
            "joint_rotations": (n, 3, 3),
            "joint_translations": (n, 3),
            "joint_axes": (n, 3),
            "flange": (4, 4),
            "masses": (n,),
            "coms": (n, 3),
            "inertias": (n, 3, 3),
            "gravity": (3,),
            "joint_limits": (2, n),
            "velocity_limits": (n,),
        }
        for field, shape in expected.items():
            value = getattr(self, field)
            if not isinstance(value, Tensor) or tuple(value.shape) != shape or n < 1:
                got = tuple(value.shape) if isinstance(value, Tensor) else type(value).__name__
                raise ValueError(f"Robot.{field} must be a tensor of shape {shape}; got {got}")
            if value.dtype != self.joint_axes.dtype or value.device != self.joint_axes.device:
                raise ValueError(
                    f"Robot.{field} must share joint_axes' dtype and device ({self.joint_axes.dtype}, "
                    f"{self.joint_axes.device}); got ({value.dtype}, {value.device})"
                )
        if self.joint_names and len(self.joint_names) != n:
            raise ValueError(f"Robot.joint_names must have {n} names; got {len(self.joint_names)}")

    # ------------------------------------------------------------------ construction, properties

    @classmethod
    def from_urdf(
        cls,
        urdf: str | Path,
        *,
        end_link: str | None = None,
        root_link: str | None = None,
        gravity: tuple[float, float, float] = (0.0, 0.0, -9.81),
        name: str | None = None,
        dtype: torch.dtype = torch.float64,
        device: torch.device | str = "cpu",
    ) -> Robot:
        """Build a Robot from a URDF of a serial chain of revolute (or continuous) joints.

        The chain from ``root_link`` to ``end_link`` is found by pytorch-kinematics
        (``pk.build_serial_chain_from_urdf``); fixed joints on it are folded into the next joint's
        fixed transform (or the flange), and the inertials of links hung on fixed joints are merged
        into the moving link that carries them. See ``_urdf.read_serial_arm``.

        Args:
            urdf: a path to a URDF file, or URDF text (starting with ``<``).
            end_link: the flange link; default the unique leaf link.
            root_link: the base link; default the URDF root.
            gravity: (3,) [m/s^2] in the base frame (a URDF does not carry it).
            name: the robot's name; default the URDF's.
            dtype, device: of every tensor of the model.
        """
        data: SerialArmData = read_serial_arm(urdf, end_link=end_link, root_link=root_link)

        def t(x) -> Tensor:
            return torch.as_tensor(x, dtype=torch.float64).to(device=device, dtype=dtype)

        return cls(
            name=name or data.name,
            joint_rotations=t(data.rotations),
            joint_translations=t(data.translations),
            joint_axes=t(data.axes),
            flange=t(data.flange),
            masses=t(data.masses),
            coms=t(data.coms),
            inertias=t(data.inertias),
            gravity=t(gravity),
            joint_limits=t(data.limits),
            velocity_limits=t(data.velocity_limits),
            joint_names=tuple(data.joint_names),
        )

    @property
    def dof(self) -> int:
        """Number of joints."""
        return self.joint_axes.shape[0]

    @property
    def dtype(self) -> torch.dtype:
        return self.joint_axes.dtype

    @property
    def device(self) -> torch.device:
        return self.joint_axes.device

    def to(self, device: torch.device | str | None = None, dtype: torch.dtype | None = None) -> Robot:
        """A copy with every tensor field on ``device`` and (floating fields) of ``dtype``."""
        changes = {}
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if isinstance(value, Tensor):
                changes[f.name] = value.to(device=device, dtype=dtype if value.is_floating_point() else None)
        return dataclasses.replace(self, **changes)

    # ------------------------------------------------------------------ public kinematics

    def fk(self, q: Tensor, *, check: bool = True) -> Tensor:
        """Flange pose in the base frame.

        Args:
            q: (..., dof) joint angles [rad]; float32 or float64, any device.
            check: validate ``q`` (shape, finite); ``False`` skips it for hot loops.
        Returns:
            (..., 4, 4) homogeneous transforms, dtype and device of ``q``.
        """
        q2, batch = self._flatten(q, check)
        rot, pos, _, _ = self._chain(q2, frames=False)
        return _pose(rot, pos).reshape(*batch, 4, 4)

    def joint_origins(self, q: Tensor, *, check: bool = True) -> Tensor:
        """Base origin, then the origin of joint frame 1..dof (for link segments and drawing).

        The flange origin is ``fk(q)[..., :3, 3]`` (for the KR15 it is the origin of frame 6).

        Args:
            q: (..., dof) [rad].
        Returns:
            (..., dof + 1, 3) [m] in the base frame.
        """
        q2, batch = self._flatten(q, check)
        _, _, _, origins = self._chain(q2, frames=True)  # (dof, 3, B)
        base = origins.new_zeros(1, 3, origins.shape[-1])
        out = torch.cat((base, origins), 0).permute(2, 0, 1)  # (B, dof + 1, 3)
        return out.reshape(*batch, self.dof + 1, 3)

    def jacobian(self, q: Tensor, *, check: bool = True) -> Tensor:
        """Geometric Jacobian at the flange origin, base frame, rows [v; omega].

        Args:
            q: (..., dof) [rad].
        Returns:
            (..., 6, dof): d(flange velocity [m/s]; angular velocity [rad/s]) / d(qd [rad/s]).
        """
        return self.fk_jacobian(q, check=check)[1]

    def fk_jacobian(self, q: Tensor, *, check: bool = True) -> tuple[Tensor, Tensor]:
        """Flange pose and Jacobian from one pass: ((..., 4, 4), (..., 6, dof))."""
        q2, batch = self._flatten(q, check)
        rot, pos, axes, origins = self._chain(q2, frames=True)
        jac = _jacobian_t(pos, axes, origins).permute(2, 1, 0)  # (B, 6, dof)
        return _pose(rot, pos).reshape(*batch, 4, 4), jac.reshape(*batch, 6, self.dof)

    # ------------------------------------------------------------------ dynamics (dynamics.py)

    def rnea(self, q: Tensor, qd: Tensor, qdd: Tensor, *, gravity: bool = True) -> Tensor:
        """Inverse dynamics (recursive Newton-Euler), see :func:`nurbs_env.robots.dynamics.rnea`.

        Args:
            q, qd, qdd: (..., dof) [rad], [rad/s], [rad/s^2].
        Returns:
            (..., dof) joint torques [N m], gravity included unless ``gravity=False``.
        """
        from .dynamics import rnea

        return rnea(self, q, qd, qdd, gravity=gravity)

    def gravity_torques(self, q: Tensor) -> Tensor:
        """Torques [N m] that hold the arm still at ``q`` (..., dof): ``rnea(q, 0, 0)``."""
        from .dynamics import rnea

        zero = torch.zeros_like(torch.as_tensor(q))
        return rnea(self, q, zero, zero, gravity=True)

    # ------------------------------------------------------------------ inverse kinematics

    def ik(
        self,
        target: Tensor,
        q0: Tensor,
        *,
        max_iterations: int = 100,
        pos_tol: float = 1e-5,
        rot_tol: float = 1e-4,
        damping: float = 1e-3,
        max_step: float = 0.5,
        check: bool = True,
    ) -> IKResult:
        """Iterative damped-least-squares IK (the paper's pseudo-inverse Jacobian, damped), batched.

        Each iteration, for the items not yet converged::

            e  = [p_target - p; log(R_target R^T)]                    (6,) [m; rad], base frame
            dq = J^T (J J^T + (damping^2 + |e|^2) I)^-1 e             (Levenberg-Marquardt damping)
            dq *= min(1, max_step / max|dq|),  q += dq

        The damping floor ``damping`` keeps the step finite at singular Jacobians (e.g. theta_5 = 0);
        the ``|e|^2`` term (Sugihara 2011) damps long steps far from the solution and vanishes at
        it, so convergence stays fast. An item stops (is frozen) once its position error <=
        ``pos_tol`` and rotation error <= ``rot_tol``; the loop ends when all have stopped or after
        ``max_iterations`` updates. Joint limits are not enforced. An unreachable target gives
        ``converged=False`` with the last iterate, never an exception or NaN.

        Args:
            target: (..., 7) flange position [m] and unit quaternion (w, x, y, z), base frame.
            q0: (..., dof) start [rad], same leading shape as ``target``.
            max_iterations: most updates per item (>= 0).
            pos_tol: position tolerance [m].
            rot_tol: rotation tolerance [rad].
            damping: damping floor lambda [-] (mixed m / rad units of e); 1e-3 by default.
            max_step: largest joint change per update [rad].
            check: validate the inputs (shapes, finite values, unit quaternion).
        Returns:
            IKResult (see its docstring), tensors of the batch shape ``...``.
        """
        if check:
            target = _as_float(target, "target", self)
            if target.ndim < 1 or target.shape[-1] != 7:
                raise ValueError(
                    f"target must have shape (..., 7) (xyz [m], quaternion w, x, y, z); got shape {tuple(target.shape)}"
                )
            if not bool(torch.isfinite(target).all()):
                raise ValueError("target must be finite; got non-finite values")
            check_quaternion(target[..., 3:], "target[..., 3:] (quaternion)", unit_tol=1e-3)
            q0 = self._check_q(q0, "q0")
            if q0.shape[:-1] != target.shape[:-1]:
                raise ValueError(
                    f"q0 (..., {self.dof}) and target (..., 7) must have the same leading shape; got "
                    f"{tuple(q0.shape)} and {tuple(target.shape)}"
                )
            if q0.dtype != target.dtype or q0.device != target.device:
                raise ValueError(
                    f"q0 and target must share dtype and device; got {q0.dtype}/{q0.device} and "
                    f"{target.dtype}/{target.device}"
                )
            if int(max_iterations) != max_iterations or max_iterations < 0:
                raise ValueError(f"max_iterations must be an integer >= 0; got {max_iterations}")
            for nm, v in (("pos_tol", pos_tol), ("rot_tol", rot_tol), ("damping", damping), ("max_step", max_step)):
                if not (math.isfinite(v) and v > 0):
                    raise ValueError(f"{nm} must be a finite number > 0; got {v}")
        return _solve_ik(self, target, q0, int(max_iterations), pos_tol, rot_tol, damping, max_step)

    # ------------------------------------------------------------------ internals

    def _check_q(self, q: Tensor, name: str = "q") -> Tensor:
        q = _as_float(q, name, self)
        if q.ndim < 1 or q.shape[-1] != self.dof:
            raise ValueError(f"{name} must have shape (..., {self.dof}) [rad]; got shape {tuple(q.shape)}")
        if not bool(torch.isfinite(q).all()):
            bad = int((~torch.isfinite(q)).sum())
            raise ValueError(f"{name} must be finite; got {bad} non-finite value(s)")
        return q

    def _flatten(self, q: Tensor, check: bool) -> tuple[Tensor, tuple[int, ...]]:
        if check:
            q = self._check_q(q)
        batch = tuple(q.shape[:-1])
        return q.reshape(-1, self.dof), batch

    @cached_property
    def _kernels(self) -> dict:
        return {}

    def _kernel(self, dtype: torch.dtype, device: torch.device) -> _Kernel:
        """Precomputed fixed blocks, cached per (dtype, device) (they depend on the model only)."""
        key = (dtype, device)
        kernel = self._kernels.get(key)
        if kernel is None:
            kernel = self._kernels[key] = self._build_kernel(dtype, device)
        return kernel

    def _build_kernel(self, dtype: torch.dtype, device: torch.device) -> _Kernel:
        rot = self.joint_rotations.double().cpu()  # (dof, 3, 3)
        trans = self.joint_translations.double().cpu()  # (dof, 3)
        axes = self.joint_axes.double().cpu()  # (dof, 3)
        axes = axes / axes.norm(dim=-1, keepdim=True)
        z = torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64)
        all_z = bool(torch.equal(axes, z.expand_as(axes)))
        if all_z:
            # columns [Rf | t]: M = R_{j-1} Rf gives x, y (rotated by q_j) and the joint axis z
            blocks = torch.cat((rot, trans.unsqueeze(-1)), -1)  # (dof, 3, 4)
        else:
            # Rodrigues: Rot(a, q) = cos q I + sin q [a]x + (1 - cos q) a a^T; columns
            # [Rf | Rf [a]x | Rf a a^T | t | Rf a]
            zero = torch.zeros_like(axes[:, 0])
            ax, ay, az = axes.unbind(-1)
            skew = torch.stack((zero, -az, ay, az, zero, -ax, -ay, ax, zero), -1).reshape(-1, 3, 3)
            outer = axes.unsqueeze(-1) * axes.unsqueeze(-2)  # (dof, 3, 3)
            blocks = torch.cat(
                (rot, rot @ skew, rot @ outer, trans.unsqueeze(-1), (rot @ axes.unsqueeze(-1))), -1
            )  # (dof, 3, 11)
        flange = self.flange.double().cpu()
        flange_t = None
        if not torch.equal(flange, torch.eye(4, dtype=torch.float64)):
            flange_t = flange[:3, :4].t().contiguous().to(device=device, dtype=dtype)  # (4, 3)
        return _Kernel(
            all_z=all_z,
            first=blocks[0].unsqueeze(-1).to(device=device, dtype=dtype),
            blocks_t=blocks.transpose(1, 2).contiguous().to(device=device, dtype=dtype),
            flange_t=flange_t,
        )

    def _chain(self, q2: Tensor, *, frames: bool) -> tuple[Tensor, Tensor, Tensor | None, Tensor | None]:
        """The fused forward pass, batch last.

        Args:
            q2: (B, dof) joint angles.
            frames: also return every joint's world axis and origin (for Jacobians / origins).
        Returns:
            rot (3, 3, B) and pos (3, B) of the flange; axes (dof, 3, B) and origins (dof, 3, B) of
            joint frames 1..dof (None unless ``frames``).
        """
        k = self._kernel(q2.dtype, q2.device)
        n, b = self.dof, q2.shape[0]
        qt = q2.t().contiguous()  # (dof, B)
        cos, sin = torch.cos(qt), torch.sin(qt)  # (dof, B)
        if k.all_z:
            cs_x = torch.stack((cos, -sin), 1)  # (dof, 2, B): new x, y from old x
            cs_y = torch.stack((sin, cos), 1)  # (dof, 2, B): new x, y from old y
        axes, origins = [], []
        rot = pos = None
        for j in range(n):
            m = k.first if j == 0 else torch.matmul(k.blocks_t[j], rot)  # (3, C, B) = R_{j-1} @ blocks
            if k.all_z:
                pos = m[:, 3] if j == 0 else pos + m[:, 3]  # (3, B)
                xy = torch.addcmul(m[:, 0:1] * cs_x[j], m[:, 1:2], cs_y[j])  # (3, 2, B)
                axis = m[:, 2:3].expand(3, 1, b)  # (3, 1, B)
                rot = torch.cat((xy, axis), 1)  # (3, 3, B)
                axis = axis[:, 0]
            else:
                pos = m[:, 9] if j == 0 else pos + m[:, 9]
                c, s = cos[j], sin[j]  # (B,)
                rot = m[:, 0:3] * c + m[:, 3:6] * s + m[:, 6:9] * (1.0 - c)  # (3, 3, B)
                axis = m[:, 10].expand(3, b)
            if frames:
                axes.append(axis)
                origins.append(pos.expand(3, b))
        pos = pos.expand(3, b)
        if k.flange_t is not None:
            m = torch.matmul(k.flange_t, rot)  # (3, 4, B)
            rot, pos = m[:, 0:3], pos + m[:, 3]
        if not frames:
            return rot, pos, None, None
        return rot, pos, torch.stack(axes), torch.stack(origins)


def _as_float(x, name: str, robot: Robot) -> Tensor:
    if not isinstance(x, Tensor):
        try:
            x = torch.as_tensor(x, dtype=robot.dtype, device=robot.device)
        except (TypeError, ValueError, RuntimeError) as err:
            raise ValueError(f"{name} must be a tensor or array of numbers; got {type(x).__name__}") from err
    if not x.is_floating_point():
        x = x.to(robot.dtype)
    return x


def _pose(rot: Tensor, pos: Tensor) -> Tensor:
    """(3, 3, B), (3, B) -> (B, 4, 4) homogeneous transforms."""
    out = rot.new_zeros(rot.shape[-1], 4, 4)
    out[:, :3, :3] = rot.permute(2, 0, 1)
    out[:, :3, 3] = pos.t()
    out[:, 3, 3] = 1.0
    return out


def _jacobian_t(pos: Tensor, axes: Tensor, origins: Tensor) -> Tensor:
    """Transposed geometric Jacobian (dof, 6, B): rows [z_j x (p - o_j); z_j]."""
    lin = torch.linalg.cross(axes, pos.unsqueeze(0) - origins, dim=1)  # (dof, 3, B)
    return torch.cat((lin, axes), 1)  # (dof, 6, B)


def _dls_step(jac_t: Tensor, err: Tensor, mu: Tensor) -> Tensor:
    """dq = J^T (J J^T + mu I)^-1 e, batch last, by an unrolled Cholesky of the 6x6 system.

    Args:
        jac_t: (dof, 6, B) transposed Jacobians.
        err: (6, B) task-space errors.
        mu: (B,) > 0 damping.
    Returns:
        (dof, B) joint steps. Pivots are clamped to a tiny positive number: never NaN.
    """
    m = jac_t.shape[1]
    a = (jac_t.unsqueeze(2) * jac_t.unsqueeze(1)).sum(0)  # (6, 6, B) = J J^T
    a = a + torch.eye(m, dtype=a.dtype, device=a.device).unsqueeze(-1) * mu
    # right-looking Cholesky a = L L^T; cols[j] = L[j:, j]. Exact pivots are >= mu, so clamping
    # them at mu changes nothing but round-off and rules out a zero or negative pivot.
    diag, cols = [], []  # diag[j] = L[j, j] (B,), cols[j] = L[j+1:, j] (m-j-1, B)
    for j in range(m):
        d = a[0, 0].clamp_min(mu).sqrt()  # (B,)
        col = a[1:, 0] / d  # (m - j - 1, B)
        diag.append(d)
        cols.append(col)
        if j + 1 < m:
            a = a[1:, 1:] - col.unsqueeze(1) * col.unsqueeze(0)  # (m-j-1, m-j-1, B)
    y = []
    rhs = err  # (6, B)
    for j in range(m):  # forward: L y = e
        y.append(rhs[0] / diag[j])
        rhs = rhs[1:] - cols[j] * y[j]
    x = [err[0]] * m
    for j in reversed(range(m)):  # backward: L^T x = y
        acc = y[j]
        if j + 1 < m:
            acc = acc - (cols[j] * torch.stack(x[j + 1 :])).sum(0)
        x[j] = acc / diag[j]
    sol = torch.stack(x)  # (6, B)
    return (jac_t * sol.unsqueeze(0)).sum(1)  # (dof, B)


def _solve_ik(
    robot: Robot,
    target: Tensor,
    q0: Tensor,
    max_iterations: int,
    pos_tol: float,
    rot_tol: float,
    damping: float,
    max_step: float,
) -> IKResult:
    batch = tuple(q0.shape[:-1])
    n = robot.dof
    q = q0.reshape(-1, n).clone()  # (B, dof)
    b = q.shape[0]
    tgt = target.reshape(-1, 7)
    p_t = tgt[:, :3].t().contiguous()  # (3, B)
    r_t = quaternion_to_matrix(tgt[:, 3:]).permute(1, 2, 0).contiguous()  # (3, 3, B)
    converged = torch.zeros(b, dtype=torch.bool, device=q.device)
    iterations = torch.zeros(b, dtype=torch.int64, device=q.device)
    pos_error = q.new_zeros(b)
    rot_error = q.new_zeros(b)
    idx = torch.arange(b, device=q.device)
    lam2 = damping * damping
    for it in range(max_iterations + 1):
        qa = q.index_select(0, idx)  # (A, dof)
        rot, pos, axes, origins = robot._chain(qa, frames=True)
        e_pos = p_t.index_select(1, idx) - pos  # (3, A)
        rt = r_t.index_select(2, idx)  # (3, 3, A)
        r_err = (rt.unsqueeze(1) * rot.unsqueeze(0)).sum(2)  # (3, 3, A) = R_t R^T
        e_rot = rotation_vector(matrix_to_quaternion(r_err.permute(2, 0, 1))).t()  # (3, A)
        pe = torch.linalg.vector_norm(e_pos, dim=0)  # (A,)
        re = torch.linalg.vector_norm(e_rot, dim=0)  # (A,)
        done = (pe <= pos_tol) & (re <= rot_tol)  # (A,)
        pos_error[idx] = pe
        rot_error[idx] = re
        converged[idx] = done
        if it == max_iterations:
            break
        keep = ~done
        if not bool(keep.any()):
            break
        if not bool(keep.all()):
            idx, axes, origins, pos = idx[keep], axes[..., keep], origins[..., keep], pos[:, keep]
            e_pos, e_rot = e_pos[:, keep], e_rot[:, keep]
        err = torch.cat((e_pos, e_rot), 0)  # (6, A)
        mu = lam2 + (err * err).sum(0)  # (A,)
        dq = _dls_step(_jacobian_t(pos, axes, origins), err, mu)  # (dof, A)
        scale = (max_step / dq.abs().amax(0).clamp_min(1e-300)).clamp(max=1.0)  # (A,)
        q.index_add_(0, idx, (dq * scale).t())
        iterations.index_add_(0, idx, torch.ones_like(idx))
    return IKResult(
        q=q.reshape(*batch, n),
        converged=converged.reshape(batch),
        iterations=iterations.reshape(batch),
        pos_error=pos_error.reshape(batch),
        rot_error=rot_error.reshape(batch),
    )
