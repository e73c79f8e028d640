"""Export a study's raw runs in the IOHprofiler format, so IOHanalyzer can load them; and read it back.

The format is the one ``ioh.logger.Analyzer`` writes (IOHprofiler documentation, "data format";
the tests compare the layout with a folder the ``ioh`` package writes itself). Per optimiser and
scenario (a "function")::

    OUT/<optimizer>/IOHprofiler_f<id>_<scenario>.json                 meta data, one entry per run
    OUT/<optimizer>/data_f<id>_<scenario>/IOHprofiler_f<id>_DIM<D>.dat

The ``.dat`` file holds one block per run, each a header line ``evaluations raw_y`` followed by
one line ``<evaluations> <best-so-far cost>`` per improvement of the run's best cost (minimised),
at the history's resolution (one population per row). Function ids are the scenarios' 1-based
positions in the study, ``suite`` the study's suite name (else ``nurbs-env``). Every run has
``instance`` 1 (a scenario has one instance); its seed is kept beside IOHanalyzer's own keys as
``runs[i]["seed"]`` and listed in ``algorithm.info``.

``ioh`` has a writer (``ioh.logger.Analyzer``, attached to a problem it evaluates) but no reader;
the runs here are already evaluated, so this module writes the documented files itself and
:func:`read_ioh` parses them (and folders ``ioh`` wrote).
"""

from __future__ import annotations

import json
import os
import re
from pathlib import Path

import numpy as np

from .._untrusted import json_loads
from .store import atomic_write_text

VERSION = "0.4.2"  # the ioh version whose writer this follows
HEADER = "evaluations raw_y"


def _safe(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.+-]", "_", name)


def improvements(evaluations, best_cost) -> tuple[np.ndarray, np.ndarray]:
    """The rows of a history at which the best-so-far cost strictly improves (the first included)."""
    ev = np.asarray(evaluations, dtype=np.int64)
    y = np.asarray([float(v) for v in best_cost], dtype=np.float64)
    keep = np.ones(y.size, dtype=bool)
    keep[1:] = y[1:] < np.minimum.accumulate(y)[:-1]
    return ev[keep], y[keep]


def export_ioh(data, out: str | os.PathLike) -> list[Path]:
    """Write every successful run of a :class:`~nurbs_env.study.results.StudyData` under ``out``."""
    out = Path(out)
    written = []
    for fid, scenario in enumerate(data.scenarios, start=1):
        for label in data.labels:
            runs = data.runs(scenario, label)
            if not runs:
                continue
            folder = out / _safe(label)
            fname = f"IOHprofiler_f{fid}_{_safe(scenario)}"
            dims = sorted({len(r["best_weights"]) for r in runs})
            scenarios_meta = []
            for dim in dims:
                rel = f"data_f{fid}_{_safe(scenario)}/IOHprofiler_f{fid}_DIM{dim}.dat"
                blocks, meta_runs = [], []
                for r in (r for r in runs if len(r["best_weights"]) == dim):
                    ev, y = improvements(r["history"]["evaluations"], r["history"]["best_cost"])
                    blocks.append(HEADER + "\n" + "".join(f"{int(e)} {float(v)!r}\n" for e, v in zip(ev, y)))
                    meta_runs.append({"instance": 1, "evals": int(r["evaluations"]), "seed": int(r["spec"]["seed"]),
                                      "best": {"evals": int(ev[-1]), "y": float(y[-1]),
                                               "x": [float(v) for v in r["best_weights"]]}})
                path = folder / rel
                path.parent.mkdir(parents=True, exist_ok=True)
                atomic_write_text(path, "".join(blocks))
                written.append(path)
                scenarios_meta.append({"dimension": dim, "path": rel, "runs": meta_runs})
            suite = data.config.get("suite") or {}
            meta = {"version": VERSION, "suite": suite.get("name", "nurbs-env"),
                    "function_id": fid, "function_name": scenario, "maximization": False,
                    "algorithm": {"name": label, "info": f"nurbs-env {data.kind} study, objective version "
                                                         f"{data.config.get('objective_version')}, seeds "
                                                         f"{[r['spec']['seed'] for r in runs]}"},
                    "attributes": ["evaluations", "raw_y"], "scenarios": scenarios_meta}
            path = folder / f"{fname}.json"
            folder.mkdir(parents=True, exist_ok=True)
            atomic_write_text(path, json.dumps(meta, indent=1) + "\n")
            written.append(path)
    return written


def read_ioh(out: str | os.PathLike) -> dict[tuple[str, str], list[dict]]:
    """Parse an IOHprofiler folder (ours or ``ioh``'s): ``(algorithm, function) -> runs``, each run
    ``{"dimension", "evals", "best", "evaluations" (n,), "raw_y" (n,)}`` with the meta data's keys."""
    out = Path(out)
    result: dict[tuple[str, str], list[dict]] = {}
    for meta_path in sorted(out.rglob("IOHprofiler_f*.json")):
        meta = json_loads(meta_path.read_text(encoding="utf-8"), os.fspath(meta_path))
        runs = []
        for sc in meta["scenarios"]:
            blocks = _blocks((meta_path.parent / sc["path"]).read_text(encoding="utf-8"), meta["attributes"])
            if len(blocks) != len(sc["runs"]):
                raise ValueError(f"{sc['path']}: {len(blocks)} runs in the data, {len(sc['runs'])} in the meta data")
            for block, run in zip(blocks, sc["runs"]):
                runs.append({**run, "dimension": sc["dimension"], **block})
        result[(meta["algorithm"]["name"], meta["function_name"])] = runs
    return result


def _blocks(text: str, attributes) -> list[dict[str, np.ndarray]]:
    header = " ".join(attributes)
    blocks: list[list[list[float]]] = []
    for line in text.splitlines():
        if not line.strip():
            continue
        if line.strip() == header:
            blocks.append([])
        elif not blocks:
            raise ValueError(f"data before the first header line {header!r}: {line!r}")
        else:
            blocks[-1].append([float(v) for v in line.split()])
    out = []
    for rows in blocks:
        a = np.asarray(rows, dtype=np.float64).reshape(-1, len(attributes))
        out.append({name: a[:, j] for j, name in enumerate(attributes)})
    return out
