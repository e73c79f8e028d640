"""nurbs_env.collision against an independent projection-based reference, dense sampling and hand cases."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from nurbs_env.collision import (
    DEFAULT_ITERATIONS,
    arm_clearance,
    as_cylinders,
    capsule_clearance,
    moving_links,
    point_cylinder_distance,
    segment_cylinder_distance,
)

F64 = torch.float64
CYL = torch.tensor([[0.1, -0.2, 0.15, -0.3, 0.4], [1.0, 0.5, 0.05, 0.0, 0.1], [-0.4, 0.3, 0.3, 0.2, 0.25]], dtype=F64)


def reference_sdf(p: np.ndarray, cyl: np.ndarray) -> np.ndarray:
    """Signed distance by projection: (..., 3), (M, 5) -> (..., M). Outside: distance to the clamped point;
    inside: minus the distance to the nearest face."""
    x0, y0, r, zlo, zhi = (cyl[:, i] for i in range(5))
    dx, dy, z = p[..., 0:1] - x0, p[..., 1:2] - y0, p[..., 2:3]
    rho = np.sqrt(dx**2 + dy**2)
    inside = (rho <= r) & (z >= zlo) & (z <= zhi)
    scale = np.minimum(1.0, r / np.maximum(rho, 1e-300))
    cx, cy, cz = dx * scale, dy * scale, np.clip(z, zlo, zhi)
    outside = np.sqrt((dx - cx) ** 2 + (dy - cy) ** 2 + (z - cz) ** 2)
    depth = np.minimum(np.minimum(r - rho, z - zlo), zhi - z)
    return np.where(inside, -depth, outside)


def reference_segment(a: np.ndarray, b: np.ndarray, cyl: np.ndarray, n: int = 401, steps: int = 100) -> np.ndarray:
    """min over the segment: dense sampling, then golden section in the bracket around the best sample.
    a, b: (S, 3) -> (S, M)."""
    t = np.linspace(0.0, 1.0, n)
    p = a[:, None, :] + t[None, :, None] * (b - a)[:, None, :]  # (S, n, 3)
    vals = reference_sdf(p, cyl)  # (S, n, M)
    j = vals.argmin(axis=1)  # (S, M)
    lo, hi = t[np.maximum(j - 1, 0)], t[np.minimum(j + 1, n - 1)]
    g = (math.sqrt(5.0) - 1.0) / 2.0
    m_idx = np.arange(cyl.shape[0])

    def f(tt):  # (S, M) -> (S, M)
        pts = a[:, None, :] + tt[..., None] * (b - a)[:, None, :]  # (S, M, 3)
        return reference_sdf(pts, cyl)[..., m_idx, m_idx]  # (S, M)

    for _ in range(steps):
        x1, x2 = hi - g * (hi - lo), lo + g * (hi - lo)
        left = f(x1) <= f(x2)
        hi, lo = np.where(left, x2, hi), np.where(left, lo, x1)
    return np.minimum(vals.min(axis=1), f(0.5 * (lo + hi)))


def random_segments(rng: np.random.Generator, n: int) -> tuple[torch.Tensor, torch.Tensor]:
    box = ([-0.9, -0.8, -0.6], [1.2, 0.9, 0.7])
    return torch.tensor(rng.uniform(*box, (n, 3))), torch.tensor(rng.uniform(*box, (n, 3)))


# ---------------------------------------------------------------- points


@pytest.mark.parametrize(
    ("p", "expected"),
    [
        ((0.0, 0.0, 0.5), -0.1),  # on the axis, mid-height: depth = min(r, half height) = r
        ((0.05, 0.0, 0.5), -0.05),  # inside, nearer the side
        ((0.0, 0.0, 0.95), -0.05),  # inside, nearer the top
        ((0.0, 0.0, 1.3), 0.3),  # above the top cap
        ((0.0, 0.0, -0.2), 0.2),  # below the bottom cap
        ((0.4, 0.0, 0.5), 0.3),  # beside
        ((0.0, -0.4, 0.5), 0.3),  # beside, other direction
        ((0.13, 0.0, 1.04), 0.05),  # beside the rim: sqrt(0.03^2 + 0.04^2)
        ((0.1, 0.0, 0.5), 0.0),  # on the side
        ((0.0, 0.0, 1.0), 0.0),  # on the top
    ],
)
def test_point_hand_cases(p, expected):
    cyl = torch.tensor([[0.0, 0.0, 0.1, 0.0, 1.0]], dtype=F64)
    d = point_cylinder_distance(torch.tensor(p, dtype=F64), cyl)
    assert d.shape == (1,)
    assert d.item() == pytest.approx(expected, abs=1e-12)


def test_point_matches_projection_reference():
    rng = np.random.default_rng(0)
    c = CYL.numpy()
    near = [rng.uniform([x - 2 * r, y - 2 * r, lo - r], [x + 2 * r, y + 2 * r, hi + r], (5000, 3)) for x, y, r, lo, hi in c]
    p = np.concatenate([rng.uniform([-1.0, -1.0, -0.8], [1.5, 1.0, 0.9], (5000, 3)), *near])
    ours = point_cylinder_distance(torch.tensor(p), CYL).numpy()
    ref = reference_sdf(p, CYL.numpy())
    assert np.abs(ours - ref).max() <= 1e-12
    assert ((ours < 0).sum(axis=0) >= 50).all() and ((ours > 0).sum(axis=0) >= 5000).all()  # both sides


def test_point_gradient_matches_finite_differences():
    rng = np.random.default_rng(1)
    p = torch.tensor(rng.uniform([-0.2, -0.5, -0.5], [0.4, 0.1, 0.6], (40, 3)), requires_grad=True)
    assert torch.autograd.gradcheck(lambda x: point_cylinder_distance(x, CYL[:1]), (p,), eps=1e-7, atol=1e-6)
    # on the axis (rho = 0) the gradient is finite
    q = torch.tensor([[0.1, -0.2, 0.05]], dtype=F64, requires_grad=True)
    point_cylinder_distance(q, CYL[:1]).sum().backward()
    assert torch.isfinite(q.grad).all()


# ---------------------------------------------------------------- segments


def test_segment_matches_dense_reference():
    rng = np.random.default_rng(2)
    a, b = random_segments(rng, 1000)
    ours = segment_cylinder_distance(a, b, CYL).numpy()  # (S, M)
    ref = reference_segment(a.numpy(), b.numpy(), CYL.numpy())
    length = (b - a).norm(dim=-1, keepdim=True).numpy()
    err = ours - ref
    assert err.max() <= length.max() * 2.0 ** -(DEFAULT_ITERATIONS + 1) + 1e-15  # never worse than the bound
    assert err.min() >= -1e-12  # and never below the true minimum (every value is attained on the segment)
    assert (ours < 0).any(axis=0).all() and (ours > 0).any(axis=0).all()  # crossing and missing, every cylinder


def test_segment_error_bound_with_few_iterations():
    rng = np.random.default_rng(3)
    a, b = random_segments(rng, 400)
    ref = reference_segment(a.numpy(), b.numpy(), CYL.numpy())
    length = (b - a).norm(dim=-1, keepdim=True).numpy()
    for k in (0, 3, 8):
        err = segment_cylinder_distance(a, b, CYL, iterations=k).numpy() - ref
        assert err.min() >= -1e-12
        assert (err <= length * 2.0 ** -(k + 1) + 1e-12).all()


@pytest.mark.parametrize(
    ("a", "b", "expected"),
    [
        ((-1.0, 0.0, 0.5), (1.0, 0.0, 0.5), -0.1),  # through the axis at mid-height
        ((-1.0, 0.05, 0.9), (1.0, 0.05, 0.9), -0.05),  # through, nearer the side and the top
        ((-1.0, 0.1, 0.5), (1.0, 0.1, 0.5), 0.0),  # grazing the side
        ((-1.0, 0.11, 0.5), (1.0, 0.11, 0.5), 0.01),  # passing beside
        ((-1.0, 0.0, 1.05), (1.0, 0.0, 1.05), 0.05),  # passing over the top
        ((-1.0, 0.13, 1.04), (1.0, 0.13, 1.04), 0.05),  # passing beside the rim
        ((0.2, 0.0, -1.0), (0.2, 0.0, 2.0), 0.1),  # vertical, beside
        ((0.0, 0.0, 2.0), (0.0, 0.0, -1.0), -0.1),  # down the axis
        ((0.5, 0.5, 0.5), (2.0, 2.0, 0.5), math.hypot(0.5, 0.5) - 0.1),  # pointing away: nearest at a
        ((0.0, 0.0, 0.5), (0.0, 0.0, 0.5), -0.1),  # zero length = the point
        ((0.3, -1.0, 1.6), (0.3, 1.0, 0.4), None),  # slanted past the rim: checked against the reference
    ],
)
def test_segment_hand_cases(a, b, expected):
    cyl = torch.tensor([[0.0, 0.0, 0.1, 0.0, 1.0]], dtype=F64)
    ta, tb = torch.tensor(a, dtype=F64), torch.tensor(b, dtype=F64)
    d = segment_cylinder_distance(ta, tb, cyl)
    if expected is None:
        expected = reference_segment(ta[None].numpy(), tb[None].numpy(), cyl.numpy())[0, 0]
    assert d.shape == (1,)
    assert d.item() == pytest.approx(expected, abs=1e-9)


def test_capsule_clearance_is_segment_distance_minus_radius():
    rng = np.random.default_rng(4)
    a, b = random_segments(rng, 50)
    seg = segment_cylinder_distance(a, b, CYL)
    assert torch.equal(capsule_clearance(a, b, 0.08, CYL), seg - 0.08)
    with pytest.raises(ValueError, match="radius"):
        capsule_clearance(a, b, -0.1, CYL)


def test_segment_gradient_matches_finite_differences():
    # minima beside the side (smooth) and at an end point
    a = torch.tensor([[-1.0, 0.3, 0.2], [0.6, 0.6, 0.5]], dtype=F64, requires_grad=True)
    b = torch.tensor([[1.0, 0.25, 0.3], [1.5, 1.1, 0.7]], dtype=F64, requires_grad=True)
    cyl = torch.tensor([[0.0, 0.0, 0.1, 0.0, 1.0]], dtype=F64)
    assert torch.autograd.gradcheck(lambda x, y: segment_cylinder_distance(x, y, cyl), (a, b), eps=1e-6, atol=1e-5)


# ---------------------------------------------------------------- shapes, batches, dtypes, devices


def test_batch_shapes_and_batch_equals_loop():
    rng = np.random.default_rng(5)
    a, b = (x.reshape(2, 3, 4, 3) for x in random_segments(rng, 24))
    seg = segment_cylinder_distance(a, b, CYL)
    pt = point_cylinder_distance(a, CYL)
    assert seg.shape == (2, 3, 4, 3) and pt.shape == (2, 3, 4, 3)
    flat_a, flat_b = a.reshape(-1, 3), b.reshape(-1, 3)
    loop = torch.stack([segment_cylinder_distance(flat_a[i], flat_b[i], CYL) for i in range(24)])
    assert torch.equal(seg.reshape(24, 3), loop)
    loop_m = torch.stack([segment_cylinder_distance(a, b, CYL[m : m + 1])[..., 0] for m in range(3)], dim=-1)
    assert torch.equal(seg, loop_m)


def test_cpu_chunking_does_not_change_results(monkeypatch):
    import nurbs_env.collision as collision

    rng = np.random.default_rng(9)
    a, b = (x.reshape(10, 7, 3) for x in random_segments(rng, 70))
    whole = segment_cylinder_distance(a, b, CYL)  # 210 elements, one chunk
    monkeypatch.setattr(collision, "_CHUNK", 16)  # 14 chunks, the last one partial
    assert torch.equal(segment_cylinder_distance(a, b, CYL), whole)


def test_zero_obstacles():
    a = torch.zeros(5, 7, 3, dtype=F64)
    b = torch.ones(5, 7, 3, dtype=F64)
    empty = torch.zeros(0, 5, dtype=F64)
    assert point_cylinder_distance(a, empty).shape == (5, 7, 0)
    assert segment_cylinder_distance(a, b, empty).shape == (5, 7, 0)
    assert point_cylinder_distance(a, []).shape == (5, 7, 0)  # an empty list works as well
    clr = arm_clearance(torch.rand(4, 8, 3, dtype=F64), empty)
    assert clr.minimum.shape == (4,) and torch.isinf(clr.minimum).all() and (clr.minimum > 0).all()
    assert clr.combined.shape == (4, 0)


def test_float32_and_array_like_cylinders():
    rng = np.random.default_rng(6)
    a, b = random_segments(rng, 400)
    d64 = segment_cylinder_distance(a, b, CYL)
    d32 = segment_cylinder_distance(a.float(), b.float(), CYL.numpy())  # cylinders converted to float32
    assert d32.dtype == torch.float32
    assert (d32.double() - d64).abs().max() <= 2e-6
    p32 = point_cylinder_distance(a.float(), CYL.tolist())
    assert p32.dtype == torch.float32 and (p32.double() - point_cylinder_distance(a, CYL)).abs().max() <= 1e-6


@pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device on this machine")
def test_cuda_follows_input():
    rng = np.random.default_rng(7)
    a, b = random_segments(rng, 300)
    cpu = segment_cylinder_distance(a, b, CYL)
    gpu = segment_cylinder_distance(a.cuda(), b.cuda(), CYL)  # cylinders moved to the points' device
    assert gpu.device.type == "cuda"
    assert (gpu.cpu() - cpu).abs().max() <= 1e-9
    assert arm_clearance(a.cuda().reshape(100, 3, 3), CYL).minimum.device.type == "cuda"


# ---------------------------------------------------------------- arm


def kr15_like_origins(rng: np.random.Generator, batch: tuple[int, ...]) -> torch.Tensor:
    """(..., 7, 3) origins with the KR15's coincidences: base = joint 1, joint 4 = joint 5 = joint 6."""
    o = torch.tensor(rng.uniform(-1.0, 1.0, (*batch, 4, 3)))  # base, joint 2, joint 3, wrist
    return torch.stack([o[..., 0, :], o[..., 0, :], o[..., 1, :], o[..., 2, :], o[..., 3, :], o[..., 3, :], o[..., 3, :]], -2)


def test_arm_clearance_links_and_end_effector():
    rng = np.random.default_rng(8)
    origins = kr15_like_origins(rng, (6, 5))
    clr = arm_clearance(origins, CYL, link_radius=0.08)
    assert clr.link_indices == (1, 2, 3) == moving_links(origins)
    assert clr.per_link.shape == (6, 5, 3, 3) and clr.end_effector.shape == (6, 5, 3)
    for k, i in enumerate(clr.link_indices):
        expected = capsule_clearance(origins[..., i, :], origins[..., i + 1, :], 0.08, CYL)
        assert torch.equal(clr.per_link[..., k, :], expected)
    assert torch.equal(clr.end_effector, point_cylinder_distance(origins[..., -1, :], CYL))
    assert torch.equal(clr.minimum, torch.minimum(clr.per_link.amin(dim=(-2, -1)), clr.end_effector.amin(-1)))
    # zero-length links are balls already covered by their neighbours: counting all segments changes no minimum
    every = arm_clearance(origins, CYL, links=range(6))
    assert torch.allclose(every.links, clr.links, atol=1e-12, rtol=0.0)
    # per-link radii, and a subset of links
    sub = arm_clearance(origins, CYL, link_radius=[0.1, 0.02], links=[2, 3])
    assert torch.equal(sub.per_link[..., 0, :], capsule_clearance(origins[..., 2, :], origins[..., 3, :], 0.1, CYL))
    assert torch.equal(sub.per_link[..., 1, :], capsule_clearance(origins[..., 3, :], origins[..., 4, :], 0.02, CYL))


def test_arm_clearance_detects_a_link_through_an_obstacle():
    # a link crossing the cylinder while both its end points (and the end effector) are outside
    origins = torch.tensor([[[0.0, 0.0, 0.0], [-1.0, 0.0, 0.5], [1.0, 0.0, 0.5], [1.0, 0.5, 0.5]]], dtype=F64)
    cyl = torch.tensor([[0.0, 0.0, 0.1, 0.0, 1.0]], dtype=F64)
    clr = arm_clearance(origins, cyl, link_radius=0.05)
    assert clr.end_effector.item() > 0
    assert clr.per_link[0, 1, 0].item() == pytest.approx(-0.15, abs=1e-9)
    assert clr.minimum.item() == pytest.approx(-0.15, abs=1e-9)


@pytest.mark.parametrize(
    ("call", "match"),
    [
        (lambda: point_cylinder_distance(torch.zeros(4, 2, dtype=F64), CYL), r"p must have shape \(\.\.\., 3\)"),
        (lambda: point_cylinder_distance(np.zeros((4, 3)), CYL), "p must be a floating-point torch tensor"),
        (lambda: point_cylinder_distance(torch.zeros(4, 3, dtype=F64), torch.zeros(2, 4)), r"cylinders must have shape \(M, 5\)"),
        (lambda: point_cylinder_distance(torch.zeros(3), [[0, 0, -0.1, 0, 1]]), r"cylinders\[0\] radius .* >= 0"),
        (lambda: point_cylinder_distance(torch.zeros(3), [[0, 0, 1, 0, 1], [0, 0, 0.1, 1, 0]]), r"cylinders\[1\] needs z_min <= z_max"),
        (lambda: point_cylinder_distance(torch.zeros(3), [[0, 0, math.nan, 0, 1]]), r"cylinders\[0\] must be finite"),
        (lambda: segment_cylinder_distance(torch.zeros(4, 3), torch.zeros(3), CYL), "a and b must have the same shape"),
        (lambda: segment_cylinder_distance(torch.zeros(3), torch.zeros(3, dtype=F64), CYL), "share dtype"),
        (lambda: segment_cylinder_distance(torch.zeros(3), torch.zeros(3), CYL, iterations=-1), "iterations"),
        (lambda: arm_clearance(torch.zeros(4, 3, dtype=F64), CYL, links=[3]), r"links must hold segment indices in \[0, 2\]"),
        (lambda: arm_clearance(torch.zeros(4, 3, dtype=F64), CYL, links=[0, 1], link_radius=[0.1]), "one per link"),
        (lambda: arm_clearance(torch.zeros(4, 3, dtype=F64), CYL, link_radius=-0.01), "link_radius"),
    ],
)
def test_bad_input_raises(call, match):
    with pytest.raises(ValueError, match=match):
        call()


def test_as_cylinders_converts_dtype_and_device():
    like = torch.zeros(1, dtype=torch.float32)
    c = as_cylinders([[1.15, 0.0, 0.06, -0.6, 0.25]], like)
    assert c.dtype == torch.float32 and c.shape == (1, 5)
