"""Whether a study folder's configuration still describes its runs (``nurbs-env plot`` checks it first).

The manifest (``study.json``) holds the configuration and the list of runs made from it. A configuration edited
by hand afterwards (a budget changed) no longer gives that list, and the tables built from it would contradict
the records. :func:`check_configuration` rebuilds the run list from the configuration, as ``compare`` and
``reproduce`` build it, and refuses a manifest whose stored list differs, naming the values to restore
(:meth:`StudyStore.check_runs`). ``compare`` and ``reproduce`` make the same check when they open the folder.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Mapping

from .compare import compare_specs
from .reproduce import reproduce_specs
from .store import StudyStore


def configured_runs(store: StudyStore) -> list[dict] | None:
    """The run specs (``RunSpec.to_dict()``) that ``store``'s configuration gives, stamped with its scenario
    hashes as the study stamped them; None where they cannot be built (the manifest's own checks then speak)."""
    cfg = store.config
    try:
        specs = compare_specs(cfg, store.root) if store.kind == "compare" else reproduce_specs(cfg)
        hashes = cfg.get("scenario_hashes")
        if isinstance(hashes, Mapping):
            specs = [dataclasses.replace(s, scenario_hash=hashes.get(s.scenario)) for s in specs]
        return [s.to_dict() for s in specs]
    except (KeyError, TypeError, ValueError, AttributeError):
        return None


def check_configuration(root: str | os.PathLike) -> None:
    """Raise ``ConfigMismatchError`` (one line: the values the runs were made with) when the configuration of
    the study in ``root`` was edited after its runs were made; ``StudyError`` when ``root`` holds no study."""
    store = StudyStore.load(root)
    runs = configured_runs(store)
    if runs is not None:
        store.check_runs(runs)
