"""Drive the runs of a study through an executor into its store: resumable and fault-tolerant.

Every run is a pure function of its :class:`~nurbs_env.study.runs.RunSpec` (seeded), so a study
stopped at any point (Ctrl-C, a crash, ``max_runs``) and started again with the same configuration
skips what is stored and ends with the same records as an uninterrupted one.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

from .executors import Executor, LocalExecutor
from .runs import RunSpec, run_safely
from .store import StudyStore


@dataclass
class StudyProgress:
    """What one call of :func:`run_study` did: keys executed now, skipped (stored), failed now."""

    executed: list[str] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)
    failed: list[str] = field(default_factory=list)
    remaining: list[str] = field(default_factory=list)

    @property
    def complete(self) -> bool:
        return not self.remaining


def run_study(store: StudyStore, specs: Sequence[RunSpec], *, executor: Executor | None = None,
              run_fn: Callable = run_safely, max_runs: int | None = None, retry_failed: bool = False,
              progress: bool = False, on_record: Callable[[dict], None] | None = None) -> StudyProgress:
    """Execute the runs of ``specs`` that ``store`` does not hold yet, storing each as it finishes.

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
    """
    keys = [s.key for s in specs]
    if len(set(keys)) != len(keys):
        dup = sorted({k for k in keys if keys.count(k) > 1})
        raise ValueError(f"specs must have unique keys; duplicated: {dup}")
    if max_runs is not None and max_runs < 0:
        raise ValueError(f"max_runs must be >= 0 or None; got {max_runs}")
    executor = executor or LocalExecutor(1)
    outcome = StudyProgress()
    pending: list[RunSpec] = []
    for spec in specs:
        status = store.status(spec.key)
        if status == "ok" or (status == "failed" and not retry_failed):
            outcome.skipped.append(spec.key)
        else:
            pending.append(spec)
    todo = pending if max_runs is None else pending[:max_runs]
    outcome.remaining = [s.key for s in pending]

    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=len(specs), initial=len(outcome.skipped), unit="run", desc="runs",
                   dynamic_ncols=True)
    try:
        for spec, (record, arrays) in executor.map_unordered(run_fn, todo):
            store.write_run(record, arrays)
            outcome.executed.append(spec.key)
            outcome.remaining.remove(spec.key)
            if record.get("status") != "ok":
                outcome.failed.append(spec.key)
            if bar is not None:
                bar.update(1)
                bar.set_postfix_str(f"{spec.key}: {_short(record)}")
            if on_record is not None:
                on_record(record)
    finally:
        if bar is not None:
            bar.close()
    return outcome


def _short(record: dict) -> str:
    if record.get("status") != "ok":
        return f"FAILED ({record.get('error', '?')[:60]})"
    return f"fitness {record['best_fitness']:.4f}"


def run_and_render(out, kind: str, config: dict, specs: Sequence[RunSpec], *, render: bool = True,
                   **run_options) -> StudyProgress:
    """Open (or create) the study folder ``out`` for ``config``, run the missing ``specs``
    (:func:`run_study` with ``run_options``) and, once every run is stored, draw its figures and report."""
    store = StudyStore.create_or_open(out, kind, config)
    outcome = run_study(store, specs, **run_options)
    if render and outcome.complete:
        from .render import render_study

        render_study(out)
    return outcome
