"""nurbs_env.rotations against scipy.spatial.transform.Rotation (scalar-last (x, y, z, w) there)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from nurbs_env.rotations import (
    check_quaternion,
    make_continuous,
    matrix_to_quaternion,
    normalize_quaternion,
    quaternion_angle,
    quaternion_conjugate,
    quaternion_error,
    quaternion_multiply,
    quaternion_to_matrix,
    rotation_vector,
)


def wxyz(rot: Rotation) -> torch.Tensor:
    return torch.from_numpy(np.roll(rot.as_quat(), 1, axis=-1))  # (..., 4) w first


def canonical(q: torch.Tensor) -> torch.Tensor:
    return torch.where(q[..., :1] < 0, -q, q)


@pytest.fixture
def rots() -> Rotation:
    rng = np.random.default_rng(0)
    random = Rotation.random(500, random_state=rng)
    # the hard cases for a quaternion from a matrix: angle pi about each axis and near it, identity
    axes = np.array([[1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 0], [1, -1, 1], [0, 1, -1]], dtype=float)
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    angles = np.array([math.pi, math.pi - 1e-9, math.pi - 1e-4, 1e-12, 0.0])
    special = Rotation.from_rotvec((axes[:, None, :] * angles[None, :, None]).reshape(-1, 3))
    return Rotation.concatenate([random, special])


def test_matrix_to_quaternion_matches_scipy(rots):
    quat = matrix_to_quaternion(torch.from_numpy(rots.as_matrix()))  # (N, 4)
    ref = canonical(wxyz(rots))
    # where w = 0 both signs are the same rotation: compare up to sign
    err = torch.minimum((quat - ref).abs().amax(-1), (quat + ref).abs().amax(-1))
    assert float(err.max()) < 1e-12
    assert bool((quat[:, 0] >= 0).all())
    assert torch.allclose(torch.linalg.vector_norm(quat, dim=-1), torch.ones(len(quat), dtype=torch.float64))


def test_quaternion_to_matrix_matches_scipy_and_round_trips(rots):
    quat = wxyz(rots)
    mat = quaternion_to_matrix(quat)
    assert torch.allclose(mat, torch.from_numpy(rots.as_matrix()), atol=1e-13, rtol=0)
    assert torch.allclose(quaternion_to_matrix(matrix_to_quaternion(mat)), mat, atol=1e-13, rtol=0)
    # a non-unit quaternion gives the rotation of its normalisation
    assert torch.allclose(quaternion_to_matrix(3.0 * quat), mat, atol=1e-13, rtol=0)


def test_multiply_conjugate_and_rotation_vector_match_scipy(rots):
    a, b = rots[:250], rots[250:500]
    prod = quaternion_multiply(wxyz(a), wxyz(b))
    ref = wxyz(a * b)
    assert float(torch.minimum((prod - ref).abs().amax(-1), (prod + ref).abs().amax(-1)).max()) < 1e-13
    ident = quaternion_multiply(wxyz(a), quaternion_conjugate(wxyz(a)))
    assert torch.allclose(ident, torch.tensor([1.0, 0, 0, 0], dtype=torch.float64).expand_as(ident), atol=1e-14)
    rv = rotation_vector(wxyz(rots))
    ref_rv = torch.from_numpy(rots.as_rotvec())
    # at angle pi the vector's sign is arbitrary
    err = torch.minimum((rv - ref_rv).abs().amax(-1), (rv + ref_rv).abs().amax(-1))
    assert float(err.max()) < 1e-9
    assert torch.allclose(rotation_vector(-wxyz(rots)), rv)


def test_quaternion_error_and_angle(rots):
    a, b = rots[:250], rots[250:500]
    qa, qb = wxyz(a), wxyz(b)
    err = quaternion_error(qa, qb)  # rotation taking b to a, base frame
    assert torch.allclose(err, torch.from_numpy((a * b.inv()).as_rotvec()), atol=1e-9)
    angle = quaternion_angle(qa, -qb)  # sign-agnostic
    assert torch.allclose(angle, torch.from_numpy((a * b.inv()).magnitude()), atol=1e-12)
    assert torch.allclose(torch.linalg.vector_norm(err, dim=-1), angle, atol=1e-9)
    assert float(quaternion_angle(qa, qa).abs().max()) < 1e-7


def test_make_continuous_flips_cumulatively():
    gen = torch.Generator().manual_seed(3)
    base = torch.nn.functional.normalize(torch.randn(5, 1, 4, generator=gen, dtype=torch.float64), dim=-1)
    steps = 0.05 * torch.randn(5, 40, 4, generator=gen, dtype=torch.float64)
    smooth = torch.nn.functional.normalize(base + steps.cumsum(1), dim=-1)  # (5, 40, 4) continuous
    signs = torch.where(torch.rand(5, 40, 1, generator=gen) < 0.5, -1.0, 1.0).double()
    signs[:, 0] = 1.0
    out = make_continuous(smooth * signs)
    assert torch.allclose(out, smooth)
    # per-item loop reference with a random first sign, sequence on dim 0
    raw = (smooth * signs).transpose(0, 1).contiguous()  # (40, 5, 4)
    raw[0] *= -1.0
    ref = raw.clone()
    for i in range(1, ref.shape[0]):
        flip = (ref[i] * ref[i - 1]).sum(-1, keepdim=True) < 0
        ref[i] = torch.where(flip, -ref[i], ref[i])
    got = make_continuous(raw, dim=0)
    assert torch.equal(got, ref)
    assert bool(((got[1:] * got[:-1]).sum(-1) >= 0).all())
    assert torch.equal(make_continuous(raw[:1], dim=0), raw[:1])


def test_shapes_dtypes_and_checks():
    q = torch.nn.functional.normalize(torch.randn(2, 3, 4), dim=-1)  # float32
    assert matrix_to_quaternion(quaternion_to_matrix(q)).shape == (2, 3, 4)
    assert quaternion_to_matrix(q).dtype == torch.float32
    assert torch.allclose(canonical(matrix_to_quaternion(quaternion_to_matrix(q))), canonical(q), atol=1e-6)
    assert torch.allclose(normalize_quaternion(2 * q), q, atol=1e-7)
    with pytest.raises(ValueError, match=r"quat must have shape \(\.\.\., 4\)"):
        check_quaternion(torch.ones(3, 3))
    with pytest.raises(ValueError, match="finite"):
        check_quaternion(torch.tensor([1.0, float("nan"), 0, 0]))
    with pytest.raises(ValueError, match="unit quaternions"):
        check_quaternion(torch.tensor([2.0, 0, 0, 0]))
    with pytest.raises(ValueError, match="non-zero"):
        normalize_quaternion(torch.zeros(2, 4))
    with pytest.raises(ValueError, match="dim must index the sequence"):
        make_continuous(q, dim=-1)
