"""The on-disk store of a study: one manifest, one file pair per finished run, nothing lost or faked.

Layout of a study folder::

    DIR/study.json              manifest: study kind, its configuration (refuses a different one) and
                                the list of its runs; written first, before anything else in DIR
    DIR/runs/<key>.npz          the arrays of that run's best path (written first)
    DIR/runs/<key>.json         one record per finished run, holding the SHA-256 of its .npz
    DIR/.study.lock             exclusive lock while the manifest is created or compared
    DIR/runs/.<key>.lock        held by the process executing run <key>

Every file is written atomically (a temporary file in the same folder, flushed, fsynced, then
``os.replace``), so a crash or Ctrl-C leaves either the old state or the complete new file, never a
half-written one; only a missing path or a regular file is replaced (a link, a device or a FIFO in the
way is refused: :class:`~nurbs_env._safe_files.UnsafeOutputError`), and a sub-folder of the study folder
that is a symbolic link out of it (``runs/``, ``figures/``, ...) is refused when the study is opened.
A run counts as done only when it *verifies*: its JSON parses, names this key and
the very spec the study configures, and (for a successful run) its ``.npz`` exists with the checksum
the record holds. Anything else is not done: a resumed study runs it again, a reader
(:meth:`StudyStore.read_record`, :meth:`StudyStore.read_arrays`) raises :class:`CorruptStoreError`
naming the file and how to recover.

Concurrency: several processes may run one study folder at once. Each run is claimed by an
exclusive lock (``filelock``, an ``fcntl`` lock on POSIX) before it executes, so a run is executed by
one process only; the others skip it while it is claimed and, once they have nothing else to do,
wait for its lock and run it themselves only if the claimant died without storing it.
"""

from __future__ import annotations

import hashlib
import io
import json
import math
import os
import time
import zipfile
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .._safe_files import UnsafeOutputError, atomic_write_bytes  # noqa: F401 - re-exported for the study modules
from .._untrusted import json_loads

MANIFEST = "study.json"
RUNS = "runs"
LOCK = ".study.lock"
FORMAT_VERSION = 2  # 2: records hold arrays_sha256
MAX_ARRAY_BYTES = 1 << 30
"""Most bytes of a run's arrays, decompressed, that :meth:`StudyStore.read_arrays` reads: 1 GiB. A run stores its
best path (33 float64 per sample, 26 MB at the 100,000 samples of :data:`nurbs_env.scenarios.scenario.MAX_SAMPLES`),
its ``topp`` trajectory (19 per grid point) and a few per optimiser iteration; a small ``.npz`` that claims more
is a compression bomb, refused before anything is decompressed."""


class StudyError(ValueError):
    """A study that cannot go on for a reason the user can fix (the CLI prints it as one line)."""


class ConfigMismatchError(StudyError):
    """An existing study folder holds a study with another configuration."""


class InvalidStudyError(StudyError):
    """A study configuration refused before any run starts (a scenario, an override, an optimiser...)."""


class CorruptStoreError(StudyError):
    """A file of a study folder that does not read back or does not verify; the message names it."""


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
    def create_or_open(cls, root: str | os.PathLike, kind: str, config: Mapping,
                       runs: list[Mapping] | None = None) -> StudyStore:
        """Open the study in ``root``, creating it if needed (under the folder's lock).

        Args:
            root: the study folder; created when missing. An existing, non-empty folder that is not
                a study is refused rather than written into.
            kind: the study kind (``"reproduce"``, ``"compare"``).
            config: the configuration that determines every run (JSON-able).
            runs: the spec of every run (``RunSpec.to_dict()``), stored with a new study: the runs
                its tables read (:attr:`runs`); they follow from ``config``, so it is not compared.

        Raises:
            ConfigMismatchError: the folder holds a study of another kind or configuration; the
                message names every differing key with both values.
            CorruptStoreError: the manifest does not read back.
            StudyError: an entry of the folder (``runs/``, ``figures/``, ...) is a symbolic link out of it.
            OSError: ``root`` cannot be created (a file in the way, no permission).
        """
        root = Path(root)
        config = to_jsonable(config)
        manifest_path = root / MANIFEST
        root.mkdir(parents=True, exist_ok=True)
        _check_links(root)
        with _lock(root / LOCK):
            if manifest_path.exists():
                store = cls.load(root)
                store._check_same(kind, config, runs)
                return store
            # a suite study writes its inputs (scenarios/, baselines/) before its manifest, which hashes them
            if any(p for p in root.iterdir() if not p.name.startswith(".") and p.name not in ("scenarios", "baselines")):
                raise ConfigMismatchError(
                    f"output folder {os.fspath(root)!r} exists, is not empty and holds no study "
                    f"({MANIFEST} missing); choose an empty or new folder")
            manifest = {"format": FORMAT_VERSION, "kind": kind, "config": config, "runs": to_jsonable(runs),
                        "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "versions": _versions()}
            atomic_write_text(manifest_path, json.dumps(manifest, indent=2, sort_keys=True) + "\n")
            (root / RUNS).mkdir(exist_ok=True)
            return cls(root, manifest)

    def _check_same(self, kind: str, config: Mapping, runs: list[Mapping] | None = None) -> None:
        old_cfg = self.manifest.get("config", {})
        if "objective_version" in config and old_cfg.get("objective_version") != config["objective_version"]:
            found = old_cfg.get("objective_version")
            held = f"objective version {found!r}" if found is not None else "an unversioned objective"
            raise ConfigMismatchError(
                f"output folder {os.fspath(self.root)!r} holds a study of {held}; this nurbs-env computes objective "
                f"version {config['objective_version']!r}, and results of two objectives are not comparable: "
                "choose another output folder")
        lines = []
        diffs = config_differences(old_cfg, config)
        if self.manifest.get("kind") != kind:
            diffs.insert(0, "kind")
            lines.append(f"  kind: existing {self.manifest.get('kind')!r}, requested {kind!r}")
        if self.manifest.get("format") != FORMAT_VERSION:
            diffs.insert(0, "format")
            lines.append(f"  format: existing {self.manifest.get('format')!r}, requested {FORMAT_VERSION!r}")
        stored = self.manifest.get("runs")
        same_runs = runs is not None and isinstance(stored, list) and to_jsonable(runs) == stored
        if diffs and same_runs and not {"kind", "format"} & set(diffs) and not any(
                k.startswith("package_version") for k in diffs):
            # this command asks for exactly the runs the study holds: the manifest's configuration was edited
            fa, fb = _flatten(to_jsonable(old_cfg)), _flatten(config)
            now = ", ".join(f"{k} {fa.get(k, '<absent>')!r}" for k in diffs)
            back = ", ".join(f'"{k}": {json.dumps(fb.get(k))}' for k in diffs if k in fb)
            raise ConfigMismatchError(
                f"{self.root / MANIFEST}: its configuration was edited after the study started (it now gives "
                f"{now}; its runs were made as this command asks); restore {back} in its \"config\" and rerun, "
                "or start the edited study in another folder")
        if not diffs and runs is not None:
            self.check_runs(runs)
        if diffs:
            fa, fb = _flatten(to_jsonable(old_cfg)), _flatten(config)
            lines += [f"  {k}: existing {fa.get(k, '<absent>')!r}, requested {fb.get(k, '<absent>')!r}"
                      for k in diffs if k not in ("kind", "format")]
            hint = ""
            if any(k.startswith("scenario_hashes") for k in diffs):
                hint = "\na scenario's content changed since the study started (a TOML file edited?)"
            if any(k.startswith("package_version") for k in diffs):
                hint += "\nthe study was started by another nurbs-env version"

            raise ConfigMismatchError(
                f"output folder {os.fspath(self.root)!r} already holds a study with a different "
                f"configuration (differing keys: {', '.join(diffs)}):\n" + "\n".join(lines) + hint
                + "\nchoose another output folder, or delete this one to start over")

    def check_runs(self, runs: list[Mapping]) -> None:
        """Refuse (``ConfigMismatchError``, one line with the fix) a manifest whose run list is not the one its
        configuration gives (``runs``, the specs built from :attr:`config`): its configuration was edited after
        the study started (a budget changed by hand), so its records, made with the old values, no longer
        match it. A manifest without a run list is left alone."""
        stored = self.runs
        if not isinstance(stored, list) or to_jsonable(runs) == stored:
            return
        mine = {_spec_key(d): d for d in stored if isinstance(d, Mapping)}
        given = {_spec_key(d): d for d in to_jsonable(runs)}
        common = [k for k in given if k in mine]
        changed = {}
        for k in common:
            a, b = _flatten(mine[k]), _flatten(given[k])
            for name in sorted(set(a) | set(b)):
                if a.get(name, "<absent>") != b.get(name, "<absent>"):
                    changed.setdefault(name, (a.get(name, "<absent>"), b.get(name, "<absent>")))
        if changed:
            what = ", ".join(f"{n} {old!r} (the configuration now gives {new!r})" for n, (old, new) in changed.items())
            back = ", ".join(f"{n} {old!r}" for n, (old, new) in changed.items())
        else:
            what = f"{len(stored)} runs (the configuration now gives {len(given)})"
            back = "the values it was started with"
        raise ConfigMismatchError(
            f"{self.root / MANIFEST}: its configuration was edited after the study started: its runs were made "
            f"with {what}; restore {back} in its \"config\" (and rerun the study's own command), or start the "
            "edited study in another folder")

    @classmethod
    def load(cls, root: str | os.PathLike) -> StudyStore:
        """Open an existing study folder for reading.

        Raises:
            StudyError: ``root`` holds no study, or an entry of it is a symbolic link out of it.
            CorruptStoreError: its manifest does not read back (the file named).
        """
        root = Path(root)
        manifest_path = root / MANIFEST
        if not manifest_path.is_file():
            raise StudyError(f"{os.fspath(root)!r} is not a study folder: {MANIFEST} is missing")
        _check_links(root)
        recover = "the study's configuration is lost: delete the folder and run the study again"
        try:
            manifest = json_loads(manifest_path.read_text(encoding="utf-8"), "the file")
        except (UnicodeDecodeError, ValueError) as err:
            raise CorruptStoreError(f"{manifest_path}: not a valid study manifest ({err}); {recover}") from None
        if not (isinstance(manifest, dict) and isinstance(manifest.get("kind"), str)
                and isinstance(manifest.get("config"), dict)):
            raise CorruptStoreError(f"{manifest_path}: not a study manifest (an object with 'kind' and 'config' "
                                    f"expected; got {_short(manifest)}); {recover}")
        return cls(root, manifest)

    # -- properties ----------------------------------------------------------------------------
    @property
    def kind(self) -> str:
        return self.manifest["kind"]

    @property
    def config(self) -> dict:
        return self.manifest["config"]

    @property
    def runs(self) -> list[dict] | None:
        """The spec of every run of the study (None when it was created without the list)."""
        return self.manifest.get("runs")

    def run_path(self, key: str, suffix: str = ".json") -> Path:
        if not key or "/" in key or "\\" in key or key.startswith("."):
            raise ValueError(f"run key must be a plain file name; got {key!r}")
        return self.root / RUNS / f"{key}{suffix}"

    # -- runs ----------------------------------------------------------------------------------
    def has(self, key: str) -> bool:
        """Whether a record file (finished, failed or corrupt) of run ``key`` exists."""
        return self.run_path(key).is_file()

    def status(self, key: str, spec: Mapping | None = None) -> str | None:
        """``"ok"`` or ``"failed"`` for a run that verifies (see :meth:`verify`), else ``None``."""
        return self.verify(key, spec)[0]

    def verify(self, key: str, spec: Mapping | None = None) -> tuple[str | None, str | None]:
        """``(status, problem)`` of run ``key``: ``("ok" | "failed", None)`` when its files verify,
        ``(None, None)`` when it has no record, ``(None, why)`` when its files do not verify.

        Args:
            key: the run's key.
            spec: the spec the study configures for ``key`` (``RunSpec.to_dict()``); when given, the
                record must hold exactly it.
        """
        path = self.run_path(key)
        if not path.is_file():
            return None, None
        try:
            record = json_loads(path.read_text(encoding="utf-8"), "the file")
        except (OSError, UnicodeDecodeError, ValueError) as err:
            return None, f"{path} does not read back ({err})"
        if not isinstance(record, dict) or record.get("key") != key or record.get("status") not in ("ok", "failed"):
            return None, f"{path} is not the record of run {key!r} (no 'key' {key!r} with a status)"
        if spec is not None and record.get("spec") != to_jsonable(spec):
            return None, f"{path} holds another spec than the study configures for {key!r}"
        if record["status"] == "ok":
            if "arrays_sha256" not in record:
                return None, f"{path} has no arrays checksum (not written by StudyStore.write_run)"
            problem = self._check_arrays(key, record["arrays_sha256"])
            if problem:
                return None, problem
        return record["status"], None

    def _check_arrays(self, key: str, digest: str | None) -> str | None:
        npz = self.run_path(key, ".npz")
        if digest is None:
            return None
        if not npz.is_file():
            return f"{npz} is missing"
        if _sha256(npz.read_bytes()) != digest:
            return f"{npz} does not match the checksum in its record (truncated or replaced)"
        return None

    def write_run(self, record: Mapping, arrays: Mapping[str, np.ndarray] | None = None) -> None:
        """Store one run atomically: the arrays (``.npz``) first, the JSON record (with the arrays'
        SHA-256 as ``arrays_sha256``, None without arrays) last.

        Args:
            record: a JSON-able mapping with at least ``key`` and ``status``.
            arrays: optional named arrays (e.g. the best path's ``times (n,)``, ``torques (n, 6)``).
        """
        key = record["key"]
        digest = None
        if arrays:
            buffer = io.BytesIO()
            np.savez_compressed(buffer, **{k: np.asarray(v) for k, v in arrays.items()})
            data = buffer.getvalue()
            digest = _sha256(data)
            atomic_write_bytes(self.run_path(key, ".npz"), data)
        text = json.dumps(to_jsonable({**record, "arrays_sha256": digest}), indent=1, sort_keys=True,
                          allow_nan=False)
        atomic_write_text(self.run_path(key), text + "\n")

    def recovery_hint(self, key: str) -> str:
        """How to recover from a run ``key`` whose files do not verify (for error messages)."""
        return (f"rerun the study's command to run it again (with --retry-failed if it is stored as failed), "
                f"or delete {self.run_path(key)} and {self.run_path(key, '.npz').name}")

    def read_record(self, key: str, spec: Mapping | None = None) -> dict | None:
        """The record of run ``key``, None when it has none.

        Raises:
            CorruptStoreError: the record (or, for a successful run, its arrays) does not verify.
        """
        status, problem = self.verify(key, spec)
        if problem:
            raise CorruptStoreError(f"{problem}; {self.recovery_hint(key)}")
        if status is None:
            return None
        return json.loads(self.run_path(key).read_text(encoding="utf-8"))

    def read_arrays(self, key: str, names: Sequence[str] | None = None) -> dict[str, np.ndarray]:
        """The arrays stored with run ``key`` (empty when none were stored): those of ``names`` that it holds, or
        all of them when None. Nothing is decompressed beyond :data:`MAX_ARRAY_BYTES` (the sizes the file states
        are checked first, and no member is read past its stated size); no pickled object is loaded.

        Raises:
            CorruptStoreError: the ``.npz`` is missing, truncated, larger than :data:`MAX_ARRAY_BYTES` once
                decompressed, or does not match its record.
        """
        record = self.read_record(key)
        if record is None or record.get("arrays_sha256") is None:
            return {}
        path = self.run_path(key, ".npz")
        try:
            with zipfile.ZipFile(path) as archive:
                members = {i.filename.removesuffix(".npy"): i for i in archive.infolist()}
                chosen = list(members) if names is None else [n for n in names if n in members]
                size = sum(members[n].file_size for n in chosen)
                if size > MAX_ARRAY_BYTES:
                    raise CorruptStoreError(
                        f"{path} holds {size:,} bytes of arrays once decompressed, more than the "
                        f"{MAX_ARRAY_BYTES:,} a run may store; not read ({self.recovery_hint(key)})")
            with np.load(path, allow_pickle=False) as data:
                return {k: data[k] for k in chosen}
        except (OSError, ValueError, zipfile.BadZipFile, EOFError) as err:  # changed since read_record
            if isinstance(err, CorruptStoreError):
                raise
            raise CorruptStoreError(f"{path} does not read back ({err}); {self.recovery_hint(key)}") from None

    def records(self, keys: list[str] | None = None) -> list[dict]:
        """The records of the runs ``keys`` that have one (every ``runs/*.json`` when None), in order.

        Raises:
            CorruptStoreError: one of them does not verify.
        """
        if keys is None:
            keys = sorted(p.stem for p in (self.root / RUNS).glob("*.json") if not p.name.startswith("."))
        return [r for r in (self.read_record(k) for k in keys) if r is not None]

    # -- locks ---------------------------------------------------------------------------------
    def claim(self, key: str, *, wait: bool = False):
        """The exclusive lock of run ``key`` (release it with ``.release()``), or None when another
        process holds it and ``wait`` is False. With ``wait``, block until it is free."""
        lock = _file_lock(self.root / RUNS / f".{key}.lock")
        import filelock

        try:
            lock.acquire(timeout=-1 if wait else 0)
        except filelock.Timeout:
            return None
        return lock


def _spec_key(spec: Mapping) -> str:
    """A run's key from its spec dict (``RunSpec.key``), or its repr where the spec does not build."""
    from .runs import RunSpec

    try:
        return RunSpec.from_dict(spec).key
    except (TypeError, ValueError, KeyError):
        return repr(sorted(spec.items(), key=lambda kv: kv[0]))


def _check_links(root: Path) -> None:
    """Refuse a study folder with an entry (``runs/``, ``figures/``, a file) that is a symbolic link leading out
    of it, a dangling one included: the study's files would be written into, or read from, another folder."""
    real = os.path.realpath(root)
    with os.scandir(root) as entries:
        for entry in entries:
            if not entry.is_symlink():
                continue
            target = os.path.realpath(entry.path)
            if os.path.commonpath([real, target]) != real:
                raise StudyError(f"{entry.path!r} is a symbolic link out of the study folder (to {target!r}); "
                                 "refused: replace it by a folder of its own, or choose another output folder")


def _file_lock(path: Path):
    import filelock

    path.parent.mkdir(parents=True, exist_ok=True)
    return filelock.FileLock(os.fspath(path), thread_local=False)


class _lock:
    """``with _lock(path):`` holds an exclusive lock on the file ``path`` (blocking)."""

    def __init__(self, path: Path):
        self._lock = _file_lock(path)

    def __enter__(self):
        self._lock.acquire()
        return self

    def __exit__(self, *exc):
        self._lock.release()


def _sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _short(value: Any, limit: int = 60) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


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
