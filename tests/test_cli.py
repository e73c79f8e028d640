"""The ``nurbs-env`` command line, called in-process through ``nurbs_env.cli.main``."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from nurbs_env import scenarios
from nurbs_env.cli import main, parse_weights
from nurbs_env.problem import PathProblem

from study_helpers import check_png

ROOT = Path(__file__).resolve().parents[1]
TINY = ["--scenario", "paper-free", "--runs", "1", "--iterations", "2", "--popsize", "6", "--workers", "1",
        "--no-progress", "--set", "n_samples=30"]


def test_reproduce_resume_plot_and_refusal(tmp_path, capsys):
    out = str(tmp_path / "study")
    assert main(["reproduce", *TINY, "--out", out]) == 0
    text = capsys.readouterr().out
    assert "4 runs executed now, 0 already stored" in text and "report.md" in text
    assert "Average execution time per run, paper (min) | 31 | 41 | 37" in text  # the table is printed
    assert main(["reproduce", *TINY, "--out", out]) == 0
    assert "0 runs executed now, 4 already stored" in capsys.readouterr().out
    (Path(out) / "report.md").unlink()
    assert main(["plot", out]) == 0
    assert (Path(out) / "report.md").is_file()
    assert main(["reproduce", *TINY[:2], "--runs", "2", *TINY[4:], "--out", out]) == 2
    err = capsys.readouterr().err
    assert "differing keys: runs" in err and "existing 1, requested 2" in err


def test_reproduce_stops_after_max_runs_and_says_how_to_resume(tmp_path, capsys):
    out = str(tmp_path / "study")
    assert main(["reproduce", *TINY, "--out", out, "--max-runs", "1"]) == 0
    text = capsys.readouterr().out
    assert "1 runs executed now" in text and "3 remaining" in text and "rerun the same command" in text
    assert not (Path(out) / "report.md").exists()


def test_evaluate_prints_the_cost_breakdown_and_writes_the_path_figure(tmp_path, capsys):
    weights = np.linspace(1.0, 10.0, 16)
    figure = tmp_path / "path.png"
    assert main(["evaluate", "--scenario", "paper-obstacle", "--weights", ",".join(map(str, weights)),
                 "--figure", str(figure)]) == 0
    text = capsys.readouterr().out
    ref = PathProblem("paper-obstacle").evaluate(weights)
    for term, value in ref.terms.items():
        line = next(line for line in text.splitlines() if line.startswith(term))
        assert float(line.split()[1]) == pytest.approx(float(value[0]), rel=1e-5)
    fitness_line = next(line for line in text.splitlines() if line.startswith("fitness"))
    assert float(fitness_line.split()[2]) == pytest.approx(float(ref.fitness[0]), rel=1e-5)
    check_png(figure)


def test_weights_from_files(tmp_path):
    w = np.arange(1.0, 17.0) / 2 + 1
    (tmp_path / "w.json").write_text(json.dumps({"weights": w.tolist()}))
    (tmp_path / "l.json").write_text(json.dumps(w.tolist()))
    np.save(tmp_path / "w.npy", w)
    (tmp_path / "w.txt").write_text(" ".join(map(str, w)))
    for name in ("w.json", "l.json", "w.npy", "w.txt"):
        np.testing.assert_array_equal(parse_weights(str(tmp_path / name)), w)


def test_evaluate_rejects_bad_weights(capsys):
    assert main(["evaluate", "--scenario", "paper-free", "--weights", "1,2,3"]) == 2
    assert "16 numbers; got 3" in capsys.readouterr().err
    assert main(["evaluate", "--scenario", "paper-free", "--weights", ",".join(["20"] * 16)]) == 2
    assert "weights" in capsys.readouterr().err


def test_scenarios_lists_every_builtin_with_its_description(capsys):
    assert main(["scenarios"]) == 0
    lines = capsys.readouterr().out.split("\n\n")[0].splitlines()
    described = scenarios.describe()
    assert len(lines) == len(scenarios.names()) == len(described)
    for name, line in zip(sorted(described), lines):
        assert line.split()[0] == name and described[name] in line


def test_scenarios_lists_every_suite_with_its_members(capsys):
    from nurbs_env.scenarios import suite

    assert main(["scenarios"]) == 0
    text = capsys.readouterr().out.split("\n\n", 1)[1]
    assert text.startswith("suites (nurbs-env compare --suite NAME)")
    blocks = {}  # suite name -> (description, members), read back from the listing
    for line in text.splitlines()[1:]:
        if not line.startswith(" "):
            name, description = line.split(maxsplit=1)
            blocks[name] = (description, [])
        else:
            blocks[name][1].extend(m.strip() for m in line.split(",") if m.strip())
    assert sorted(blocks) == suite.names() and {"small-v1", "standard-v1"} <= set(blocks)
    for name, (description, members) in blocks.items():
        assert description == suite.get(name).description
        assert tuple(members) == suite.get(name).members


def test_version_prints_the_package_version_and_exits_0(capsys):
    import nurbs_env
    from nurbs_env.cli import package_version

    assert package_version() == nurbs_env.__version__ == "0.2.0"
    with pytest.raises(SystemExit) as exit_:
        main(["--version"])
    assert exit_.value.code == 0
    assert capsys.readouterr().out == "nurbs-env 0.2.0\n"
    done = subprocess.run([sys.executable, "-m", "nurbs_env.cli", "--version"], cwd=ROOT, capture_output=True,
                          text=True, timeout=120)
    assert (done.returncode, done.stdout) == (0, "nurbs-env 0.2.0\n")


def test_version_reads_the_metadata_only_of_the_copy_imported(monkeypatch):
    """A distribution whose files are this package gives its version; one of another copy does not."""
    import importlib.metadata

    import nurbs_env
    from nurbs_env.cli import package_version

    here = Path(nurbs_env.__file__)

    class Dist:
        def __init__(self, root, version):
            self.root, self.version = root, version
            self.files = [importlib.metadata.PackagePath("nurbs_env/__init__.py")]

        def locate_file(self, file):
            return self.root / file

    monkeypatch.setattr(importlib.metadata, "distribution", lambda name: Dist(here.parents[1], "7.0"))
    assert package_version() == "7.0"
    monkeypatch.setattr(importlib.metadata, "distribution", lambda name: Dist(Path("/elsewhere"), "7.0"))
    assert package_version() == nurbs_env.__version__


def test_compare_unknown_optimizer_says_did_you_mean(tmp_path, capsys):
    assert main(["compare", "--optimizers", "pso-wc,rando", "--out", str(tmp_path / "c")]) == 2
    assert "Did you mean 'random'" in capsys.readouterr().err


def test_compare_an_optimizer_name_that_cannot_name_a_file_is_one_line(tmp_path, capsys):
    assert main(["compare", "--optimizers", "ng:../../x", "--out", str(tmp_path / "c")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "label must be letters, digits and _.+-:" in err and "'ng:../../x'" in err
    assert not (tmp_path / "c").exists()


def test_bench_unknown_name(capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["bench", "no-such-benchmark"])
    assert exit_.value.code == 2
    err = capsys.readouterr().err
    assert "invalid choice" in err and "kinematics" in err


@pytest.mark.parametrize("argv, flag", [
    (["bench", "kinematics", "--batches", "0"], "--batches"),
    (["bench", "problem", "--repeats", "-1"], "--repeats"),
    (["bench", "env", "--min-time", "nan"], "--min-time"),
    (["bench", "optimizers", "--popsize", "0"], "--popsize"),
    (["bench", "kinematics", "--threads", "0"], "--threads"),
])
def test_bench_refuses_counts_below_one_as_it_parses(capsys, argv, flag):
    with pytest.raises(SystemExit) as exit_:
        main(argv)
    assert exit_.value.code == 2
    err = capsys.readouterr().err
    assert f"argument {flag}: must be" in err and "got '" in err


def test_bench_input_errors_exit_2_not_as_a_failed_benchmark(capsys):
    argv = ["bench", "problem", "--no-first-call", "--large", "0", "--batches", "1", "--fit-batches", "1"]
    assert main([*argv, "--scenarios", "paper-free", "no-such-scenario"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "error: --scenarios 'no-such-scenario'" in err and "unknown scenario" in err
    assert main([*argv, "--set", "n_samples=2"]) == 2
    assert "n_samples must be" in capsys.readouterr().err


def _subcommands(parser):
    """name -> sub-parser of ``parser``'s sub-commands."""
    import argparse

    return next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction)).choices


def test_bench_command_and_module_take_the_same_options():
    import argparse

    from nurbs_env import benchmarks
    from nurbs_env.cli import build_parser

    def options(parser):
        return {name: sorted(o for a in p._actions for o in a.option_strings) for name, p in _subcommands(parser).items()}

    module = argparse.ArgumentParser()
    benchmarks.add_arguments(module)
    assert options(_subcommands(build_parser())["bench"]) == options(module)
    assert set(options(module)) == set(benchmarks.BENCHMARKS) == {"kinematics", "problem", "env", "optimizers"}
    assert all("--threads" in opts for opts in options(module).values())


def test_console_script_and_module_entry_point():
    assert 'nurbs-env = "nurbs_env.cli:main"' in (ROOT / "pyproject.toml").read_text()
    done = subprocess.run([sys.executable, "-m", "nurbs_env.cli", "--help"], cwd=ROOT, capture_output=True,
                          text=True, timeout=120)
    assert done.returncode == 0
    for command in ("reproduce", "compare", "evaluate", "plot", "bench", "scenarios"):
        assert command in done.stdout


def test_bench_gathers_every_benchmarks_headlines_into_one_table(monkeypatch, capsys):
    from nurbs_env import benchmarks
    from nurbs_env.benchmarks import Benchmark, headline

    fake = {
        "fast": Benchmark(lambda args: [headline("fast", "things/s", 3e6, "1/s", at_least=2e6)], "a fake one", None),
        "slow": Benchmark(lambda args: [headline("slow", "seconds", 2.5, "s", at_most=1.0)], "another", None),
    }
    monkeypatch.setattr(benchmarks, "BENCHMARKS", fake)
    assert main(["bench"]) == 0
    out = capsys.readouterr().out
    for key in ("machine", "cpu", "threads", "date", "versions"):  # what the figures depend on, per benchmark
        assert sum(line.startswith(f"{key}: ") for line in out.splitlines()) == len(fake), key
    table = out[out.index("headline figures"):].splitlines()
    assert any(line.split()[0] == "fast" and line.split()[-1] == "yes" for line in table[2:])
    assert any(line.split()[0] == "slow" and line.split()[-1] == "NO" for line in table[2:])


# ---------------------------------------------------------------------------- errors and exit status

FAST = ["--runs", "1", "--iterations", "2", "--popsize", "6", "--workers", "1", "--no-progress"]
FAST_COMPARE = ["--seeds", "1", "--budget", "12", "--popsize", "6", "--workers", "1", "--no-progress",
                "--scenario", "paper-free"]
THREE_VIA = """name = "three"
angle_unit = "deg"
via_joints = [[0, -90, 0, 0, 30, 0], [40, -70, -10, 0, 30, 0], [80, -60, -20, 0, 30, 0]]
n_samples = 30
"""


@pytest.mark.parametrize(("args", "named"), [
    (["reproduce", "--scenario", "nope", *FAST], "unknown scenario 'nope'"),
    (["reproduce", "--scenario", "paper-free", *FAST, "--set", "nonsense=3"], "--set: nonsense is not a scenario field"),
    (["reproduce", "--scenario", "paper-free", *FAST, "--set", "n_samples=abc"], "(--set) of 'paper-free': n_samples"),
    (["reproduce", "--scenario", "paper-free", *FAST, "--set", "n_samples=2"], "n_samples must be an integer in [3"),
    (["reproduce", "--scenario", "paper-free", *FAST, "--set", "weight_bounds=[10,1]"], "weight_bounds must satisfy"),
    (["reproduce", "--scenario", "paper-free", *FAST, "--set", "ik.metod=iterative"], "ik.metod is not a known setting"),
    (["reproduce", "--scenario", "paper-free", *FAST, "--seed", "-5"], "seed must be an integer in [0, 4,294,967,295]"),
    (["reproduce", "--scenario", "paper-free", *FAST, "--max-runs", "-1"], "max_runs must be an integer >= 0"),
    (["reproduce", "--scenario", ".", *FAST], "'.' is a directory, not a TOML file"),
    (["compare", "--optimizers", "pso-w", *FAST_COMPARE, "--options", '{"pso-w": {"nonsense": 1}}'],
     "optimizer 'pso-w' (options {'nonsense': 1})"),
    (["compare", "--optimizers", "pso-w", *FAST_COMPARE, "--options", "[1, 2]"], "--options must be a JSON object"),
    (["compare", "--optimizers", "sb3-ppo", *FAST_COMPARE[:-2], "--scenario", "THREE"],
     "optimizer 'sb3-ppo' (options {}) on"),
], ids=lambda v: v[2] if isinstance(v, list) else None)
def test_a_study_that_cannot_run_is_refused_before_writing_anything(tmp_path, capsys, args, named):
    three = tmp_path / "three.toml"
    three.write_text(THREE_VIA)
    out = tmp_path / "study"
    args = [str(three) if a == "THREE" else a for a in args]
    assert main([*args, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and named in err and "Traceback" not in err, err
    assert not out.exists()  # validated up front: not even the folder


def test_nested_set_reaches_the_ik_settings(tmp_path, capsys):
    for spelling in ("ik.method=iterative", 'ik={"method": "iterative"}'):
        out = tmp_path / spelling.split("=")[0]
        assert main(["reproduce", "--scenario", "paper-free", *FAST, "--set", "n_samples=30", "--set", spelling,
                     "--out", str(out), "--max-runs", "1"]) == 0
        manifest = json.loads((out / "study.json").read_text())
        assert manifest["config"]["scenario_overrides"] == {"n_samples": 30, "ik": {"method": "iterative"}}
        record = json.loads(next((out / "runs").glob("*.json")).read_text())
        assert record["status"] == "ok", record.get("error")
    capsys.readouterr()


def test_a_study_whose_runs_all_failed_exits_non_zero_with_the_first_error(tmp_path, capsys, monkeypatch):
    from nurbs_env.study import runs

    def broken(*args, **kwargs):
        raise RuntimeError("the path problem broke on purpose")

    monkeypatch.setattr(runs, "build_problem", broken)  # the runs fail; the up-front checks do not
    out = tmp_path / "study"
    assert main(["compare", "--optimizers", "random", *FAST_COMPARE, "--set", "n_samples=30", "--out", str(out)]) == 1
    captured = capsys.readouterr()
    assert "1 failed now" in captured.out
    assert "1 of 1 stored runs failed; first error (paper-free__random__seed0): RuntimeError: the path problem " \
           "broke on purpose" in captured.err and "--retry-failed" in captured.err
    # resuming does not make the failure disappear
    assert main(["compare", "--optimizers", "random", *FAST_COMPARE, "--set", "n_samples=30", "--out", str(out)]) == 1


@pytest.mark.parametrize("where", ["file", "below-file", "unwritable"])
def test_an_output_folder_that_cannot_be_written_is_one_line(tmp_path, capsys, monkeypatch, where):
    blocker = tmp_path / "afile"
    blocker.write_text("x")
    out = {"file": blocker, "below-file": blocker / "sub", "unwritable": tmp_path / "ro" / "study"}[where]
    if where == "unwritable":  # what a folder without write permission gives (also as root, which may write)
        real_mkdir = Path.mkdir

        def mkdir(self, *args, **kwargs):
            if "ro" in self.parts:
                raise PermissionError(13, "Permission denied", str(self))
            return real_mkdir(self, *args, **kwargs)

        monkeypatch.setattr(Path, "mkdir", mkdir)
    assert main(["reproduce", "--scenario", "paper-free", *FAST, "--set", "n_samples=30", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and str(out).split("/")[-1] in err and "Traceback" not in err


def test_debug_shows_the_traceback_and_bugs_always_do(tmp_path, capsys, monkeypatch):
    with pytest.raises(Exception, match="unknown scenario"):
        main(["--debug", "reproduce", "--scenario", "nope", *FAST, "--out", str(tmp_path / "s")])
    from nurbs_env import cli

    def bug(args):
        raise ValueError("a bug, not an input error")

    monkeypatch.setattr(cli, "cmd_scenarios", bug)
    with pytest.raises(ValueError, match="a bug"):
        main(["scenarios"])  # the parser binds cmd_scenarios at build time: patch before
    assert "--debug" in cli.build_parser().format_help()


@pytest.mark.parametrize(("weights", "figure", "named"), [
    ("2x8.npy", "f.png", "must hold one flat list of numbers; got an array of shape (2, 8)"),
    ("2x8.json", "f.png", "must hold one flat list of numbers; got an array of shape (2, 8)"),
    ("ok", ".", "--figure: . is a directory"),
    ("ok", "/nonexistent/f.png", "--figure: the folder /nonexistent does not exist"),
    ("ok", "f.png|scenario=.", "--scenario: scenario '.' is a directory"),
])
def test_evaluate_refuses_bad_files_in_one_line(tmp_path, capsys, monkeypatch, weights, figure, named):
    monkeypatch.chdir(tmp_path)
    np.save("2x8.npy", np.full((2, 8), 2.0))
    Path("2x8.json").write_text(json.dumps(np.full((2, 8), 2.0).tolist()))
    figure, _, scenario = figure.partition("|scenario=")
    text = ",".join(["2"] * 16) if weights == "ok" else weights
    assert main(["evaluate", "--scenario", scenario or "paper-free", "--weights", text, "--figure", figure]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and named in err, err
    assert not Path("/nonexistent").exists() and not list(tmp_path.glob(".*.png"))
