"""The study store: atomic files, the configuration manifest, refusal of another configuration."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from nurbs_env.study.store import (ConfigMismatchError, StudyStore, atomic_write_text, config_differences,
                                   to_jsonable)

CONFIG = {"scenarios": ["paper-free"], "runs": 3, "seed": 0,
          "variants": [{"label": "pso-w", "optimizer": "pso-w", "config": {}},
                       {"label": "pso-wc-alt", "optimizer": "pso-wc", "config": {"switch_stagnation": 5}}]}


def test_atomic_write_replaces_and_leaves_no_temporary(tmp_path):
    path = tmp_path / "a.txt"
    atomic_write_text(path, "one")
    atomic_write_text(path, "two")
    assert path.read_text() == "two"
    assert [p.name for p in tmp_path.iterdir()] == ["a.txt"]


def test_atomic_write_keeps_old_file_when_writing_fails(tmp_path, monkeypatch):
    path = tmp_path / "a.txt"
    atomic_write_text(path, "old")
    import os

    def broken_replace(src, dst):
        raise OSError("disk full")

    monkeypatch.setattr(os, "replace", broken_replace)
    with pytest.raises(OSError, match="disk full"):
        atomic_write_text(path, "new")
    monkeypatch.undo()
    assert path.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["a.txt"]  # the temporary file was removed


def test_record_round_trip_with_non_finite_values_and_arrays(tmp_path):
    store = StudyStore.create_or_open(tmp_path / "s", "reproduce", CONFIG)
    record = {"key": "paper-free__pso-w__seed0", "status": "ok", "clearance": math.inf,
              "history": {"best": np.array([0.01, 0.02]), "mean": [math.nan, 1.0]}, "flag": np.bool_(True)}
    arrays = {"torques": np.arange(12.0).reshape(2, 6)}
    store.write_run(record, arrays)
    back = store.read_record(record["key"])
    assert back["clearance"] == "inf" and float(back["clearance"]) == math.inf
    assert back["history"]["best"] == [0.01, 0.02]
    assert math.isnan(float(back["history"]["mean"][0]))
    assert back["flag"] is True
    np.testing.assert_array_equal(store.read_arrays(record["key"])["torques"], arrays["torques"])
    assert store.status(record["key"]) == "ok" and store.status("missing") is None
    json.loads((tmp_path / "s" / "runs" / f"{record['key']}.json").read_text())  # strict JSON


def test_reopening_with_the_same_configuration_resumes(tmp_path):
    a = StudyStore.create_or_open(tmp_path / "s", "reproduce", CONFIG)
    a.write_run({"key": "k1", "status": "ok"})
    b = StudyStore.create_or_open(tmp_path / "s", "reproduce", json.loads(json.dumps(CONFIG)))
    assert [r["key"] for r in b.records()] == ["k1"]


def test_a_different_configuration_is_refused_naming_each_key(tmp_path):
    StudyStore.create_or_open(tmp_path / "s", "reproduce", CONFIG)
    other = json.loads(json.dumps(CONFIG))
    other["runs"] = 5
    other["variants"][1]["config"]["switch_stagnation"] = 7
    with pytest.raises(ConfigMismatchError) as info:
        StudyStore.create_or_open(tmp_path / "s", "reproduce", other)
    msg = str(info.value)
    assert "runs" in msg and "variants.1.config.switch_stagnation" in msg
    assert "existing 3, requested 5" in msg and "existing 5, requested 7" in msg
    with pytest.raises(ConfigMismatchError, match="kind"):
        StudyStore.create_or_open(tmp_path / "s", "compare", CONFIG)


def test_a_non_empty_folder_that_is_no_study_is_refused(tmp_path):
    (tmp_path / "s").mkdir()
    (tmp_path / "s" / "precious.txt").write_text("keep me")
    with pytest.raises(ConfigMismatchError, match="not empty"):
        StudyStore.create_or_open(tmp_path / "s", "reproduce", CONFIG)
    assert (tmp_path / "s" / "precious.txt").read_text() == "keep me"


def test_load_needs_a_manifest(tmp_path):
    with pytest.raises(ValueError, match="study.json"):
        StudyStore.load(tmp_path)


def test_config_differences_and_jsonable():
    assert config_differences({"a": 1, "b": {"c": 2}}, {"a": 1, "b": {"c": 3}, "d": 0}) == ["b.c", "d"]
    assert config_differences(CONFIG, json.loads(json.dumps(CONFIG))) == []
    assert to_jsonable({"x": (np.float32(0.5), np.int64(3), -math.inf)}) == {"x": [0.5, 3, "-inf"]}
    with pytest.raises(TypeError, match="object"):
        to_jsonable({"x": object()})


def test_run_keys_must_be_plain_file_names(tmp_path):
    store = StudyStore.create_or_open(tmp_path / "s", "reproduce", CONFIG)
    with pytest.raises(ValueError, match="file name"):
        store.write_run({"key": "../escape", "status": "ok"})
