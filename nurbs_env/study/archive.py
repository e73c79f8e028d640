"""The reference archive: the baselines' runs on every member of a calibrated suite, as package data,
so that a new optimiser is ranked against them without running them again.

    nurbs-env archive small-v2                        # recompute it (compare.compute_archive: resumable)
    nurbs-env compare --suite small-v2 --optimizers my-opt --seeds 15 --budget 800 --against-reference

**What it holds** (``nurbs_env/study/data/archive.json.gz``, gzip-compressed JSON). For each run of
:data:`BASELINES` (random search, PSO-WC, BIPOP-CMA-ES and Nevergrad's TwoPointsDE) x :data:`BUDGETS`
(200 and 800 evaluations) x :data:`SEEDS` seeds (0-14) x every suite member, at population
:data:`POPSIZE`: what the tables, tests and figures of a suite comparison read from a run record, i.e.
the best weights (D,), the best fitness and cost, the cost terms, collisions, clearance, the feasibility
verdicts (``collision_free``, ``ik_success``), the via errors, evaluations, iterations, wall time, the
stop reasons, and the per-iteration best-so-far cost at its evaluation counts (``history.evaluations``,
``history.best_cost``, each (T,)); per member its bound, baseline cost and content hash; and the suite's
fingerprints, the objective version, the package version and the optimisers' options. The population
statistics of a run (mean and median cost per iteration) and its best path's arrays are not kept:
archived runs show NaN there in ``history.csv``. Everything but the wall times is a pure function of the
seeds, so recomputing the archive under the same objective reproduces it.

**How it is used.** ``compare(..., against_reference=True)`` (``--against-reference``) runs only the
optimisers named and writes the archived baselines' runs of the same suite, budget, population and seeds
into the study folder (``baselines/runs.json``, its SHA-256 in the manifest), as the very records a full
study of baselines + new optimisers would hold, so every table, test and figure is that of the full
study. It refuses, in one line, an archive of another objective version (:func:`load_archive`), another
suite content, a budget or population not archived, seeds beyond the archived ones, scenario overrides,
and a new optimiser that is one of the baselines.
"""

from __future__ import annotations

import gzip
import json
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["ARCHIVE_FILE", "BASELINES", "BUDGETS", "FORMAT", "POPSIZE", "SEEDS", "baseline_records", "check_against",
           "load_archive", "pack", "write_archive"]

ARCHIVE_FILE = Path(__file__).parent / "data" / "archive.json.gz"
FORMAT = 1
BASELINES = ("random", "pso-wc", "cma-bipop", "ng:TwoPointsDE")
BUDGETS = (200, 800)
SEEDS = 15
POPSIZE = 20

#: Record fields kept per archived run (the rest of a record is rebuilt: spec, key, history, per-member values).
RUN_FIELDS = ("best_weights", "best_fitness", "best_cost", "optimizer_best_cost", "terms", "collisions", "clearance",
              "collision_free", "ik_success", "via_position_error", "via_orientation_error", "evaluations",
              "iterations", "wall_time", "total_time", "can_switch", "switch_iteration", "stop")
SCENARIO_FIELDS = ("fitness_bound", "baseline_cost")


def _recompute(what: str) -> str:
    return f"{what}; recompute it with `nurbs-env archive SUITE`"


# -- building ------------------------------------------------------------------------------------
def pack(study_dirs: Sequence[str | os.PathLike], optimizers: Sequence[str] | None = None) -> dict[str, Any]:
    """The archive of finished suite comparisons (one per budget; the same suite, optimisers, seeds,
    population and options, no scenario overrides, every run successful) as a JSON-able dict, with the
    runs of ``optimizers`` (default all of them)."""
    from nurbs_env.objective_version import OBJECTIVE_VERSION

    from .results import StudyData
    from .store import to_jsonable

    if not study_dirs:
        raise ValueError("study_dirs must name at least one finished suite comparison; got none")
    head: dict[str, Any] | None = None
    runs, scenarios, budgets = [], {}, []
    for root in study_dirs:
        data = StudyData.load(root)
        cfg = data.config
        if data.kind != "compare" or not cfg.get("suite") or cfg.get("against_reference"):
            raise ValueError(f"{os.fspath(root)!r} is not a full suite comparison")
        if cfg.get("scenario_overrides"):
            raise ValueError(f"{os.fspath(root)!r} ran with scenario overrides {cfg['scenario_overrides']}")
        if cfg.get("objective_version") != OBJECTIVE_VERSION:
            raise ValueError(f"{os.fspath(root)!r} holds objective version {cfg.get('objective_version')!r}; this "
                             f"nurbs-env computes {OBJECTIVE_VERSION}")
        if data.failed or len(data.records) != len(data.store.runs):
            raise ValueError(f"{os.fspath(root)!r} is not complete: {len(data.records)} of {len(data.store.runs)} "
                             f"runs succeeded; finish it (rerun its command, --retry-failed)")
        names = list(cfg["optimizers"]) if optimizers is None else list(optimizers)
        if not set(names) <= set(cfg["optimizers"]) or not names:
            raise ValueError(f"optimizers must be some of the study's {cfg['optimizers']}; got {optimizers!r}")
        this = {"suite": {k: cfg["suite"][k] for k in ("name", "scenarios", "fingerprints")},
                "optimizers": names, "options": {n: cfg["options"][n] for n in names}, "popsize": cfg["popsize"],
                "seeds": list(range(cfg["seed"], cfg["seed"] + cfg["seeds"]))}
        if head is None:
            head = this
        elif this != head:
            raise ValueError(f"{os.fspath(root)!r} differs from {os.fspath(study_dirs[0])!r} in suite, optimisers, "
                             "options, population or seeds")
        if cfg["budget"] in budgets:
            raise ValueError(f"two studies of budget {cfg['budget']}")
        budgets.append(cfg["budget"])
        hashes = cfg["scenario_hashes"]
        for r in data.records:
            if r["spec"]["label"] not in names:
                continue
            name = Path(r["spec"]["scenario"]).stem
            entry = {k: r[k] for k in SCENARIO_FIELDS} | {"scenario_hash": hashes[r["spec"]["scenario"]]}
            if scenarios.setdefault(name, entry) != entry:
                raise ValueError(f"the runs of {name!r} disagree on {sorted(entry)}")
            runs.append({"scenario": name, "optimizer": r["spec"]["label"], "seed": r["spec"]["seed"],
                         "budget": r["spec"]["budget"], **{k: r[k] for k in RUN_FIELDS},
                         "history": {"evaluations": r["history"]["evaluations"],
                                     "best_cost": r["history"]["best_cost"]}})
    import nurbs_env

    runs.sort(key=lambda r: (r["budget"], head["suite"]["scenarios"].index(r["scenario"]),
                             head["optimizers"].index(r["optimizer"]), r["seed"]))
    return to_jsonable({"format": FORMAT, "objective_version": OBJECTIVE_VERSION,
                        "package_version": nurbs_env.__version__, **head, "budgets": sorted(budgets),
                        "scenarios": scenarios, "runs": runs})


def write_archive(archive: Mapping[str, Any], path: str | os.PathLike = ARCHIVE_FILE) -> Path:
    """Write ``archive`` as gzip-compressed JSON (no time stamp in the gzip header: the same archive,
    the same bytes), atomically."""
    from .store import atomic_write_bytes

    text = json.dumps(archive, sort_keys=True, separators=(",", ":")) + "\n"
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(path, gzip.compress(text.encode("utf-8"), compresslevel=9, mtime=0))
    return path


def load_archive(path: str | os.PathLike = ARCHIVE_FILE) -> dict[str, Any]:
    """The archive in ``path``; ``ValueError`` in one line when it is missing, not an archive of this
    format, or of another objective version."""
    from nurbs_env.objective_version import check_objective_version

    from .._untrusted import json_loads

    path = Path(path)
    if not path.is_file():
        raise ValueError(_recompute(f"no reference archive at {path}"))
    try:
        data = json_loads(gzip.decompress(path.read_bytes()).decode("utf-8"), "the archive")
    except (OSError, EOFError, UnicodeDecodeError, ValueError) as err:
        raise ValueError(_recompute(f"{path} is not a reference archive ({err})".replace("\n", " "))) from None
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise ValueError(_recompute(f"{path} is not a reference archive of format {FORMAT}"))
    try:
        check_objective_version(data.get("objective_version"), f"the reference archive in {path}")
    except ValueError as err:
        raise ValueError(_recompute(str(err))) from None
    return data


# -- ranking against it ----------------------------------------------------------------------------
def check_against(archive: Mapping[str, Any], config: Mapping[str, Any], members: Sequence) -> None:
    """``ValueError`` (one line) unless a comparison of ``config`` can use ``archive``: the same suite
    (names and fingerprints of ``members``), an archived budget and population, archived seeds, no
    scenario overrides, new optimisers only."""
    from nurbs_env.scenarios import suite as S

    name = config["suite"]["name"]
    if archive["suite"]["name"] != name:
        raise ValueError(f"the reference archive holds suite {archive['suite']['name']!r}, not {name!r}")
    if archive["suite"]["fingerprints"] != S.fingerprints(list(members)):
        raise ValueError(f"the members of suite {name!r} differ from the archived ones (another generator?); "
                         "recompute the archive with `nurbs-env archive SUITE`")
    if config["budget"] not in archive["budgets"]:
        raise ValueError(f"budget must be an archived budget, one of {archive['budgets']}, with --against-reference; "
                         f"got {config['budget']!r}")
    if config["popsize"] != archive["popsize"]:
        raise ValueError(f"popsize must be the archived {archive['popsize']} with --against-reference; "
                         f"got {config['popsize']!r}")
    seeds = range(config["seed"], config["seed"] + config["seeds"])
    if not set(seeds) <= set(archive["seeds"]):
        raise ValueError(f"seeds must lie within the archived seeds {archive['seeds'][0]}-{archive['seeds'][-1]} with "
                         f"--against-reference; got seeds {seeds.start}-{seeds.stop - 1}")
    if config.get("scenario_overrides"):
        raise ValueError(f"scenario overrides (--set) cannot be used with --against-reference (the archive ran "
                         f"without); got {config['scenario_overrides']}")
    both = sorted(set(config["optimizers"]) & set(archive["optimizers"]))
    if both:
        raise ValueError(f"optimizers {both} are archived baselines; name only new optimisers with "
                         f"--against-reference (the baselines {archive['optimizers']} are added)")


def baseline_records(archive: Mapping[str, Any], specs: Sequence) -> list[dict]:
    """The archived runs of ``specs`` (the :class:`~nurbs_env.study.runs.RunSpec` of every run a full
    comparison of the baselines would hold: label, member, seed, budget) as that study's run records
    (spec, key and history rebuilt; population statistics NaN); specs without an archived run are left out."""
    import dataclasses

    from nurbs_env.objective_version import OBJECTIVE_VERSION

    runs = {(r["scenario"], r["optimizer"], r["seed"], r["budget"]): r for r in archive["runs"]}
    out = []
    for spec in specs:
        run = runs.get((Path(spec.scenario).stem, spec.label, spec.seed, spec.budget))
        if run is None:
            continue
        member = archive["scenarios"][run["scenario"]]
        spec = dataclasses.replace(spec, scenario_hash=member["scenario_hash"])
        ev = [int(v) for v in run["history"]["evaluations"]]
        best = np.asarray([float(v) for v in run["history"]["best_cost"]], dtype=np.float64)  # (T,)
        nan = [float("nan")] * len(ev)
        out.append({"key": spec.key, "status": "ok", "spec": spec.to_dict(),
                    **{k: run[k] for k in RUN_FIELDS}, **{k: member[k] for k in SCENARIO_FIELDS},
                    "objective_version": OBJECTIVE_VERSION, "time_laws": None, "archived": True,
                    "history": {"iteration": list(range(1, len(ev) + 1)), "evaluations": ev,
                                "best_cost": best.tolist(), "best_fitness": (1.0 / (1.0 + best)).tolist(),
                                "mean_cost": nan, "median_cost": nan, "mean_fitness": nan, "median_fitness": nan,
                                "wall_time": nan}})
    return out
