"""Batched inverse dynamics of a serial revolute arm: the recursive Newton-Euler algorithm (RNEA).

Conventions (those of :class:`nurbs_env.robots.Robot`, see ROBOT_API): joint j is reached from frame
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
(:class:`_Program`) writes those sums once per model: it folds the constants, drops every term whose
coefficient is exactly 0 (the KR15's fixed rotations are signed permutations once the cos(pi/2)
round-off is snapped to 0, its inertias diagonal, its link-1 mass 0), carries scale factors instead
of multiplying by them, and emits one ``mul`` / ``add`` / ``addcmul`` (in place where it can) per
remaining term. The result is compiled into a straight-line Python function (about 250 torch calls
for the KR15) and cached per model content, so a call costs one pass of that function over the
batch, cut on the CPU into chunks that stay in cache and below torch's threading threshold.
Joints about any unit axis are handled by re-expressing each link in a frame whose z axis is the
joint axis (:func:`_z_aligned`), exactly, before the code is written.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from typing import Any, Union

import torch
from torch import Tensor

__all__ = ["rnea", "gravity_torques"]

#: Entries of the fixed rotations and translations smaller than this are taken as exact zeros:
#: they are the round-off of cos(+-pi/2) (6e-17) in a model built from angles.
SNAP = 1e-14
#: Batch chunk on the CPU: every (chunk,) float64 temporary (128 KiB) stays below glibc's mmap
#: threshold and torch's intra-op grain (32768), so no call pays page faults or a thread hand-off.
CPU_CHUNK = 16384

# A scalar value of the symbolic program: a Python float (a constant), or (k, name) meaning the
# tensor variable `name` times the float k. A vector is a tuple of three values.
Value = Union[float, tuple[float, str]]
Vec = tuple[Value, Value, Value]
# A term of a sum: (coef, x, y) means coef * x * y, or coef * x when y is None.
Term = tuple[float, Value, Union[Value, None]]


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
        ValueError: a model field of the wrong shape or not finite, ``q``/``qd``/``qdd`` not a
            floating tensor of shape (..., dof), of different shapes, dtypes or devices, or not finite.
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


def _rnea_unchecked(model: Any, q: Tensor, qd: Tensor, qdd: Tensor, gravity: bool = True) -> Tensor:
    """:func:`rnea` without input checks: the hot loop's entry (same arguments, same result)."""
    kernel = _kernel(_constants(model, gravity), True)
    return _run(kernel, q, (q, qd, qdd))


def _gravity_unchecked(model: Any, q: Tensor) -> Tensor:
    """:func:`gravity_torques` without input checks."""
    kernel = _kernel(_constants(model, True), False)
    return _run(kernel, q, (q,))


# ------------------------------------------------------------------------------------ batch driver


def _run(kernel: Any, q: Tensor, inputs: Sequence[Tensor]) -> Tensor:
    """Flatten the batch, run ``kernel`` over it (in chunks on the CPU), restore the batch shape."""
    dof = q.shape[-1]
    batch = q.shape[:-1]
    flat = [x.reshape(-1, dof) for x in inputs]  # each (n, dof)
    n = flat[0].shape[0]
    if q.device.type != "cpu" or n <= CPU_CHUNK:
        tau = kernel(*flat)  # (n, dof)
    else:
        tau = torch.empty((n, dof), dtype=q.dtype, device=q.device)
        for start in range(0, n, CPU_CHUNK):
            stop = min(start + CPU_CHUNK, n)
            tau[start:stop] = kernel(*(x[start:stop] for x in flat))
    return tau.reshape(*batch, dof)


# ------------------------------------------------------------------------------- model constants


def _constants(model: Any, gravity: bool) -> tuple:
    """The model's numbers as nested tuples of floats (hashable), z-aligned and snapped.

    Returns (A, P, m, C, I, g): per joint the fixed rotation (3x3), translation, mass, centre of mass,
    inertia about it (3x3), all re-expressed so that every joint turns about its own z axis, and the
    base acceleration due to gravity ``g`` (zeros when ``gravity`` is False).
    """
    values = [
        model.joint_rotations.detach().tolist(),
        model.joint_translations.detach().tolist(),
        model.joint_axes.detach().tolist(),
        model.masses.detach().tolist(),
        model.coms.detach().tolist(),
        model.inertias.detach().tolist(),
    ]
    g = model.gravity.detach().tolist() if gravity else [0.0, 0.0, 0.0]
    A, P, axes, m, C, I = _z_aligned(*values)
    snap = lambda x: 0.0 if abs(x) < SNAP else x  # noqa: E731
    A = tuple(tuple(tuple(snap(x) for x in row) for row in a) for a in A)
    P = tuple(tuple(snap(x) for x in p) for p in P)
    C = tuple(tuple(c) for c in C)
    I = tuple(tuple(tuple(row) for row in i) for i in I)  # noqa: E741
    return A, P, tuple(m), C, I, tuple(float(x) for x in g)


def _z_aligned(A: list, P: list, axes: list, m: list, C: list, I: list) -> tuple:  # noqa: E741
    """Re-express every link in a frame whose z axis is its joint axis (exact for axes along +-z, x, y).

    With B_j a rotation taking z to axis k_j, Rot(k_j, q) = B_j Rz(q) B_j^T, so frame j' = frame j
    rotated by B_j gives the same chain with axes z: A'_j = B_{j-1}^T A_j B_j, p'_j = B_{j-1}^T p_j,
    c'_j = B_j^T c_j, I'_j = B_j^T I_j B_j; torques about z' equal torques about k_j.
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
    return out_a, out_p, axes, m, out_c, out_i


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


# ------------------------------------------------------------------------ the symbolic program


class _Program:
    """Straight-line code for sums of products of scalar tensors, with constant folding.

    ``ops`` holds (target, kind, args, scalar) in order; see :meth:`source` for what each kind is.
    """

    def __init__(self) -> None:
        self.ops: list[tuple[str, str, tuple[str, ...], float]] = []
        self._count = 0

    def _new(self) -> str:
        self._count += 1
        return f"t{self._count}"

    def call(self, kind: str, arg: str) -> Value:
        """``kind(arg)`` for an elementwise torch function ``kind`` (cos, sin) of a variable."""
        target = self._new()
        self.ops.append((target, kind, (arg,), 1.0))
        return (1.0, target)

    def sop(self, terms: Sequence[Term], const: float = 0.0) -> Value:
        """The value of ``const + sum(coef * x * y)``: a float if no tensor is left, else (k, name).

        Emits no op for a single scaled variable, otherwise one op per tensor term (the first
        product costs a ``mul``, each further term an in-place ``add_``/``addcmul_``).
        """
        linear: dict[str, float] = {}  # like terms merged, in first-seen order
        products: dict[tuple[str, str], float] = {}
        for coef, x, y in terms:
            names = []
            for factor in (x, y):
                if factor is None:
                    continue
                if type(factor) is float:
                    coef *= factor
                else:
                    coef *= factor[0]
                    names.append(factor[1])
            if coef == 0.0:
                continue
            if not names:
                const += coef
            elif len(names) == 1:
                linear[names[0]] = linear.get(names[0], 0.0) + coef
            else:
                pair = (min(names), max(names))
                products[pair] = products.get(pair, 0.0) + coef
        lin = [(c, x) for x, c in linear.items() if c != 0.0]
        prod = [(c, x, y) for (x, y), c in products.items() if c != 0.0]
        if not lin and not prod:
            return const
        if lin:
            scale, acc = lin.pop(0)
            if not lin and not prod and const == 0.0:
                return (scale, acc)
            owned = False
        else:
            scale, x, y = prod.pop(0)
            acc = self._new()
            self.ops.append((acc, "mul", (x, y), 1.0))
            owned = True
        for coef, x in lin:
            acc, owned = self._accumulate(acc, owned, "add", (x,), coef / scale)
        for coef, x, y in prod:
            acc, owned = self._accumulate(acc, owned, "addcmul", (x, y), coef / scale)
        if const != 0.0:
            acc, owned = self._accumulate(acc, owned, "adds", (), const / scale)
        return (scale, acc)

    def _accumulate(self, acc: str, owned: bool, kind: str, args: tuple, scalar: float) -> tuple:
        if owned:
            self.ops.append((acc, "i" + kind, args, scalar))
            return acc, True
        target = self._new()
        self.ops.append((target, kind, (acc, *args), scalar))
        return target, True

    def vec(self, terms: Sequence[Sequence[Term]]) -> Vec:
        """Three :meth:`sop` values from three term lists."""
        return tuple(self.sop(t) for t in terms)  # type: ignore[return-value]

    def source(self, name: str, inputs: Sequence[str], prologue: Sequence[str], outputs: Sequence[Value]) -> str:
        """Python source of ``def name(*inputs)`` returning ``torch.stack(outputs, -1)``.

        Dead ops are dropped first; each temporary is deleted after its last use so that the
        working set stays small.
        """
        outs = []
        for value in outputs:
            if type(value) is float:
                outs.append(f"torch.full_like({inputs[0]}0, {value!r})")
            elif value[0] == 1.0:
                outs.append(value[1])
            else:
                outs.append(f"{value[1]} * {value[0]!r}")
        live_out = {v[1] for v in outputs if type(v) is not float}
        ops = _drop_dead(self.ops, live_out)
        last: dict[str, int] = {}
        for i, (target, _, args, _) in enumerate(ops):
            for var in (target, *args):
                last[var] = i
        lines = list(prologue)
        for i, (target, kind, args, scalar) in enumerate(ops):
            lines.append(_render(target, kind, args, scalar))
            dead = sorted(v for v, k in last.items() if k == i and v not in live_out)
            if dead:
                lines.append("del " + ", ".join(dead))
        body = "\n    ".join(lines)
        return f"def {name}({', '.join(inputs)}):\n    {body}\n    return torch.stack(({', '.join(outs)},), -1)\n"


def _drop_dead(ops: list, live_out: set) -> list:
    """Remove every op whose target is never read by another op or returned (to a fixed point)."""
    while True:
        read = set(live_out)
        for target, _, args, _ in ops:
            read.update(a for a in args if a != target)
        kept = [op for op in ops if op[0] in read]
        if len(kept) == len(ops):
            return ops
        ops = kept


def _render(target: str, kind: str, args: tuple, scalar: float) -> str:
    s = repr(scalar)
    if kind in ("cos", "sin"):
        return f"{target} = torch.{kind}({args[0]})"
    if kind == "mul":
        return f"{target} = torch.mul({args[0]}, {args[1]})"
    if kind == "add":
        return f"{target} = torch.add({args[0]}, {args[1]}, alpha={s})"
    if kind == "addcmul":
        return f"{target} = torch.addcmul({args[0]}, {args[1]}, {args[2]}, value={s})"
    if kind == "adds":
        return f"{target} = torch.add({args[0]}, {s})"
    if kind == "iadd":
        return f"{target}.add_({args[0]}, alpha={s})"
    if kind == "iaddcmul":
        return f"{target}.addcmul_({args[0]}, {args[1]}, value={s})"
    if kind == "iadds":
        return f"{target}.add_({s})"
    raise AssertionError(kind)


# ------------------------------------------------------------------------ term builders (3-vectors)


def _v(v: Vec, coef: float = 1.0) -> list[list[Term]]:
    """coef * v."""
    return [[(coef, v[i], None)] for i in range(3)]


def _m(M: Sequence[Sequence[float]], v: Vec, transpose: bool = False) -> list[list[Term]]:
    """M v (or M^T v) for a constant 3x3 M."""
    if transpose:
        return [[(M[k][i], v[k], None) for k in range(3)] for i in range(3)]
    return [[(M[i][k], v[k], None) for k in range(3)] for i in range(3)]


def _x(a: Sequence[Value], b: Sequence[Value]) -> list[list[Term]]:
    """a x b."""
    return [[(1.0, a[1], b[2]), (-1.0, a[2], b[1])],
            [(1.0, a[2], b[0]), (-1.0, a[0], b[2])],
            [(1.0, a[0], b[1]), (-1.0, a[1], b[0])]]


def _wwx(W: dict, p: Sequence[float]) -> list[list[Term]]:
    """w x (w x p) = (w w^T - |w|^2 1) p for a constant p, in the products W[i, k] = w_i w_k (i <= k)."""
    out = []
    for i in range(3):
        terms: list[Term] = []
        for k in range(3):
            if k != i:
                terms.append((p[k], W[min(i, k), max(i, k)], None))
                terms.append((-p[i], W[k, k], None))
        out.append(terms)
    return out


_LEVI_CIVITA = {(0, 1, 2): 1.0, (1, 2, 0): 1.0, (2, 0, 1): 1.0, (0, 2, 1): -1.0, (2, 1, 0): -1.0, (1, 0, 2): -1.0}


def _wIw(I: Sequence[Sequence[float]], W: dict) -> list[list[Term]]:  # noqa: E741
    """w x (I w) = sum_{j,k,l} eps_ijk I_kl w_j w_l for a constant I, in the products W."""
    out = []
    for i in range(3):
        coefs: dict[tuple[int, int], float] = {}
        for (a, j, k), eps in _LEVI_CIVITA.items():
            if a == i:
                for l in range(3):  # noqa: E741
                    key = (min(j, l), max(j, l))
                    coefs[key] = coefs.get(key, 0.0) + eps * I[k][l]
        out.append([(c, W[key], None) for key, c in coefs.items()])
    return out


def _plus(*parts: list[list[Term]]) -> list[list[Term]]:
    """Sum of term lists, per component."""
    return [[t for part in parts for t in part[i]] for i in range(3)]


def _rz_t(prog: _Program, c: Value, s: Value, u: Vec) -> Vec:
    """Rz(q)^T u with c, s = cos q, sin q."""
    return (prog.sop([(1.0, c, u[0]), (1.0, s, u[1])]), prog.sop([(1.0, c, u[1]), (-1.0, s, u[0])]), u[2])


def _rz(prog: _Program, c: Value, s: Value, u: Vec) -> Vec:
    """Rz(q) u with c, s = cos q, sin q."""
    return (prog.sop([(1.0, c, u[0]), (-1.0, s, u[1])]), prog.sop([(1.0, s, u[0]), (1.0, c, u[1])]), u[2])


# ---------------------------------------------------------------------------------- the kernel


@functools.lru_cache(maxsize=64)
def _kernel(constants: tuple, moving: bool) -> Any:
    """Compiled RNEA of one model: ``f(q, qd, qdd)`` (or ``f(q)`` with qd = qdd = 0 when not
    ``moving``), each (n, dof), returning (n, dof) torques. The source is in ``f.source``."""
    A, P, m, C, I, g = constants  # noqa: E741
    dof = len(A)
    prog = _Program()
    cos = [prog.call("cos", f"q{j}") for j in range(dof)]
    sin = [prog.call("sin", f"q{j}") for j in range(dof)]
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
        a = prog.vec(_plus(_v(vd), _x(wd, P[j]), _wwx(W, P[j])))  # origin j's acceleration, frame j-1
        uw, uwd, ua = (prog.vec(_m(A[j], x, transpose=True)) for x in (w, wd, a))
        w0, w1 = prog.sop([(1.0, c, uw[0]), (1.0, s, uw[1])]), prog.sop([(1.0, c, uw[1]), (-1.0, s, uw[0])])
        w = (w0, w1, prog.sop([(1.0, uw[2], None), (1.0, qd, None)]))
        wd = (prog.sop([(1.0, c, uwd[0]), (1.0, s, uwd[1]), (1.0, w1, qd)]),  # + (R^T w) x qd z
              prog.sop([(1.0, c, uwd[1]), (-1.0, s, uwd[0]), (-1.0, w0, qd)]),
              prog.sop([(1.0, uwd[2], None), (1.0, qdd, None)]))
        vd = _rz_t(prog, c, s, ua)
        W = {(i, k): prog.sop([(1.0, w[i], w[k])]) for i in range(3) for k in range(i, 3)}
        forces.append(prog.vec(_plus(_v(vd, m[j]), _x(wd, mc[j]), _wwx(W, mc[j]))))  # F_j [N]
        moments.append(prog.vec(_plus(_m(I[j], wd), _wIw(I[j], W))))  # N_j about the COM [N m]

    taus: list[Value] = [0.0] * dof
    f = n = None
    for j in range(dof - 1, -1, -1):
        F, N = forces[j], moments[j]
        if f is None:
            n = prog.vec(_plus(_v(N), _x(C[j], F)))
            f = F
        else:
            c, s = cos[j + 1], sin[j + 1]
            fr = prog.vec(_m(A[j + 1], _rz(prog, c, s, f)))  # R_{j+1} f_{j+1}
            nr = _m(A[j + 1], _rz(prog, c, s, n))  # R_{j+1} n_{j+1}
            n = prog.vec(_plus(_v(N), nr, _x(C[j], F), _x(P[j + 1], fr)))
            f = prog.vec(_plus(_v(F), _v(fr)))
        taus[j] = n[2]

    inputs = ("q", "qd", "qdd") if moving else ("q",)
    prologue = [f"{', '.join(f'{x}{j}' for j in range(dof))}, = {x}.unbind(-1)" for x in inputs]
    name = "rnea_kernel" if moving else "gravity_kernel"
    source = prog.source(name, inputs, prologue, taus)
    namespace: dict[str, Any] = {"torch": torch}
    exec(compile(source, f"<{name}>", "exec"), namespace)  # noqa: S102 - code written above from floats
    kernel = namespace[name]
    kernel.source = source
    return kernel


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
        if not isinstance(x, Tensor) or not x.is_floating_point():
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
