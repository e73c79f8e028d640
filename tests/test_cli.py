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
    lines = capsys.readouterr().out.splitlines()
    described = scenarios.describe()
    assert len(lines) == len(scenarios.names()) == len(described)
    for name, line in zip(sorted(described), lines):
        assert line.split()[0] == name and described[name] in line


def test_compare_unknown_optimizer_says_did_you_mean(tmp_path, capsys):
    assert main(["compare", "--optimizers", "pso-wc,rando", "--out", str(tmp_path / "c")]) == 2
    assert "Did you mean 'random'" in capsys.readouterr().err


def test_bench_unknown_name(capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["bench", "no-such-benchmark"])
    assert exit_.value.code == 2
    err = capsys.readouterr().err
    assert "invalid choice" in err and "kinematics" in err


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
    table = out[out.index("headline figures"):].splitlines()
    assert any(line.split()[0] == "fast" and line.split()[-1] == "yes" for line in table[2:])
    assert any(line.split()[0] == "slow" and line.split()[-1] == "NO" for line in table[2:])
