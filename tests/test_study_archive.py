"""The reference archive: a comparison against archived baselines gives the very tables, ranks and
ECDF areas of a full study; the archive is tied to the objective version and to the suite's content;
bad uses are refused in one line; the shipped archive covers every -v2 member."""

from __future__ import annotations

import gzip
import json
import math

import pytest

from nurbs_env import cli
from nurbs_env.objective_version import OBJECTIVE_VERSION
from nurbs_env.scenarios import suite as S
from nurbs_env.study import archive as A
from nurbs_env.study import compare
from nurbs_env.study.results import StudyData
from nurbs_env.study.store import InvalidStudyError

from study_helpers import read_csv

TINY = S.Suite("tiny-archive-v2", "the two paper scenarios", ("paper-free", "paper-obstacle"), ())
RUN = dict(suite=TINY.name, seeds=3, budget=40, popsize=10)
BASE = ["random", "pso-c"]


@pytest.fixture(autouse=True)
def tiny_suite(monkeypatch):
    monkeypatch.setitem(S.SUITES, TINY.name, TINY)


@pytest.fixture(scope="module")
def studies(tmp_path_factory):
    """A full study of two baselines and a new optimiser, an archive of the baselines made from it, and
    the comparison of the new optimiser against that archive."""
    mp = pytest.MonkeyPatch()
    mp.setitem(S.SUITES, TINY.name, TINY)
    root = tmp_path_factory.mktemp("archive")
    compare.compare(root / "full", optimizers=BASE + ["cma"], **RUN)
    path = A.write_archive(A.pack([root / "full"], optimizers=BASE), root / "archive.json.gz")
    compare.compare(root / "against", optimizers=["cma"], against_reference=path, **RUN)
    yield root, path
    mp.undo()


def _without_times(rows):
    return [{k: v for k, v in r.items() if "time" not in k} for r in rows]


def test_against_the_archive_gives_the_ranks_tables_and_areas_of_the_full_study(studies):
    root, _ = studies
    full, against = root / "full", root / "against"
    assert (full / "ranks.csv").read_text() == (against / "ranks.csv").read_text()
    assert (full / "pairwise.csv").read_text() == (against / "pairwise.csv").read_text()
    assert json.loads((full / "friedman.json").read_text()) == json.loads((against / "friedman.json").read_text())
    for name in ("ecdf_area", "ecdf", "ert", "fixed_budget", "targets"):
        assert (full / "anytime" / f"{name}.csv").read_text() == (against / "anytime" / f"{name}.csv").read_text(), name
    assert _without_times(read_csv(full / "summary.csv")) == _without_times(read_csv(against / "summary.csv"))
    a, b = StudyData.load(full), StudyData.load(against)
    assert a.labels == b.labels == BASE + ["cma"] and len(a.records) == len(b.records) == 18
    assert len(list((against / "runs").glob("*.json"))) == 6  # only the new optimiser ran
    assert sorted(p.name for p in (full / "figures").iterdir()) == sorted(p.name for p in (against / "figures").iterdir())
    report = (against / "report.md").read_text()
    assert "Against the reference archive: the runs of random, pso-c are the archived ones" in report


def test_the_archive_round_trips_and_holds_what_the_tables_need(studies):
    root, path = studies
    data = A.load_archive(path)
    assert data["objective_version"] == OBJECTIVE_VERSION and data["optimizers"] == BASE
    assert data["budgets"] == [40] and data["seeds"] == [0, 1, 2] and len(data["runs"]) == 2 * 2 * 3
    full = {r["key"]: r for r in StudyData.load(root / "full").records}
    specs = compare.compare_specs(compare.compare_config(optimizers=BASE, **RUN), root / "full")
    for rec in A.baseline_records(data, specs):
        orig = full[rec["key"]]
        for k in A.RUN_FIELDS + A.SCENARIO_FIELDS + ("spec",):
            assert rec[k] == orig[k], k
        for k in ("iteration", "evaluations", "best_cost", "best_fitness"):
            assert rec["history"][k] == orig["history"][k], k
        assert all(math.isnan(v) for v in rec["history"]["mean_cost"])
    assert A.write_archive(data, root / "again.json.gz").read_bytes() == path.read_bytes()  # the same bytes


def test_a_stale_or_foreign_archive_is_refused_in_one_line(studies, tmp_path):
    _, path = studies
    data = json.loads(gzip.decompress(path.read_bytes()))
    data["objective_version"] = OBJECTIVE_VERSION + 1
    stale = A.write_archive(data, tmp_path / "stale.json.gz")
    with pytest.raises(ValueError, match=r"objective version .*recompute it with `nurbs-env archive SUITE`") as e:
        A.load_archive(stale)
    assert "\n" not in str(e.value)
    with pytest.raises(InvalidStudyError, match="--against-reference: .*objective version"):
        compare.compare(tmp_path / "s", optimizers=["cma"], against_reference=stale, **RUN)
    (tmp_path / "junk.json.gz").write_bytes(b"not gzip")
    with pytest.raises(ValueError, match="is not a reference archive"):
        A.load_archive(tmp_path / "junk.json.gz")
    with pytest.raises(ValueError, match="no reference archive at"):
        A.load_archive(tmp_path / "absent.json.gz")


@pytest.mark.parametrize("change, message", [
    (dict(budget=30), r"budget must be an archived budget, one of \[40\]"),
    (dict(popsize=20), "popsize must be the archived 10"),
    (dict(seeds=4), "seeds must lie within the archived seeds 0-2"),
    (dict(optimizers=["random"]), r"optimizers \['random'\] are archived baselines"),
    (dict(scenario_overrides={"n_samples": 30}), "scenario overrides"),
])
def test_uses_the_archive_cannot_serve_are_refused(studies, tmp_path, change, message):
    _, path = studies
    kwargs = {**RUN, "optimizers": ["cma"], **change}
    with pytest.raises(InvalidStudyError, match=message):
        compare.compare(tmp_path / "s", against_reference=path, **kwargs)


def test_another_suite_content_and_no_suite_are_refused(studies, tmp_path):
    _, path = studies
    data = A.load_archive(path)
    data["suite"]["fingerprints"]["paper-free"] = "0" * 64  # an archive of other members under the same name
    other = A.write_archive(data, tmp_path / "other.json.gz")
    with pytest.raises(InvalidStudyError, match="differ from the archived ones"):
        compare.compare(tmp_path / "s", optimizers=["cma"], against_reference=other, **RUN)
    with pytest.raises(InvalidStudyError, match="give a suite"):
        compare.compare(tmp_path / "t", optimizers=["cma"], scenario="paper-free", seeds=1, budget=40, popsize=10,
                        against_reference=path)


def test_an_edited_baseline_file_is_refused_on_reading(studies, tmp_path):
    import shutil

    root, _ = studies
    copy = tmp_path / "copy"
    shutil.copytree(root / "against", copy)
    f = copy / "baselines" / "runs.json"
    f.write_text(f.read_text().replace('"best_fitness": 0.0', '"best_fitness": 0.1', 1) + " ")
    from nurbs_env.study.store import CorruptStoreError

    with pytest.raises(CorruptStoreError, match="differ from those the manifest names"):
        StudyData.load(copy)


def test_the_cli_runs_against_the_archive(studies, tmp_path, capsys):
    _, path = studies
    code = cli.main(["compare", "--optimizers", "cma", "--suite", TINY.name, "--seeds", "1", "--budget", "40",
                     "--popsize", "10", "--against-reference", str(path), "--out", str(tmp_path / "c"),
                     "--no-progress", "--workers", "1"])
    out = capsys.readouterr().out
    assert code == 0 and "against the archived baselines" in out and "time: " in out
    assert [r["optimizer"] for r in read_csv(tmp_path / "c" / "ranks.csv")] != []


def test_the_shipped_archive_covers_every_v2_member():
    data = A.load_archive()
    spec = S.get("small-v2")
    assert data["suite"]["name"] == "small-v2" and data["suite"]["scenarios"] == list(spec.members)
    from nurbs_env.scenarios import difficulty

    measured = difficulty.load_difficulty()["members"]  # the members' content hashes, without generating them
    assert {n: m["scenario_hash"] for n, m in data["scenarios"].items()} == {
        n: measured[n]["content_hash"] for n in spec.members}
    assert data["optimizers"] == list(A.BASELINES) and data["budgets"] == list(A.BUDGETS)
    assert data["seeds"] == list(range(A.SEEDS)) and data["popsize"] == A.POPSIZE
    keys = {(r["scenario"], r["optimizer"], r["seed"], r["budget"]) for r in data["runs"]}
    assert len(keys) == len(data["runs"]) == len(spec.members) * len(A.BASELINES) * A.SEEDS * len(A.BUDGETS)
    assert all(r["evaluations"] == r["budget"] for r in data["runs"])
    assert A.ARCHIVE_FILE.stat().st_size < 3_000_000


def test_the_archive_command_runs_resumes_and_packs_with_progress_and_time(tmp_path, capsys):
    argv = ["archive", TINY.name, "--budgets", "20,30", "--seeds", "1", "--optimizers", "random",
            "--work", str(tmp_path / "work"), "--out", str(tmp_path / "a.json.gz"), "--no-progress", "--workers", "1"]
    assert cli.main(argv) == 0
    out = capsys.readouterr().out
    assert "at budget 20 ->" in out and "budget 30: 2 runs executed now" in out and "\ntime: " in out
    first = (tmp_path / "a.json.gz").read_bytes()
    data = A.load_archive(tmp_path / "a.json.gz")
    assert data["budgets"] == [20, 30] and data["optimizers"] == ["random"] and len(data["runs"]) == 4
    assert cli.main(argv) == 0  # resumed: nothing run again
    assert "budget 20: 0 runs executed now, 2 stored" in capsys.readouterr().out
    again = A.load_archive(tmp_path / "a.json.gz")
    assert [{k: v for k, v in r.items() if "time" not in k} for r in again["runs"]] == [
        {k: v for k, v in r.items() if "time" not in k} for r in data["runs"]]
    assert first[:10] == (tmp_path / "a.json.gz").read_bytes()[:10]  # no time stamp in the gzip header
    assert cli.main(argv[:2] + ["--budgets", "20,x"]) == 2
    assert "--budgets must be comma-separated integers like 200,800; got '20,x'" in capsys.readouterr().err
