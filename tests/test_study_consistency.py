"""A study folder stays consistent: a configuration edited in ``study.json`` is refused up front with advice
that resolves it, and a suite study resumes after its folder was moved."""

from __future__ import annotations

import json
import shutil

import pytest

from nurbs_env import cli
from nurbs_env.scenarios import suite as S
from nurbs_env.study import compare
from nurbs_env.study.store import MANIFEST, ConfigMismatchError

from study_helpers import SMALL

CONFIG = dict(optimizers=["random"], scenario="paper-free", seeds=2, budget=20, popsize=10, scenario_overrides=SMALL)
ONE = S.Suite("one-test-v1", "one paper scenario", ("paper-free",), ())


def _edit(out, **changes) -> None:
    path = out / MANIFEST
    manifest = json.loads(path.read_text())
    manifest["config"].update(changes)
    path.write_text(json.dumps(manifest, indent=2))


def test_an_edited_budget_is_refused_up_front_and_restoring_it_resolves_it(tmp_path, capsys):
    out = tmp_path / "study"
    assert compare.compare(out, render=False, **CONFIG).complete
    before = {p.name: p.read_bytes() for p in (out / "runs").iterdir()}
    _edit(out, budget=15)
    # the study's own command: the manifest no longer says what its runs were made with
    with pytest.raises(ConfigMismatchError, match=r'edited after the study started \(it now gives budget 15; .*'
                                                  r'restore "budget": 20 in its "config"'):
        compare.compare(out, render=False, **CONFIG)
    # the edited value: the runs stored were made with another
    with pytest.raises(ConfigMismatchError, match=r"its runs were made with budget 20 \(the configuration now "
                                                  r"gives 15\); restore budget 20 in its \"config\""):
        compare.compare(out, render=False, **{**CONFIG, "budget": 15})
    assert cli.main(["plot", str(out)]) == 2  # reading it: the same advice, one line, no traceback
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "restore budget 20" in err
    assert {p.name: p.read_bytes() for p in (out / "runs").iterdir()} == before  # nothing ran, nothing written
    _edit(out, budget=20)  # the advice, followed
    outcome = compare.compare(out, **CONFIG)
    assert outcome.complete and not outcome.executed and len(outcome.skipped) == 2
    assert cli.main(["plot", str(out)]) == 0


def test_fewer_seeds_edited_in_are_refused_with_the_count(tmp_path):
    out = tmp_path / "study"
    assert compare.compare(out, render=False, max_runs=1, **CONFIG).remaining
    _edit(out, seeds=1)
    with pytest.raises(ConfigMismatchError, match=r"its runs were made with 2 runs \(the configuration now gives 1\)"):
        compare.compare(out, render=False, **{**CONFIG, "seeds": 1})


def test_a_suite_study_resumes_after_its_folder_is_moved(tmp_path, monkeypatch):
    monkeypatch.setitem(S.SUITES, ONE.name, ONE)
    config = {**CONFIG, "suite": ONE.name}
    first = tmp_path / "here" / "study"
    part = compare.compare(first, render=False, max_runs=1, **config)
    assert len(part.executed) == 1 and part.remaining
    manifest = json.loads((first / MANIFEST).read_text())
    assert all(not r["scenario"].startswith("/") for r in manifest["runs"])  # names relative to the folder
    assert list(manifest["config"]["scenario_hashes"]) == ["scenarios/paper-free.toml"]
    moved = tmp_path / "there" / "study"
    shutil.move(str(first.parent), str(moved.parent))
    rest = compare.compare(moved, render=False, **config)
    assert rest.complete and rest.skipped == part.executed and len(rest.executed) == 1 and not rest.failed
    assert cli.main(["plot", str(moved)]) == 0
