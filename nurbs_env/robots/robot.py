"""A serial revolute arm as a frozen dataclass of tensors, with fused batched kinematics and IK.

Joint j (0-based) is reached from the previous joint frame (the base frame for j = 0) by a fixed
transform, then a rotation q_j about a unit axis of the joint's own frame::

    T_{j-1, j}(q_j) = [joint_rotations[j], joint_translations[j]; 0 1] @ Rot(joint_axes[j], q_j)

and the flange is the last joint frame composed with ``flange``. The model is read from a URDF through
pytorch-kinematics (:meth:`Robot.from_urdf`); the kernels below do not call pytorch-kinematics: they
run one fused product per joint over the whole batch, with the fixed parts precomputed.

Kernel layout (``_kinematics.py``): internally the batch is the LAST dimension and a frame is its
three axes and its origin, each (3, B); a joint step is a few contiguous multiply-adds with cos/sin
computed once per call and the fixed parts as precomputed coefficients. The public methods take and
return batch-first tensors of any leading shape; ``check=False`` skips the input validation for
hot loops. The IK solver is in ``_ik.py``, the URDF reader in ``_urdf.py``.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import torch
from torch import Tensor

from .. import fixed_order
from ..rotations import check_quaternion
from ._ik import IKResult, solve_ik
from ._kinematics import ChainKernel, build_kernel, chain, jacobian_t, pose
from ._urdf import SerialArmData, read_serial_arm

__all__ = ["Robot", "IKResult"]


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
        cols, pos, _, _ = self._chain(q2, False)
        return pose(cols, pos).reshape(*batch, 4, 4)

    def fk_fixed_order(self, q: Tensor) -> Tensor:
        """:meth:`fk` of a few configurations q (K, dof) [rad] -> (K, 4, 4), computed so that its bits are the
        same on every CPU: libm's cos and sin (:func:`nurbs_env.fixed_order.cos_sin`) and the 4 x 4 products
        summed in a fixed order. For the poses that set up a problem (its via points), not for batches.

        Raises:
            ValueError: a joint axis is not +z (the layout this product covers).
        """
        if not bool((self.joint_axes == self.joint_axes.new_tensor([0.0, 0.0, 1.0])).all()):
            raise ValueError(f"fk_fixed_order needs every joint axis to be +z; got {self.joint_axes.tolist()}")
        q = q.to(torch.float64)
        K = q.shape[0]
        cos, sin = fixed_order.cos_sin(q)  # (K, dof) each

        def frame(rot: Tensor, trans: Tensor) -> Tensor:  # (..., 3, 3), (..., 3) -> (..., 4, 4)
            T = torch.zeros(*rot.shape[:-2], 4, 4, dtype=torch.float64)
            T[..., :3, :3], T[..., :3, 3], T[..., 3, 3] = rot, trans, 1.0
            return T

        rot = self.joint_rotations.detach().to("cpu", torch.float64)
        trans = self.joint_translations.detach().to("cpu", torch.float64)
        T = torch.eye(4, dtype=torch.float64).expand(K, 4, 4)
        for j in range(self.dof):
            turn = torch.zeros(K, 4, 4, dtype=torch.float64)
            turn[:, 0, 0], turn[:, 0, 1], turn[:, 1, 0], turn[:, 1, 1] = cos[:, j], -sin[:, j], sin[:, j], cos[:, j]
            turn[:, 2, 2] = turn[:, 3, 3] = 1.0
            T = fixed_order.matmul(fixed_order.matmul(T, frame(rot[j], trans[j])), turn)
        T = fixed_order.matmul(T, self.flange.detach().to("cpu", torch.float64))
        return T.to(device=self.joint_rotations.device, dtype=self.joint_rotations.dtype)

    def joint_origins(self, q: Tensor, *, check: bool = True) -> Tensor:
        """Base origin, then the origin of joint frame 1..dof (for link segments and drawing).

        The flange origin is ``fk(q)[..., :3, 3]`` (for the KR15 it is the origin of frame 6).

        Args:
            q: (..., dof) [rad].
        Returns:
            (..., dof + 1, 3) [m] in the base frame.
        """
        q2, batch = self._flatten(q, check)
        _, pos, _, origins = self._chain(q2, True)  # dof x (3, B)
        out = torch.stack([torch.zeros_like(pos)] + origins, 0).permute(2, 0, 1)  # (B, dof + 1, 3)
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
        cols, pos, axes, origins = self._chain(q2, True)
        jac = jacobian_t(pos, axes, origins).permute(2, 1, 0)  # (B, 6, dof)
        return pose(cols, pos).reshape(*batch, 4, 4), jac.reshape(*batch, 6, self.dof)

    # ------------------------------------------------------------------ dynamics (dynamics.py)

    def rnea(self, q: Tensor, qd: Tensor, qdd: Tensor, *, gravity: bool = True, check: bool = True) -> Tensor:
        """Inverse dynamics (recursive Newton-Euler), see :func:`nurbs_env.robots.dynamics.rnea`.

        Args:
            q, qd, qdd: (..., dof) [rad], [rad/s], [rad/s^2].
            check: validate the inputs (shapes, dtypes, finite values); False for hot loops.
        Returns:
            (..., dof) joint torques [N m], gravity included unless ``gravity=False``.
        """
        from . import dynamics

        return (dynamics.rnea if check else dynamics._rnea_unchecked)(self, q, qd, qdd, gravity=gravity)

    def gravity_torques(self, q: Tensor) -> Tensor:
        """Torques [N m] that hold the arm still at ``q`` (..., dof): ``rnea(q, 0, 0)``."""
        from .dynamics import gravity_torques

        return gravity_torques(self, q)

    # ------------------------------------------------------------------ inverse kinematics

    def ik(
        self,
        target: Tensor,
        q0: Tensor,
        *,
        max_iterations: int = 100,
        pos_tol: float = 1e-5,
        rot_tol: float = 1e-4,
        damping: float = 1e-4,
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
            damping: damping floor lambda (units of e: m and rad). 1e-4: on 2,000 random KR15 poses
                from starts within 0.3 rad (1 rad) it converged 100 % (99.95 %), mean 3.8 (6.7)
                iterations, as 1e-5 did; 1e-2 fell to 99.5 % (99.0 %); the paper's via points
                (theta_5 = 0) converged for every floor tried (1e-5 .. 1e-2).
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
            if not _all_finite(target):
                bad = int((~torch.isfinite(target)).sum())
                raise ValueError(f"target must be finite; got {bad} non-finite value(s)")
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
        return solve_ik(self, target, q0, int(max_iterations), pos_tol, rot_tol, damping, max_step)

    # ------------------------------------------------------------------ internals

    def _check_q(self, q: Tensor, name: str = "q") -> Tensor:
        q = _as_float(q, name, self)
        if q.ndim < 1 or q.shape[-1] != self.dof:
            raise ValueError(f"{name} must have shape (..., {self.dof}) [rad]; got shape {tuple(q.shape)}")
        if not _all_finite(q):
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

    def _kernel(self, dtype: torch.dtype, device: torch.device) -> ChainKernel:
        """Precomputed fixed blocks, cached per (dtype, device) (they depend on the model only)."""
        key = (dtype, device)
        kernel = self._kernels.get(key)
        if kernel is None:
            kernel = self._kernels[key] = build_kernel(
                self.joint_rotations, self.joint_translations, self.joint_axes, self.flange, dtype, device
            )
        return kernel

    def _chain(self, q2: Tensor, frames: bool):
        """Fused forward pass of (B, dof) angles, batch last; see ``_kinematics.chain``."""
        return chain(self._kernel(q2.dtype, q2.device), q2, frames)


def _all_finite(x: Tensor) -> bool:
    """Exact, and cheap in the common case: one sum is finite unless some value is NaN or
    infinite (or huge finite values overflow it; then the elementwise check decides)."""
    if x.numel() == 0 or bool(torch.isfinite(x.sum())):
        return True
    return bool(torch.isfinite(x).all())


def _as_float(x, name: str, robot: Robot) -> Tensor:
    if not isinstance(x, Tensor):
        try:
            x = torch.as_tensor(x, dtype=robot.dtype, device=robot.device)
        except (TypeError, ValueError, RuntimeError) as err:
            raise ValueError(f"{name} must be a tensor or array of numbers; got {type(x).__name__}") from err
    if not x.is_floating_point():
        x = x.to(robot.dtype)
    return x
