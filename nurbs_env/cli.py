"""The ``nurbs-env`` command line: reproduce, compare, evaluate, plot, bench, reference, scenarios.

    nurbs-env reproduce [--scenario paper-free|paper-obstacle|both] [--runs R] [--out DIR] [--seed S]
    nurbs-env compare --optimizers pso-w,pso-c,pso-wc,cma,random,sb3-ppo --scenario S --seeds K --budget N --out DIR
    nurbs-env compare --optimizers pso-wc,cma,ng:NGOpt,optuna:tpe,pyswarms --suite small-v1 --out DIR
    nurbs-env evaluate --scenario S --weights FILE|LIST [--figure PNG] [--animate GIF]
    nurbs-env plot DIR
    nurbs-env bench [NAME [options]]
    nurbs-env reference SUITE [--members A,B] [--out FILE]
    nurbs-env difficulty [SCENARIO ...] [--suite SUITE [--write]] [--select SUITE]
    nurbs-env archive SUITE [--budgets 200,800] [--seeds 15] [--work DIR] [--out FILE]
    nurbs-env scenarios
    nurbs-env --version

Studies are resumable: rerunning the same command skips the runs already stored in DIR (after
Ctrl-C or a crash); a different configuration in an existing DIR is refused. Processes started on one
DIR share its runs (none is executed twice).

Exit status: 0 when the work was done; 1 when a benchmark or a run of the study failed (the first
error is printed); 2 for an input error, a file that cannot be written or a corrupt study file (one
line on stderr, naming the flag or the file); 130 after Ctrl-C. ``--debug`` (before the command)
shows the traceback of those errors too; an unexpected exception always shows it.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

PROG = "nurbs-env"


class CLIError(Exception):
    """An error the command line reports as one line and exit status 2."""


@contextlib.contextmanager
def _input(flag: str):
    """Within the block a ``ValueError`` is a bad value of ``flag``: a :class:`CLIError` naming it."""
    try:
        yield
    except ValueError as exc:
        raise CLIError(f"{flag}: {exc}") from exc


def package_version() -> str:
    """The version of this copy of the package: its distribution's metadata, else ``nurbs_env.__version__``.

    The metadata counts only when it belongs to the files imported (a regular install from a wheel);
    an editable install or a source tree on ``sys.path`` may sit beside the metadata of another copy,
    so they report ``__version__``, which is where the metadata's version is read from at build time.
    """
    import importlib.metadata

    from . import __file__ as init, __version__

    try:
        dist = importlib.metadata.distribution("nurbs-env")
    except importlib.metadata.PackageNotFoundError:
        return __version__
    here = Path(init).resolve()
    for file in dist.files or ():
        if file.name == "__init__.py" and file.parent.name == "nurbs_env":
            with contextlib.suppress(OSError):
                if Path(dist.locate_file(file)).resolve() == here:
                    return dist.version
    return __version__


# -- shared options ------------------------------------------------------------------------------
def _add_execution(p: argparse.ArgumentParser) -> None:
    from .study.executors import default_workers

    g = p.add_argument_group("execution")
    g.add_argument("--executor", choices=("local", "ray"), default="local",
                   help="local worker processes (default) or Ray (needs nurbs-env[ray])")
    g.add_argument("--workers", type=int, default=None,
                   help=f"local worker processes (default min(2, cpus) = {default_workers()}); "
                        "with --executor ray, the CPUs of a local Ray instance")
    g.add_argument("--address", default=None, help="Ray cluster address (e.g. auto, ray://host:10001)")
    g.add_argument("--cpus-per-run", type=float, default=None,
                   help="with --executor ray, the CPUs Ray reserves for each run (> 0, default 1)")
    g.add_argument("--gpus-per-run", type=float, default=None,
                   help="with --executor ray, the GPUs Ray reserves for each run (>= 0, default 0)")
    g.add_argument("--runtime-env", default=None, metavar="JSON",
                   help="with --executor ray, a Ray runtime environment as a JSON object, e.g. "
                        "'{\"env_vars\": {\"OMP_NUM_THREADS\": \"1\"}}' (this package is added to its py_modules "
                        "unless it is installed)")
    g.add_argument("--max-runs", type=int, default=None, help="execute at most this many runs now, then stop")
    g.add_argument("--retry-failed", action="store_true", help="run again the runs stored as failed")
    g.add_argument("--no-progress", action="store_true", help="no progress bar")
    g.add_argument("--set", dest="overrides", action="append", default=[], metavar="FIELD=VALUE",
                   help="override a scenario field for every run, e.g. --set n_samples=50 or a nested "
                        "setting --set ik.method=iterative (value as JSON, else a string)")


def _overrides(items: Sequence[str]) -> dict:
    """``--set`` items -> nested scenario overrides (checked: unknown fields are refused here)."""
    from ._untrusted import check_nesting
    from .scenarios.overrides import nest

    out = {}
    for item in items:
        if "=" not in item:
            raise CLIError(f"--set expects FIELD=VALUE; got {item!r}")
        key, value = item.split("=", 1)
        key = key.strip()
        if key in out:
            raise CLIError(f"--set: {key} is given twice")
        with _input(f"--set {key}"):
            check_nesting(value, "the value")
        try:
            out[key] = json.loads(value)
        except json.JSONDecodeError:
            out[key] = value
    with _input("--set"):
        return nest(out)


def _executor(args):
    from .study.executors import make_executor

    from ._untrusted import json_loads

    if args.workers is not None and args.workers < 1:
        raise CLIError(f"--workers must be >= 1; got {args.workers!r}")
    ray_only = {"--cpus-per-run": args.cpus_per_run, "--gpus-per-run": args.gpus_per_run,
                "--runtime-env": args.runtime_env}
    for flag, value in ray_only.items():
        if value is not None and args.executor != "ray":
            raise CLIError(f"{flag} needs --executor ray; got --executor {args.executor} with {flag} {value}")
    for flag, value, bound in (("--cpus-per-run", args.cpus_per_run, "> 0"),
                               ("--gpus-per-run", args.gpus_per_run, ">= 0")):
        if value is not None and not (math.isfinite(value) and (value > 0 if bound == "> 0" else value >= 0)):
            raise CLIError(f"{flag} must be a finite number {bound}; got {value!r}")
    runtime_env = None
    if args.runtime_env is not None:
        try:
            runtime_env = json_loads(args.runtime_env, "the JSON")
        except ValueError as exc:
            raise CLIError(f"--runtime-env must be a JSON object (a Ray runtime environment): {exc}") from None
        if not isinstance(runtime_env, dict):
            raise CLIError(f"--runtime-env must be a JSON object (a Ray runtime environment); got {args.runtime_env!r}")
    return make_executor(args.executor, workers=args.workers, address=args.address, cpus_per_run=args.cpus_per_run,
                         gpus_per_run=args.gpus_per_run, runtime_env=runtime_env)


def _print_placements(executor) -> None:
    """With Ray, one line saying how many runs each node ran."""
    describe = getattr(executor, "describe_placements", None)
    if describe is not None and executor.placements:
        print(describe(), flush=True)


def _finish(outcome, out: Path, what: str) -> int:
    """Print what the study did; 1 when a run of it is stored as failed (the first error printed)."""
    from ._untrusted import escape_controls
    from .study.store import StudyStore

    for key, problem in outcome.invalid.items():
        print(f"{what}: stored run {key} did not verify ({problem}); "
              + ("it was run again" if key not in outcome.remaining else "it is not done"), file=sys.stderr)
    done = len(outcome.executed) + len(outcome.skipped)
    print(f"{what}: {len(outcome.executed)} runs executed now, {len(outcome.skipped)} already stored, "
          f"{len(outcome.failed)} failed now, {len(outcome.remaining)} remaining ({done} stored in {out})")
    if outcome.remaining:
        print("stopped before the end: rerun the same command to resume")
    else:
        print(f"report: {out / 'report.md'}")
    store = StudyStore.load(out)
    failed = [r for r in (store.read_record(k) for k in outcome.executed + outcome.skipped)
              if r is not None and r.get("status") != "ok"]
    if not failed:
        return 0
    first = failed[0]
    print(f"{PROG} {what}: {len(failed)} of {done} stored runs failed; first error "
          f"({escape_controls(first['key'])}): {escape_controls(first.get('error', '?'))}\n"
          f"(traceback in {store.run_path(first['key'])}; fix the cause and rerun "
          "with --retry-failed)", file=sys.stderr)
    return 1


# -- sub-commands --------------------------------------------------------------------------------
def cmd_reproduce(args) -> int:
    from .study import reproduce

    scenarios = list(reproduce.PAPER_SCENARIOS) if args.scenario == "both" else [args.scenario]
    out = Path(args.out)
    overrides = _overrides(args.overrides)
    executor = _executor(args)
    print(f"reproduce: {', '.join(scenarios)}, {args.runs} runs x {len(reproduce.VARIANTS)} variants, "
          f"{args.popsize} particles x {args.iterations} iterations, {executor.describe()} -> {out}", flush=True)
    with executor:
        outcome = reproduce.reproduce(out, scenarios=scenarios, runs=args.runs, seed=args.seed, popsize=args.popsize,
                              iterations=args.iterations, scenario_overrides=overrides,
                              executor=executor, progress=not args.no_progress, max_runs=args.max_runs,
                              retry_failed=args.retry_failed)
    _print_placements(executor)
    code = _finish(outcome, out, "reproduce")
    if outcome.complete:
        for md in sorted(out.glob("table_*.md")):
            print(f"\n{md.stem.removeprefix('table_')}:\n{md.read_text()}")
    return code


def cmd_compare(args) -> int:
    from ._untrusted import json_loads
    from .study import compare

    names = [n.strip() for n in args.optimizers.split(",") if n.strip()]
    example = '\'{"cma": {"sigma0": 0.3}}\''
    try:
        options = json_loads(args.options, "the JSON") if args.options else {}
    except ValueError as exc:
        raise CLIError(f"--options must be a JSON object like {example}: {exc}") from None
    if not isinstance(options, dict) or not all(isinstance(v, dict) for v in options.values()):
        raise CLIError(f"--options must be a JSON object of objects like {example}; got {args.options!r}")
    out = Path(args.out)
    overrides = _overrides(args.overrides)
    executor = _executor(args)
    where = f"suite {args.suite}" if args.suite else args.scenario
    against = " against the archived baselines" if args.against_reference else ""
    print(f"compare: {', '.join(names)} on {where}{against}, {args.seeds} seeds, budget {args.budget}, "
          f"{executor.describe()} -> {out}", flush=True)
    t0 = time.perf_counter()
    with executor:
        outcome = compare.compare(out, optimizers=names, scenario=args.scenario, seeds=args.seeds, budget=args.budget,
                            seed=args.seed, popsize=args.popsize, options=options, target=args.target,
                            scenario_overrides=overrides, executor=executor,
                            progress=not args.no_progress, max_runs=args.max_runs, retry_failed=args.retry_failed,
                            suite=args.suite, against_reference=args.against_reference)
    _print_placements(executor)
    code = _finish(outcome, out, "compare")
    if outcome.complete:
        summary = out / ("ranks.csv" if args.suite else "summary.md")
        if summary.is_file():
            print("\n" + summary.read_text())
    print(f"time: {time.perf_counter() - t0:.1f} s")
    return code


def cmd_plot(args) -> int:
    from ._untrusted import escape_controls
    from .study.consistency import check_configuration
    from .study.render import render_study
    from .study.results import StudyData

    t0 = time.perf_counter()
    check_configuration(args.dir)  # an edited study.json: refused with the values to restore, before any table
    written = render_study(args.dir)
    for flag in StudyData.load(args.dir).flags:
        print(f"{PROG} plot: warning: a stored value cannot be right: {escape_controls(flag)}", file=sys.stderr)
    print(f"plot: wrote {len(written)} files in {time.perf_counter() - t0:.1f} s; report: "
          f"{Path(args.dir) / 'report.md'}")
    return 0


def parse_weights(text: str) -> np.ndarray:
    """Weights (D,) from a file (.json list or ``{"weights": [...]}``, .npy, or text) or a comma list.

    A file must hold one flat list of numbers (a 2-D array is refused, not flattened).
    """
    from ._untrusted import json_loads
    from .validation import real_array

    path = Path(text)
    if path.is_dir():
        raise CLIError(f"--weights: {text} is a directory, not a weights file")
    if path.is_file():
        try:
            if path.suffix == ".npy":
                values = real_array(np.load(path, allow_pickle=False), "the array")  # no complex, bool, str
            elif path.suffix == ".json":
                data = json_loads(path.read_text(), "the file")
                if isinstance(data, dict):
                    if "weights" not in data:
                        raise CLIError(f"{text}: a JSON object must have a 'weights' entry; keys: {sorted(data)}")
                    data = data["weights"]
                if isinstance(data, list) and any(isinstance(v, bool) for v in data):
                    raise ValueError("true and false are not weights")
                values = real_array(data, "the list")
            else:
                values = np.asarray(path.read_text().replace(",", " ").split(), dtype=np.float64)
        except (ValueError, TypeError, UnicodeDecodeError) as exc:
            raise CLIError(f"--weights: {text} does not hold a list of numbers ({exc})") from None
        if values.ndim != 1:
            raise CLIError(f"--weights: {text} must hold one flat list of numbers; got an array of shape {values.shape}")
    else:
        try:
            values = np.asarray([float(v) for v in text.replace(",", " ").split()], dtype=np.float64)
        except ValueError:
            raise CLIError(f"--weights must be a file or a comma-separated list of numbers; got {text!r}") from None
    return np.asarray(values, dtype=np.float64).reshape(-1)


def cmd_evaluate(args) -> int:
    from .problem import PathProblem
    from .study import figures, tables
    from .study.runs import path_arrays, scalar

    from ._safe_files import UnsafeOutputError, check_regular

    weights = parse_weights(args.weights)
    figure = Path(args.figure or f"evaluate_{Path(args.scenario).stem}.png")
    if figure.is_dir():
        raise CLIError(f"--figure: {figure} is a directory; give the path of a .png file")
    if not figure.parent.is_dir():
        raise CLIError(f"--figure: the folder {figure.parent} does not exist")
    if args.fps < 1:
        raise CLIError(f"--fps must be >= 1; got {args.fps!r}")
    for flag, path in (("--figure", figure), ("--animate", args.animate)):
        if path is None:
            continue
        try:
            check_regular(path)
        except UnsafeOutputError as exc:
            raise CLIError(f"{flag}: {exc.filename} {exc.strerror}") from None
    with _input("--scenario"):
        problem = PathProblem(args.scenario)
    if weights.shape != (problem.dim,):
        raise CLIError(f"--weights must hold {problem.dim} numbers; got {weights.size}")
    with _input("--weights"):
        problem.check_weights(weights)
    res = problem.evaluate(weights[None, :], details=True)
    print(f"scenario {args.scenario}, weights {np.array2string(weights, precision=4, separator=', ')}")
    print(tables.aligned_text(("term", "value", "unit"), tables.evaluation_rows(res, problem.fitness_bound())),
          end="")
    arrays = path_arrays(res, problem)
    figures.path_figure(arrays, figure, f"{args.scenario}: fitness {scalar(res.fitness):.4f}", problem.robot)
    print(f"path figure: {figure}")
    if args.animate:
        from .study.animation import animate_path

        gif = animate_path(problem, weights, args.animate, fps=args.fps, title=f"{args.scenario}")
        print(f"animation (time-optimal trajectory, real time): {gif}")
    return 0


def cmd_scenarios(args) -> int:
    from . import scenarios
    from .scenarios import suite

    descriptions = scenarios.describe()
    width = max((len(n) for n in descriptions), default=0)
    for name, text in descriptions.items():
        print(f"{name:<{width}}  {text}")
    import textwrap

    print(f"\nsuites ({PROG} compare --suite NAME), each with its members:")
    width = max((len(n) for n in suite.names()), default=0)
    for name in suite.names():
        s = suite.get(name)
        indent = " " * (width + 2)
        print(f"{name:<{width}}  {s.description}")
        print(textwrap.fill(", ".join(s.members), width=100, initial_indent=indent, subsequent_indent=indent,
                            break_on_hyphens=False))
    return 0


def cmd_reference(args) -> int:
    from .scenarios import reference_values, suite

    t0 = time.perf_counter()
    with _input("SUITE"):
        spec = suite.get(args.suite)
    members = None if args.members is None else [m.strip() for m in args.members.split(",") if m.strip()]
    unknown = sorted(set(members or ()) - set(spec.members))
    if unknown:
        raise CLIError(f"--members: {unknown} are not members of {spec.name} ({', '.join(spec.members)})")
    out = args.out or reference_values.REFERENCES_FILE
    refs = reference_values.compute_references(spec.name, out, members=members, progress=_flushed_print)
    for name, ref in refs.items():
        print(f"{name}: {ref.cost!r} ({ref.found_by})")
    print(f"time: {time.perf_counter() - t0:.1f} s")
    return 0


def cmd_difficulty(args) -> int:
    from .scenarios import difficulty as D, suite

    t0 = time.perf_counter()
    if not (args.scenarios or args.suite or args.select):
        raise CLIError("name scenarios, --suite SUITE or --select SUITE")
    if args.write and not args.suite:
        raise CLIError("--write stores the measures of a suite's members: give --suite SUITE")
    out = args.out or D.DIFFICULTY_FILE
    if args.select:
        with _input("--select"):
            members = D.select_suite(args.select, out, progress=_flushed_print)
        print(f"{args.select} members, easy to hard (setting, via points, seed): {tuple(members)!r}")
        current = suite.get(args.select).generated if args.select in suite.SUITES else ()
        print("nurbs_env/scenarios/suite.py holds this choice" if tuple(current) == tuple(members) else
              "nurbs_env/scenarios/suite.py holds another choice: replace its members by the tuple above")
    for name in args.scenarios:
        with _input("SCENARIO"):
            print(D._line(D.measure(name)), flush=True)
    if args.suite:
        with _input("--suite"):
            suite.get(args.suite)
        if args.write:
            D.write_members(args.suite, out, progress=_flushed_print)
            print(f"wrote the measures of {args.suite} to {out}")
        else:
            for scn in suite.scenarios(args.suite):
                print(D._line(D.measure(scn)), flush=True)
    print(f"time: {time.perf_counter() - t0:.1f} s")
    return 0


def cmd_archive(args) -> int:
    from .scenarios import suite
    from .study import compare

    t0 = time.perf_counter()
    with _input("SUITE"):
        suite.get(args.suite)
    try:
        budgets = [int(b) for b in args.budgets.split(",") if b.strip()]
    except ValueError:
        raise CLIError(f"--budgets must be comma-separated integers like 200,800; got {args.budgets!r}") from None
    optimizers = [n.strip() for n in args.optimizers.split(",") if n.strip()]
    executor = _executor(args)
    with executor, _input("archive"):
        compare.compute_archive(args.suite, work=args.work, out=args.out, budgets=budgets,
                                seeds=args.seeds, optimizers=optimizers, popsize=args.popsize, executor=executor,
                                progress=_flushed_print, bar=not args.no_progress, max_runs=args.max_runs,
                                retry_failed=args.retry_failed)
    print(f"time: {time.perf_counter() - t0:.1f} s")
    return 0


def _flushed_print(line: str) -> None:
    print(line, flush=True)


def cmd_bench(args) -> int:
    from .benchmarks import InputError, run

    try:
        return run(args)
    except InputError as exc:
        raise CLIError(str(exc)) from None


# -- parser --------------------------------------------------------------------------------------
def build_parser() -> argparse.ArgumentParser:
    from . import benchmarks
    from .study import compare
    from .study import reproduce

    parser = argparse.ArgumentParser(prog=PROG, description="NURBS path planning for the KUKA KR15: "
                                     "reproduce the paper, compare optimisers, evaluate weights.")
    parser.add_argument("--version", action="version", version=f"{PROG} {package_version()}",
                        help="print the version and exit")
    parser.add_argument("--debug", action="store_true",
                        help="show the traceback of an input, file or study error too (not only the one line)")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("reproduce", help="the paper's protocol: PSO-W, PSO-C, PSO-WC, figures, tables, report",
                       description=reproduce.__doc__.split("\n\n")[0])
    p.add_argument("--scenario", default="both",
                   help="paper-free, paper-obstacle, both (default), or any scenario name / TOML path")
    p.add_argument("--runs", type=int, default=reproduce.DEFAULT_RUNS, help=f"runs per variant (default {reproduce.DEFAULT_RUNS})")
    p.add_argument("--out", default="nurbs-env-reproduce", help="study folder (default ./nurbs-env-reproduce)")
    p.add_argument("--seed", type=int, default=0, help="base seed; run r uses seed + r (default 0)")
    p.add_argument("--iterations", type=int, default=reproduce.PAPER_ITERATIONS, help="iterations (default 40)")
    p.add_argument("--popsize", type=int, default=reproduce.PAPER_POPSIZE, help="particles (default 20)")
    _add_execution(p)
    p.set_defaults(func=cmd_reproduce)

    p = sub.add_parser("compare", help="every (optimiser, seed) pair on one budget: tables, tests, figures")
    p.add_argument("--optimizers", default=",".join(compare.DEFAULT_OPTIMIZERS),
                   help=f"comma-separated registry names (default {','.join(compare.DEFAULT_OPTIMIZERS)})")
    p.add_argument("--scenario", default="paper-obstacle", help="scenario name or TOML path (default paper-obstacle)")
    p.add_argument("--suite", default=None,
                   help="a scenario suite instead of --scenario (small-v1, standard-v1): optimisers x scenarios "
                        "x seeds, ranks, Friedman test, critical differences")
    p.add_argument("--seeds", type=int, default=5, help="seeds per optimiser (default 5)")
    p.add_argument("--budget", type=int, default=800, help="evaluations per run (default 800)")
    p.add_argument("--out", default="nurbs-env-compare", help="study folder (default ./nurbs-env-compare)")
    p.add_argument("--seed", type=int, default=0, help="first seed (default 0)")
    p.add_argument("--popsize", type=int, default=20, help="population / parallel envs (default 20)")
    p.add_argument("--target", type=float, default=None,
                   help="fitness target for 'evaluations to target' (default: median final fitness of pso-wc)")
    p.add_argument("--options", default=None, help="per-optimiser options as JSON, e.g. '{\"cma\": {\"sigma0\": 0.3}}'")
    p.add_argument("--against-reference", nargs="?", const=True, default=False, metavar="ARCHIVE",
                   help="with --suite: run only the optimisers named and rank them against the archived baselines "
                        "(random, pso-wc, cma-bipop, ng:TwoPointsDE) of the package's reference archive, or of the "
                        "ARCHIVE file given (nurbs_env.study.archive)")
    _add_execution(p)
    p.set_defaults(func=cmd_compare)

    p = sub.add_parser("evaluate", help="the cost breakdown and path figure of one weight vector")
    p.add_argument("--scenario", default="paper-obstacle", help="scenario name or TOML path")
    p.add_argument("--weights", required=True,
                   help="a file (.json, .npy, text) or a comma-separated list of 16 numbers")
    p.add_argument("--figure", default=None, help="PNG to write (default evaluate_<scenario>.png)")
    p.add_argument("--animate", default=None, metavar="GIF",
                   help="also write a GIF of the arm executing the path's time-optimal (topp) trajectory")
    p.add_argument("--fps", type=int, default=15, help="frames per second of motion of --animate (default 15)")
    p.set_defaults(func=cmd_evaluate)

    p = sub.add_parser("plot", help="redraw every figure, table and the report of a study folder from its raw data")
    p.add_argument("dir", help="a study folder written by reproduce or compare")
    p.set_defaults(func=cmd_plot)

    p = sub.add_parser("bench", help="run the benchmarks (all, or the one named, with its options)")
    benchmarks.add_arguments(p)
    p.set_defaults(func=cmd_bench)

    p = sub.add_parser("reference", help="recompute the reference values (best-known costs) of a suite's members",
                       description="Run the documented reference search (nurbs_env.scenarios.reference_values) on "
                                   "every member of SUITE and write the best-known costs and weights; prints "
                                   "progress and the time taken.")
    p.add_argument("suite", metavar="SUITE", help="a suite name (small-v1, standard-v1)")
    p.add_argument("--members", default=None, help="comma-separated members only (default: all)")
    p.add_argument("--out", default=None,
                   help="the JSON file to write (default: the package's nurbs_env/scenarios/data/references.json)")
    p.set_defaults(func=cmd_reference)

    p = sub.add_parser("archive", help="recompute the reference archive: the baselines' runs on a suite's members",
                       description="Run the baseline optimisers on every member of SUITE at each budget (one resumable "
                                   "suite comparison per budget in --work) and pack their runs into the reference "
                                   "archive that `compare --against-reference` ranks new optimisers against; prints "
                                   "progress and the time taken.")
    p.add_argument("suite", metavar="SUITE", help="a suite name (small-v2)")
    p.add_argument("--budgets", default="200,800", help="comma-separated budgets (default 200,800)")
    p.add_argument("--seeds", type=int, default=15, help="seeds per optimiser (default 15: seeds 0-14)")
    p.add_argument("--optimizers", default="random,pso-wc,cma-bipop,ng:TwoPointsDE",
                   help="the baselines (default random,pso-wc,cma-bipop,ng:TwoPointsDE)")
    p.add_argument("--work", default="nurbs-env-archive", help="folder of the studies (default ./nurbs-env-archive)")
    p.add_argument("--out", default=None, help="the archive file to write (default: the package's "
                                               "nurbs_env/study/data/archive.json.gz)")
    from .study.executors import default_workers

    p.add_argument("--workers", type=int, default=None,
                   help=f"local worker processes (default min(2, cpus) = {default_workers()})")
    p.add_argument("--max-runs", type=int, default=None, help="execute at most this many runs now, then stop")
    p.add_argument("--retry-failed", action="store_true", help="run again the runs stored as failed")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_archive, popsize=20, executor="local", address=None, cpus_per_run=None,
                   gpus_per_run=None, runtime_env=None)

    p = sub.add_parser("difficulty", help="the measured difficulty of scenarios; the selection of the calibrated suites",
                       description="Measure the difficulty of scenarios (nurbs_env.scenarios.difficulty): the share of "
                                   "uniform weight vectors that are feasible, random search's chance of a feasible "
                                   "path and its median gap to the reference within a budget.")
    p.add_argument("scenarios", nargs="*", metavar="SCENARIO", help="scenario names or TOML paths to measure")
    p.add_argument("--suite", default=None, help="measure every member of this suite")
    p.add_argument("--write", action="store_true", help="with --suite: store the measures (default: the package's "
                                                        "nurbs_env/scenarios/data/difficulty.json)")
    p.add_argument("--select", default=None, metavar="SUITE",
                   help="rebuild the candidate pool, measure it and choose the members of a calibrated suite (small-v2)")
    p.add_argument("--out", default=None, help="the JSON file to write (default: the package's difficulty.json)")
    p.set_defaults(func=cmd_difficulty)

    p = sub.add_parser("scenarios", help="list the built-in scenarios and the named suites with their members")
    p.set_defaults(func=cmd_scenarios)
    return parser


def _one_line(exc: BaseException) -> str | None:
    """The message of an error the user can fix (bad input, a file, a study), else None (a bug)."""
    from .scenarios import ScenarioError
    from .study.store import StudyError

    if isinstance(exc, (CLIError, StudyError, ScenarioError)):
        return str(exc)
    if isinstance(exc, OSError):
        where = f"{exc.filename}: " if exc.filename else ""
        return f"{where}{exc.strerror or exc}"
    if isinstance(exc, ImportError) and "pip install" in str(exc):  # a missing optional extra
        return str(exc)
    return None


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``nurbs-env`` console script; returns the exit status (see the module)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except Exception as exc:
        from ._interrupts import interrupt_in

        if interrupt_in(exc) is not None:  # Ctrl-C inside a compiled kernel, wrapped in another error
            return _interrupted(args)
        message = _one_line(exc)
        if message is None or args.debug:
            raise
        from ._untrusted import escape_controls

        message = escape_controls(message, keep="\n")  # a message quotes values from files and flags
        print(f"{PROG} {args.command}: error: {message}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return _interrupted(args)


def _interrupted(args) -> int:
    print(f"\n{PROG} {args.command}: interrupted; finished runs are stored, rerun the same command to resume",
          file=sys.stderr)
    return 130


if __name__ == "__main__":
    sys.exit(main())
