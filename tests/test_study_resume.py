"""Nothing lost, nothing done twice: resume after a run limit or Ctrl-C, failed runs recorded,
another configuration refused."""

from __future__ import annotations

from collections import Counter

import numpy as np
import pytest

import optimizers
from nurbs_env.study import compare
from nurbs_env.study.results import StudyData
from nurbs_env.study.runner import run_study
from nurbs_env.study.runs import run_safely
from nurbs_env.study.store import ConfigMismatchError, StudyStore
from nurbs_env.study.tables import run_rows

from study_helpers import SMALL

CONFIG = dict(optimizers=["pso-c", "random"], scenario="paper-free", seeds=2, budget=20, popsize=10,
              scenario_overrides=SMALL)
EXECUTED: Counter = Counter()


def counting_run(spec):
    """``run_safely`` that counts how often each run executes."""
    EXECUTED[spec.key] += 1
    return run_safely(spec)


def open_study(out, **overrides):
    cfg = compare.compare_config(**{**CONFIG, **overrides})
    specs = compare.compare_specs(cfg)
    return StudyStore.create_or_open(out, compare.KIND, cfg, runs=[s.to_dict() for s in specs]), specs


def table(out):
    """The tidy results table without the wall times (which differ from run to run)."""
    return [{k: v for k, v in row.items() if k != "wall_time_s"} for row in run_rows(StudyData.load(out))]


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    out = tmp_path_factory.mktemp("full") / "study"
    store, specs = open_study(out)
    assert run_study(store, specs).complete
    return table(out)


def test_resume_after_a_run_limit_gives_the_same_table(tmp_path, uninterrupted):
    EXECUTED.clear()
    store, specs = open_study(tmp_path / "study")
    first = run_study(store, specs, run_fn=counting_run, max_runs=3)
    assert len(first.executed) == 3 and len(first.remaining) == 1 and not first.complete
    store, specs = open_study(tmp_path / "study")  # a new process would do just this
    second = run_study(store, specs, run_fn=counting_run)
    assert second.complete and sorted(second.skipped) == sorted(first.executed)
    assert set(EXECUTED) == {s.key for s in specs} and max(EXECUTED.values()) == 1  # no run done twice
    assert table(tmp_path / "study") == uninterrupted


def test_resume_after_ctrl_c(tmp_path, uninterrupted):
    EXECUTED.clear()
    store, specs = open_study(tmp_path / "study")
    seen = []

    def interrupt_after_two(record):
        seen.append(record["key"])
        if len(seen) == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_study(store, specs, run_fn=counting_run, on_record=interrupt_after_two)
    assert sorted(r["key"] for r in store.records()) == sorted(seen)  # both were stored before the stop
    outcome = run_study(store, specs, run_fn=counting_run)
    assert sorted(outcome.executed) == sorted({s.key for s in specs} - set(seen))
    assert max(EXECUTED.values()) == 1
    assert table(tmp_path / "study") == uninterrupted


class BrokenOnSecondTell(optimizers.Optimizer):
    """Uniform sampling that raises at its second tell (a stand-in for a crashing optimiser)."""

    def _ask(self):
        return self.lower + (self.upper - self.lower) * self.rng.random((self.popsize, self.dim))

    def _tell(self, X, values):
        if self.iterations == 1:
            raise RuntimeError("the optimiser crashed on purpose")


def test_a_run_that_raises_is_recorded_and_the_study_finishes(tmp_path):
    if "test-broken" not in optimizers.names():
        optimizers.register("test-broken", BrokenOnSecondTell)
    out = tmp_path / "study"
    outcome = compare.compare(out, **{**CONFIG, "optimizers": ["random", "test-broken"]})
    broken = sorted(k for k in outcome.executed if "test-broken" in k)
    assert outcome.complete and sorted(outcome.failed) == broken and len(broken) == 2
    store = StudyStore.load(out)
    for key in broken:
        rec = store.read_record(key)
        assert rec["status"] == "failed" and rec["error"] == "RuntimeError: the optimiser crashed on purpose"
        assert "Traceback" in rec["traceback"] and "_tell" in rec["traceback"]
    assert all(store.status(k) == "ok" for k in outcome.executed if k not in broken)
    report = (out / "report.md").read_text()
    assert "## Failed runs" in report and all(k in report for k in broken)
    rows = {r["key"]: r for r in run_rows(StudyData.load(out))}
    assert rows[broken[0]]["status"] == "failed" and "crashed on purpose" in rows[broken[0]]["error"]
    assert np.isfinite(float(rows[next(k for k in rows if k not in broken)]["best_fitness"]))
    again = compare.compare(out, **{**CONFIG, "optimizers": ["random", "test-broken"]}, render=False)
    assert not again.executed  # failed runs are kept, not retried by default
    retried = compare.compare(out, **{**CONFIG, "optimizers": ["random", "test-broken"]}, retry_failed=True,
                              render=False)
    assert sorted(retried.executed) == broken


def test_another_configuration_in_an_existing_folder_is_refused(tmp_path):
    store, specs = open_study(tmp_path / "study")
    run_study(store, specs, max_runs=1)
    with pytest.raises(ConfigMismatchError, match=r"differing keys: budget, seeds") as info:
        open_study(tmp_path / "study", seeds=3, budget=30)
    assert "existing 2, requested 3" in str(info.value)
    assert len(StudyStore.load(tmp_path / "study").records()) == 1  # nothing was touched


def _stamped(out, version, monkeypatch):
    from nurbs_env import objective_version
    from nurbs_env.study import runner

    monkeypatch.setattr(objective_version, "OBJECTIVE_VERSION", version)
    cfg = compare.compare_config(**CONFIG)
    specs = compare.compare_specs(cfg)
    cfg, specs = runner.stamp(cfg, specs, runner.scenario_hashes(specs))
    return StudyStore.create_or_open(out, compare.KIND, cfg, runs=[s.to_dict() for s in specs]), specs


def test_a_study_of_another_objective_version_is_refused_in_one_line(tmp_path, monkeypatch):
    from nurbs_env.objective_version import OBJECTIVE_VERSION

    store, specs = _stamped(tmp_path / "study", OBJECTIVE_VERSION, monkeypatch)
    run_study(store, specs, max_runs=1)
    (record,) = store.records()
    assert record["objective_version"] == OBJECTIVE_VERSION
    _stamped(tmp_path / "study", OBJECTIVE_VERSION, monkeypatch)  # the same version resumes
    with pytest.raises(ConfigMismatchError) as info:
        _stamped(tmp_path / "study", OBJECTIVE_VERSION + 1, monkeypatch)
    message = str(info.value)
    assert "\n" not in message
    assert f"objective version {OBJECTIVE_VERSION}" in message and f"version {OBJECTIVE_VERSION + 1}" in message
    assert len(StudyStore.load(tmp_path / "study").records()) == 1  # nothing was touched
