"""Batched inverse dynamics of a serial revolute arm: the recursive Newton-Euler algorithm (RNEA).

Conventions (those of :class:`nurbs_env.robots.Robot`, see its fields): joint j is reached from frame
j-1 by ``T_{j-1,j}(q_j) = [joint_rotations[j], joint_translations[j]; 0 1] @ Rot(joint_axes[j], q_j)``;
link j moves with frame j and has mass ``masses[j]``, centre of mass ``coms[j]`` and inertia
``inertias[j]`` about that centre, both in frame j. Gravity ``model.gravity`` is in the base frame and
enters as a base acceleration ``-g`` (Luh, Walker and Paul's trick), so ``gravity=False`` gives the
pure inertial torques.

The recursion, written in link frames (Craig, *Introduction to Robotics*, eqs. 6.45-6.53), with
``R_j = R_{j-1,j}`` and ``p_j`` the origin of frame j in frame j-1, axis ``z_j``:

    forward  w_j   = R_j^T w_{j-1} + qd_j z_j
             wd_j  = R_j^T wd_{j-1} + (R_j^T w_{j-1}) x qd_j z_j + qdd_j z_j
             vd_j  = R_j^T (vd_{j-1} + wd_{j-1} x p_j + w_{j-1} x (w_{j-1} x p_j)),   vd_{-1} = -g
             F_j   = m_j (vd_j + wd_j x c_j + w_j x (w_j x c_j)),   N_j = I_j wd_j + w_j x (I_j w_j)
    backward f_j   = R_{j+1} f_{j+1} + F_j
             n_j   = N_j + R_{j+1} n_{j+1} + c_j x F_j + p_{j+1} x (R_{j+1} f_{j+1}),   tau_j = n_j . z_j

How it is made fast. Every 3-vector is kept as three separate (n,) tensors, and the model's numbers
are Python floats, so each component of each equation is one small sum of products. A symbolic pass
(``_symbolic.Program``) writes those sums once per model: it folds the constants, drops every term
whose coefficient is exactly 0 (the KR15's fixed rotations are signed permutations once the
cos(pi/2) round-off is snapped to 0, its inertias diagonal, its link-1 mass 0), carries scale
factors instead of multiplying by them, and emits one ``mul`` / ``add`` / ``addcmul`` (in place
where it can) per remaining term. The result is compiled into a straight-line Python function
(about 250 torch calls for the KR15) and cached per model content, so a call costs one pass of that
function over the batch (on the CPU in chunks of :data:`CPU_CHUNK` configurations, see there).
Joints about any unit axis are handled by re-expressing each link in a frame whose z axis is the
joint axis (:func:`_z_aligned`; exact for axes along +-x, +-y, +-z) before the code is written.

Reading the generated code. ``python -m nurbs_env.robots.dynamics --source`` prints the KR15's
kernel (``--gravity`` the gravity-only one); the source is registered with :mod:`linecache`, so a
traceback or a debugger inside the kernel shows the generated line. :func:`reference_rnea` is the
same recursion written plainly, a loop over joints on (..., 3) vectors and (..., 3, 3) matrices; the
tests hold the generated kernel to it and both to pinocchio.

Threads: the kernel's ops run in the calling thread (each touches one chunk row, below torch's
parallel grain); only cos q and sin q of the whole batch use torch's (MKL's) threads. On a machine
whose cores are already busy, such parallel regions can stall for milliseconds when torch runs more
than one thread; processes that share cores should call ``torch.set_num_threads(1)``.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from typing import Any

import torch
from torch import Tensor

from ._symbolic import Program, Value, Vec, centripetal, cross, gyroscopic, matvec, plus, rot_z, rot_z_t, scaled

__all__ = ["rnea", "gravity_torques", "reference_rnea"]

#: Entries of the fixed rotations and translations smaller than this are taken as exact zeros:
#: they are the round-off of cos(+-pi/2) (6e-17) in a model built from angles.
SNAP = 1e-14
#: Batch chunk on the CPU: every (chunk,) float64 temporary (125 KiB) stays below glibc's default
#: mmap threshold (128 KiB: no fresh pages per op) and torch's intra-op grain (32768 elements: the
#: kernel's ops run in the calling thread, no hand-off), and a chunk's live set stays in L2/L3.
CPU_CHUNK = 16000

# ---------------------------------------------------------------------------------------------- API


def rnea(model: Any, q: Tensor, qd: Tensor, qdd: Tensor, gravity: bool = True) -> Tensor:
    """Joint torques of a serial revolute arm by the recursive Newton-Euler algorithm.

    Args:
        model: any object with the Robot fields ``joint_rotations`` (dof, 3, 3), ``joint_translations``
            (dof, 3) [m], ``joint_axes`` (dof, 3) unit, ``masses`` (dof,) [kg], ``coms`` (dof, 3) [m],
            ``inertias`` (dof, 3, 3) [kg m^2] about the centre of mass, ``gravity`` (3,) [m/s^2]
            (see the module docstring); its dtype and device do not matter.
        q: (..., dof) joint angles [rad], float32 or float64, any leading shape.
        qd: (..., dof) joint speeds [rad/s], same shape, dtype and device as ``q``.
        qdd: (..., dof) joint accelerations [rad/s^2], same shape, dtype and device as ``q``.
        gravity: include ``model.gravity``; ``False`` gives the inertial torques only.
    Returns:
        (..., dof) joint torques [N m] (torques about the joint axes), dtype and device of ``q``.
    Raises:
        ValueError: a model field of the wrong shape or not finite, a joint axis not of unit length,
            ``q``/``qd``/``qdd`` not a float32/float64 tensor of shape (..., dof), of different
            shapes, dtypes or devices (nothing is broadcast), or not finite.
    """
    dof = _check_model(model)
    _check_joints(dof, q=q, qd=qd, qdd=qdd)
    return _rnea_unchecked(model, q, qd, qdd, gravity)


def gravity_torques(model: Any, q: Tensor) -> Tensor:
    """Torques [N m] that hold the arm still at ``q``: ``rnea(model, q, 0, 0)``, computed directly.

    Args:
        model: as for :func:`rnea`.
        q: (..., dof) joint angles [rad], float32 or float64.
    Returns:
        (..., dof) joint torques [N m], dtype and device of ``q``.
    """
    dof = _check_model(model)
    _check_joints(dof, q=q)
    return _gravity_unchecked(model, q)


def reference_rnea(model: Any, q: Tensor, qd: Tensor, qdd: Tensor, gravity: bool = True) -> Tensor:
    """:func:`rnea` written plainly: the recursion of the module docstring as a loop over joints.

    Slower than the generated kernel (3x3 matrix products instead of the nonzero terms alone) and
    meant to be read and to check it. Same arguments, checks and result as :func:`rnea`.
    """
    dof = _check_model(model)
    _check_joints(dof, q=q, qd=qd, qdd=qdd)
    like = dict(dtype=q.dtype, device=q.device)
    A, P, axes, m, C, I = (getattr(model, f).to(**like) for f in  # noqa: E741
                           ("joint_rotations", "joint_translations", "joint_axes", "masses", "coms", "inertias"))
    g = model.gravity.to(**like) if gravity else torch.zeros(3, **like)

    def mv(M: Tensor, v: Tensor) -> Tensor:  # (..., 3, 3) @ (..., 3)
        return (M @ v[..., None])[..., 0]

    eye = torch.eye(3, **like)
    R, z = [], []  # R_j = R_{j-1,j}(q_j) (..., 3, 3); z_j the joint axis in frame j (3,)
    for j in range(dof):
        k, o = axes[j], axes.new_zeros(())
        K = torch.stack([torch.stack([o, -k[2], k[1]]), torch.stack([k[2], o, -k[0]]),
                         torch.stack([-k[1], k[0], o])])  # the cross-product matrix of k
        s, c = torch.sin(q[..., j])[..., None, None], torch.cos(q[..., j])[..., None, None]
        R.append(A[j] @ (eye + s * K + (1 - c) * (K @ K)))  # A_j Rot(k, q_j) (Rodrigues)
        z.append(k)

    w = torch.zeros(*q.shape[:-1], 3, **like)  # frame j-1: angular velocity, acceleration, linear acceleration
    wd = torch.zeros_like(w)
    vd = (-g).expand_as(w)  # gravity as a base acceleration
    F, N = [], []
    for j in range(dof):
        Rt = R[j].transpose(-1, -2)
        qd_z, qdd_z = qd[..., j, None] * z[j], qdd[..., j, None] * z[j]
        vd = mv(Rt, vd + torch.cross(wd, P[j].expand_as(wd), dim=-1)
                + torch.cross(w, torch.cross(w, P[j].expand_as(w), dim=-1), dim=-1))
        w_in = mv(Rt, w)
        wd = mv(Rt, wd) + torch.cross(w_in, qd_z, dim=-1) + qdd_z
        w = w_in + qd_z
        c = C[j].expand_as(w)
        F.append(m[j] * (vd + torch.cross(wd, c, dim=-1) + torch.cross(w, torch.cross(w, c, dim=-1), dim=-1)))
        N.append(mv(I[j], wd) + torch.cross(w, mv(I[j], w), dim=-1))

    tau = []
    f = n = torch.zeros_like(w)
    for j in range(dof - 1, -1, -1):
        if j + 1 < dof:
            f_child, n_child = mv(R[j + 1], f), mv(R[j + 1], n)  # R_{j+1} f_{j+1}, R_{j+1} n_{j+1}
            p_child = P[j + 1].expand_as(f_child)
        else:
            f_child = n_child = p_child = torch.zeros_like(w)
        f = f_child + F[j]
        n = N[j] + n_child + torch.cross(C[j].expand_as(F[j]), F[j], dim=-1) + torch.cross(p_child, f_child, dim=-1)
        tau.append((n * z[j]).sum(-1))
    return torch.stack(tau[::-1], -1)


def _rnea_unchecked(model: Any, q: Tensor, qd: Tensor, qdd: Tensor, gravity: bool = True) -> Tensor:
    """:func:`rnea` without input checks: the hot loop's entry (same arguments, same result)."""
    kernel = _kernel(_constants(model, gravity), True)
    return _run(kernel, q, (qd, qdd))


def _gravity_unchecked(model: Any, q: Tensor) -> Tensor:
    """:func:`gravity_torques` without input checks."""
    kernel = _kernel(_constants(model, True), False)
    return _run(kernel, q, ())


# ------------------------------------------------------------------------------------ batch driver


def _run(kernel: Any, q: Tensor, rates: Sequence[Tensor]) -> Tensor:
    """Flatten the batch, run ``kernel`` over it (in chunks on the CPU), restore the batch shape.

    cos q and sin q are taken once for the whole batch, joint-major (dof, n) so that each joint's row
    is contiguous; ``rates`` (qd, qdd, or none) are passed as (n, dof) slices.
    """
    dof = q.shape[-1]
    batch = q.shape[:-1]
    q_t = q.reshape(-1, dof).t()  # (dof, n), a strided view
    if q.requires_grad and torch.is_grad_enabled():  # out= does not record gradients
        q_t = q_t.contiguous()
        cos, sin = torch.cos(q_t), torch.sin(q_t)  # (dof, n)
    else:  # one pass each, straight into joint-major rows
        cos = torch.empty_like(q_t, memory_format=torch.contiguous_format)  # (dof, n)
        sin = torch.empty_like(cos)
        torch.cos(q_t, out=cos)
        torch.sin(q_t, out=sin)
    flat = [x.reshape(-1, dof) for x in rates]  # each (n, dof)
    n = q_t.shape[1]
    if q.device.type != "cpu" or n <= CPU_CHUNK:
        tau = kernel(cos, sin, *flat)  # (n, dof)
    else:
        tau = torch.empty((n, dof), dtype=q.dtype, device=q.device)
        for start in range(0, n, CPU_CHUNK):
            stop = min(start + CPU_CHUNK, n)
            tau[start:stop] = kernel(cos[:, start:stop], sin[:, start:stop], *(x[start:stop] for x in flat))
    return tau.reshape(*batch, dof)


# ------------------------------------------------------------------------------- model constants


def _constants(model: Any, gravity: bool) -> tuple:
    """The model's numbers as nested tuples of floats (hashable), z-aligned and snapped.

    Returns (A, P, m, C, I, g): per joint the fixed rotation (3x3), translation, mass, centre of mass,
    inertia about it (3x3), all re-expressed so that every joint turns about its own z axis, and the
    base acceleration due to gravity ``g`` (zeros when ``gravity`` is False).
    """
    floats = lambda t: t.detach().to(torch.float64).tolist()  # noqa: E731 - Python floats
    fields = (model.joint_rotations, model.joint_translations, model.joint_axes, model.coms, model.inertias)
    A, P, axes, C, I = (floats(t) for t in fields)  # noqa: E741
    m = floats(model.masses)
    g = floats(model.gravity) if gravity else [0.0, 0.0, 0.0]
    A, P, C, I = _z_aligned(A, P, axes, C, I)  # noqa: E741
    snap = lambda x: 0.0 if abs(x) < SNAP else x  # noqa: E731
    A = tuple(tuple(tuple(snap(x) for x in row) for row in a) for a in A)
    P = tuple(tuple(snap(x) for x in p) for p in P)
    C = tuple(tuple(c) for c in C)
    I = tuple(tuple(tuple(row) for row in i) for i in I)  # noqa: E741
    return A, P, tuple(m), C, I, tuple(g)


def _z_aligned(A: list, P: list, axes: list, C: list, I: list) -> tuple:  # noqa: E741
    """(A', P', C', I'): every link re-expressed in a frame whose z axis is its joint axis.

    With B_j a rotation taking z to axis k_j, Rot(k_j, q) = B_j Rz(q) B_j^T, so frame j' = frame j
    rotated by B_j gives the same chain with axes z: A'_j = B_{j-1}^T A_j B_j, p'_j = B_{j-1}^T p_j,
    c'_j = B_j^T c_j, I'_j = B_j^T I_j B_j; torques about z' equal torques about k_j. Exact (no
    round-off) for axes along +-x, +-y, +-z.
    """
    prev = None  # B_{j-1}^T, None for the identity
    out_a, out_p, out_c, out_i = [], [], [], []
    for a, p, k, c, inertia in zip(A, P, axes, C, I):
        b = _z_to(k)  # None when k is already z
        bt = None if b is None else _transpose(b)
        a2 = a if prev is None else _matmul(prev, a)
        out_a.append(a2 if b is None else _matmul(a2, b))
        out_p.append(p if prev is None else _matvec(prev, p))
        out_c.append(c if bt is None else _matvec(bt, c))
        out_i.append(inertia if b is None else _matmul(_matmul(bt, inertia), b))
        prev = bt
    return out_a, out_p, out_c, out_i


def _z_to(k: Sequence[float]) -> list | None:
    """A rotation matrix whose third column is the unit vector along ``k`` (None if k = z)."""
    norm = math.sqrt(sum(x * x for x in k))
    k = [x / norm for x in k]
    if k == [0.0, 0.0, 1.0]:
        return None
    helper = [1.0, 0.0, 0.0] if abs(k[0]) < 0.9 else [0.0, 1.0, 0.0]
    x = _cross3(helper, k)
    nx = math.sqrt(sum(v * v for v in x))
    x = [v / nx for v in x]
    y = _cross3(k, x)
    return [[x[i], y[i], k[i]] for i in range(3)]


def _cross3(a: Sequence[float], b: Sequence[float]) -> list:
    return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]


def _transpose(a: Sequence[Sequence[float]]) -> list:
    return [[a[j][i] for j in range(3)] for i in range(3)]


def _matmul(a: Sequence[Sequence[float]], b: Sequence[Sequence[float]]) -> list:
    return [[sum(a[i][k] * b[k][j] for k in range(3)) for j in range(3)] for i in range(3)]


def _matvec(a: Sequence[Sequence[float]], v: Sequence[float]) -> list:
    return [sum(a[i][k] * v[k] for k in range(3)) for i in range(3)]


# ---------------------------------------------------------------------------------- the kernel


@functools.lru_cache(maxsize=64)
def _kernel(constants: tuple, moving: bool) -> Any:
    """Compiled RNEA of one model: ``f(cos_q, sin_q, qd, qdd)`` (or ``f(cos_q, sin_q)`` with
    qd = qdd = 0 when not ``moving``), cos_q and sin_q (dof, n), qd and qdd (n, dof), returning (n, dof)
    torques. The source is in ``f.source``."""
    A, P, m, C, I, g = constants  # noqa: E741
    dof = len(A)
    prog = Program()
    cos = [(1.0, f"c{j}") for j in range(dof)]  # cos q_j, sin q_j: computed in the prologue
    sin = [(1.0, f"s{j}") for j in range(dof)]
    speed = [(1.0, f"qd{j}") if moving else 0.0 for j in range(dof)]
    accel = [(1.0, f"qdd{j}") if moving else 0.0 for j in range(dof)]
    mc = [[mass * x for x in c] for mass, c in zip(m, C)]  # first moments m_j c_j [kg m]

    zero: Vec = (0.0, 0.0, 0.0)
    w: Vec = zero  # angular velocity of frame j-1, in frame j-1 [rad/s]
    wd: Vec = zero  # its angular acceleration [rad/s^2]
    vd: Vec = tuple(-x for x in g)  # linear acceleration of its origin, gravity included [m/s^2]
    W = {(i, k): 0.0 for i in range(3) for k in range(i, 3)}  # products w_i w_k
    forces, moments = [], []
    for j in range(dof):
        c, s, qd, qdd = cos[j], sin[j], speed[j], accel[j]
        a = prog.vec(plus(scaled(vd), cross(wd, P[j]), centripetal(W, P[j])))  # origin j's acceleration, frame j-1
        uw, uwd, ua = (prog.vec(matvec(A[j], x, transpose=True)) for x in (w, wd, a))
        w0, w1 = prog.sop([(1.0, c, uw[0]), (1.0, s, uw[1])]), prog.sop([(1.0, c, uw[1]), (-1.0, s, uw[0])])
        w = (w0, w1, prog.sop([(1.0, uw[2], None), (1.0, qd, None)]))
        wd = (prog.sop([(1.0, c, uwd[0]), (1.0, s, uwd[1]), (1.0, w1, qd)]),  # + (R^T w) x qd z
              prog.sop([(1.0, c, uwd[1]), (-1.0, s, uwd[0]), (-1.0, w0, qd)]),
              prog.sop([(1.0, uwd[2], None), (1.0, qdd, None)]))
        vd = rot_z_t(prog, c, s, ua)
        W = {(i, k): prog.sop([(1.0, w[i], w[k])]) for i in range(3) for k in range(i, 3)}
        forces.append(prog.vec(plus(scaled(vd, m[j]), cross(wd, mc[j]), centripetal(W, mc[j]))))  # F_j [N]
        moments.append(prog.vec(plus(matvec(I[j], wd), gyroscopic(I[j], W))))  # N_j about the COM [N m]

    taus: list[Value] = [0.0] * dof
    f = n = None
    for j in range(dof - 1, -1, -1):
        F, N = forces[j], moments[j]
        if f is None:
            n = prog.vec(plus(scaled(N), cross(C[j], F)))
            f = F
        else:
            c, s = cos[j + 1], sin[j + 1]
            fr = prog.vec(matvec(A[j + 1], rot_z(prog, c, s, f)))  # R_{j+1} f_{j+1}
            nr = matvec(A[j + 1], rot_z(prog, c, s, n))  # R_{j+1} n_{j+1}
            n = prog.vec(plus(scaled(N), nr, cross(C[j], F), cross(P[j + 1], fr)))
            f = prog.vec(plus(scaled(F), scaled(fr)))
        taus[j] = n[2]

    inputs = ("c", "s", "qd", "qdd") if moving else ("c", "s")
    names = lambda x: ", ".join(f"{x}{j}" for j in range(dof))  # noqa: E731
    prologue = [f"{names(x)}, = {x}.unbind(0)" for x in ("c", "s")]  # (dof, n) -> rows
    prologue += [f"{names(x)}, = {x}.unbind(-1)" for x in inputs[2:]]  # (n, dof) -> columns
    name = "rnea_kernel" if moving else "gravity_kernel"
    return prog.compile(name, inputs, prologue, taus)


# ---------------------------------------------------------------------------------- validation


_MODEL_FIELDS = {
    "joint_rotations": (3, 3),
    "joint_translations": (3,),
    "joint_axes": (3,),
    "masses": (),
    "coms": (3,),
    "inertias": (3, 3),
}


def _check_model(model: Any) -> int:
    """Check the model's fields (shapes, finiteness, unit axes); return dof."""
    axes = getattr(model, "joint_axes", None)
    if not isinstance(axes, Tensor) or axes.ndim != 2 or axes.shape[0] < 1:
        got = tuple(axes.shape) if isinstance(axes, Tensor) else type(axes).__name__
        raise ValueError(f"model.joint_axes must be a tensor of shape (dof, 3) with dof >= 1; got {got}")
    dof = axes.shape[0]
    for field, tail in (*_MODEL_FIELDS.items(), ("gravity", None)):
        value = getattr(model, field, None)
        shape = (3,) if tail is None else (dof, *tail)
        if not isinstance(value, Tensor) or tuple(value.shape) != shape:
            got = tuple(value.shape) if isinstance(value, Tensor) else type(value).__name__
            raise ValueError(f"model.{field} must be a tensor of shape {shape}; got {got}")
        if not bool(torch.isfinite(value).all()):
            raise ValueError(f"model.{field} must be finite; got non-finite values")
    norms = torch.linalg.vector_norm(axes.double(), dim=-1)
    if not bool(((norms - 1.0).abs() < 1e-6).all()):
        raise ValueError(f"model.joint_axes must be unit vectors; got norms {norms.tolist()}")
    return dof


def _check_joints(dof: int, **arrays: Any) -> None:
    """Each named array must be a floating tensor (..., dof), finite, of one shape, dtype and device."""
    first_name, first = None, None
    for name, x in arrays.items():
        if not isinstance(x, Tensor) or x.dtype not in (torch.float32, torch.float64):
            got = f"dtype {x.dtype}" if isinstance(x, Tensor) else type(x).__name__
            raise ValueError(f"{name} must be a float32 or float64 tensor of shape (..., {dof}); got {got}")
        if x.ndim < 1 or x.shape[-1] != dof:
            raise ValueError(f"{name} must have shape (..., {dof}); got {tuple(x.shape)}")
        if first is None:
            first_name, first = name, x
        elif x.shape != first.shape or x.dtype != first.dtype or x.device != first.device:
            raise ValueError(
                f"{name} must have the shape, dtype and device of {first_name} ({tuple(first.shape)}, "
                f"{first.dtype}, {first.device}); got ({tuple(x.shape)}, {x.dtype}, {x.device})"
            )
        # A finite sum means every entry is finite (a NaN or inf makes it NaN or inf); only an
        # overflowing sum of finite values needs the elementwise look.
        if not bool(torch.isfinite(x.sum())) and not bool(torch.isfinite(x).all()):
            raise ValueError(f"{name} must be finite; got {int((~torch.isfinite(x)).sum())} non-finite values")


# ---------------------------------------------------------------------------------- command line


def main(model: Any, argv: Sequence[str] | None = None) -> None:
    """``python -m nurbs_env.robots.dynamics --source [--gravity]``: print the generated kernel of
    ``model`` (the KR15 from the command line)."""
    import argparse

    parser = argparse.ArgumentParser(prog="python -m nurbs_env.robots.dynamics",
                                     description="Print the generated RNEA kernel of the KR15.")
    parser.add_argument("--source", action="store_true", required=True, help="print the kernel's Python source")
    parser.add_argument("--gravity", action="store_true", help="the gravity-only kernel (qd = qdd = 0)")
    args = parser.parse_args(argv)
    print(_kernel(_constants(model, True), not args.gravity).source, end="")


if __name__ == "__main__":
    from nurbs_env.robots import kr15  # run as a script only: the KR15 is built on top of this module

    main(kr15())
