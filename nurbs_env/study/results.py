"""A study's stored runs as arrays: the one reader that tables, figures and the report share."""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .record import RunRecord
from .runs import RunSpec
from .store import StudyStore


@dataclass
class StudyData:
    """The runs of a study folder, grouped by scenario and label.

    Attributes:
        root: the study folder.
        kind: ``"reproduce"`` or ``"compare"``.
        config: the manifest's configuration.
        records: the successful run records, in key order.
        failed: the failed run records.
        scenarios: scenario slugs in configuration order.
        labels: optimiser labels in configuration order.
    """

    root: Path
    kind: str
    config: dict
    records: list[dict]
    failed: list[dict]
    scenarios: list[str]
    labels: list[str]
    store: StudyStore

    @classmethod
    def load(cls, root: str | os.PathLike) -> StudyData:
        store = StudyStore.load(root)
        cfg = store.config
        if store.kind == "reproduce":
            labels = [v["label"] for v in cfg["variants"]]
            scenario_names = list(cfg["scenarios"])
        elif store.kind == "compare":
            labels = list(cfg["optimizers"])
            scenario_names = [cfg["scenario"]]
        else:
            raise ValueError(f"unknown study kind {store.kind!r} in {os.fspath(root)!r}")
        slugs = [RunSpec("x", "x", s, 0, 1).scenario_slug for s in scenario_names]
        records = store.records()
        ok = [r for r in records if r.get("status") == "ok"]
        for r in ok:
            RunRecord.from_dict(r)  # every field of the schema is there (a clear error otherwise)
        failed = [r for r in records if r.get("status") != "ok"]
        return cls(Path(root), store.kind, cfg, ok, failed, slugs, labels, store)

    # -- selection -----------------------------------------------------------------------------
    def runs(self, scenario: str, label: str) -> list[dict]:
        """Successful records of one (scenario, label), sorted by seed."""
        out = [r for r in self.records
               if _slug(r) == scenario and r["spec"]["label"] == label]
        return sorted(out, key=lambda r: r["spec"]["seed"])

    def failures(self, scenario: str, label: str) -> list[dict]:
        return [r for r in self.failed if _slug(r) == scenario and r["spec"]["label"] == label]

    def best_run(self, scenario: str, label: str) -> dict | None:
        """The run of highest final fitness (lowest seed on ties); None without runs."""
        runs = self.runs(scenario, label)
        return max(runs, key=lambda r: (r["best_fitness"], -r["spec"]["seed"])) if runs else None

    def arrays(self, record: dict) -> dict[str, np.ndarray]:
        return self.store.read_arrays(record["key"])


def _slug(record: dict) -> str:
    return RunSpec.from_dict(record["spec"]).scenario_slug


def finals(records: Sequence[dict], field: str = "best_fitness") -> np.ndarray:
    """(R,) a scalar field of each record (``inf`` strings read back as floats)."""
    return np.array([float(r[field]) for r in records], dtype=np.float64)


def curves(records: Sequence[dict], field: str) -> np.ndarray:
    """(R, T) a per-iteration history field of each record; shorter runs padded with NaN."""
    rows = [np.asarray([float(v) for v in r["history"][field]], dtype=np.float64) for r in records]
    if not rows:
        return np.zeros((0, 0))
    T = max(len(x) for x in rows)
    out = np.full((len(rows), T), np.nan)
    for i, x in enumerate(rows):
        out[i, : len(x)] = x
    return out


def on_evaluation_grid(records: Sequence[dict], grid: np.ndarray, field: str = "best_fitness") -> np.ndarray:
    """(R, G) best-so-far ``field`` of each run after ``grid`` (G,) evaluations (step function).

    Before a run's first recorded iteration the value is NaN.
    """
    out = np.full((len(records), len(grid)), np.nan)
    for i, r in enumerate(records):
        ev = np.asarray(r["history"]["evaluations"], dtype=np.float64)  # (T,)
        y = np.asarray([float(v) for v in r["history"][field]], dtype=np.float64)  # (T,)
        idx = np.searchsorted(ev, grid, side="right") - 1  # (G,) last row with ev <= grid
        ok = idx >= 0
        out[i, ok] = y[idx[ok]]
    return out


def first_reach_evaluations(record: dict, target: float, field: str = "best_fitness") -> float:
    """Evaluations after which a run's best-so-far ``field`` first reached ``target`` (inf: never)."""
    from .stats import first_reach

    h = record["history"]
    return first_reach(h["evaluations"], [float(v) for v in h[field]], target)


def first_reach_iteration(record: dict, target: float, field: str = "best_fitness") -> float:
    """The 1-based iteration at which a run's ``field`` first reached ``target`` (inf: never)."""
    from .stats import first_reach

    h = record["history"]
    return first_reach(h["iteration"], [float(v) for v in h[field]], target)
