"""Text from outside: JSON and TOML nested too deep are refused with one line (no RecursionError), control
characters never reach the terminal or a report raw, scenario names and descriptions are bounded, and
``--weights`` refuses what the API refuses."""

from __future__ import annotations

import json

import numpy as np
import pytest

from nurbs_env import scenarios
from nurbs_env._untrusted import MAX_NESTING, check_nesting, escape_controls, json_loads, nesting_depth
from nurbs_env.cli import main
from nurbs_env.scenarios import Scenario, ScenarioError

DEEP = 100_000  # far beyond Python's recursion limit: a RecursionError without the check


def test_nesting_depth_counts_brackets_outside_strings_and_comments():
    assert nesting_depth('{"a": [1, [2, {"b": "[[[[["}]]}') == 4
    assert nesting_depth('"[[[\\"[[["') == 0
    toml = 'a = "[[[" # [[[[\nb = \'[[[\'\nc = """[[\n[[[\\""""\nd = \'\'\'[[[\'\'\'\'\ne = [[1], [2]]\n[[f]]\n'
    assert nesting_depth(toml, "toml") == 2
    for name in scenarios.names():
        text = (scenarios.files._data_dir() / f"{name}.toml").read_text()
        assert nesting_depth(text, "toml") <= 3
    check_nesting("[" * MAX_NESTING + "]" * MAX_NESTING, "x")
    with pytest.raises(ValueError, match=f"x nests arrays/tables {MAX_NESTING + 1} deep; at most {MAX_NESTING}"):
        check_nesting("[" * (MAX_NESTING + 1), "x")


def test_deep_json_and_toml_are_refused_with_one_line(tmp_path):
    with pytest.raises(ValueError, match=f"nests arrays/tables {DEEP} deep"):
        json_loads("[" * DEEP + "]" * DEEP, "the file")
    assert json_loads('{"a": [1, 2]}', "the file") == {"a": [1, 2]}
    with pytest.raises(json.JSONDecodeError):
        json_loads("{", "the file")
    deep_toml = GOOD_TOML + "x = " + "[" * DEEP + "]" * DEEP + "\n"
    with pytest.raises(ScenarioError, match=f"f.toml: \\(file\\) nests arrays/tables {DEEP} deep"):
        scenarios.loads(deep_toml, source="f.toml")
    inline = GOOD_TOML + "x = " + "{a = " * DEEP + "1" + "}" * DEEP + "\n"
    with pytest.raises(ScenarioError, match="nests arrays/tables"):
        scenarios.loads(inline)


def test_the_cli_refuses_deep_json_in_every_flag(tmp_path, capsys):
    deep = "[" * DEEP + "]" * DEEP
    weights = tmp_path / "w.json"
    weights.write_text(deep)
    cases = [
        (["evaluate", "--weights", str(weights), "--figure", str(tmp_path / "f.png")], "--weights: "),
        (["compare", "--options", deep, "--out", str(tmp_path / "c")], "--options must be a JSON object"),
        (["compare", "--set", f"witness={deep}", "--out", str(tmp_path / "c")], "--set witness: the value nests"),
    ]
    for argv, start in cases:
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and start in err and f"{DEEP} deep" in err, err[:300]
    assert not (tmp_path / "c").exists()


def test_a_deep_study_manifest_is_named_as_corrupt(tmp_path, capsys):
    (tmp_path / "study.json").write_text('{"kind": "compare", "config": ' + "[" * DEEP + "]" * DEEP + "}")
    assert main(["plot", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "study.json: not a valid study manifest" in err and f"{DEEP + 1} deep" in err


def test_escape_controls():
    assert escape_controls("plain text, ümlaut") == "plain text, ümlaut"
    assert escape_controls("\x1b[2Jred\u202eevil\x00") == "\\x1b[2Jred\\u202eevil\\x00"
    assert escape_controls("a\nb\tc", keep="\n") == "a\nb\\x09c"
    assert escape_controls(ValueError("\x07")) == "\\x07"


def test_failed_run_errors_are_escaped_in_the_report_and_on_the_terminal():
    from nurbs_env.study import report

    class Data:
        flags = []
        failed = [{"key": "k\x1b", "error": "ValueError: \x1b[31mred\x1b[0m\nsecond line"}]

    lines = report._failed_section(Data())
    assert "- `k\\x1b`: ValueError: \\x1b[31mred\\x1b[0m\\x0asecond line" in lines
    assert not any("\x1b" in line or "\n" in line for line in lines)


def test_cli_error_lines_escape_control_characters(tmp_path, capsys):
    assert main(["evaluate", "--weights", "1,2", "--figure", str(tmp_path / "no\x1b[2Jdir" / "f.png")]) == 2
    err = capsys.readouterr().err
    assert "\x1b" not in err and "no\\x1b[2Jdir" in err


GOOD_TOML = 'name = "n"\nvia_joints = [[0, 0, 0, 0, 0, 0], [0.5, 0, 0, 0, 0, 0]]\n'


@pytest.mark.parametrize("name, match", [
    ("a\x1b[2Jb", "name must not hold control characters; got '\\\\x1b'"),
    ("a\u202eb", "name must not hold control characters; got '\\\\u202e'"),
    ("a\nb", "name must not hold control characters; got '\\\\n'"),
    ("x" * 201, "name must have at most 200 characters; got 201"),
])
def test_scenario_names_are_bounded_plain_text(name, match):
    q = [[0.0] * 6, [0.5] + [0.0] * 5]
    with pytest.raises(ScenarioError, match=match):
        Scenario(name=name, via_joints=q)
    with pytest.raises(ScenarioError, match=match.replace("name", "f.toml: name", 1)):
        scenarios.loads(GOOD_TOML.replace('"n"', json.dumps(name)), source="f.toml")


def test_scenario_descriptions_keep_newlines_and_tabs_only():
    q = [[0.0] * 6, [0.5] + [0.0] * 5]
    assert Scenario(name="n", via_joints=q, description="one\n\ttwo").summary == "one"
    with pytest.raises(ScenarioError, match="description must not hold control characters; got '\\\\x1b'"):
        Scenario(name="n", via_joints=q, description="one\x1b[2J")
    with pytest.raises(ScenarioError, match="description must have at most 100000 characters"):
        Scenario(name="n", via_joints=q, description="x" * 100_001)
    s = Scenario(name="random-1 b", via_joints=q, description="with \u00e9 and \u00a0")
    assert scenarios.loads(scenarios.to_toml(s)) == s


@pytest.mark.parametrize("values, what", [
    (np.array([1 + 2j] * 16), "dtype complex128"),
    (np.ones(16, dtype=bool), "dtype bool"),
    (np.array(["1"] * 16), "dtype <U1"),
])
def test_weights_files_refuse_complex_bool_and_text(tmp_path, capsys, values, what):
    path = tmp_path / "w.npy"
    np.save(path, values)
    assert main(["evaluate", "--weights", str(path), "--figure", str(tmp_path / "f.png")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "does not hold a list of numbers" in err and what in err


def test_weights_json_refuses_booleans(tmp_path, capsys):
    path = tmp_path / "w.json"
    path.write_text(json.dumps([True] + [2.0] * 15))
    assert main(["evaluate", "--weights", str(path), "--figure", str(tmp_path / "f.png")]) == 2
    assert "true and false are not weights" in capsys.readouterr().err


def test_out_of_bounds_weights_are_reported_exactly():
    from nurbs_env import PathProblem

    problem = PathProblem("paper-free")
    w = np.full(problem.dim, 5.0)
    w[3] = np.nextafter(10.0, np.inf)
    with pytest.raises(ValueError, match=r"got 10\.000000000000002 at index \(0, 3\)"):
        problem.check_weights(w)


def test_a_sparse_tensor_is_refused_by_name():
    import torch

    from nurbs_env import PathProblem

    problem = PathProblem("paper-free")
    w = torch.full((1, problem.dim), 5.0, dtype=torch.float64)
    for sparse in (w.to_sparse(), w.to_sparse_csr()):
        with pytest.raises(ValueError, match="weights must be a dense array .*got a tensor of layout sparse_c"):
            problem.evaluate(sparse)


def test_impossible_stored_values_are_flagged_on_reading():
    from nurbs_env.study import report
    from nurbs_env.study.results import implausible

    good = {"best_fitness": 0.05, "fitness_bound": 0.0695, "evaluations": 12, "iterations": 2, "collisions": 0}
    assert implausible(good) == []
    assert implausible({**good, "best_fitness": 0.99}) == ["best_fitness 0.99 is above the scenario's fitness "
                                                           "bound 0.0695"]
    assert implausible({**good, "best_fitness": float("nan")}) == ["best_fitness nan is outside (0, 1]"]
    assert implausible({**good, "evaluations": -3, "collisions": 1.5}) == [
        "evaluations -3 is not a count (an int >= 0)", "collisions 1.5 is not a count (an int >= 0)"]

    class Data:
        failed = []
        flags = ["k\x1b: best_fitness 0.99 is above the scenario's fitness bound 0.0695"]

    lines = report._failed_section(Data())
    assert lines[0] == "## Values flagged on reading"
    assert "- k\\x1b: best_fitness 0.99 is above the scenario's fitness bound 0.0695" in lines
