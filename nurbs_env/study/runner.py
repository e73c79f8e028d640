"""Drive the runs of a study through an executor into its store: resumable and fault-tolerant.

Every run is a pure function of its :class:`~nurbs_env.study.runs.RunSpec` (seeded), so a study
stopped at any point (Ctrl-C, a crash, ``max_runs``) and started again with the same configuration
skips what is stored and ends with the same records as an uninterrupted one.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from .._interrupts import noticing_interrupts, raise_if_interrupted
from .._untrusted import escape_controls
from .executors import Executor, LocalExecutor
from .runs import RunSpec, build_problem, run_safely
from .store import InvalidStudyError, StudyError, StudyStore


@dataclass
class StudyProgress:
    """What one call of :func:`run_study` did: keys executed now, skipped (stored, or run by another
    process meanwhile), failed now, not done yet, and the stored runs that did not verify (key ->
    why; they were run again or are among ``remaining``)."""

    executed: list[str] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)
    failed: list[str] = field(default_factory=list)
    remaining: list[str] = field(default_factory=list)
    invalid: dict[str, str] = field(default_factory=dict)

    @property
    def complete(self) -> bool:
        return not self.remaining


def run_study(store: StudyStore, specs: Sequence[RunSpec], *, executor: Executor | None = None,
              run_fn: Callable = run_safely, max_runs: int | None = None, retry_failed: bool = False,
              progress: bool = False, on_record: Callable[[dict], None] | None = None) -> StudyProgress:
    """Execute the runs of ``specs`` that ``store`` does not hold yet, storing each as it finishes.

    A stored run counts only when it verifies (:meth:`StudyStore.verify`, against its spec); one that
    does not is run again and listed in ``invalid``. Each run is claimed by its lock first, so
    processes sharing ``store`` never execute one run twice: runs claimed by another process are
    left to it, then waited for, and run here only when that process stopped without storing them.

    Args:
        store: the study folder.
        specs: every run of the study (unique keys).
        executor: where runs execute; default in this process.
        run_fn: ``spec -> (record, arrays)``, picklable for process / Ray executors; the default
            :func:`~nurbs_env.study.runs.run_safely` records an exception as a failed run.
        max_runs: execute at most this many runs now (the rest stays for a later call).
        retry_failed: run again the runs stored as failed (default: keep their records).
        progress: show a tqdm bar over the runs (on stderr).
        on_record: called with each new record after it is stored.

    Returns:
        A :class:`StudyProgress`.

    Raises:
        KeyboardInterrupt: Ctrl-C during the study (the runs finished before it are stored), also one that
            Python dropped where it landed (:func:`~nurbs_env._interrupts.noticing_interrupts`).
    """
    keys = [s.key for s in specs]
    if len(set(keys)) != len(keys):
        dup = sorted({k for k in keys if keys.count(k) > 1})
        raise ValueError(f"specs must have unique keys; duplicated: {dup}")
    _check_max_runs(max_runs)
    executor = executor or LocalExecutor(1)
    outcome = StudyProgress()
    budget = [len(specs) if max_runs is None else max_runs]

    def done(spec: RunSpec) -> bool:
        status, problem = store.verify(spec.key, spec.to_dict())
        if problem:
            outcome.invalid[spec.key] = problem
        return status == "ok" or (status == "failed" and not retry_failed)

    pending = [s for s in specs if not done(s)]
    outcome.skipped = [s.key for s in specs if s not in pending]
    outcome.remaining = [s.key for s in pending]
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=len(specs), initial=len(outcome.skipped), unit="run", desc="runs", dynamic_ncols=True)
    try:
        with noticing_interrupts():
            busy = _execute(store, pending, executor, run_fn, outcome, budget, done, bar, on_record, wait=False)
            for spec in busy:  # one at a time: never wait for a lock while holding another
                _execute(store, [spec], executor, run_fn, outcome, budget, done, bar, on_record, wait=True)
            raise_if_interrupted()
    finally:
        if bar is not None:
            bar.close()
    return outcome


def _execute(store, specs, executor, run_fn, outcome, budget, done, bar, on_record, *, wait: bool) -> list[RunSpec]:
    """Claim and execute ``specs`` (blocking on each claim when ``wait``); the ones claimed elsewhere.

    Runs are claimed lazily, as the executor draws them (just before each starts), so that other
    processes on the same folder take the runs this one has not reached yet.
    """
    locks, busy = {}, []

    def claimed() -> Iterator[RunSpec]:
        for spec in specs:
            raise_if_interrupted()
            if budget[0] <= 0:
                return
            lock = store.claim(spec.key, wait=wait)
            if lock is None:
                busy.append(spec)
                continue
            if done(spec):  # stored by another process since we looked
                lock.release()
                outcome.remaining.remove(spec.key)
                outcome.skipped.append(spec.key)
                outcome.invalid.pop(spec.key, None)
                if bar is not None:
                    bar.update(1)
                continue
            locks[spec.key] = lock
            budget[0] -= 1
            yield spec

    try:
        for spec, (record, arrays) in executor.map_unordered(run_fn, claimed()):
            store.write_run(record, arrays)
            locks.pop(spec.key).release()
            outcome.executed.append(spec.key)
            outcome.remaining.remove(spec.key)
            if record.get("status") != "ok":
                outcome.failed.append(spec.key)
            if bar is not None:
                bar.update(1)
                bar.set_postfix_str(f"{spec.key}: {_short(record)}")
            if on_record is not None:
                on_record(record)
            raise_if_interrupted()
    finally:
        for lock in locks.values():
            lock.release()
    return busy


def _short(record: dict) -> str:
    if record.get("status") != "ok":
        return f"FAILED ({escape_controls(record.get('error', '?'))[:60]})"
    return f"fitness {record['best_fitness']:.4f}"


def _check_max_runs(max_runs: int | None) -> None:
    if max_runs is not None and (isinstance(max_runs, bool) or not isinstance(max_runs, int) or max_runs < 0):
        raise InvalidStudyError(f"max_runs must be an integer >= 0 or None; got {max_runs!r}")


@contextlib.contextmanager
def study_input(what: str = "") -> Iterator[None]:
    """Within the block, a ``ValueError`` (or ``TypeError``) is the caller's input: re-raised as
    :class:`~nurbs_env.study.store.InvalidStudyError`, prefixed with ``what``."""
    try:
        yield
    except StudyError:
        raise
    except (ValueError, TypeError) as err:
        raise InvalidStudyError(f"{what}{err}") from err


def scenario_hashes(specs: Sequence[RunSpec]) -> dict[str, str]:
    """scenario -> :func:`~nurbs_env.scenarios.content_hash` of every scenario the specs name (keyed by the
    spec's ``scenario``: a built-in name, or a suite member's path relative to the study folder)."""
    from nurbs_env import scenarios

    out = {}
    for spec in specs:
        if spec.scenario not in out:
            with study_input(f"scenario {spec.scenario!r}: "):
                out[spec.scenario] = scenarios.content_hash(scenarios.load(spec.scenario_source))
    return out


def stamp(config: Mapping[str, Any], specs: Sequence[RunSpec],
          hashes: Mapping[str, str]) -> tuple[dict[str, Any], list[RunSpec]]:
    """The configuration with the scenarios' content hashes, the package version and the objective version
    (:data:`nurbs_env.objective_version.OBJECTIVE_VERSION`) added, and the specs carrying their scenario's
    hash: what the manifest stores and the runs check."""
    import nurbs_env
    from nurbs_env.objective_version import OBJECTIVE_VERSION

    config = {**config, "scenario_hashes": dict(hashes), "package_version": nurbs_env.__version__,
              "objective_version": OBJECTIVE_VERSION}
    return config, [dataclasses.replace(s, scenario_hash=hashes[s.scenario]) for s in specs]


def check_specs(specs: Sequence[RunSpec]) -> None:
    """Refuse, before any run starts, what would make the runs fail: every scenario with its
    overrides must build a problem, every optimiser with its options and the smallest seed must be
    constructible on it (a self-driven one, e.g. SB3, also gets its environment built).

    Raises:
        InvalidStudyError: the first problem, naming the scenario, the override or the optimiser.
    """
    import optimizers
    from nurbs_env import scenarios
    from nurbs_env.envs.objective import PathObjective

    problems = {}
    for spec in specs:
        key = (spec.scenario, json.dumps(dict(spec.scenario_overrides), sort_keys=True, default=repr))
        if key in problems:
            continue
        with study_input(f"scenario {spec.scenario!r}: "):
            base = scenarios.load(spec.scenario_source)
        with study_input(f"scenario_overrides (--set) of {spec.scenario!r}: "):
            scenarios.apply_overrides(base, spec.scenario_overrides)
        with study_input(f"scenario {spec.scenario!r}: "):
            problems[key] = build_problem(spec.scenario_source, spec.scenario_overrides)
    checked = set()
    for spec in sorted(specs, key=lambda s: s.seed):
        key = (spec.optimizer, json.dumps(dict(spec.config), sort_keys=True, default=repr), spec.popsize,
               spec.iterations, spec.scenario, json.dumps(dict(spec.scenario_overrides), sort_keys=True, default=repr))
        if key in checked:
            continue
        checked.add(key)
        problem = problems[key[4:]]
        config = dict(spec.config)
        if spec.iterations is not None:
            config["iterations"] = spec.iterations
        with study_input(f"optimizer {spec.optimizer!r} (options {dict(spec.config)}) on {spec.scenario!r}: "):
            opt = optimizers.make(spec.optimizer, dim=problem.dim, bounds=problem.bounds, popsize=spec.popsize,
                                  seed=spec.seed, **config)
            if not callable(getattr(opt, "ask", None)):  # self-driven: it trains on the problem's env
                PathObjective(problem).make_sb3_vec_env(1).close()


def run_and_render(out, kind: str, config: dict, specs: Sequence[RunSpec], *, render: bool = True,
                   **run_options) -> StudyProgress:
    """Check the study (:func:`check_specs`), open (or create) the study folder ``out`` for
    ``config`` (stamped with the scenarios' content hashes and the package version, :func:`stamp`),
    run the missing ``specs`` (:func:`run_study` with ``run_options``) and, once every run is
    stored, draw its figures and report. Nothing is written before the checks pass."""
    _check_max_runs(run_options.get("max_runs"))
    config, specs = stamp(config, specs, scenario_hashes(specs))
    check_specs(specs)
    store = StudyStore.create_or_open(out, kind, config, runs=[s.to_dict() for s in specs])
    outcome = run_study(store, specs, **run_options)
    if render and outcome.complete:
        from .render import render_study

        render_study(out)
    return outcome

