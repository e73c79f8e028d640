"""Straight-line torch code for sums of products of scalar tensors, written once from constants.

A value is a Python float (a constant) or ``(k, name)``: the tensor variable ``name`` times the float
``k``. :meth:`Program.sop` turns ``const + sum(coef * x * y)`` into the fewest torch calls: constants
are folded, terms with a zero coefficient vanish, like terms merge, scale factors are carried in the
value instead of being multiplied out, and each remaining tensor term costs one ``mul`` (the first
product), ``add`` or ``addcmul`` (in place on a temporary the sum owns). :meth:`Program.compile`
drops dead code and ``exec``s the ops as one Python function whose source is registered with
:mod:`linecache` (tracebacks and debuggers show the generated line). The 3-vector helpers below return
per-component term lists for the rigid-body equations of :mod:`nurbs_env.robots.dynamics`.
"""

from __future__ import annotations

import hashlib
import linecache
from collections.abc import Sequence
from typing import Any, Union

import torch

# A scalar of the program: a Python float, or (k, name) meaning the tensor variable `name` times k.
Value = Union[float, tuple[float, str]]
Vec = tuple[Value, Value, Value]
# A term of a sum: (coef, x, y) means coef * x * y, or coef * x when y is None.
Term = tuple[float, Value, Union[Value, None]]
Terms3 = list[list[Term]]  # term lists of the three components of a vector


class Program:
    """Straight-line code for sums of products of scalar tensors, with constant folding.

    ``ops`` holds (target, kind, args, scalar) in order; :func:`_render` writes each kind as a line.
    """

    def __init__(self) -> None:
        self.ops: list[tuple[str, str, tuple[str, ...], float]] = []
        self._count = 0

    def _new(self) -> str:
        self._count += 1
        return f"t{self._count}"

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

    def compile(self, name: str, inputs: Sequence[str], prologue: Sequence[str], outputs: Sequence[Value]) -> Any:
        """Compile ``def name(*inputs)``: ``prologue`` lines, then the ops, then
        ``return torch.stack(outputs, -1)``. The function's source is in its ``source`` attribute
        and in :mod:`linecache` under its code's file name (``<generated NAME HASH>``).

        Dead ops are dropped first; each temporary is deleted after its last use so that the
        working set stays small. A float output becomes ``torch.full_like(<first input>0, value)``.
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
        source = f"def {name}({', '.join(inputs)}):\n    {body}\n    return torch.stack(({', '.join(outs)},), -1)\n"
        # one file name per source, kept in linecache: a traceback through the kernel shows its line
        filename = f"<generated {name} {hashlib.sha1(source.encode()).hexdigest()[:12]}>"
        linecache.cache[filename] = (len(source), None, source.splitlines(True), filename)
        namespace: dict[str, Any] = {"torch": torch}
        exec(compile(source, filename, "exec"), namespace)  # noqa: S102 - written above from names and floats
        function = namespace[name]
        function.source = source
        return function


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


def scaled(v: Vec, coef: float = 1.0) -> Terms3:
    """coef * v."""
    return [[(coef, v[i], None)] for i in range(3)]


def matvec(M: Sequence[Sequence[float]], v: Vec, transpose: bool = False) -> Terms3:
    """M v (or M^T v) for a constant 3x3 M."""
    if transpose:
        return [[(M[k][i], v[k], None) for k in range(3)] for i in range(3)]
    return [[(M[i][k], v[k], None) for k in range(3)] for i in range(3)]


def cross(a: Sequence[Value], b: Sequence[Value]) -> Terms3:
    """a x b."""
    return [[(1.0, a[1], b[2]), (-1.0, a[2], b[1])],
            [(1.0, a[2], b[0]), (-1.0, a[0], b[2])],
            [(1.0, a[0], b[1]), (-1.0, a[1], b[0])]]


def centripetal(W: dict, p: Sequence[float]) -> Terms3:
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


LEVI_CIVITA = {(0, 1, 2): 1.0, (1, 2, 0): 1.0, (2, 0, 1): 1.0, (0, 2, 1): -1.0, (2, 1, 0): -1.0, (1, 0, 2): -1.0}


def gyroscopic(I: Sequence[Sequence[float]], W: dict) -> Terms3:  # noqa: E741
    """w x (I w) = sum_{j,k,l} eps_ijk I_kl w_j w_l for a constant I, in the products W."""
    out = []
    for i in range(3):
        coefs: dict[tuple[int, int], float] = {}
        for (a, j, k), eps in LEVI_CIVITA.items():
            if a == i:
                for l in range(3):  # noqa: E741
                    key = (min(j, l), max(j, l))
                    coefs[key] = coefs.get(key, 0.0) + eps * I[k][l]
        out.append([(c, W[key], None) for key, c in coefs.items()])
    return out


def plus(*parts: Terms3) -> Terms3:
    """Sum of term lists, per component."""
    return [[t for part in parts for t in part[i]] for i in range(3)]


def rot_z_t(prog: Program, c: Value, s: Value, u: Vec) -> Vec:
    """Rz(q)^T u with c, s = cos q, sin q."""
    return (prog.sop([(1.0, c, u[0]), (1.0, s, u[1])]), prog.sop([(1.0, c, u[1]), (-1.0, s, u[0])]), u[2])


def rot_z(prog: Program, c: Value, s: Value, u: Vec) -> Vec:
    """Rz(q) u with c, s = cos q, sin q."""
    return (prog.sop([(1.0, c, u[0]), (-1.0, s, u[1])]), prog.sop([(1.0, s, u[0]), (1.0, c, u[1])]), u[2])
