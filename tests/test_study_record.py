"""nurbs_env.study.record: the run record's one schema, written by execute_run and read by StudyData."""

from __future__ import annotations

import json

import pytest

from nurbs_env.study.record import HISTORY_FIELDS, RunRecord
from nurbs_env.study.runs import RunSpec, execute_run
from nurbs_env.study.store import to_jsonable
from study_helpers import SMALL


@pytest.fixture(scope="module")
def stored():
    """One real (tiny) run's record as the store writes it: JSON text read back."""
    record, _ = execute_run(RunSpec("pso-w", "pso-w", "paper-free", 0, budget=20, popsize=10,
                                    scenario_overrides=SMALL))
    return json.loads(json.dumps(to_jsonable(record), allow_nan=False))


def test_execute_run_writes_exactly_the_schema(stored):
    assert sorted(stored) == sorted(RunRecord.__dataclass_fields__)
    assert sorted(stored["history"]) == sorted(HISTORY_FIELDS) and len(stored["history"]["iteration"]) == 2
    back = RunRecord.from_dict(stored)
    assert back.to_dict() == stored and back.best_fitness == stored["best_fitness"]


def test_a_missing_field_fails_when_read_naming_it(stored):
    broken = {k: v for k, v in stored.items() if k != "best_cost"}
    with pytest.raises(ValueError, match=r"lacks \['best_cost'\]"):
        RunRecord.from_dict(broken)
    with pytest.raises(ValueError, match="history must hold"):
        RunRecord.from_dict({**stored, "history": {"iteration": [1]}})
    with pytest.raises(TypeError, match="best_fitnes"):
        RunRecord(**{**stored, "best_fitnes": 0.1})  # a misspelt field fails where the record is built
