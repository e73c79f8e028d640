"""nurbs_env.collision against an independent projection-based reference, dense sampling and hand cases:
point and segment distances, the closed form against the bisection, the arm model (capsules, end point),
certified motions against dense scans, the per-sample verdicts, and the problem's counts on grazing paths
against a check at 4,951 samples."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import torch

from nurbs_env.collision import (
    DEFAULT_ITERATIONS,
    DEFAULT_TOLERANCE,
    ArmObstacleModel,
    as_cylinders,
    capsule_clearance,
    moving_links,
    point_cylinder_distance,
    samples_in_collision,
    segment_cylinder_distance,
)
from nurbs_env import PathProblem, kernels
from nurbs_env.robots import kr15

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


@pytest.mark.parametrize("closed_form", [True, False])
def test_segment_matches_dense_reference(closed_form):
    rng = np.random.default_rng(2)
    a, b = random_segments(rng, 1000)
    ours = segment_cylinder_distance(a, b, CYL, closed_form=closed_form).numpy()  # (S, M)
    ref = reference_segment(a.numpy(), b.numpy(), CYL.numpy())
    length = (b - a).norm(dim=-1, keepdim=True).numpy()
    err = ours - ref
    assert err.max() <= length.max() * 2.0 ** -(DEFAULT_ITERATIONS + 1) + 1e-15  # never worse than the bound
    assert err.min() >= -1e-12  # and never below the true minimum (every value is attained on the segment)
    assert (ours < 0).any(axis=0).all() and (ours > 0).any(axis=0).all()  # crossing and missing, every cylinder


@pytest.mark.parametrize("closed_form", [True, False])
def test_segment_error_bound_with_few_iterations(closed_form):
    rng = np.random.default_rng(3)
    a, b = random_segments(rng, 400)
    ref = reference_segment(a.numpy(), b.numpy(), CYL.numpy())
    length = (b - a).norm(dim=-1, keepdim=True).numpy()
    for k in (0, 3, 8):
        err = segment_cylinder_distance(a, b, CYL, iterations=k, closed_form=closed_form).numpy() - ref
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
        ((0.05, 0.0, 1.5), (0.05, 0.0, 0.5), -0.05),  # vertical, into the top, nearer the side
        ((0.3, 0.0, 2.0), (0.3, 0.0, 1.2), math.hypot(0.2, 0.2)),  # vertical, above the rim
        ((-1.0, 0.0, -0.3), (1.0, 0.0, -0.3), 0.3),  # horizontal under the bottom cap
        ((0.05, 0.0, 0.5), (0.2, 0.0, 1.5), None),  # from inside out through the top cap
    ],
)
@pytest.mark.parametrize("closed_form", [True, False])
def test_segment_hand_cases(a, b, expected, closed_form):
    cyl = torch.tensor([[0.0, 0.0, 0.1, 0.0, 1.0]], dtype=F64)
    ta, tb = torch.tensor(a, dtype=F64), torch.tensor(b, dtype=F64)
    d = segment_cylinder_distance(ta, tb, cyl, closed_form=closed_form)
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
    whole = segment_cylinder_distance(a, b, CYL, closed_form=False)  # 210 elements, one chunk
    monkeypatch.setattr(collision, "_CHUNK", 16)  # 14 chunks, the last one partial
    assert torch.equal(segment_cylinder_distance(a, b, CYL, closed_form=False), whole)


def test_zero_obstacles():
    a = torch.zeros(5, 7, 3, dtype=F64)
    b = torch.ones(5, 7, 3, dtype=F64)
    empty = torch.zeros(0, 5, dtype=F64)
    assert point_cylinder_distance(a, empty).shape == (5, 7, 0)
    assert segment_cylinder_distance(a, b, empty).shape == (5, 7, 0)
    assert point_cylinder_distance(a, []).shape == (5, 7, 0)  # an empty list works as well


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
    ],
)
def test_bad_input_raises(call, match):
    with pytest.raises(ValueError, match=match):
        call()


def test_as_cylinders_converts_dtype_and_device():
    like = torch.zeros(1, dtype=torch.float32)
    c = as_cylinders([[1.15, 0.0, 0.06, -0.6, 0.25]], like)
    assert c.dtype == torch.float32 and c.shape == (1, 5)


# ---------------------------------------------------------------- the closed form


def test_closed_form_is_exact_where_it_claims_and_brackets_elsewhere():
    from nurbs_env.collision import _closed_form, _relative

    rng = np.random.default_rng(10)
    a, b = random_segments(rng, 3000)
    a[:100, :2] = b[:100, :2]  # some vertical segments
    b[100:200, 2] = a[100:200, 2]  # some horizontal ones
    _, exact, upper, lower = _closed_form(*_relative(a, b, CYL))  # (S, M) each
    ref = reference_segment(a.numpy(), b.numpy(), CYL.numpy())
    bisected = segment_cylinder_distance(a, b, CYL, closed_form=False).numpy()
    ex = exact.numpy()
    assert 0.3 < ex.mean() < 0.99 and ex[:200].all()  # both branches taken; vertical and horizontal exact
    assert np.abs(upper.numpy()[ex] - ref[ex]).max() <= 1e-12  # exact: equals the dense reference
    assert np.abs(upper.numpy()[ex] - bisected[ex]).max() <= 1e-9  # and the bisection
    assert (lower.numpy() <= ref + 1e-12).all() and (upper.numpy() >= ref - 1e-12).all()  # bounds elsewhere



@pytest.mark.parametrize(
    ("a", "b", "exact"),
    [
        ((-1.0, 0.0, 1.05), (1.0, 0.0, 1.05), True),  # horizontal over the top: axial excess constant
        ((-1.0, 0.0, 1.2), (1.0, 0.0, 1.0), False),  # radial minimiser's height above the cylinder: fallback
        ((-1.0, 0.02, -0.1), (1.0, 0.02, -0.3), False),  # below the bottom cap: fallback
        ((-0.05, 0.0, 0.97), (0.05, 0.01, 0.99), False),  # inside, nearer the top than the side: fallback
        ((0.3, -1.0, 1.7), (0.3, 1.0, 0.5), False),  # slanted past the rim: fallback
        ((0.5, 0.0, 1.5), (0.9, 0.0, 1.8), False),  # minimiser clamped at the end a, above the cap
        ((0.5, 0.0, 0.5), (0.5, 0.0, 0.5), True),  # zero length, beside
        ((0.0, 0.0, 1.3), (0.0, 0.0, 1.3), True),  # zero length, above
        ((0.02, 0.0, 0.5), (0.02, 0.0, 0.5), True),  # zero length, inside
        ((0.3, 0.0, 2.0), (0.3, 0.0, 1.2), True),  # vertical above the rim: the end nearest mid-height
        ((0.3, 1e-13, 2.0), (0.3, 0.0, 1.2), True),  # within 1e-12 m of vertical: treated as vertical
        ((-1.0, 0.0, 1.05), (1.0, 0.0, 1.05 + 1e-13), True),  # within 1e-12 m of horizontal
        ((-1.0, 0.05, 1.05), (1.0, 0.05, 1.05 + 1e-9), False),  # not horizontal: the fallback
    ],
)
def test_closed_form_branch_and_fallback_equal_bisection_and_dense_scan(a, b, exact):
    """Each case takes the branch it should (closed form where exact, bisection fallback elsewhere); the
    result equals the bisection of every pair and a dense scan (with golden-section polish); the closed
    form's bounds bracket the true minimum."""
    from nurbs_env.collision import _closed_form, _relative

    cyl = torch.tensor([[0.0, 0.0, 0.1, 0.0, 1.0], [0.0, 0.0, 0.0, 0.2, 0.9], [0.0, 0.0, 0.1, 0.6, 0.6]],
                       dtype=F64)  # solid, a zero-radius segment, a zero-height disc
    ta, tb = torch.tensor([a], dtype=F64), torch.tensor([b], dtype=F64)
    _, flag, upper, lower = _closed_form(*_relative(ta, tb, cyl))  # (1, 3)
    ref = reference_segment(ta.numpy(), tb.numpy(), cyl.numpy(), n=4001)  # (1, 3)
    ours = segment_cylinder_distance(ta, tb, cyl).numpy()
    bisected = segment_cylinder_distance(ta, tb, cyl, closed_form=False).numpy()
    assert bool(flag[0, 0]) == exact
    length = float((tb - ta).norm())
    assert np.abs(ours - ref).max() <= max(1e-12, length * 2.0 ** -(DEFAULT_ITERATIONS + 1)) + 1e-12
    assert np.abs(ours - bisected).max() <= max(1e-12, length * 2.0 ** -DEFAULT_ITERATIONS) + 1e-12
    assert (lower.numpy() <= ref + 1e-12).all() and (upper.numpy() >= ref - 1e-12).all()
    assert np.allclose(upper.numpy()[flag.numpy()], ref[flag.numpy()], atol=1e-12, rtol=0)


def test_nearly_flat_segments_equal_flat_ones():
    """Rounding (1e-13 m) in a horizontal or vertical segment's ends changes the distance by no more."""
    rng = np.random.default_rng(11)
    a, b = random_segments(rng, 500)
    b[:250, 2] = a[:250, 2]  # horizontal
    b[250:, :2] = a[250:, :2]  # vertical
    nudge = torch.zeros_like(b)
    nudge[:250, 2] = 1e-13
    nudge[250:, 0] = 1e-13
    flat = segment_cylinder_distance(a, b, CYL)
    assert (segment_cylinder_distance(a, b + nudge, CYL) - flat).abs().max() <= 1e-12
    ref = reference_segment(a.numpy(), b.numpy(), CYL.numpy())
    assert np.abs(flat.numpy() - ref).max() <= 1e-12

# ---------------------------------------------------------------- the arm model

R = 0.08  # the paper scenarios' link radius


@pytest.fixture(scope="module")
def robot():
    return kr15()


def reference_clearance(robot, q: torch.Tensor, cyl: torch.Tensor, radius: float = R) -> torch.Tensor:
    """Capsules on every segment of non-zero length and the end point, all by bisection: (..., 6) -> (...,)."""
    o = robot.joint_origins(q)  # (..., 7, 3)
    per_link = torch.stack([segment_cylinder_distance(o[..., i, :], o[..., i + 1, :], cyl, closed_form=False) - radius
                            for i in range(6) if float((o[..., i + 1, :] - o[..., i, :]).norm(dim=-1).max()) > 1e-9], -2)
    end = point_cylinder_distance(o[..., -1, :], cyl)  # (..., M)
    return torch.minimum(per_link.amin(-2), end).amin(-1)


def test_build_kr15(robot):
    arm = ArmObstacleModel.build(robot, CYL, R)
    assert arm.links.tolist() == [1, 2, 3] and not arm.end_point  # the wrist centre ends the forearm capsule
    assert moving_links(robot.joint_origins(torch.rand(5, 6, dtype=F64))) == (1, 2, 3)
    assert arm.chain.dof == 4 and arm.dof == 6  # the wrist joints move no checked point
    o = robot.joint_origins(torch.zeros(6, dtype=F64))
    upper_arm, forearm = float((o[3] - o[2]).norm()), float((o[4] - o[3]).norm())
    expected = [float((o[2] - o[1]).norm()) + upper_arm + forearm, upper_arm + forearm, forearm, 0.0]
    assert arm.reach.tolist() == pytest.approx(expected, abs=1e-12)
    assert arm.tolerance == DEFAULT_TOLERANCE


def _cyl(*row) -> torch.Tensor:
    return torch.tensor([row], dtype=F64)


@pytest.mark.parametrize(
    ("cylinder", "expected"),
    [
        # at q = 0 the upper arm runs along x at z = 0 from x = 0.3 to 0.95; the forearm goes down to the wrist
        (_cyl(0.6, 0.3, 0.1, -1.0, 1.0), 0.2 - R),  # beside the upper arm
        (_cyl(0.6, 0.0, 0.1, -1.0, -0.2), 0.2 - R),  # above a cap: the upper arm 0.2 m over the top
        (_cyl(0.6, 0.13, 0.1, -1.0, -0.04), 0.05 - R),  # beside the rim: sqrt(0.03^2 + 0.04^2) - R
        (_cyl(0.6, 0.0, 0.05, -1.0, 1.0), -0.05 - R),  # through: the upper arm's axis crosses the cylinder's
        (_cyl(1.3, 0.0, 0.05, -1.0, 1.0), None),  # beside the slanted forearm: against the reference
        (_cyl(1.0, 0.02, 0.05, -1.0, -0.1), None),  # through the forearm near the cap: against the reference
    ],
)
def test_capsule_cases_at_a_known_pose(robot, cylinder, expected):
    q = torch.zeros(6, dtype=F64)
    arm = ArmObstacleModel.build(robot, cylinder, R)
    c = arm.configuration_clearance(q)
    assert c.shape == ()
    ref = float(reference_clearance(robot, q, cylinder))
    assert float(c) == pytest.approx(ref, abs=1e-9)
    if expected is not None:
        assert float(c) == pytest.approx(expected, abs=1e-9)
    assert arm.obstacle_clearance(q).shape == (1,)


def near_configurations(rng: np.random.Generator, n: int) -> torch.Tensor:
    """(n, 6) configurations of the KR15 around the paper's via points 3-4 (the arm near the obstacle)."""
    via = torch.tensor(kr15_via(), dtype=F64)
    s = torch.tensor(rng.uniform(0.0, 1.0, (n, 1)))
    q = via[3] + s * (via[4] - via[3]) + torch.tensor(rng.normal(0.0, 0.15, (n, 6)))
    return q


def kr15_via() -> np.ndarray:
    from nurbs_env.robots.kr15 import PAPER_VIA_JOINTS

    return np.asarray(PAPER_VIA_JOINTS, dtype=np.float64)


PAPER_CYL = torch.tensor([[1.15, 0.0, 0.06, -0.6, 0.25]], dtype=F64)  # paper-obstacle's cylinder


def test_configuration_clearance_matches_the_bisection_reference(robot):
    rng = np.random.default_rng(11)
    q = near_configurations(rng, 4000).reshape(40, 100, 6)
    cyl = torch.cat([PAPER_CYL, torch.tensor([[0.9, 0.4, 0.1, 0.3, 0.5]], dtype=F64)])  # a cap to pass over
    arm = ArmObstacleModel.build(robot, cyl, R)
    ours, ref = arm.configuration_clearance(q), reference_clearance(robot, q, cyl)
    assert ours.shape == (40, 100)
    assert (ours - ref).abs().max() <= 1e-9
    assert (ref < 0).double().mean() > 0.1 and (ref > 0).double().mean() > 0.1  # both sides
    per = arm.obstacle_clearance(q)
    assert per.shape == (40, 100, 2) and torch.equal(per.amin(-1), ours)


def test_end_point_is_redundant_where_a_capsule_ends_there(robot):
    # the flange joint's origin moved 0.3 m: a fourth capsule, the end point is its end, all joints count
    far = dataclasses.replace(robot, joint_translations=robot.joint_translations.clone())
    far.joint_translations[5, 2] = 0.3
    arm = ArmObstacleModel.build(far, PAPER_CYL, R)
    assert arm.links.tolist() == [1, 2, 3, 5] and not arm.end_point and arm.chain.dof == 6
    q = near_configurations(np.random.default_rng(12), 500)
    assert (arm.configuration_clearance(q) - reference_clearance(far, q, PAPER_CYL)).abs().max() <= 1e-9
    # zero radius: the capsules are segments; the reference still checks the end point separately
    thin = ArmObstacleModel.build(robot, PAPER_CYL, 0.0)
    assert not thin.end_point
    assert (thin.configuration_clearance(q) - reference_clearance(robot, q, PAPER_CYL, 0.0)).abs().max() <= 1e-9


def test_end_point_alone_without_capsules(robot):
    # a robot whose joint origins all coincide: no capsule, only the end point (here the base origin)
    point = dataclasses.replace(robot, joint_translations=torch.zeros_like(robot.joint_translations))
    arm = ArmObstacleModel.build(point, _cyl(0.1, 0.0, 0.05, -1.0, 1.0), R)
    assert arm.links.numel() == 0 and arm.end_point
    q = near_configurations(np.random.default_rng(19), 5)
    assert torch.allclose(arm.configuration_clearance(q), torch.full((5,), 0.05, dtype=F64), atol=1e-12)


def test_lipschitz_bound_holds_on_random_motions(robot):
    """Every checked point moves along q0 -> q1 by at most sum_j |dq_j| R_j (its dense path length)."""
    arm = ArmObstacleModel.build(robot, PAPER_CYL, R)
    g = torch.Generator().manual_seed(13)
    lo, hi = robot.joint_limits
    q0 = lo + (hi - lo) * torch.rand(300, 6, generator=g, dtype=F64)
    q1 = q0 + 0.5 * torch.randn(300, 6, generator=g, dtype=F64)
    t = torch.linspace(0.0, 1.0, 2001, dtype=F64)[:, None, None]
    o = robot.joint_origins(q0 + t * (q1 - q0))  # (T, 300, 7, 3)
    travelled = (o[1:] - o[:-1]).norm(dim=-1).sum(0)  # (300, 7)
    bound = ((q1 - q0)[:, :4].abs() * arm.reach).sum(-1)  # (300,)
    assert (travelled <= bound[:, None] * (1 + 1e-9)).all()
    assert (travelled[:, -1] / bound).max() > 0.7  # and it is not loose by much for the wrist centre


# ---------------------------------------------------------------- motions


def dense_motion(arm: ArmObstacleModel, joints: torch.Tensor, steps: int = 200) -> torch.Tensor:
    """Exact clearance at ``steps + 1`` configurations of every straight motion: (B, m, 6) -> (B, m-1)."""
    t = torch.linspace(0.0, 1.0, steps + 1, dtype=joints.dtype)[:, None]  # (T, 1)
    q = joints[:, :-1, None] + t * (joints[:, 1:, None] - joints[:, :-1, None])  # (B, m-1, T, 6)
    return arm.configuration_clearance(q).amin(-1)


def test_swept_motion_between_free_configurations_is_caught(robot):
    # the arm at q = 0 has its upper arm through the cylinder; turning joint 1 from -0.5 to 0.7 rad sweeps
    # it through, while both end configurations are clear
    arm = ArmObstacleModel.build(robot, _cyl(0.6, 0.0, 0.05, -1.0, 1.0), R)
    q = torch.zeros(1, 2, 6, dtype=F64)
    q[0, 0, 0], q[0, 1, 0] = -0.5, 0.7
    m = arm.motion_clearance(q)
    assert (m.points > 0).all()
    depth = -0.05 - R  # the path's minimum, to the accuracy of a colliding path (1 % of its depth)
    assert float(m.segments[0, 0]) == pytest.approx(depth, abs=float(arm.accuracy(torch.tensor(depth))))
    assert float(m.segments[0, 0]) <= depth + 1e-12  # never above the true minimum
    fine = dataclasses.replace(arm, relative_tolerance=0.0).motion_clearance(q)  # every path to the tolerance
    assert float(fine.segments[0, 0]) == pytest.approx(depth, abs=DEFAULT_TOLERANCE)
    assert float(m.clearance[0]) == float(m.segments[0, 0]) and int(m.configurations[0]) > 2
    hit = samples_in_collision(m.points, m.segments, torch.arange(2)[None])
    assert hit.tolist() == [[True, False]]


def test_certified_motion_against_a_dense_scan(robot):
    """Random motions near the obstacle: the pruning bound never excludes a true collision, every
    reported value is a lower bound of the true minimum, grazes within the tolerance, the path's minimum
    within the tolerance (a colliding path's: 1 % of its depth where that is larger)."""
    rng = np.random.default_rng(14)
    arm = ArmObstacleModel.build(robot, PAPER_CYL, R)
    start = near_configurations(rng, 4000)
    c = arm.configuration_clearance(start)
    start = start[(c > 0.0) & (c < 0.03)][:40]  # (40, 6) just clear of the obstacle
    assert start.shape == (40, 6)
    steps = torch.tensor(rng.normal(0.0, 0.04, (40, 7, 6)))
    joints = torch.cat([start[:, None], start[:, None] + steps.cumsum(1)], 1)  # (40, 8, 6) random walks
    m = arm.motion_clearance(joints)
    dense = dense_motion(arm, joints)  # (40, 7), >= the true minimum by at most L / 400
    lipschitz = ((joints[:, 1:, :4] - joints[:, :-1, :4]).abs() * arm.reach).sum(-1)
    slack = lipschitz / 400 + 1e-12
    assert (m.segments <= dense + 1e-12).all()  # certified: never above the true minimum
    assert ((dense < 0) <= (m.segments < 0)).all()  # no collision excluded
    assert (dense[m.segments < 0] < DEFAULT_TOLERANCE).all()  # a reported collision is one, or a graze
    # the path's minimum to the tolerance, or where it collides to 1 % of its depth if that is larger
    assert ((m.clearance - dense.amin(1)).abs() <= arm.accuracy(m.clearance) + slack.amax(1)).all()
    assert ((m.clearance - dense.amin(1)).abs() <= DEFAULT_TOLERANCE + slack.amax(1))[m.clearance > 0].all()
    assert (m.segments <= torch.minimum(m.points[:, :-1], m.points[:, 1:])).all()  # end points included
    free, hit = (dense > 0.01).sum(), (dense < -0.01).sum()
    print(f"motions: {int(free)} free, {int(hit)} colliding, {int((dense.abs() <= 0.01).sum())} within 1 cm")
    assert free > 30 and hit > 30 and (dense.abs() <= 0.01).sum() > 10  # free, colliding and grazing motions


def test_zero_length_segments_cost_nothing(robot):
    rng = np.random.default_rng(15)
    arm = ArmObstacleModel.build(robot, PAPER_CYL, R)
    joints = near_configurations(rng, 8 * 10).reshape(8, 10, 6)
    padded = torch.cat([joints, joints[:, -1:].expand(8, 5, 6)], 1)  # the last configuration repeated
    padded = torch.cat([padded[:, :4], padded[:, 3:4], padded[:, 4:]], 1)  # and one in the middle
    a, b = arm.motion_clearance(joints), arm.motion_clearance(padded)
    assert torch.equal(b.configurations - a.configurations, torch.full((8,), 6))  # only the 6 given ones
    pad = torch.tensor([3] + list(range(10, 15)))  # the zero-length motions
    assert torch.equal(b.segments[:, pad], torch.minimum(b.points[:, pad], b.points[:, pad + 1]))
    keep = torch.tensor([i for i in range(15) if i not in pad.tolist()])
    assert torch.allclose(b.segments[:, keep], a.segments, rtol=0.0, atol=1e-12)
    assert torch.allclose(b.clearance, a.clearance, rtol=0.0, atol=1e-12)


def test_empty_obstacle_table(robot):
    arm = ArmObstacleModel.build(robot, torch.zeros(0, 5, dtype=F64), R)
    joints = near_configurations(np.random.default_rng(16), 30).reshape(3, 10, 6)
    m = arm.motion_clearance(joints)
    assert torch.isinf(m.points).all() and torch.isinf(m.segments).all() and torch.isinf(m.clearance).all()
    assert m.segments.shape == (3, 9) and (m.configurations == 10).all()
    assert not samples_in_collision(m.points, m.segments, torch.arange(10).expand(3, 10)).any()
    assert arm.obstacle_clearance(joints).shape == (3, 10, 0)
    assert torch.isinf(arm.configuration_clearance(joints)).all()


def test_one_configuration(robot):
    arm = ArmObstacleModel.build(robot, PAPER_CYL, R)
    q = torch.zeros(2, 1, 6, dtype=F64)
    m = arm.motion_clearance(q)
    assert m.segments.shape == (2, 0) and torch.equal(m.clearance, m.points[:, 0])


def test_float32(robot):
    rng = np.random.default_rng(17)
    joints = near_configurations(rng, 32 * 10).reshape(32, 10, 6)
    arm = ArmObstacleModel.build(robot, PAPER_CYL, R)
    arm32 = arm.to(dtype=torch.float32)
    assert arm32.obstacles.dtype == torch.float32 and arm32.links.dtype == torch.int64
    m64, m32 = arm.motion_clearance(joints), arm32.motion_clearance(joints.float())
    assert m32.segments.dtype == torch.float32
    assert (m32.points.double() - m64.points).abs().max() <= 1e-5
    assert (m32.clearance.double() - m64.clearance).abs().max() <= 2 * DEFAULT_TOLERANCE
    sure = m64.segments.abs() > 1e-3
    assert torch.equal((m32.segments < 0)[sure], (m64.segments < 0)[sure])


@pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device on this machine")
def test_model_on_cuda(robot):
    rng = np.random.default_rng(18)
    joints = near_configurations(rng, 16 * 10).reshape(16, 10, 6)
    arm = ArmObstacleModel.build(robot, PAPER_CYL, R)
    gpu = arm.to(device="cuda")
    assert gpu.reach.device.type == "cuda" and gpu.chain.device.type == "cuda"
    a, b = arm.motion_clearance(joints), gpu.motion_clearance(joints.cuda())
    assert b.segments.device.type == "cuda"
    assert (b.points.cpu() - a.points).abs().max() <= 1e-9
    assert (b.clearance.cpu() - a.clearance).abs().max() <= 1e-9
    assert torch.equal(b.segments.cpu() < 0, a.segments < 0)


@pytest.mark.parametrize(
    ("call", "match"),
    [
        (lambda arm: arm.motion_clearance(torch.zeros(2, 5, dtype=F64)), r"joints must have shape \(B, m, 6\)"),
        (lambda arm: arm.motion_clearance(torch.zeros(2, 0, 6, dtype=F64)), r"m >= 1"),
        (lambda arm: arm.configuration_clearance(torch.zeros(3, 5, dtype=F64)), r"joints must have shape \(\.\.\., 6\)"),
        (lambda arm: arm.configuration_clearance(torch.zeros(3, 6)), "model's dtype and device"),
        (lambda arm: arm.configuration_clearance(np.zeros((3, 6))), "floating-point torch tensor"),
        (lambda arm: ArmObstacleModel.build(kr15(), PAPER_CYL, -0.1), "link_radius"),
        (lambda arm: ArmObstacleModel.build(kr15(), PAPER_CYL, R, tolerance=0.0), "tolerance"),
        (lambda arm: ArmObstacleModel.build(kr15(), PAPER_CYL, R, relative_tolerance=-0.01), "relative_tolerance"),
        (lambda arm: ArmObstacleModel.build(kr15(), torch.zeros(2, 4, dtype=F64), R), r"cylinders must have shape"),
    ],
)
def test_model_bad_input(robot, call, match):
    with pytest.raises(ValueError, match=match):
        call(ArmObstacleModel.build(robot, PAPER_CYL, R))


# ---------------------------------------------------------------- per-sample verdicts


def test_samples_in_collision_hand_case():
    inf = math.inf
    # 7 configurations, samples at 0, 3, 6: sample 0 covers points 0-3 and motions 0-2, sample 1 points 3-6
    points = torch.tensor([[1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0],  # nothing
                           [1.0, 1.0, 1.0, -1.0, 1.0, 1.0, 1.0],  # point 3: samples 0 and 1
                           [1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0],  # motion 4: sample 1
                           [1.0, 1.0, 1.0, 1.0, 1.0, 1.0, -1.0]])  # the last point: samples 1 and 2
    segments = torch.full((4, 6), inf)
    segments[2, 4] = -0.5
    s = torch.tensor([0, 3, 6]).expand(4, 3)
    hit = samples_in_collision(points, segments, s)
    assert hit.tolist() == [[False, False, False], [True, True, False], [False, True, False], [False, True, True]]
    # identity index: sample i is hit by point i, motion i or point i+1
    seg = torch.tensor([[1.0, -1.0, 1.0]])
    assert samples_in_collision(torch.ones(1, 4), seg, torch.arange(4)[None]).tolist() == [[False, True, False, False]]
    # a padded row: the last sample at position 4 of 7, the padding repeats it
    points = torch.tensor([[1.0, 1.0, 1.0, 1.0, -1.0, -1.0, -1.0]])
    segments = torch.tensor([[1.0, 1.0, 1.0, -1.0, -1.0, -1.0]])
    assert samples_in_collision(points, segments, torch.tensor([[0, 2, 4]])).tolist() == [[False, True, True]]


@pytest.mark.parametrize(
    ("index", "match"),
    [
        (torch.tensor([[0, 2, 2, 6]]), "increase strictly"),
        (torch.tensor([[1, 3, 6]]), "from 0 to at most m - 1"),
        (torch.tensor([[0, 3, 7]]), "from 0 to at most m - 1"),
        (torch.tensor([[0, 3, 6]], dtype=torch.int32), "int64"),
        (torch.tensor([0, 3, 6]), r"shape \(B, n\)"),
    ],
)
def test_samples_in_collision_bad_index(index, match):
    with pytest.raises(ValueError, match=match):
        samples_in_collision(torch.ones(1, 7), torch.ones(1, 6), index)


# ---------------------------------------------------------------- the problem's counts on grazing paths


def _motion_clearance(model, joints):
    """The model's motion clearance along joints (B, m, dof): by the compiled backend's kernel where numba is
    there (the same results as the torch method's, tests/test_kernels_collision.py; much faster at n = 4,951)."""
    if kernels.available():
        from nurbs_env.backend.collision_tables import motion_clearance

        return motion_clearance(model, joints)
    return model.motion_clearance(joints)


@pytest.fixture(scope="module")
def grazing(one_torch_thread):
    """>= 300 paths of paper-obstacle with |clearance| < 2 cm: random weight vectors in [1, 10]^16 (fixed
    seed; about 1 % graze), and more found by bisecting the segment between a random free and a random
    colliding vector for the clearance's sign (each midpoint is a path; those within 2 cm are kept)."""
    from nurbs_env import PathProblem

    problem = PathProblem("paper-obstacle")
    g = torch.Generator().manual_seed(0)
    w = 1.0 + 9.0 * torch.rand(512, 16, generator=g, dtype=F64)
    c = problem.evaluate(w).clearance
    found = [w[c.abs() < 0.02]]
    free, hit = w[c > 0], w[c < 0]
    a = free[torch.arange(96) % free.shape[0]]
    b = hit[torch.randperm(hit.shape[0], generator=g)[:96]]
    lo, hi = torch.zeros(96, dtype=F64), torch.ones(96, dtype=F64)
    for _ in range(6):
        s = (lo + hi) / 2
        ws = a + s[:, None] * (b - a)
        cs = problem.evaluate(ws).clearance
        found.append(ws[cs.abs() < 0.02])
        lo, hi = torch.where(cs > 0, s, lo), torch.where(cs > 0, hi, s)
    weights = torch.cat(found)
    assert weights.shape[0] >= 300 and ((weights >= 1.0) & (weights <= 10.0)).all()
    return problem, weights


def test_collision_counts_on_grazing_paths_equal_a_check_at_4951_samples(grazing):
    """On >= 300 grazing paths the problem's collision count k, verdict and clearance at n = 100 (its
    refined joint path, each motion refined in u until the chord stands for the curve's IK) equal those
    of the same curves sampled at n = 4,951 (every 50th sample is a sample of 100), tracked by that
    problem's own joint path and checked as straight chords between its refined points (no curve
    refinement: at 50x the samples the chords deviate from the curve by ~1e-8 m), counted on the
    n = 100 samples."""
    problem, weights = grazing
    control_points = problem.curve(weights)
    jp, _ = problem.joint_path(weights, control_points)
    k, clearance = problem.collisions(jp, weights, control_points)  # the compiled stage where numba is there
    with kernels.enabled(False):
        k_torch, clearance_torch = problem.collisions(jp, weights, control_points)  # the torch stage
    fine = PathProblem(dataclasses.replace(problem.scenario, n_samples=4951))
    jp_fine, _ = fine.joint_path(weights, fine.curve(weights))
    assert torch.allclose(fine._nurbs.u[::50], problem._nurbs.u, atol=1e-15, rtol=0)
    m = _motion_clearance(fine.collision_model, jp_fine.refined.joints)
    k_dense = samples_in_collision(m.points, m.segments, jp_fine.refined.sample_index[:, ::50]).sum(1)  # (B,)
    chord = _motion_clearance(problem.collision_model, jp.refined.joints)  # chords only
    chord_k = samples_in_collision(chord.points, chord.segments, jp.refined.sample_index).sum(1)
    chord_clearance = chord.clearance
    B = weights.shape[0]
    print(f"{B} grazing paths ({int((clearance < 0).sum())} colliding): k mismatches {int((k != k_dense).sum())} "
          f"(chords alone: {int((chord_k != k_dense).sum())}), max clearance error "
          f"{float((clearance - m.clearance).abs().max()):.2e} m (chords alone: "
          f"{float((chord_clearance - m.clearance).abs().max()):.2e} m)")
    assert B >= 300 and (clearance.abs() < 0.02).all()
    assert (m.clearance < 0).sum() > 50 and (m.clearance > 0).sum() > 50
    assert torch.equal(k, k_dense) and torch.equal(k_torch, k_dense)
    assert torch.equal(k == 0, k_dense == 0)
    assert (clearance - clearance_torch).abs().max() <= 1e-12
    assert (clearance - m.clearance).abs().max() <= 5e-4
    assert (clearance - m.clearance).abs().max() <= 2 * DEFAULT_TOLERANCE  # in fact within the tolerances
