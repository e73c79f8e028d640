"""A study's stored runs as arrays: the one reader that tables, figures and the report share."""

from __future__ import annotations

import hashlib
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .record import RunRecord
from .runs import RunSpec
from .store import MANIFEST, CorruptStoreError, StudyError, StudyStore


BASELINE_FILE = Path("baselines") / "runs.json"
"""Where a comparison against the reference archive keeps the archived baselines' records, in its folder."""


@dataclass
class StudyData:
    """The runs of a study folder, grouped by scenario and label.

    Attributes:
        root: the study folder.
        kind: ``"reproduce"`` or ``"compare"``.
        config: the manifest's configuration.
        records: the successful run records of the configured runs (no other file of ``runs/``), in
            the configuration's order; in a comparison against the reference archive, the archived
            baselines' records (``baselines/runs.json``, checked against the manifest) first.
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
        if store.kind not in ("reproduce", "compare"):
            raise StudyError(f"unknown study kind {store.kind!r} in {os.fspath(root)!r}")
        try:
            if store.kind == "reproduce":
                labels = [v["label"] for v in cfg["variants"]]
                scenario_names = list(cfg["scenarios"])
            else:
                labels = list(cfg["optimizers"])
                scenario_names = list(cfg["suite"]["scenarios"]) if cfg.get("suite") else [cfg["scenario"]]
                if cfg.get("against_reference"):  # archived baselines first, as in a full study of all of them
                    labels = list(cfg["against_reference"]["baselines"]) + labels
            if not isinstance(store.runs, list):
                raise KeyError("runs (the list of the study's runs)")
            specs = [RunSpec.from_dict(d) for d in store.runs]
        except (KeyError, TypeError, ValueError) as err:
            raise CorruptStoreError(f"{store.root / MANIFEST}: its configuration is incomplete or malformed "
                                    f"({type(err).__name__}: {err}); delete the folder and run the study again") from None
        slugs = [RunSpec("x", "x", s, 0, 1).scenario_slug for s in scenario_names]
        # exactly the configured runs, each verified against its spec: a stray or copied file in
        # runs/ is not read, a corrupt one raises CorruptStoreError naming it
        records = [r for r in (store.read_record(s.key, s.to_dict()) for s in specs) if r is not None]
        if store.kind == "compare" and cfg.get("against_reference"):
            records = read_baselines(root, cfg["against_reference"]["sha256"]) + records
        ok = [r for r in records if r.get("status") == "ok"]
        for r in ok:
            try:
                RunRecord.from_dict(r)  # every field of the schema is there (a clear error otherwise)
            except ValueError as err:
                raise CorruptStoreError(f"{store.run_path(r['key'])}: {err}; {store.recovery_hint(r['key'])}") from None
        failed = [r for r in records if r.get("status") != "ok"]
        return cls(Path(root), store.kind, cfg, ok, failed, slugs, labels, store)

    @property
    def flags(self) -> list[str]:
        """Values of the successful records outside their possible range (:func:`implausible`), one line each,
        ``"<key>: <why>"``: shown by the report and ``nurbs-env plot``, not corrected (a JSON record carries no
        checksum, so a hand-edited value reads back)."""
        return [f"{r['key']}: {why}" for r in self.records for why in implausible(r)]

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
        """The best path's arrays of ``record`` (:data:`ARRAY_SHAPES` checked).

        Raises:
            CorruptStoreError: the ``.npz`` does not read back, or an array has another shape or a dtype
                that is not real numbers (the array, the shape expected and the one found named).
        """
        key = record["key"]
        arrays = self.store.read_arrays(key, list(ARRAY_SHAPES))
        problem = shape_problem(arrays)
        if problem:
            raise CorruptStoreError(f"{self.store.run_path(key, '.npz')}: {problem}; {self.store.recovery_hint(key)}")
        return arrays


#: The arrays a run stores and the figures read, by name: their shapes, ``"n"`` the samples of the path, ``"G"`` the
#: points of the ``topp`` grid, other letters any length.
ARRAY_SHAPES: dict[str, tuple[str | int, ...]] = {
    "u": ("n",), "times": ("n",), "poses": ("n", 7), "joints": ("n", 6), "joint_velocities": ("n", 6),
    "joint_accelerations": ("n", 6), "torques": ("n", 6), "control_points": ("C", 7), "via_poses": ("K", 7),
    "obstacles": ("M", 5), "topp_times": ("G",), "topp_velocities": ("G", 6), "topp_accelerations": ("G", 6),
    "topp_torques": ("G", 6),
}


def shape_problem(arrays: dict[str, np.ndarray]) -> str | None:
    """Why ``arrays`` do not fit :data:`ARRAY_SHAPES` (one line), or None: a path array missing (every name but
    the ``topp_`` ones, where any array is stored), a dtype that is not real numbers, a shape of another rank or
    size, or one letter given two lengths (``u`` of 100 samples, ``poses`` of 99)."""
    missing = [n for n in ARRAY_SHAPES if arrays and not n.startswith("topp_") and n not in arrays]
    if missing:
        return f"arrays {', '.join(map(repr, missing))} are missing"
    sizes: dict[str, int] = {}
    for name, array in arrays.items():
        expected = ARRAY_SHAPES.get(name)
        if expected is None:
            continue
        if array.dtype.kind not in "fiu":
            return f"array {name!r} must hold real numbers; got dtype {array.dtype}"
        ok = array.ndim == len(expected)
        for dim, want in zip(array.shape, expected):
            ok = ok and (dim == want if isinstance(want, int) else sizes.setdefault(want, dim) == dim)
        if not ok:
            shape = "(" + ", ".join(f"{d if isinstance(d, int) else sizes.get(d, d)}" for d in expected) + ")"
            return f"array {name!r} must have shape {shape}; got {array.shape}"
    return None


def implausible(record: dict) -> list[str]:
    """Why the values of a successful run record cannot be (empty when none): a fitness outside (0, 1] or
    above the record's ``fitness_bound`` (the most any path of the scenario can reach), a negative or
    non-integer count (``evaluations``, ``iterations``, ``collisions``)."""
    out = []
    fitness, bound = record.get("best_fitness"), record.get("fitness_bound")
    real = lambda v: isinstance(v, (int, float)) and not isinstance(v, bool) and np.isfinite(v)  # noqa: E731
    if not real(fitness) or not 0.0 < fitness <= 1.0:
        out.append(f"best_fitness {fitness!r} is outside (0, 1]")
    elif real(bound) and fitness > bound * (1.0 + 1e-9):
        out.append(f"best_fitness {fitness!r} is above the scenario's fitness bound {bound!r}")
    for name in ("evaluations", "iterations", "collisions"):
        value = record.get(name)
        if isinstance(value, bool) or not isinstance(value, int) or value < 0:
            out.append(f"{name} {value!r} is not a count (an int >= 0)")
    return out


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


def read_baselines(root: str | os.PathLike, sha256: str) -> list[dict]:
    """The baseline records of the study in ``root``; ``CorruptStoreError`` when the file is missing or
    differs from the one the manifest names."""
    from .._untrusted import json_loads

    path = Path(root) / BASELINE_FILE
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as err:
        raise CorruptStoreError(f"{path}: the archived baselines cannot be read ({err}); run the comparison again "
                                "into a new folder") from None
    if hashlib.sha256(text.encode("utf-8")).hexdigest() != sha256:
        raise CorruptStoreError(f"{path}: the archived baselines differ from those the manifest names (edited?); "
                                "run the comparison again into a new folder")
    return json_loads(text, "the file")
