"""A study store that cannot be fooled: a run counts only when its JSON and NPZ verify,
the tables read exactly the configured runs, an edited scenario or another package version is refused,
and every corrupt file is named with how to recover."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

import nurbs_env
from nurbs_env import scenarios
from nurbs_env.cli import main
from nurbs_env.study import compare
from nurbs_env.study.results import StudyData
from nurbs_env.study.runs import build_problem
from nurbs_env.study.store import ConfigMismatchError, CorruptStoreError, StudyStore
from nurbs_env.study.tables import run_rows

from study_helpers import SMALL

pytestmark = pytest.mark.usefixtures("one_torch_thread")

CONFIG = dict(optimizers=["random"], scenario="paper-free", seeds=2, budget=12, popsize=6, scenario_overrides=SMALL)
KEYS = ["paper-free__random__seed0", "paper-free__random__seed1"]


@pytest.fixture(scope="module")
def stored(tmp_path_factory):
    out = tmp_path_factory.mktemp("stored") / "study"
    assert compare.compare(out, render=False, **CONFIG).complete
    return out


@pytest.fixture
def study(stored, tmp_path):
    out = tmp_path / "study"
    shutil.copytree(stored, out)
    return out


def rerun(out, **extra):
    return compare.compare(out, render=False, **{**CONFIG, **extra})


def test_records_hold_the_checksum_of_their_arrays_and_verify(study):
    store = StudyStore.load(study)
    for key in KEYS:
        record = store.read_record(key)
        assert len(record["arrays_sha256"]) == 64 and record["spec"]["scenario_hash"]
        assert store.verify(key) == ("ok", None)
    again = rerun(study)
    assert not again.executed and sorted(again.skipped) == KEYS and not again.invalid


@pytest.mark.parametrize("damage", ["truncate", "delete", "swap"])
def test_a_damaged_npz_is_named_by_plot_and_run_again_on_resume(study, damage, capsys):
    npz = study / "runs" / f"{KEYS[0]}.npz"
    if damage == "truncate":
        npz.write_bytes(npz.read_bytes()[:100])
    elif damage == "delete":
        npz.unlink()
    else:  # another run's (valid) arrays under this name
        shutil.copy(study / "runs" / f"{KEYS[1]}.npz", npz)
    assert main(["plot", str(study)]) == 2
    err = capsys.readouterr().err
    assert f"{KEYS[0]}.npz" in err and "--retry-failed" in err and "delete" in err
    again = rerun(study)
    assert again.executed == [KEYS[0]] and KEYS[0] in again.invalid and f"{KEYS[0]}.npz" in again.invalid[KEYS[0]]
    assert StudyStore.load(study).verify(KEYS[0]) == ("ok", None)


@pytest.mark.parametrize("damage", ["truncate", "no-key", "other-key", "other-spec"])
def test_a_damaged_run_json_is_named_by_plot_and_run_again_on_resume(study, damage, capsys):
    path = study / "runs" / f"{KEYS[0]}.json"
    record = json.loads(path.read_text())
    if damage == "truncate":
        path.write_text(path.read_text()[:50])
    elif damage == "no-key":
        del record["key"]
        path.write_text(json.dumps(record))
    elif damage == "other-key":  # a copy of the other seed's record
        shutil.copy(study / "runs" / f"{KEYS[1]}.json", path)
    else:
        record["spec"]["budget"] = 999
        path.write_text(json.dumps(record))
    assert main(["plot", str(study)]) == 2
    err = capsys.readouterr().err
    assert f"{KEYS[0]}.json" in err and "rerun the study's command" in err
    again = rerun(study)
    assert again.executed == [KEYS[0]] and KEYS[0] in again.invalid


def test_tables_read_exactly_the_configured_runs(study):
    runs = study / "runs"
    shutil.copy(runs / f"{KEYS[0]}.json", runs / "paper-free__random__seed9.json")  # a copied seed
    shutil.copy(runs / f"{KEYS[0]}.npz", runs / "paper-free__random__seed9.npz")
    (runs / "notes.json").write_text('{"mine": "not a run"}')  # a foreign file
    (runs / "list.json").write_text("[1, 2]")
    data = StudyData.load(study)
    assert [r["key"] for r in data.records] == KEYS
    assert sorted(r["key"] for r in run_rows(data)) == KEYS
    assert main(["plot", str(study)]) == 0
    assert "| random | 2 (0) |" in (study / "summary.md").read_text()  # not "3": the copy is not counted


@pytest.mark.parametrize("manifest", ["{}", "[1, 2]", '{"kind": "compare"}', '{"kind": "compare", "con', ""])
def test_a_broken_manifest_is_named_with_how_to_recover(study, manifest, capsys):
    (study / "study.json").write_text(manifest)
    assert main(["plot", str(study)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "study.json" in err and "delete the folder" in err
    with pytest.raises(CorruptStoreError, match="study.json"):
        rerun(study)


@pytest.mark.parametrize("drop", ["optimizers", "runs"])
def test_a_manifest_whose_configuration_is_malformed_is_named(study, capsys, drop):
    manifest = json.loads((study / "study.json").read_text())
    del (manifest["config"] if drop == "optimizers" else manifest)[drop]
    (study / "study.json").write_text(json.dumps(manifest))
    assert main(["plot", str(study)]) == 2
    assert "study.json: its configuration is incomplete" in capsys.readouterr().err


def test_an_edited_scenario_file_is_refused_not_mixed(tmp_path):
    toml = tmp_path / "mine.toml"
    toml.write_text(scenarios.to_toml(scenarios.load("paper-obstacle")))
    config = {**CONFIG, "scenario": str(toml), "seeds": 1}
    assert compare.compare(tmp_path / "study", render=False, **config).complete
    toml.write_text(toml.read_text().replace("radius = 0.06", "radius = 0.3"))
    with pytest.raises(ConfigMismatchError, match=r"scenario_hashes\..*mine.toml.*\n.*\n.*changed since the study"):
        compare.compare(tmp_path / "study", render=False, **config)
    # a run started on the old content refuses the new one (a file edited while the study runs)
    old_hash = StudyStore.load(tmp_path / "study").config["scenario_hashes"][str(toml)]
    with pytest.raises(ValueError, match="changed since the study started"):
        build_problem(str(toml), SMALL, old_hash)


def test_another_package_version_is_refused(study, monkeypatch):
    monkeypatch.setattr(nurbs_env, "__version__", "99.0")
    with pytest.raises(ConfigMismatchError, match=r"package_version.*\n.*existing '.*', requested '99.0'"):
        rerun(study)


def test_the_manifest_is_written_before_the_runs_folder(tmp_path, monkeypatch):
    import nurbs_env.study.store as S

    seen = []
    real_mkdir = Path.mkdir

    def mkdir(self, *args, **kwargs):
        if self.name == S.RUNS:
            seen.append((self.parent / S.MANIFEST).is_file())
        return real_mkdir(self, *args, **kwargs)

    monkeypatch.setattr(Path, "mkdir", mkdir)
    StudyStore.create_or_open(tmp_path / "s", "compare", {"a": 1})
    assert seen == [True]


def test_a_record_missing_a_schema_field_is_named(study, capsys):
    path = study / "runs" / f"{KEYS[0]}.json"
    record = json.loads(path.read_text())
    del record["best_cost"]
    path.write_text(json.dumps(record))
    assert main(["plot", str(study)]) == 2
    err = capsys.readouterr().err
    assert f"{KEYS[0]}.json" in err and "best_cost" in err and "delete" in err


def test_a_hand_edited_fitness_above_the_bound_is_flagged_by_plot_and_the_report(study, capsys):
    path = study / "runs" / f"{KEYS[0]}.json"
    record = json.loads(path.read_text())
    record["best_fitness"] = 0.99
    path.write_text(json.dumps(record))
    assert main(["plot", str(study)]) == 0
    err = capsys.readouterr().err
    assert f"plot: warning: a stored value cannot be right: {KEYS[0]}: best_fitness 0.99 is above the scenario's " \
           "fitness bound" in err
    report = (study / "report.md").read_text()
    assert "## Values flagged on reading" in report and f"- {KEYS[0]}: best_fitness 0.99" in report


def test_an_npz_of_wrong_shapes_is_named(study):
    import hashlib
    import io

    import numpy as np

    store = StudyStore.load(study)
    arrays = store.read_arrays(KEYS[0])
    arrays["poses"] = arrays["poses"][:-1]  # one sample short of u's
    buffer = io.BytesIO()
    np.savez_compressed(buffer, **arrays)
    (study / "runs" / f"{KEYS[0]}.npz").write_bytes(buffer.getvalue())
    path = study / "runs" / f"{KEYS[0]}.json"
    record = json.loads(path.read_text())
    record["arrays_sha256"] = hashlib.sha256(buffer.getvalue()).hexdigest()  # a consistent, crafted pair
    path.write_text(json.dumps(record))
    data = StudyData.load(study)  # the figures of a path read its arrays through StudyData.arrays
    n = len(arrays["u"])
    with pytest.raises(CorruptStoreError, match=rf"{KEYS[0]}.npz: array 'poses' must have shape \({n}, 7\); "
                       rf"got \({n - 1}, 7\); rerun"):
        data.arrays(data.records[0])
