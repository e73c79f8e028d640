"""Fused batched forward kinematics of a serial revolute arm (the kernels behind ``Robot``).

Layout: the batch is the LAST dimension. A frame is its three axes ``x, y, z`` (columns of its
rotation, each (3, B)) and its origin ``p`` (3, B), so every step is a contiguous multiply-add over
the batch and no 4x4 matrix is ever built per joint.

RotZ path (every joint axis is +z, e.g. any modified-DH arm). With the fixed rotation F of joint j
and c, s = cos q_j, sin q_j, the new axes are linear combinations of the old ones::

    x' = sum_l (c F[l,0] + s F[l,1]) col_l      y' = sum_l (-s F[l,0] + c F[l,1]) col_l
    z' = sum_l F[l,2] col_l                      p' = p + sum_l t[l] col_l

The coefficients of x', y' are formed for all joints at once from cos/sin (computed once); those of
z' and p' are Python floats, and terms whose coefficient is structurally zero (|.| <= 1e-14, e.g.
cos(pi/2)) are dropped when the kernel is built. Generic path (any axis): Rodrigues,
Rot(a, q) = c I + s [a]x + (1 - c) a a^T, with the fixed part and the three Rodrigues blocks applied
by one GEMM per joint.
"""

from __future__ import annotations

from typing import NamedTuple

import torch
from torch import Tensor

_ZERO = 1e-14  # coefficients at most this large are structural zeros (cos(pi/2) = 6e-17)

Terms = tuple[tuple[int, float], ...]  # (column index l, coefficient)
TrigTerms = tuple[tuple[int, int, float], ...]  # (column index l, 0: cos | 1: sin, coefficient)


class ChainKernel(NamedTuple):
    """Constants of one arm for one (dtype, device); built once by :func:`build_kernel`."""

    dof: int
    all_z: bool
    # RotZ path
    x_terms: tuple[TrigTerms, ...]  # per joint, x' = sum value * col_l * (cos | sin)
    y_terms: tuple[TrigTerms, ...]  # per joint, y' likewise
    first_xy: tuple[TrigTerms, TrigTerms]  # joint 0: rows of x', y' (base axes e_x, e_y, e_z)
    z_terms: tuple[Terms, ...]  # per joint, z' = sum F[l, 2] col_l
    t_terms: tuple[Terms, ...]  # per joint, p' - p = sum t[l] col_l
    first_z: Tensor  # (3, 1) z' of joint 0 (the base frame is the identity)
    first_p: Tensor  # (3, 1) p' of joint 0
    flange_terms: tuple[Terms, Terms, Terms, Terms] | None  # x, y, z, p of the flange; None: identity
    # generic path
    first: Tensor | None  # (11, 3, 1) blocks of joint 0 by columns
    blocks_t: Tensor | None  # (dof, 11, 3) transposed blocks [F | F[a]x | F a a^T | t | F a]
    flange_t: Tensor | None  # (4, 3) transposed [R_f | t_f]


def _terms(coefs) -> Terms:
    return tuple((l, float(c)) for l, c in enumerate(coefs) if abs(float(c)) > _ZERO)


def _trig_terms(cos_coefs, sin_coefs) -> TrigTerms:
    out = [(l, 0, float(c)) for l, c in enumerate(cos_coefs)] + [(l, 1, float(c)) for l, c in enumerate(sin_coefs)]
    return tuple(t for t in out if abs(t[2]) > _ZERO)


def build_kernel(
    rotations: Tensor, translations: Tensor, axes: Tensor, flange: Tensor, dtype: torch.dtype, device
) -> ChainKernel:
    """Precompute the fixed blocks of an arm (inputs: the Robot fields, any dtype / device)."""
    rot = rotations.detach().double().cpu()  # (dof, 3, 3)
    trans = translations.detach().double().cpu()  # (dof, 3)
    ax = axes.detach().double().cpu()
    ax = ax / ax.norm(dim=-1, keepdim=True)  # (dof, 3)
    fl = flange.detach().double().cpu()  # (4, 4)
    dof = rot.shape[0]
    all_z = bool(torch.equal(ax, torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64).expand_as(ax)))
    identity = bool(torch.equal(fl, torch.eye(4, dtype=torch.float64)))
    flange_terms = None
    if not identity:
        flange_terms = tuple(_terms(fl[:3, k]) for k in range(4))
    cast = dict(dtype=dtype, device=device)
    first = blocks_t = flange_t = None
    if not all_z:
        zero = torch.zeros_like(ax[:, 0])
        a0, a1, a2 = ax.unbind(-1)
        skew = torch.stack((zero, -a2, a1, a2, zero, -a0, -a1, a0, zero), -1).reshape(dof, 3, 3)
        outer = ax.unsqueeze(-1) * ax.unsqueeze(-2)  # (dof, 3, 3)
        blocks = torch.cat((rot, rot @ skew, rot @ outer, trans.unsqueeze(-1), rot @ ax.unsqueeze(-1)), -1)
        first = blocks[0].t().unsqueeze(-1).to(**cast)  # (11, 3, 1)
        blocks_t = blocks.transpose(1, 2).contiguous().to(**cast)  # (dof, 11, 3)
        if not identity:
            flange_t = fl[:3, :4].t().contiguous().to(**cast)  # (4, 3)
    return ChainKernel(
        dof=dof,
        all_z=all_z,
        # x' = c F[:, 0] + s F[:, 1] and y' = -s F[:, 0] + c F[:, 1] in the old columns
        x_terms=tuple(_trig_terms(rot[j, :, 0], rot[j, :, 1]) for j in range(dof)),
        y_terms=tuple(_trig_terms(rot[j, :, 1], -rot[j, :, 0]) for j in range(dof)),
        first_xy=(_trig_terms(rot[0, :, 0], rot[0, :, 1]), _trig_terms(rot[0, :, 1], -rot[0, :, 0])),
        z_terms=tuple(_terms(rot[j, :, 2]) for j in range(dof)),
        t_terms=tuple(_terms(trans[j]) for j in range(dof)),
        first_z=rot[0, :, 2:3].to(**cast),
        first_p=trans[0].unsqueeze(-1).to(**cast),
        flange_terms=flange_terms,
        first=first,
        blocks_t=blocks_t,
        flange_t=flange_t,
    )


def _combine(cols: tuple[Tensor, Tensor, Tensor], terms: Terms, like: Tensor) -> Tensor:
    """sum coef * cols[l] with Python-float coefficients; (3, B)."""
    if not terms:
        return torch.zeros_like(like)
    (l, c), rest = terms[0], terms[1:]
    out = cols[l] if c == 1.0 else (-cols[l] if c == -1.0 else cols[l] * c)
    for l, c in rest:
        out = torch.add(out, cols[l], alpha=c)
    return out


def _combine_trig(cols: tuple[Tensor, Tensor, Tensor], terms: TrigTerms, trig: tuple[Tensor, ...]) -> Tensor:
    """sum value * cols[l] * trig[t] over the terms; trig = (cos, sin, -cos, -sin), each (B,); (3, B)."""
    if not terms:
        return torch.zeros_like(cols[0])
    (l, t, v), rest = terms[0], terms[1:]
    if v == 1.0 or v == -1.0:
        out = cols[l] * trig[t if v == 1.0 else t + 2]
    else:
        out = cols[l] * (trig[t] * v)
    for l, t, v in rest:
        out = torch.addcmul(out, cols[l], trig[t], value=v)
    return out


def _rows_trig(terms: TrigTerms, trig: tuple[Tensor, ...]) -> Tensor:
    """(3, B) whose row l is the sum of value * trig[t] over the terms (l, t, value)."""
    rows: list[Tensor | None] = [None, None, None]
    for l, t, v in terms:
        term = trig[t] if v == 1.0 else (trig[t + 2] if v == -1.0 else trig[t] * v)
        rows[l] = term if rows[l] is None else rows[l] + term
    zero = torch.zeros_like(trig[0])
    return torch.stack([zero if r is None else r for r in rows])


def chain(
    k: ChainKernel, q2: Tensor, frames: bool
) -> tuple[tuple[Tensor, Tensor, Tensor], Tensor, list[Tensor], list[Tensor]]:
    """Forward pass over the joints.

    Args:
        k: the arm's kernel for q2's dtype and device.
        q2: (B, dof) joint angles [rad].
        frames: also collect each joint's axis and origin.
    Returns:
        (x, y, z) flange axes, each (3, B); flange origin (3, B); lists (empty unless ``frames``)
        of the dof joint axes and joint origins in the base frame, each (3, B).
    """
    if not k.all_z:
        return _chain_generic(k, q2, frames)
    b = q2.shape[0]
    qt = q2.t().contiguous()  # (dof, B)
    cos, sin = torch.cos(qt), torch.sin(qt)  # (dof, B)
    ncos, nsin = -cos, -sin
    # joint 0: the base axes are e_x, e_y, e_z, so row l of x' is c F[l, 0] + s F[l, 1], etc.
    trig = (cos[0], sin[0], ncos[0], nsin[0])
    x, y = (_rows_trig(terms, trig) for terms in k.first_xy)  # (3, B) each
    z = k.first_z.expand(3, b)
    p = k.first_p.expand(3, b)
    axes, origins = ([z], [p]) if frames else ([], [])
    for j in range(1, k.dof):
        cols = (x, y, z)
        p = p + _combine(cols, k.t_terms[j], p) if k.t_terms[j] else p
        trig = (cos[j], sin[j], ncos[j], nsin[j])  # (B,) each
        x = _combine_trig(cols, k.x_terms[j], trig)  # (3, B)
        y = _combine_trig(cols, k.y_terms[j], trig)  # (3, B)
        z = _combine(cols, k.z_terms[j], z)  # (3, B)
        if frames:
            axes.append(z)
            origins.append(p)
    if k.flange_terms is not None:
        cols = (x, y, z)
        p = p + _combine(cols, k.flange_terms[3], p)
        x, y, z = (_combine(cols, k.flange_terms[i], x) for i in range(3))
    return (x, y, z), p, axes, origins


def _chain_generic(
    k: ChainKernel, q2: Tensor, frames: bool
) -> tuple[tuple[Tensor, Tensor, Tensor], Tensor, list[Tensor], list[Tensor]]:
    """Any joint axes: one GEMM per joint on the columns ``rt`` (3 [axis], 3, B), then Rodrigues."""
    b = q2.shape[0]
    qt = q2.t().contiguous()  # (dof, B)
    cos, sin = torch.cos(qt), torch.sin(qt)  # (dof, B)
    axes, origins = [], []
    rt = p = None
    for j in range(k.dof):
        m = k.first if j == 0 else (k.blocks_t[j] @ rt.reshape(3, 3 * b)).view(11, 3, b)  # (11, 3, B)
        p = m[9].expand(3, b) if j == 0 else p + m[9]  # (3, B)
        c, s = cos[j], sin[j]  # (B,)
        rt = m[0:3] * c + m[3:6] * s + m[6:9] * (1.0 - c)  # (3, 3, B): columns of R_j
        if frames:
            axes.append(m[10].expand(3, b))
            origins.append(p)
    if k.flange_t is not None:
        m = (k.flange_t @ rt.reshape(3, 3 * b)).view(4, 3, b)  # (4, 3, B)
        rt, p = m[0:3], p + m[3]
    return tuple(rt.unbind(0)), p, axes, origins


def pose(cols: tuple[Tensor, Tensor, Tensor], p: Tensor) -> Tensor:
    """Axes (3 x (3, B)) and origin (3, B) -> (B, 4, 4) homogeneous transforms."""
    b = p.shape[-1]
    out = p.new_empty(b, 4, 4)
    out[:, :3, :] = torch.stack((*cols, p), 0).permute(2, 1, 0)  # (B, 3, 4)
    out[:, 3, :3] = 0.0
    out[:, 3, 3] = 1.0
    return out


def jacobian_t(p: Tensor, axes: list[Tensor], origins: list[Tensor]) -> Tensor:
    """Transposed geometric Jacobian (dof, 6, B), rows [z_j x (p - o_j); z_j].

    Without autograd the rows are written into one buffer (no stacking of per-joint tensors);
    with autograd the same values come from differentiable stacks.
    """
    n, b = len(axes), p.shape[-1]
    if torch.is_grad_enabled() and (p.requires_grad or any(a.requires_grad for a in axes)):
        z = torch.stack(axes)  # (dof, 3, B)
        d = p.unsqueeze(0) - torch.stack(origins)  # (dof, 3, B)
        z0, z1, z2 = z.unbind(1)  # each (dof, B)
        d0, d1, d2 = d.unbind(1)
        lin = (z1 * d2 - z2 * d1, z2 * d0 - z0 * d2, z0 * d1 - z1 * d0)
        return torch.stack((*lin, z0, z1, z2), 1)  # (dof, 6, B)
    out = p.new_empty(n, 6, b)
    d = p.new_empty(n, 3, b)
    for j in range(n):
        out[j, 3:].copy_(axes[j])
        torch.sub(p, origins[j], out=d[j])  # (3, B) lever arm p - o_j
    z0, z1, z2 = out[:, 3], out[:, 4], out[:, 5]  # each (dof, B)
    d0, d1, d2 = d[:, 0], d[:, 1], d[:, 2]
    for row, (a, b_, c, e) in enumerate(((z1, d2, z2, d1), (z2, d0, z0, d2), (z0, d1, z1, d0))):
        torch.mul(a, b_, out=out[:, row])
        out[:, row].addcmul_(c, e, value=-1.0)
    return out
