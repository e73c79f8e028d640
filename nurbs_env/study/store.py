"""The on-disk store of a study: one manifest, one file per finished run, nothing lost.

Layout of a study folder::

    DIR/study.json              manifest: study kind + its configuration (refuses a different one)
    DIR/runs/<key>.json         one record per finished run (the completion marker)
    DIR/runs/<key>.npz          the arrays of that run's best path (optional, written first)

Every file is written atomically (a temporary file in the same folder, flushed, fsynced, then
``os.replace``), so a crash or Ctrl-C leaves either the old state or the complete new file, never a
half-written one. A run counts as done when its JSON record exists; rerunning a study skips it.
"""

from __future__ import annotations

import io
import json
import math
import os
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

MANIFEST = "study.json"
RUNS = "runs"
FORMAT_VERSION = 1


class ConfigMismatchError(ValueError):
    """An existing study folder holds a study with another configuration."""


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (tmp file in the same folder + fsync + rename)."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{time.monotonic_ns()}.tmp")
    try:
        with open(tmp, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    atomic_write_bytes(path, text.encode("utf-8"))


def to_jsonable(obj: Any) -> Any:
    """Convert numpy / torch scalars and arrays, tuples and paths to plain JSON types.

    Non-finite floats become the strings ``"inf"``, ``"-inf"`` and ``"nan"`` so the files stay
    strict JSON; :func:`from_jsonable_float` reads them back.
    """
    if isinstance(obj, Mapping):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if hasattr(obj, "detach") and hasattr(obj, "cpu"):  # a torch tensor, without importing torch
        obj = obj.detach().cpu().numpy()
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, (np.bool_, bool)):
        return bool(obj)
    if isinstance(obj, (np.integer, int)):
        return int(obj)
    if isinstance(obj, (np.floating, float)):
        value = float(obj)
        if math.isfinite(value):
            return value
        return "nan" if math.isnan(value) else ("inf" if value > 0 else "-inf")
    if isinstance(obj, os.PathLike):
        return os.fspath(obj)
    if obj is None or isinstance(obj, str):
        return obj
    raise TypeError(f"cannot store a value of type {type(obj).__name__} in a study record: {obj!r}")


def from_jsonable_float(value: Any) -> float:
    """Read back a float written by :func:`to_jsonable` (``"inf"``/``"nan"`` strings included)."""
    return float(value)


def _flatten(config: Any, prefix: str = "") -> dict[str, Any]:
    """Nested mappings (and lists of mappings) -> {dotted key: leaf value}."""
    if isinstance(config, Mapping):
        items = list(config.items())
    elif isinstance(config, list) and any(isinstance(v, Mapping) for v in config):
        items = list(enumerate(config))
    else:
        return {prefix[:-1]: config}
    flat: dict[str, Any] = {}
    for key, value in items:
        name = f"{prefix}{key}"
        if isinstance(value, (Mapping, list)) and value and (
                isinstance(value, Mapping) or any(isinstance(v, Mapping) for v in value)):
            flat.update(_flatten(value, name + "."))
        else:
            flat[name] = value
    return flat


def config_differences(old: Mapping, new: Mapping) -> list[str]:
    """Dotted keys whose values differ between two (nested) configurations, sorted."""
    a, b = _flatten(to_jsonable(old)), _flatten(to_jsonable(new))
    return sorted(k for k in set(a) | set(b) if a.get(k, "<absent>") != b.get(k, "<absent>"))


class StudyStore:
    """A study folder: its manifest and its run records (see the module docstring for the layout).

    Use :meth:`create_or_open` to start or resume a study (it refuses a folder that holds another
    configuration) and :meth:`load` to read an existing one (``nurbs-env plot``).
    """

    def __init__(self, root: str | os.PathLike, manifest: dict):
        self.root = Path(root)
        self.manifest = manifest

    # -- opening -------------------------------------------------------------------------------
    @classmethod
    def create_or_open(cls, root: str | os.PathLike, kind: str, config: Mapping) -> StudyStore:
        """Open the study in ``root``, creating it if needed.

        Args:
            root: the study folder; created when missing. An existing, non-empty folder that is not
                a study is refused rather than written into.
            kind: the study kind (``"reproduce"``, ``"compare"``).
            config: the configuration that determines every run (JSON-able).

        Raises:
            ConfigMismatchError: the folder holds a study of another kind or configuration; the
                message names every differing key with both values.
        """
        root = Path(root)
        config = to_jsonable(config)
        manifest_path = root / MANIFEST
        if manifest_path.exists():
            store = cls.load(root)
            old_cfg = store.manifest.get("config", {})
            lines = []
            diffs = config_differences(old_cfg, config)
            if store.manifest.get("kind") != kind:
                diffs.insert(0, "kind")
                lines.append(f"  kind: existing {store.manifest.get('kind')!r}, requested {kind!r}")
            if diffs:
                fa, fb = _flatten(to_jsonable(old_cfg)), _flatten(config)
                lines += [f"  {k}: existing {fa.get(k, '<absent>')!r}, requested {fb.get(k, '<absent>')!r}"
                          for k in diffs if k != "kind"]
                raise ConfigMismatchError(
                    f"output folder {os.fspath(root)!r} already holds a study with a different "
                    f"configuration (differing keys: {', '.join(diffs)}):\n" + "\n".join(lines)
                    + "\nchoose another output folder, or delete this one to start over")
            return store
        if root.exists() and any(p for p in root.iterdir() if not p.name.startswith(".")):
            raise ConfigMismatchError(
                f"output folder {os.fspath(root)!r} exists, is not empty and holds no study "
                f"({MANIFEST} missing); choose an empty or new folder")
        (root / RUNS).mkdir(parents=True, exist_ok=True)
        manifest = {"format": FORMAT_VERSION, "kind": kind, "config": config,
                    "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "versions": _versions()}
        atomic_write_text(manifest_path, json.dumps(manifest, indent=2, sort_keys=True) + "\n")
        return cls(root, manifest)

    @classmethod
    def load(cls, root: str | os.PathLike) -> StudyStore:
        """Open an existing study folder for reading; ``ValueError`` when it holds no study."""
        root = Path(root)
        manifest_path = root / MANIFEST
        if not manifest_path.is_file():
            raise ValueError(f"{os.fspath(root)!r} is not a study folder: {MANIFEST} is missing")
        manifest = json.loads(manifest_path.read_text(encoding="utf-8"))
        (root / RUNS).mkdir(exist_ok=True)
        return cls(root, manifest)

    # -- properties ----------------------------------------------------------------------------
    @property
    def kind(self) -> str:
        return self.manifest["kind"]

    @property
    def config(self) -> dict:
        return self.manifest["config"]

    def run_path(self, key: str, suffix: str = ".json") -> Path:
        if not key or "/" in key or "\\" in key or key.startswith("."):
            raise ValueError(f"run key must be a plain file name; got {key!r}")
        return self.root / RUNS / f"{key}{suffix}"

    # -- runs ----------------------------------------------------------------------------------
    def has(self, key: str) -> bool:
        """Whether a record (finished or failed) of run ``key`` exists."""
        return self.run_path(key).is_file()

    def status(self, key: str) -> str | None:
        """``"ok"``, ``"failed"`` or ``None`` when the run has no record."""
        record = self.read_record(key)
        return None if record is None else record.get("status")

    def write_run(self, record: Mapping, arrays: Mapping[str, np.ndarray] | None = None) -> None:
        """Store one run atomically: the arrays (``.npz``) first, the JSON record last.

        Args:
            record: a JSON-able mapping with at least ``key`` and ``status``.
            arrays: optional named arrays (e.g. the best path's ``times (n,)``, ``torques (n, 6)``).
        """
        key = record["key"]
        if arrays:
            buffer = io.BytesIO()
            np.savez_compressed(buffer, **{k: np.asarray(v) for k, v in arrays.items()})
            atomic_write_bytes(self.run_path(key, ".npz"), buffer.getvalue())
        text = json.dumps(to_jsonable(record), indent=1, sort_keys=True, allow_nan=False)
        atomic_write_text(self.run_path(key), text + "\n")

    def read_record(self, key: str) -> dict | None:
        path = self.run_path(key)
        if not path.is_file():
            return None
        return json.loads(path.read_text(encoding="utf-8"))

    def read_arrays(self, key: str) -> dict[str, np.ndarray]:
        """The arrays stored with run ``key`` (empty when none were stored)."""
        path = self.run_path(key, ".npz")
        if not path.is_file():
            return {}
        with np.load(path) as data:
            return {k: data[k] for k in data.files}

    def records(self) -> list[dict]:
        """Every stored run record, sorted by key."""
        out = []
        for path in sorted((self.root / RUNS).glob("*.json")):
            if path.name.startswith("."):
                continue
            out.append(json.loads(path.read_text(encoding="utf-8")))
        return out


def _versions() -> dict[str, str]:
    import platform

    versions = {"python": platform.python_version(), "numpy": np.__version__}
    try:
        import nurbs_env

        versions["nurbs_env"] = nurbs_env.__version__
    except Exception:  # pragma: no cover - the package is importable wherever this runs
        pass
    try:
        import torch

        versions["torch"] = torch.__version__
    except Exception:  # pragma: no cover
        pass
    return versions
