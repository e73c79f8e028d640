"""A curve that passes the wrist pole (q5 = 0) very closely, off the via points: the joint path must be the
curve's, not the singular band's.

The weights ``W0 + t D`` of paper-free pass the pole near u = 0.9391 at a distance of about 2.5e-5 |t - t0| in
sin q5 (t0 ~ 1e-4): for |t| < 6e-4 closer than 1.5e-8, the closed form's former singular band (``sqrt(eps)``).
There the tracker took q4 from the reference inside the band and followed the curve partly through the pole
and partly around it: joint travel 25.8-36.9 rad, changing with n (at t = -3e-4: 28.6 rad at n = 100, 30.6 at
1,600), against 31.6 on either side of the band. W0 was the best of 204,800 uniform draws (fitness 0.02845,
above every converged path: the "rare class" random search found). With the band at ``eps ** (2/3)``
(:func:`nurbs_env.robots.analytic_ik.wrist_singular_tol`) the pass is followed around the pole, as the
continuous solution at a non-zero distance must be.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from example_scripts import load_example
from nurbs_env import scenarios
from nurbs_env.problem import PathProblem
from nurbs_env.robots.analytic_ik import ik_candidates, wrist_singular_tol

W0 = [4.827431305146896, 3.416545876809267, 5.89878299442837, 5.344227147588362, 6.606662248041866,
      8.53610553889899, 8.482168134023645, 2.385684068908691, 1.3697350937027237, 6.823120224072381,
      7.0252222174885794, 8.092073369811828, 8.668962023094362, 6.357586945942099, 5.154538658979877,
      1.7006048484429677]
D = [0.03422153941586823, -0.03595660412299018, 0.17431170314001146, 0.028551954038284737, -0.14579971631394548,
     0.09841976985768779, 0.35492571757721847, 0.25777866473066174, -0.19154426756806045, -0.3444253129637101,
     -0.1696442700978188, 0.0112481996677676, -0.6328321990168715, -0.05955121597670082, -0.3391148939315985,
     -0.19931020500889357]
T_IN = [-5e-4, -3e-4, -1.5e-4, 0.0]  # inside the former band, all IK-feasible
T_OUT = [-2e-3, -1e-3]  # outside it on the feasible side


def _weights(ts) -> torch.Tensor:
    w = np.asarray(W0)[None] + np.asarray(ts)[:, None] * np.asarray(D)[None]
    return torch.as_tensor(np.clip(w, 1.0, 10.0))


def _problem(n: int, **kwargs) -> PathProblem:
    return PathProblem(scenarios.apply_overrides(scenarios.load("paper-free"), {"n_samples": n}), **kwargs)


def test_swing_ratio_is_one_constant():
    from nurbs_env import joint_path
    from nurbs_env.kernels import joint_tracking

    assert joint_tracking.SWING_RATIO == joint_path.SWING_RATIO


def test_band_values():
    assert wrist_singular_tol(torch.float64) == pytest.approx(np.finfo(np.float64).eps ** (2 / 3))
    assert 1e-11 < wrist_singular_tol(torch.float64) < 1e-10
    assert wrist_singular_tol(torch.float32) == pytest.approx(np.finfo(np.float32).eps ** (2 / 3))


def test_closed_form_band_is_the_default():
    """A wrist at |sin q5| = 1e-10 (inside sqrt(eps)'s band, outside eps ** (2/3)'s) keeps its own q4 and q6,
    where the band would have set q4 to the reference (0 without one)."""
    from test_analytic_ik import fk_numpy

    from nurbs_env.robots.kr15 import MDH_TABLE

    q = np.array([[0.3, -1.2, 1.1, 0.7, 1e-10, -0.4]])
    pose = torch.as_tensor(fk_numpy(q))
    cands, valid = ik_candidates(pose, MDH_TABLE)
    err = (cands[0] - torch.as_tensor(q[0])).abs().amax(-1)  # (8,)
    assert bool(valid.any()) and float(err.min()) < 1e-3  # q4's conditioning: ~250 eps / |sin q5|
    banded, _ = ik_candidates(pose, MDH_TABLE, singular_tol=math.sqrt(np.finfo(np.float64).eps))
    assert float((banded[0, :, 3].abs()).min()) < 1e-12  # the old band: q4 from the (zero) reference


@pytest.mark.parametrize("kernels", [True, False])
def test_pass_beside_the_pole_is_converged(kernels):
    ts = T_OUT + T_IN
    w = _weights(ts)
    coarse = _problem(100, kernels=kernels).evaluate(w, details=True)
    fine = _problem(1600, kernels=kernels).evaluate(w)
    jd_c = coarse.terms["joint_distance"].numpy()
    jd_f = fine.terms["joint_distance"].numpy()
    assert bool(coarse.ik_converged.all()) and bool((coarse.terms["singularity"] == 0).all())
    # the rows inside do pass the pole between the two bands' widths (the case this test is about)
    for i, t in enumerate(ts):
        m = int(coarse.refined_count[i])
        q5 = coarse.refined_joints[i, :m, 4].numpy()
        u = coarse.refined_u[i, :m].numpy()
        near = (u > 0.935) & (u < 0.945)
        miss = np.abs(np.sin(q5[near])).min()
        if t in T_IN:
            assert wrist_singular_tol(torch.float64) < miss < 2e-8, (t, miss)
    # converged in n, and continuous across the former band
    np.testing.assert_allclose(jd_c, jd_f, rtol=5e-3)
    np.testing.assert_allclose(jd_c, jd_c[1], rtol=1e-3)
    assert float(coarse.fitness.max()) < 0.0250  # not the 0.028-0.029 of the band's artefact


def test_kernels_equal_torch_beside_the_pole():
    w = _weights(T_IN)
    a = _problem(100, kernels=True).evaluate(w)
    b = _problem(100, kernels=False).evaluate(w)
    np.testing.assert_allclose(a.terms["joint_distance"].numpy(), b.terms["joint_distance"].numpy(), rtol=1e-9)
    np.testing.assert_allclose(a.fitness.numpy(), b.fitness.numpy(), rtol=1e-9)


#: Row 7,070 of 40,960 uniform paper-free draws (numpy seed 11): the worst of the rows whose joint travel at n = 100
#: was off the n = 400 one before the swing test (2 rows by more than 5 %, 31 by more than 1 %; none by 1 % with it).
#: Between the samples at u = 0.9192 and 0.9293 the wrist axis comes within |v| = 3e-4 of the pole and recedes
#: (v = sin q5 (cos q4, sin q4)), its direction swinging by about 2 rad and back: q4 goes 3.42 -> 5.47 -> 3.49 and q6
#: the opposite way (n = 1,600). The samples' ends differ by 0.08 rad and the pole is farther from their chord than
#: its length, so neither the 0.2-rad step rule nor the pole test flags the segment; v at its end departs from the
#: continuation of the neighbouring segment by 7x its distance to the pole, which the swing test
#: (``joint_path._swings_near_wrist_pole``) flags. Without it: 33.07 rad at n = 100, 41.0 at n >= 200.
SWING_ROW = [6.925819963374195, 4.0455783720197065, 6.465555544225033, 8.492614757724958, 9.317836287897803,
            4.359477855017381, 2.1040081066753884, 7.579374259415263, 9.283442234565305, 5.300559269308623,
            8.505902510204038, 8.225054453926603, 2.1185607301346416, 3.016218477519084, 1.6302369684705167,
            9.797753408647022]


@pytest.mark.parametrize("kernels", [True, False])
def test_wrist_swing_near_the_pole_between_samples(kernels):
    w = torch.as_tensor([SWING_ROW])
    coarse = _problem(100, kernels=kernels).evaluate(w, details=True)
    fine = _problem(1600, kernels=kernels).evaluate(w).terms["joint_distance"]
    np.testing.assert_allclose(coarse.terms["joint_distance"].numpy(), fine.numpy(), rtol=5e-3)
    assert float(coarse.terms["joint_distance"][0]) > 40.0  # the swing's 4 rad per wrist joint are counted
    m = int(coarse.refined_count[0])
    q4 = coarse.refined_joints[0, :m, 3].numpy()
    u = coarse.refined_u[0, :m].numpy()
    inside = (u > 0.9192) & (u < 0.9293)
    assert q4[inside].max() - q4[inside].min() > 1.9  # the points inside follow q4 up to ~5.47 rad and back


def test_convergence_audit_example(capsys, tmp_path):
    """The audit command: a small run passes and names its figures; the swing row, evaluated alone, is
    converged (it was 20 % off before the swing test); a threshold below its error fails the run."""
    audit = load_example("convergence_audit")
    assert audit.main(["--rows", "128", "--seed", "11", "--save", str(tmp_path / "worst.npy")]) == 0
    out = capsys.readouterr().out
    assert "IK verdict changed in" in out and "joint_distance" in out and "worst rows" in out
    assert np.load(tmp_path / "worst.npy").shape == (5, 16)
    assert audit.main(["--rows", "128", "--seed", "11", "--fail-above", "0"]) == 1  # every row differs a little
    coarse = audit.evaluate(_problem(100), np.asarray([SWING_ROW]))
    fine = audit.evaluate(_problem(400), np.asarray([SWING_ROW]))
    np.testing.assert_allclose(coarse["joint_distance"], fine["joint_distance"], rtol=5e-3)
    assert "clearance" not in out  # paper-free: no obstacles, nothing to compare
    assert audit.main(["--scenario", "paper-obstacle", "--rows", "64", "--seed", "3"]) == 0
    line = next(x for x in capsys.readouterr().out.splitlines() if x.strip().startswith("clearance [mm]"))
    assert line.endswith(f"beyond both sides' accuracy: 0 of {line.split()[-1]}") and int(line.split()[-1]) > 0
