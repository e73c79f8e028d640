"""Reference values: every built-in suite member has one, its stored weights evaluate to its stored cost
bit for bit, a stale objective version is refused in one line, and the command recomputes them."""

from __future__ import annotations

import json

import numpy as np
import pytest

from nurbs_env import scenarios
from nurbs_env.objective_version import OBJECTIVE_VERSION
from nurbs_env.problem import PathProblem
from nurbs_env.scenarios import reference_values as R
from nurbs_env.scenarios import suite

TINY = {"popsize": 10, "runs": [["cma-bipop", [0], 60], ["pso-wc", [0], 40]],
        "local": {"optimizer": "cma", "sigma0": 0.02, "seed": 0, "evaluations": 30}}


def test_every_suite_member_has_a_reference_of_this_objective():
    data = json.loads(R.REFERENCES_FILE.read_text())
    assert data["objective_version"] == OBJECTIVE_VERSION and data["search"] == json.loads(json.dumps(R.SEARCH))
    refs = R.load_references()
    members = {m for name in suite.names() for m in suite.get(name).members}
    assert members <= set(refs)
    for name in suite.get("small-v1").builtin:  # the built-ins are cheap to load: same scenario
        assert refs[name].content_hash == scenarios.content_hash(scenarios.load(name))


def test_stored_weights_evaluate_to_the_stored_cost_bit_for_bit():
    for name, ref in R.load_references().items():
        scn = scenarios.loads(ref.toml, default_name=name)
        assert scenarios.content_hash(scn) == ref.content_hash, name
        res = PathProblem(scn).evaluate(ref.weights[None, :])
        assert float(res.cost[0]) == ref.cost, name  # exact
        assert ref.feasible == (int(res.collisions[0]) == 0 and bool(res.ik_converged[0])), name
        assert res.cost.dtype.is_floating_point and ref.weights.shape == (PathProblem(scn).dim,)


def test_a_stale_objective_version_is_refused_in_one_line(tmp_path):
    data = json.loads(R.REFERENCES_FILE.read_text())
    data["objective_version"] = OBJECTIVE_VERSION + 1
    path = tmp_path / "references.json"
    path.write_text(json.dumps(data))
    with pytest.raises(ValueError, match=r"objective version .*recompute them with `nurbs-env reference SUITE`") as e:
        R.load_references(path)
    assert "\n" not in str(e.value)
    assert R.load_references(tmp_path / "absent.json") == {}


def test_reference_for_matches_the_scenario_content_without_overrides():
    refs = R.load_references()
    scn = scenarios.load("paper-obstacle")
    digest = scenarios.content_hash(scn)
    assert R.reference_for({"scenario": "paper-obstacle", "scenario_hash": digest}, refs) is refs["paper-obstacle"]
    assert R.reference_for({"scenario": "paper-obstacle"}, refs) is refs["paper-obstacle"]  # hashed from the file
    assert R.reference_for({"scenario": "paper-obstacle", "scenario_hash": digest,
                            "scenario_overrides": {"n_samples": 30}}, refs) is None
    assert R.reference_for({"scenario": "x", "scenario_hash": "0" * 64}, refs) is None


def test_the_command_recomputes_with_progress_and_time(tmp_path, monkeypatch, capsys):
    from nurbs_env.cli import main

    monkeypatch.setattr(R, "SEARCH", TINY)
    out = tmp_path / "refs.json"
    assert main(["reference", "small-v1", "--members", "paper-free", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "[1/1] paper-free" in text and "cma-bipop seed 0, 60 evaluations" in text and "\ntime: " in text
    refs = R.load_references(out)
    assert set(refs) == {"paper-free"} and json.loads(out.read_text())["search"] == TINY
    res = PathProblem("paper-free").evaluate(refs["paper-free"].weights[None, :])
    assert float(res.cost[0]) == refs["paper-free"].cost
    assert main(["reference", "small-v1", "--members", "nope", "--out", str(out)]) == 2
    assert "--members: ['nope'] are not members of small-v1" in capsys.readouterr().err
    # the same search again gives the same reference (the search is seeded)
    again = R.compute_references("small-v1", tmp_path / "again.json", members=["paper-free"], progress=None)
    assert again["paper-free"].cost == refs["paper-free"].cost
    np.testing.assert_array_equal(again["paper-free"].weights, refs["paper-free"].weights)
