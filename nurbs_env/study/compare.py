"""Optimiser comparison: every (optimiser, seed) pair on one scenario, or on every scenario of a
suite (:mod:`nurbs_env.scenarios.suite`), at one evaluation budget.

>>> from nurbs_env.study import compare
>>> compare.compare("out", optimizers=["pso-wc", "cma"], seeds=5, budget=2000)   # doctest: +SKIP
>>> compare.compare("out", optimizers=["pso-wc", "cma"], suite="small-v1", seeds=5)   # doctest: +SKIP

A suite study writes its members as TOML files into ``DIR/scenarios/`` (the runs load them from
there, in any worker) and stores the suite's name, members and fingerprints in its manifest, so a
suite whose scenarios changed is refused like any other configuration change.

``against_reference`` (``--against-reference``) runs only the optimisers named on a suite and ranks
them against the baselines of the reference archive (:mod:`nurbs_env.study.archive`), written into the
folder as ``baselines/runs.json``: the tables, tests and figures are those of a full study of the
baselines and the new optimisers.
"""

from __future__ import annotations

import difflib
import functools
import os
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from .executors import Executor
from .runner import StudyProgress, run_and_render, study_input
from .runs import (BUDGET_WHY, MAX_BUDGET, MAX_POPSIZE, MAX_RUNS, MAX_SEED, MAX_SEEDS, POPSIZE_WHY, SEEDS_WHY,
                   RunSpec, check_study_int)

KIND = "compare"
DEFAULT_OPTIMIZERS = ("pso-w", "pso-c", "pso-wc", "cma", "random", "sb3-ppo")
REFERENCE = "pso-wc"


def check_optimizer_names(names: Sequence[str]) -> list[str]:
    """``names`` as a list, each known to the registry; ``ValueError`` with "Did you mean" if not."""
    import optimizers

    known = optimizers.names()
    out = []
    for name in names:
        if not optimizers.registry.is_known(name):
            close = difflib.get_close_matches(name, known, n=1, cutoff=0.5)
            hint = f" Did you mean {close[0]!r}?" if close else ""
            raise ValueError(f"unknown optimizer {name!r}.{hint} Known: {', '.join(known)}")
        if name in out:
            raise ValueError(f"optimizers must be distinct; {name!r} is given twice")
        out.append(name)
    if not out:
        raise ValueError("optimizers must name at least one optimizer; got none")
    return out


def compare_config(optimizers: Sequence[str] = DEFAULT_OPTIMIZERS, scenario: str = "paper-obstacle",
                   seeds: int = 5, budget: int = 800, seed: int = 0, popsize: int = 20,
                   options: Mapping[str, Mapping[str, Any]] | None = None, target: float | None = None,
                   reference: str = REFERENCE,
                   scenario_overrides: Mapping[str, Any] | None = None,
                   suite: str | None = None, against_reference: bool | str | os.PathLike = False) -> dict[str, Any]:
    """The configuration of a comparison (what the manifest stores).

    Args:
        optimizers: registry names; each is run with ``seeds`` seeds ``seed, seed + 1, ...``.
        scenario: a scenario name or TOML path.
        budget: objective evaluations per run (>= popsize).
        popsize: points per iteration for every optimiser (SB3: parallel environments).
        options: per-optimiser keyword options, e.g. ``{"cma": {"sigma0": 0.3}}``.
        target: fitness target of "evaluations to reach a target"; None: the median final best
            fitness of ``reference`` (or of all runs when ``reference`` is not compared).
        reference: the optimiser every other one is tested against (Mann-Whitney U).
        scenario_overrides: scenario fields replaced for every run.
        suite: a suite name (:func:`nurbs_env.scenarios.suite.names`); its members replace
            ``scenario``, each run on every member.
        against_reference: rank ``optimizers`` against the archived baselines of ``suite`` (True: the
            package's archive, or the path of another archive file) instead of running them; see
            :mod:`nurbs_env.study.archive`. The archive's details are added by :func:`compare`.
    """
    names = check_optimizer_names([optimizers] if isinstance(optimizers, str) else list(optimizers))
    check_study_int("seeds", seeds, 1, MAX_SEEDS, SEEDS_WHY)
    check_study_int("popsize", popsize, 2, MAX_POPSIZE, POPSIZE_WHY)
    check_study_int("budget", budget, popsize, MAX_BUDGET, f">= popsize; {BUDGET_WHY}")
    check_study_int("seed", seed, 0, MAX_SEED - seeds + 1, f"the last seed, seed + seeds - 1, at most {MAX_SEED:,}")
    if not isinstance(options or {}, Mapping) or not all(isinstance(v, Mapping) for v in (options or {}).values()):
        raise ValueError(f"options must map optimizer names to mappings of options, e.g. "
                         f"{{'cma': {{'sigma0': 0.3}}}}; got {options!r}")
    options = {k: dict(v) for k, v in (options or {}).items()}
    stray = sorted(set(options) - set(names))
    if stray:
        raise ValueError(f"options given for optimizers that are not compared: {stray}; compared: {names}")
    if target is not None and not 0 < float(target) <= 1:
        raise ValueError(f"target must be a fitness in (0, 1]; got {target!r}")
    n_scenarios = 1
    if suite is not None:
        from nurbs_env.scenarios import suite as S

        n_scenarios = len(S.SUITES[suite].members) if suite in S.SUITES else 1  # an unknown name fails below
    n_runs = seeds * len(names) * n_scenarios
    if n_runs > MAX_RUNS:
        raise ValueError(f"seeds x optimizers x scenarios must be at most {MAX_RUNS:,} runs (the run list and "
                         f"records are held in memory); got {seeds!r} x {len(names)} x {n_scenarios} = {n_runs:,}")
    cfg = {"optimizers": names, "scenario": scenario, "seeds": seeds, "seed": seed, "budget": budget,
           "popsize": popsize, "options": {n: options.get(n, {}) for n in names},
           "target": None if target is None else float(target), "reference": reference,
           "scenario_overrides": dict(scenario_overrides or {})}
    if suite is not None:
        from nurbs_env.scenarios import suite as S

        members = suite_members(suite)
        cfg["scenario"] = None
        from nurbs_env.objective_version import OBJECTIVE_VERSION

        cfg["suite"] = {"name": suite, "scenarios": [m.name for m in members],
                        "fingerprints": S.fingerprints(members), "objective_version": OBJECTIVE_VERSION}
    if against_reference is not False and against_reference is not None:
        if suite is None:
            raise ValueError("against_reference (--against-reference) ranks against a suite's archived baselines: "
                             "give a suite (--suite)")
        if not (against_reference is True or isinstance(against_reference, (str, os.PathLike))):
            raise ValueError(f"against_reference must be True or the path of an archive file; got {against_reference!r}")
        cfg["against_reference"] = {"archive": "package" if against_reference is True else os.fspath(against_reference)}
    return cfg


def attach_baselines(cfg: dict[str, Any], root: str | os.PathLike) -> None:
    """For a comparison against the reference archive: check that ``cfg`` can use it, write its baselines
    into ``root`` (:func:`~nurbs_env.study.archive.write_baselines`) and record them in ``cfg``."""
    from . import archive as A

    where = cfg["against_reference"]["archive"]
    data = A.load_archive(A.ARCHIVE_FILE if where == "package" else where)
    A.check_against(data, cfg, suite_members(cfg["suite"]["name"]))
    full = {**cfg, "optimizers": list(data["optimizers"]), "options": dict(data["options"]), "scenario_overrides": {}}
    digest = write_baselines(root, A.baseline_records(data, compare_specs(full, root)))  # a full study's specs
    cfg["against_reference"].update(baselines=list(data["optimizers"]), sha256=digest,
                                    archive_package_version=data["package_version"])


@functools.lru_cache(maxsize=4)
def suite_members(name: str) -> tuple:
    """The scenarios of suite ``name`` (a pure function of the name, built once per process)."""
    from nurbs_env.scenarios import suite as S

    return tuple(S.scenarios(name))


def scenario_files(config: Mapping[str, Any], root: str | os.PathLike) -> list[Path]:
    """Write (or check) the suite members of ``config`` as ``root/scenarios/<name>.toml``; the paths.

    Raises ``ValueError`` when an existing file differs from the member it should hold."""
    from nurbs_env.scenarios import to_toml

    from .store import _check_links, atomic_write_text

    if Path(root).is_dir():
        _check_links(Path(root))  # before the suite's files, which are written ahead of the manifest
    folder = Path(root) / "scenarios"
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for member in suite_members(config["suite"]["name"]):
        path, text = folder / f"{member.name}.toml", to_toml(member)
        if path.is_file() and path.read_text(encoding="utf-8") != text:
            raise ValueError(f"{path} differs from member {member.name!r} of suite {config['suite']['name']!r}; "
                             "the folder was edited: choose another output folder")
        if not path.is_file():
            atomic_write_text(path, text)
        paths.append(path)
    return paths


def compare_specs(config: Mapping[str, Any], root: str | os.PathLike | None = None) -> list[RunSpec]:
    """Every run of a comparison, seed-major (so a partial study has every optimiser); a suite's
    runs load their scenario from ``root/scenarios/`` (see :func:`scenario_files`), named by the path relative
    to ``root`` (``scenarios/<name>.toml``), so the folder can be moved and resumed."""
    folder = None
    if config.get("suite"):
        if root is None:
            raise ValueError("a suite comparison needs the study folder (root) for its scenario files")
        scenarios = [f"scenarios/{n}.toml" for n in config["suite"]["scenarios"]]
        folder = os.fspath(Path(root).resolve())
    else:
        scenarios = [config["scenario"]]
    return [RunSpec(label=name, optimizer=name, scenario=scn, seed=config["seed"] + s, root=folder,
                    budget=config["budget"], popsize=config["popsize"], iterations=None,
                    config=config["options"].get(name, {}),
                    scenario_overrides=config["scenario_overrides"])
            for s in range(config["seeds"]) for scn in scenarios for name in config["optimizers"]]


def compare(out: str | os.PathLike, *, executor: Executor | None = None, progress: bool = False,
            max_runs: int | None = None, retry_failed: bool = False, render: bool = True,
            **config: Any) -> StudyProgress:
    """Run (or resume) a comparison in folder ``out``; write its tables, figures and report.

    ``config`` goes to :func:`compare_config`; see :func:`nurbs_env.study.reproduce.reproduce`
    for the other arguments.
    """
    with study_input():
        cfg = compare_config(**config)
    if cfg.get("suite"):
        with study_input():
            scenario_files(cfg, out)  # the members as files: the runs name them, the manifest hashes them
    if cfg.get("against_reference"):
        with study_input("--against-reference: "):
            attach_baselines(cfg, out)
    with study_input():
        specs = compare_specs(cfg, out)  # e.g. an optimiser name that cannot be a run's label: an input error
    return run_and_render(out, KIND, cfg, specs, render=render, executor=executor,
                          progress=progress, max_runs=max_runs, retry_failed=retry_failed)


def write_baselines(root: str | os.PathLike, records: Sequence[Mapping]) -> str:
    """Write the baseline records into ``root/baselines/runs.json`` (or check the file there holds them);
    their SHA-256 (what the manifest stores)."""
    import hashlib
    import json

    from .results import BASELINE_FILE
    from .store import atomic_write_text, to_jsonable

    text = json.dumps(to_jsonable(list(records)), sort_keys=True, indent=None) + "\n"
    path = Path(root) / BASELINE_FILE
    if path.is_file() and path.read_text(encoding="utf-8") != text:
        raise ValueError(f"{path} differs from the archived baselines of this comparison; the folder was edited or "
                         "the archive recomputed: choose another output folder")
    if not path.is_file():
        path.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(path, text)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def compute_archive(suite: str, *, work: str | os.PathLike, out: str | os.PathLike | None = None,
                    budgets: Sequence[int] = (200, 800), seeds: int = 15,
                    optimizers: Sequence[str] = ("random", "pso-wc", "cma-bipop", "ng:TwoPointsDE"),
                    popsize: int = 20, executor: Executor | None = None, progress: Callable[[str], Any] | None = print,
                    bar: bool = True, max_runs: int | None = None, retry_failed: bool = False) -> dict[str, Any]:
    """Run (or resume) one suite comparison of ``optimizers`` per budget in ``work/<suite>-<budget>``
    and pack them into the reference archive ``out`` (default the package's,
    :data:`nurbs_env.study.archive.ARCHIVE_FILE`; :mod:`nurbs_env.study.archive`); returns it. ``progress`` gets a line per study and the times."""
    import time

    from . import archive as A

    t_start = time.perf_counter()
    dirs = []
    for budget in budgets:
        folder = Path(work) / f"{suite}-{budget}"
        t0 = time.perf_counter()
        if progress:
            progress(f"archive {suite}: {', '.join(optimizers)} x {seeds} seeds at budget {budget} -> {folder}")
        outcome = compare(folder, optimizers=list(optimizers), suite=suite, seeds=seeds, budget=budget,
                                  popsize=popsize, executor=executor, progress=bar, render=False,
                                  max_runs=max_runs, retry_failed=retry_failed)
        if not outcome.complete or outcome.failed:
            raise ValueError(f"the study in {folder} stopped with {len(outcome.remaining)} runs remaining and "
                             f"{len(outcome.failed)} failed; rerun the same command (with --retry-failed)")
        if progress:
            progress(f"  budget {budget}: {len(outcome.executed)} runs executed now, {len(outcome.skipped)} stored "
                     f"({time.perf_counter() - t0:.1f} s)")
        dirs.append(folder)
    out = A.ARCHIVE_FILE if out is None else out
    archive = A.pack(dirs)
    path = A.write_archive(archive, out)
    if progress:
        progress(f"wrote {len(archive['runs'])} runs to {path} ({path.stat().st_size / 1e6:.2f} MB) in "
                 f"{time.perf_counter() - t_start:.1f} s")
    return archive
