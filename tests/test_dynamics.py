"""Tests of nurbs_env.robots.dynamics (RNEA) against pinocchio models of the paper's tables (benchmarks.pinocchio_models)."""

from __future__ import annotations

import math
import types

import numpy as np
import pytest
import torch

from nurbs_env.robots import dynamics
from nurbs_env.robots.dynamics import gravity_torques, rnea

pin = pytest.importorskip("pinocchio")
from nurbs_env.benchmarks.pinocchio_models import chain_model, kr15_arrays  # noqa: E402  (needs pinocchio)

F64 = torch.float64


# ------------------------------------------------------------------------------------ models


def _torch_model(arrays, dtype=F64):
    names = ("joint_rotations", "joint_translations", "joint_axes", "masses", "coms", "inertias", "gravity")
    return types.SimpleNamespace(**{n: torch.tensor(a, dtype=dtype) for n, a in zip(names, arrays)})


def _pin_rnea(model, q, qd, qdd):
    data = model.createData()
    return np.stack([pin.rnea(model, data, a, b, c).copy() for a, b, c in zip(q, qd, qdd)])


def _random_states(n, dof, seed, dtype=F64):
    g = torch.Generator().manual_seed(seed)
    q = (torch.rand(n, dof, generator=g, dtype=F64) * 2 - 1) * 2 * math.pi  # [rad]
    qd = (torch.rand(n, dof, generator=g, dtype=F64) * 2 - 1) * 6.0  # [rad/s], above the KR15's limits
    qdd = (torch.rand(n, dof, generator=g, dtype=F64) * 2 - 1) * 30.0  # [rad/s^2]
    return q.to(dtype), qd.to(dtype), qdd.to(dtype)


def _random_rotation(rng):
    quat = rng.standard_normal(4)
    return pin.Quaternion(*(quat / np.linalg.norm(quat))).toRotationMatrix()


def _random_arm(seed, dof=5):
    """A generic arm: random fixed rotations, axes (x, -z, y and random), full inertias, gravity."""
    rng = np.random.default_rng(seed)
    rotations = np.stack([_random_rotation(rng) for _ in range(dof)])
    translations = rng.uniform(-0.5, 0.5, (dof, 3))
    axes = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0], *rng.standard_normal((dof - 3, 3))])
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    masses = rng.uniform(0.5, 20.0, dof)
    masses[1] = 0.0  # a massless link with rotor inertia, as the KR15's link 1
    coms = rng.uniform(-0.3, 0.3, (dof, 3))
    inertias = []
    for _ in range(dof):
        r = _random_rotation(rng)
        inertias.append(r @ np.diag(rng.uniform(0.05, 2.0, 3)) @ r.T)
    gravity = rng.standard_normal(3) * 5.0
    return rotations, translations, axes, masses, coms, np.stack(inertias), gravity


@pytest.fixture(scope="module")
def tables():
    return kr15_arrays()


@pytest.fixture(scope="module")
def model(tables):
    return _torch_model(tables)


@pytest.fixture(scope="module")
def pin_kr15(tables):
    return chain_model(*tables)


# ------------------------------------------------------------------------------ against pinocchio


def test_pinocchio_keeps_the_massless_link_one(pin_kr15):
    inertia = pin_kr15.inertias[1]
    assert inertia.mass == 0.0
    assert inertia.inertia[2, 2] == pytest.approx(4.4)


def test_rnea_matches_pinocchio(model, pin_kr15):
    q, qd, qdd = _random_states(1000, 6, seed=0)
    tau = rnea(model, q, qd, qdd)
    expected = _pin_rnea(pin_kr15, q.numpy(), qd.numpy(), qdd.numpy())
    assert tau.shape == (1000, 6) and tau.dtype == F64
    assert np.abs(expected).max() > 100.0  # torques of realistic size, not a trivial case
    np.testing.assert_allclose(tau.numpy(), expected, rtol=0, atol=1e-9)


def test_rnea_without_gravity_matches_pinocchio(tables, model):
    q, qd, qdd = _random_states(500, 6, seed=1)
    no_gravity = chain_model(*tables[:-1], np.zeros(3))
    expected = _pin_rnea(no_gravity, q.numpy(), qd.numpy(), qdd.numpy())
    np.testing.assert_allclose(rnea(model, q, qd, qdd, gravity=False).numpy(), expected, rtol=0, atol=1e-9)


def test_gravity_torques_match_pinocchio_and_rnea(model, pin_kr15):
    q, qd, _ = _random_states(500, 6, seed=2)
    data = pin_kr15.createData()
    expected = np.stack([pin.computeGeneralizedGravity(pin_kr15, data, x).copy() for x in q.numpy()])
    tau_g = gravity_torques(model, q)
    np.testing.assert_allclose(tau_g.numpy(), expected, rtol=0, atol=1e-9)
    zero = torch.zeros_like(q)
    np.testing.assert_allclose(tau_g.numpy(), rnea(model, q, zero, zero).numpy(), rtol=0, atol=1e-10)
    # the first axis is vertical: gravity never loads it
    np.testing.assert_allclose(tau_g[:, 0].numpy(), 0.0, atol=1e-9)
    assert not torch.allclose(tau_g, rnea(model, q, qd, zero))  # speeds do matter


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_generic_axes_and_inertias_match_pinocchio(seed):
    arm = _random_arm(seed)
    q, qd, qdd = _random_states(300, 5, seed=10 + seed)
    expected = _pin_rnea(chain_model(*arm), q.numpy(), qd.numpy(), qdd.numpy())
    np.testing.assert_allclose(rnea(_torch_model(arm), q, qd, qdd).numpy(), expected, rtol=0, atol=1e-9)


# ---------------------------------------------------------------- the generated kernel, read back


@pytest.mark.parametrize("seed", [None, 0, 1])
def test_generated_kernel_equals_the_plain_reference_loop(seed, model):
    """The generated straight-line kernel against reference_rnea, the recursion written as a loop
    over joints (KR15 and generic arms); the reference itself against pinocchio."""
    arm = model if seed is None else _torch_model(_random_arm(seed))
    dof = arm.masses.shape[0]
    q, qd, qdd = _random_states(200, dof, seed=30 + (seed or 0))
    for gravity in (True, False):
        reference = dynamics.reference_rnea(arm, q, qd, qdd, gravity=gravity)
        torch.testing.assert_close(rnea(arm, q, qd, qdd, gravity=gravity), reference, rtol=0, atol=1e-9)
    tables = kr15_arrays() if seed is None else _random_arm(seed)
    expected = _pin_rnea(chain_model(*tables), q.numpy(), qd.numpy(), qdd.numpy())
    np.testing.assert_allclose(dynamics.reference_rnea(arm, q, qd, qdd).numpy(), expected, rtol=0, atol=1e-9)


def test_a_failure_inside_the_generated_kernel_shows_its_source_line(model):
    import traceback

    kernel = dynamics._kernel(dynamics._constants(model, True), True)
    c, s = torch.ones(6, 4, dtype=F64), torch.zeros(6, 4, dtype=F64)
    with pytest.raises(RuntimeError) as failure:
        kernel(c, s, torch.zeros(3, 6, dtype=F64), torch.zeros(3, 6, dtype=F64))  # 4 vs 3 configurations
    frames = [f for f in traceback.extract_tb(failure.value.__traceback__) if f.name == "rnea_kernel"]
    assert len(frames) == 1 and frames[0].filename.startswith("<generated rnea_kernel ")
    line = kernel.source.splitlines()[frames[0].lineno - 1].strip()
    assert line and frames[0].line == line and "torch." in line
    assert line in "".join(traceback.format_exception(failure.value))


def test_module_prints_the_generated_source(capsys):
    from nurbs_env.robots import kr15

    dynamics.main(kr15(), ["--source"])
    out = capsys.readouterr().out
    assert out.startswith("def rnea_kernel(c, s, qd, qdd):") and out.rstrip().splitlines()[-1].lstrip().startswith("return")


def test_mass_matrix_from_rnea_is_symmetric_positive_definite(model, pin_kr15):
    q, _, _ = _random_states(50, 6, seed=3)
    eye = torch.eye(6, dtype=F64)
    qb = q[:, None, :].expand(50, 6, 6)  # (B, column, dof)
    zero = torch.zeros_like(qb)
    mass = rnea(model, qb, zero, eye.expand(50, 6, 6), gravity=False).transpose(-1, -2)  # (B, 6, 6), column i = M e_i
    np.testing.assert_allclose(mass.numpy(), mass.transpose(-1, -2).numpy(), rtol=0, atol=1e-10)
    assert bool((torch.linalg.eigvalsh(mass) > 0).all())
    data = pin_kr15.createData()
    for i in range(0, 50, 10):
        crba = pin.crba(pin_kr15, data, q[i].numpy())
        crba = np.triu(crba) + np.triu(crba, 1).T
        np.testing.assert_allclose(mass[i].numpy(), crba, rtol=0, atol=1e-10)


# ------------------------------------------------------------------------- batching, dtypes, chunks


def test_batched_equals_per_item_loop(model):
    q, qd, qdd = (x.reshape(4, 5, 6) for x in _random_states(20, 6, seed=4))
    tau = rnea(model, q, qd, qdd)
    assert tau.shape == (4, 5, 6)
    for i in range(4):
        for k in range(5):
            one = rnea(model, q[i, k], qd[i, k], qdd[i, k])  # unbatched (6,)
            assert one.shape == (6,)
            torch.testing.assert_close(tau[i, k], one, rtol=1e-13, atol=1e-12)
    assert gravity_torques(model, q[0, 0]).shape == (6,)
    assert rnea(model, q[:0, 0], qd[:0, 0], qdd[:0, 0]).shape == (0, 6)


def test_cpu_chunks_equal_one_pass(model, monkeypatch):
    q, qd, qdd = _random_states(103, 6, seed=5)
    whole = rnea(model, q, qd, qdd)
    monkeypatch.setattr(dynamics, "CPU_CHUNK", 10)
    torch.testing.assert_close(rnea(model, q, qd, qdd), whole, rtol=1e-13, atol=1e-12)
    torch.testing.assert_close(dynamics._rnea_unchecked(model, q, qd, qdd), whole, rtol=1e-13, atol=1e-12)


def test_float32_close_to_float64(model):
    q, qd, qdd = _random_states(2000, 6, seed=6)
    tau64 = rnea(model, q, qd, qdd)
    tau32 = rnea(model, q.float(), qd.float(), qdd.float())
    assert tau32.dtype == torch.float32
    scale = tau64.abs().amax(-1, keepdim=True)  # per configuration
    assert bool(((tau32.double() - tau64).abs() <= 1e-4 * scale).all())
    g32 = gravity_torques(model, q.float())
    assert g32.dtype == torch.float32
    assert float((g32.double() - gravity_torques(model, q)).abs().max()) <= 1e-4 * float(tau64.abs().max())


def test_model_dtype_does_not_matter(tables):
    q, qd, qdd = _random_states(50, 6, seed=7)
    tau = rnea(_torch_model(tables, torch.float32), q, qd, qdd)
    assert tau.dtype == F64  # the inputs decide
    torch.testing.assert_close(tau, rnea(_torch_model(tables), q, qd, qdd), rtol=1e-6, atol=1e-4)


def test_gradients_match_finite_differences(model):
    q, qd, qdd = (x[:3].requires_grad_() for x in _random_states(3, 6, seed=8))
    assert torch.autograd.gradcheck(lambda a, b, c: rnea(model, a, b, c), (q, qd, qdd))


@pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device on this machine")
def test_cuda_follows_input(model):
    q, qd, qdd = _random_states(100, 6, seed=9)
    tau = rnea(model, q.cuda(), qd.cuda(), qdd.cuda())
    assert tau.device.type == "cuda"
    torch.testing.assert_close(tau.cpu(), rnea(model, q, qd, qdd), rtol=1e-12, atol=1e-9)


# ---------------------------------------------------------------------------------- validation


def test_bad_inputs_raise_value_error_naming_the_argument(model):
    q, qd, qdd = _random_states(4, 6, seed=10)
    with pytest.raises(ValueError, match=r"q must have shape \(\.\.\., 6\); got \(4, 5\)"):
        rnea(model, q[:, :5], qd, qdd)
    with pytest.raises(ValueError, match=r"qd must have the shape.*of q.*got \(\(1, 6\)"):
        rnea(model, q, qd[:1], qdd)  # no silent broadcast
    with pytest.raises(ValueError, match=r"qdd must have the shape, dtype and device of q"):
        rnea(model, q, qd, qdd.float())
    bad = qdd.clone()
    bad[2, 3] = float("nan")
    with pytest.raises(ValueError, match=r"qdd must be finite; got 1 non-finite"):
        rnea(model, q, qd, bad)
    bad = qd.clone()
    bad[0, 0] = float("inf")
    with pytest.raises(ValueError, match=r"qd must be finite"):
        rnea(model, q, bad, qdd)
    with pytest.raises(ValueError, match=r"q must be a float32 or float64 tensor"):
        rnea(model, q.long(), qd, qdd)
    with pytest.raises(ValueError, match=r"q must be a float32 or float64 tensor.*got dtype torch.float16"):
        rnea(model, q.half(), qd.half(), qdd.half())
    with pytest.raises(ValueError, match=r"q must be a float32 or float64 tensor"):
        gravity_torques(model, [0.0] * 6)
    huge = torch.full((3, 6), 1e308, dtype=F64)  # finite, though its sum overflows
    assert torch.isfinite(gravity_torques(model, huge)).all()  # accepted: finite input


def test_bad_model_raises_value_error(tables):
    good = _torch_model(tables)
    bad = types.SimpleNamespace(**{**vars(good), "coms": good.coms[:, :2]})
    with pytest.raises(ValueError, match=r"model.coms must be a tensor of shape \(6, 3\); got \(6, 2\)"):
        rnea(bad, *_random_states(2, 6, seed=11))
    bad = types.SimpleNamespace(**{**vars(good), "joint_axes": good.joint_axes * 2})
    with pytest.raises(ValueError, match=r"model.joint_axes must be unit vectors"):
        gravity_torques(bad, torch.zeros(6, dtype=F64))
    masses = good.masses.clone()
    masses[2] = float("nan")
    with pytest.raises(ValueError, match=r"model.masses must be finite"):
        gravity_torques(types.SimpleNamespace(**{**vars(good), "masses": masses}), torch.zeros(6, dtype=F64))


# ---------------------------------------------------------------------------------- the Robot


def test_kr15_robot_uses_this_rnea_and_matches_pinocchio(model, pin_kr15):
    from nurbs_env.robots import kr15, kr15_urdf

    robot = kr15()
    q, qd, qdd = _random_states(500, 6, seed=12)
    tau = robot.rnea(q, qd, qdd)
    torch.testing.assert_close(tau, rnea(robot, q, qd, qdd), rtol=0, atol=0)
    torch.testing.assert_close(tau, rnea(model, q, qd, qdd), rtol=0, atol=1e-9)
    np.testing.assert_allclose(tau.numpy(), _pin_rnea(pin_kr15, q.numpy(), qd.numpy(), qdd.numpy()), rtol=0, atol=1e-9)
    from_urdf = pin.buildModelFromXML(kr15_urdf())  # the shipped robot data, read by pinocchio
    np.testing.assert_allclose(tau.numpy(), _pin_rnea(from_urdf, q.numpy(), qd.numpy(), qdd.numpy()), rtol=0, atol=1e-9)
    torch.testing.assert_close(robot.gravity_torques(q), gravity_torques(robot, q), rtol=0, atol=1e-10)
