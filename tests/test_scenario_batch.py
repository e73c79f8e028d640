"""ScenarioBatch: a batch whose rows lie on different scenarios equals per-scenario PathProblem.evaluate, row by
row, on the kernels' path (one pass over scenario tables) and on the torch path (grouped by scenario)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from nurbs_env import PathProblem, kernels
from nurbs_env.cost import TERMS
from nurbs_env.robots import kr15
from nurbs_env.scenario_batch import ScenarioBatch, StageTimes
from nurbs_env.scenarios import load, random_scenario
from nurbs_env.scenarios.random import DIFFICULTIES

F64 = torch.float64


def _moved(seed: int, obstacles: tuple) -> object:
    """paper-obstacle's via joints with joints 1-3 moved at random (up to 0.3 rad), given obstacles."""
    base = load("paper-obstacle")
    via = np.array(base.via_joints)
    via[:, :3] += np.random.default_rng(seed).uniform(-0.3, 0.3, (via.shape[0], 3))
    return dataclasses.replace(base, name=f"moved-{seed}", via_joints=tuple(map(tuple, via)), obstacles=obstacles)


@pytest.fixture(scope="module")
def batch(one_torch_thread):
    """Paper-free (singular via points: a longer tracking grid), paper-obstacle (1 obstacle), random scenarios
    with 0 and 1-2 obstacles (no singular via points), and moved paper scenarios with 2 and 3 obstacles."""
    robot = kr15()
    medium_count, medium = DIFFICULTIES["medium"]
    scenarios = [
        "paper-free", "paper-obstacle",
        random_scenario(1, robot, n_obstacles=0),
        random_scenario(3, robot, n_obstacles=medium_count, config=medium),
        _moved(1, ((1.0, 0.3, 0.08, -0.6, 0.4), (0.9, -0.4, 0.05, -0.5, 0.3))),
        _moved(2, ((1.1, 0.1, 0.06, -0.6, 0.3), (0.8, -0.3, 0.05, -0.5, 0.2), (0.6, 0.6, 0.1, -0.6, 0.5))),
    ]
    return ScenarioBatch(scenarios, robot=robot)


def _weights(batch, B: int, seed: int):
    rng = np.random.default_rng(seed)
    w = torch.from_numpy(rng.uniform(1.0, 10.0, (B, 16)))
    scenario = torch.from_numpy(rng.integers(0, len(batch), B))
    scenario[: len(batch)] = torch.arange(len(batch))  # every scenario at least once
    return w, scenario[torch.from_numpy(rng.permutation(B))]


def _assert_rows_equal(result, expected, rows, exact: bool):
    """Rows ``rows`` of ``result`` against ``expected`` (a PathResult of those rows)."""
    for name in ("fitness", "cost", "clearance", *(f"terms.{t}" for t in TERMS)):
        get = (lambda r: r.terms[name[6:]]) if name.startswith("terms.") else (lambda r: getattr(r, name))
        a, b = get(result)[rows], get(expected)
        assert torch.equal(torch.isinf(a), torch.isinf(b)), name
        fin = torch.isfinite(b)
        if exact:
            assert torch.equal(a[fin], b[fin]), name
        else:
            assert torch.allclose(a[fin], b[fin], rtol=1e-12, atol=1e-12), name
    assert torch.equal(result.collisions[rows], expected.collisions)
    assert torch.equal(result.ik_converged[rows], expected.ik_converged)


def test_kernel_path_equals_each_scenarios_evaluate_row_by_row(batch):
    """One call over the tables; row i is bit for bit PathProblem.evaluate of row i alone on its scenario."""
    w, scenario = _weights(batch, 48, seed=0)
    with kernels.enabled(True):
        result = batch.evaluate(w, scenario)
        assert len(result) == 48
        for i in range(48):
            _assert_rows_equal(result, batch.problems[int(scenario[i])].evaluate(w[i : i + 1]), [i], exact=True)
    # the mix is a real one: collisions and collision-free rows, scenarios with and without obstacles
    assert (result.collisions > 0).any() and (result.collisions == 0).any()
    assert torch.isinf(result.clearance).any() and torch.isfinite(result.clearance).any()


def test_torch_path_equals_each_scenarios_evaluate(batch):
    """Kernels off: grouped by scenario, each group exactly its problem's evaluate of those rows, and every row
    that of PathProblem.evaluate of the row alone to rounding; the same verdicts as the kernel path."""
    w, scenario = _weights(batch, 18, seed=1)
    with kernels.enabled(False):
        result = batch.evaluate(w, scenario)
        for s, problem in enumerate(batch.problems):
            rows = (scenario == s).nonzero().squeeze(1)
            _assert_rows_equal(result, problem.evaluate(w[rows]), rows, exact=True)
        for i in range(0, 18, 3):
            _assert_rows_equal(result, batch.problems[int(scenario[i])].evaluate(w[i : i + 1]), [i], exact=False)
    with kernels.enabled(True):
        compiled = batch.evaluate(w, scenario)
    assert torch.equal(compiled.collisions, result.collisions)
    assert torch.equal(compiled.ik_converged, result.ik_converged)
    assert torch.allclose(compiled.cost, result.cost, rtol=1e-9)


def test_details_per_row_and_chunks(batch, backend):
    """details=True: each row's joints, times, knots are its scenario's; a batch split into chunks by
    max_batch gives the same rows."""
    w, scenario = _weights(batch, 12, seed=2)
    result = batch.evaluate(w, scenario, details=True)
    assert result.knots.shape == (12, 21)
    for i in (0, 5, 11):
        problem = batch.problems[int(scenario[i])]
        ref = problem.evaluate(w[i : i + 1], details=True)
        assert torch.equal(result.knots[i], ref.knots)
        assert torch.allclose(result.joints[i], ref.joints[0], rtol=0, atol=1e-12)
        assert torch.allclose(result.times[i], ref.times[0], rtol=1e-12, atol=1e-12)
        assert torch.allclose(result.poses[i], ref.poses[0], rtol=0, atol=1e-12)
    small = ScenarioBatch([PathProblem(p.scenario, robot=p.robot, max_batch=5) for p in batch.problems])
    assert small.max_batch == 5
    chunked, whole = small.evaluate(w, scenario).cost, batch.evaluate(w, scenario).cost
    if backend.name == "compiled":  # a row's bits do not depend on its chunk
        assert torch.equal(chunked, whole)
    else:  # torch's reductions may round by batch shape (PathProblem.evaluate's docstring)
        torch.testing.assert_close(chunked, whole, rtol=1e-12, atol=0)


def test_every_backend_gives_each_row_its_scenarios_evaluate(batch, backend):
    """The contract of a backend: the rows of scenario s in a mixed batch are bit for bit its problem's evaluate of
    those rows (one pass over per-row tables, or one pass per scenario), and the details' knots each row's own."""
    w, scenario = _weights(batch, 14, seed=6)
    result = batch.evaluate(w, scenario, details=True)
    for s, problem in enumerate(batch.problems):
        rows = (scenario == s).nonzero().squeeze(1)
        expected = problem.evaluate(w[rows], details=True)
        _assert_rows_equal(result, expected, rows, exact=True)
        assert torch.equal(result.knots[rows], expected.knots.expand(rows.shape[0], -1))
        assert torch.equal(result.refined_count[rows], expected.refined_count)


def test_float32_rows_equal_their_problems():
    """The torch path serves float32 (and CUDA, autograd): row i equals its float32 problem's evaluate."""
    batch32 = ScenarioBatch(["paper-free", "paper-obstacle"], dtype=torch.float32)
    w = np.random.default_rng(3).uniform(1.0, 10.0, (4, 16))
    scenario = np.array([1, 0, 1, 0])
    result = batch32.evaluate(w, scenario)
    assert result.cost.dtype == torch.float32
    for s in (0, 1):
        rows = np.nonzero(scenario == s)[0]
        expected = batch32.problems[s].evaluate(w[rows])
        assert torch.equal(result.cost[rows], expected.cost)
        assert torch.equal(result.collisions[rows], expected.collisions)


def test_bad_input_is_refused(batch):
    w = torch.full((3, 16), 2.0, dtype=F64)
    with pytest.raises(ValueError, match=r"scenario must have shape \(B,\) = \(3,\)"):
        batch.evaluate(w, [0, 1])
    with pytest.raises(ValueError, match=r"scenario must lie in \[0, 6\)"):
        batch.evaluate(w, [0, 1, 6])
    with pytest.raises(ValueError, match="scenario must be integers"):
        batch.evaluate(w, np.array([0.0, 1.0, 2.0]))
    with pytest.raises(ValueError, match="weights"):
        batch.evaluate(torch.full((3, 16), 20.0, dtype=F64), [0, 1, 2])
    with pytest.raises(ValueError, match="n_samples"):
        ScenarioBatch(["paper-free", dataclasses.replace(load("paper-obstacle"), n_samples=50)])
    with pytest.raises(ValueError, match="at least one"):
        ScenarioBatch([])


def test_stage_times_time_each_stage_and_change_nothing(batch):
    """A StageTimes passed to evaluate gets every stage's seconds (kernels: the stages in order; torch: the
    grouped call) and the IK fallback's sample count; the results are bit for bit those without it."""
    w, scenario = _weights(batch, 10, seed=4)
    with kernels.enabled(True):
        plain = batch.evaluate(w, scenario)
        times = StageTimes()
        timed = batch.evaluate(w, scenario, stages=times)
        batch.evaluate(w, scenario, stages=times)
    for name in ("fitness", "cost", "clearance", "collisions", "ik_converged"):
        assert torch.equal(getattr(timed, name), getattr(plain, name)), name
    assert list(times.seconds) == ["checks", "curve", "joint path", "time law", "collisions", "costs", "result"]
    assert times.calls == 2 and all(t >= 0 for t in times.seconds.values())
    assert times.seconds["collisions"] > times.seconds["checks"]  # obstacles in most rows: the big stage
    assert set(times.counts) == {"IK fallback samples"} and times.counts["IK fallback samples"] % 2 == 0  # 2 calls
    work = times.totals  # the collision stage's work, summed over the 2 calls
    assert work["rows"] == 2 * 10 and work["colliding rows"] == 2 * int((plain.collisions > 0).sum())
    assert work["depth of colliding rows"] == pytest.approx(-2 * float(plain.clearance[plain.collisions > 0].sum()))
    assert work["configurations checked"] >= work["refined points"] > 0
    with kernels.enabled(False):
        grouped = StageTimes()
        batch.evaluate(w[:2], scenario[:2], stages=grouped)
    assert list(grouped.seconds) == ["checks", "grouped torch path"] and grouped.counts == grouped.totals == {}


def test_control_points_of_each_row_are_its_own_on_both_paths(batch):
    """The compiled control points of a mixed batch are bit for bit PathProblem.curve of each row alone on its
    scenario, and the torch path's fixed-order sum gives the same bits."""
    from nurbs_env.backend import get

    w, scenario = _weights(batch, 20, seed=5)
    mixed = get("compiled").curve(batch._scenes, w, scenario.numpy())
    expected = torch.cat([batch.problems[int(s)].curve(w[i : i + 1]) for i, s in enumerate(scenario)])
    assert torch.equal(mixed, expected)
    torch_path = torch.cat([batch.problems[int(s)].nurbs.control_points(w[i : i + 1]) for i, s in enumerate(scenario)])
    assert torch.equal(torch_path, expected)
