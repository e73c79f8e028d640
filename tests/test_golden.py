"""The golden results (``tests/golden/objective.json``, written by ``python tests/golden.py --write``): the current
code reproduces them bit for bit on the CPU float64 path, within stated tolerances on the torch path and in
float32, and the file is the one registered for the current objective version."""

from __future__ import annotations

import numpy as np
import pytest
import torch

import golden
from nurbs_env import PathProblem
from nurbs_env.objective_version import GOLDEN_DIGESTS, OBJECTIVE_VERSION

#: the torch path (no compiled kernels) against the golden values: max relative difference of a cost
TORCH_RTOL = 1e-8
#: float32 against the golden values: max relative difference of a cost
FLOAT32_RTOL = 1e-5


@pytest.fixture(scope="module")
def stored() -> dict:
    return golden.load()


def test_the_file_is_the_current_versions(stored):
    """A regenerated golden file must come with a new objective version and its digest registered."""
    assert stored["objective_version"] == OBJECTIVE_VERSION
    assert golden.digest(stored["cases"]) == stored["digest"], "the file was edited by hand"
    assert GOLDEN_DIGESTS.get(OBJECTIVE_VERSION) == stored["digest"], (
        "the golden results changed without a new objective version: move nurbs_env.objective_version.OBJECTIVE_VERSION, "
        "register the digest that `python tests/golden.py --write` prints and say what moved in the CHANGELOG")
    assert sorted(GOLDEN_DIGESTS) == list(range(1, OBJECTIVE_VERSION + 1))
    assert len(set(GOLDEN_DIGESTS.values())) == len(GOLDEN_DIGESTS)


def test_the_cases_exercise_every_verdict(stored):
    cases = stored["cases"]
    assert sum(len(c["cost"]) for c in cases.values()) >= 300
    collisions = [n for c in cases.values() for n in c["collisions"]]
    converged = [v for c in cases.values() for v in c["ik_converged"]]
    assert 0 < sum(n > 0 for n in collisions) < len(collisions)
    assert 0 < sum(converged) < len(converged)


def _rows(case: dict, n: int):
    w = np.array([[float.fromhex(x) for x in row] for row in case["weights"][:n]])
    cost = np.array([float.fromhex(x) for x in case["cost"][:n]])
    return w, cost, np.array(case["collisions"][:n]), np.array(case["ik_converged"][:n])


def test_each_backend_reproduces_the_file(stored, backend):
    """Bit for bit on the compiled backend (every row of every case); on the torch backend each case's first 20
    rows within :data:`TORCH_RTOL` with identical verdicts."""
    if backend.name == "compiled":
        current = golden.compute(golden.stored_cases(stored["cases"]))
        found = golden.differences(stored["cases"], current)
        assert not found, "\n".join(found)
        return
    for name, (scenario, _) in golden.stored_cases(stored["cases"]).items():
        w, cost, collisions, converged = _rows(stored["cases"][name], 20)
        r = PathProblem(scenario).evaluate(w)
        got = r.cost.double().numpy()
        assert np.all(np.abs(got - cost) <= TORCH_RTOL * np.abs(cost)), (name, np.abs(got / cost - 1).max())
        assert np.array_equal(r.collisions.numpy(), collisions), name
        assert np.array_equal(r.ik_converged.numpy(), converged), name


def test_float32_agrees_within_its_stated_tolerance(stored):
    for name, (scenario, _) in golden.stored_cases(stored["cases"]).items():
        if name == "paper-obstacle-topp":
            continue  # see test_float32_topp_on_paper_obstacle
        w, cost, collisions, converged = _rows(stored["cases"][name], 20)
        r = PathProblem(scenario, dtype=torch.float32).evaluate(w.astype(np.float32))
        got = r.cost.double().numpy()
        assert np.all(np.abs(got - cost) <= FLOAT32_RTOL * np.abs(cost)), (name, np.abs(got / cost - 1).max())
        assert np.array_equal(r.collisions.numpy(), collisions), name
        assert np.array_equal(r.ik_converged.numpy(), converged), name


@pytest.mark.xfail(strict=True, reason="TOPP-RA in float32 finds paper-obstacle's paths infeasible (time inf)")
def test_float32_topp_on_paper_obstacle(stored):
    scenario, _ = golden.stored_cases(stored["cases"])["paper-obstacle-topp"]
    w, cost, _, _ = _rows(stored["cases"]["paper-obstacle-topp"], 5)
    got = PathProblem(scenario, dtype=torch.float32).evaluate(w.astype(np.float32)).cost.double().numpy()
    assert np.all(np.abs(got - cost) <= FLOAT32_RTOL * np.abs(cost))
