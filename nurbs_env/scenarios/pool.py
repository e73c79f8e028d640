"""A pool of seeded random scenarios, generated once and cached on disk: what vector envs draw from.

:func:`~nurbs_env.scenarios.random_scenario` takes seconds per scenario (it places obstacles and verifies a
witness path by ``PathProblem.evaluate``), so N sub-envs cannot each get a freshly generated scenario at
every step. :func:`random_pool` returns ``size`` scenarios, ``random_scenario(seed)`` for the seeds
``seed, seed + 1, ...``; every env id takes such a list as ``scenario=pool`` and then draws each episode's
scenario uniformly from it (each sub-env of a vector env from its own random stream):

>>> from nurbs_env.scenarios import random_pool                        # doctest: +SKIP
>>> pool = random_pool(64)             # the first call generates (progress on stderr), later ones load
>>> venv = gymnasium.make_vec("nurbs_env/KR15Random-v1", 256, scenario=pool)

The scenarios are stored as TOML files under :func:`cache_dir` in a folder named by a hash of everything
that decides them (generator arguments, robot, package version -- so the objective's version -- and the
cache's file format); delete it to regenerate. A scenario read back equals the one generated (the TOML numbers
round-trip exactly) and is validated like any scenario file. The cache is data, never
code: TOML text, nothing unpickled. Each file starts with a line holding the SHA-256 of the rest, checked on
every read (a file that fails is ignored, with a warning, and written anew), and every folder of the cache is
private to this user (made with mode 0700; one that others can write, or that another user owns, is refused
with a warning and the pool is then not cached).
"""

from __future__ import annotations

import hashlib
import importlib.metadata
import os
import stat
import sys
import time
import warnings
from pathlib import Path
from typing import TextIO

from .._private_dirs import private_dir
from .._safe_files import atomic_write_bytes
from .files import loads, to_toml
from .random import random_scenario
from .scenario import Scenario

__all__ = ["cache_dir", "random_pool"]

_ENV_VAR = "NURBS_ENV_CACHE_DIR"
_CHECKSUM = "# sha256 "  # the first line of every cache file: the SHA-256 of the rest
_FORMAT = 2  # of the cache files, in the folder's key: 2 adds the checksum line (older folders are not read)


def cache_dir() -> Path:
    """The folder of nurbs-env's on-disk caches, an absolute path: ``$NURBS_ENV_CACHE_DIR`` if set, else
    ``$XDG_CACHE_HOME/nurbs-env`` (``~/.cache/nurbs-env``; ``%LOCALAPPDATA%\\nurbs-env`` on Windows). An empty
    variable counts as unset, and so does a relative ``XDG_CACHE_HOME`` (the XDG specification's rule); a
    relative ``NURBS_ENV_CACHE_DIR`` is taken from the current folder."""
    if os.environ.get(_ENV_VAR):
        return Path(os.path.abspath(os.environ[_ENV_VAR]))
    if os.name == "nt" and os.environ.get("LOCALAPPDATA"):
        return Path(os.path.abspath(os.environ["LOCALAPPDATA"])) / "nurbs-env"
    xdg = os.environ.get("XDG_CACHE_HOME", "")
    return (Path(xdg) if os.path.isabs(xdg) else Path(os.path.abspath(Path.home() / ".cache"))) / "nurbs-env"


def _pool_folder(key: str) -> Path | None:
    """``cache_dir() / "scenario-pools" / key``, each level made with mode 0700 where missing; None, with a
    warning, when one of them is not private to this user (:func:`nurbs_env._private_dirs.private_dir`) or
    cannot be made: the pool is then generated without a disk cache."""
    folder = cache_dir()
    for part in ("", "scenario-pools", key):
        folder = folder / part if part else folder
        try:
            reason = private_dir(folder)
        except OSError as err:
            reason = f"cannot be made ({err.strerror or err})"
        if reason:
            warnings.warn(f"random_pool: the cache folder {os.fspath(folder)!r} {reason}; the pool is not cached "
                          "(another user could plant scenarios there)", RuntimeWarning, stacklevel=3)
            return None
    return folder


def random_pool(size: int, seed: int = 0, *, robot=None, cache: bool = True, progress: bool | TextIO = True,
                **settings) -> list[Scenario]:
    """``size`` random scenarios, ``random_scenario(s, robot, **settings)`` for the seeds s = seed, seed + 1, ...

    Args:
        size: scenarios in the pool (>= 1).
        seed: the first seed (>= 0). A seed whose generation raises ``ValueError`` (no via sequence fits the
            settings) is skipped and the next one taken; the scenarios' names say their seeds.
        robot: the arm (default :func:`nurbs_env.robots.kr15`, float64 CPU).
        cache: read the scenarios from, and write new ones to, :func:`cache_dir` ``/ "scenario-pools"``.
        progress: print a line per generated scenario to stderr (True), to that stream, or nothing (False).
        **settings: :func:`random_scenario`'s keyword arguments (``n_obstacles``, ``config``, ``n_via``, ...).

    Returns:
        list of ``size`` :class:`Scenario` objects, in seed order.
    """
    if isinstance(size, bool) or not isinstance(size, int) or size < 1:
        raise ValueError(f"size must be an int >= 1; got {size!r}")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ValueError(f"seed must be an int >= 0; got {seed!r}")
    if robot is None:
        from ..robots import kr15

        robot = kr15()
    out = sys.stderr if progress is True else (progress or None)
    folder = _pool_folder(_key(robot, settings)) if cache else None
    pool: list[Scenario] = []
    s = seed
    start = time.perf_counter()
    while len(pool) < size:
        path = None if folder is None else folder / f"seed-{s}.toml"
        skipped = None if folder is None else folder / f"seed-{s}.skipped"
        if skipped is not None and _read(skipped) is not None:
            s += 1
            continue
        text = None if path is None else _read(path)
        if text is not None:
            pool.append(loads(text, source=os.fspath(path), default_name=path.stem))
            s += 1
            continue
        t0 = time.perf_counter()
        try:
            scenario = random_scenario(s, robot, **settings)
        except ValueError as error:
            if out is not None:
                print(f"scenario pool: seed {s} skipped ({error})", file=out, flush=True)
            if skipped is not None:
                _write(skipped, str(error))
            s += 1
            continue
        if path is not None:
            _write(path, to_toml(scenario))
        pool.append(scenario)
        if out is not None:
            print(f"scenario pool: {len(pool)}/{size} generated (seed {s}, {len(scenario.obstacles)} obstacles, "
                  f"{time.perf_counter() - t0:.1f} s; {time.perf_counter() - start:.0f} s in all)"
                  + (f" -> {folder}" if folder is not None and len(pool) == size else ""), file=out, flush=True)
        s += 1
    return pool


def _key(robot, settings: dict) -> str:
    """A folder name for everything that decides the pool's scenarios (not the count or the first seed): the
    generator's settings, the robot, the package and objective versions (a pool cached by another version is
    never read: its folder has another name)."""
    from ..objective_version import OBJECTIVE_VERSION

    try:
        version = importlib.metadata.version("nurbs-env")
    except importlib.metadata.PackageNotFoundError:  # a source tree that was not installed
        version = "unknown"
    tables = (robot.joint_rotations, robot.joint_translations, robot.joint_limits, robot.flange)
    digest = hashlib.sha256()
    digest.update(repr(sorted((k, repr(v)) for k, v in settings.items())).encode())
    digest.update(repr((getattr(robot, "name", ""), version, _FORMAT, OBJECTIVE_VERSION)).encode())
    for t in tables:
        digest.update(t.detach().cpu().double().numpy().tobytes())
    return f"random-{digest.hexdigest()[:16]}"


def _checksum(payload: str) -> str:
    return hashlib.sha256(payload.encode("utf-8")).hexdigest()


def _write(path: Path, text: str) -> None:
    """``text`` to ``path`` atomically (a partial file is never read back), after a first line holding the
    SHA-256 of ``text`` (:func:`_read` checks it)."""
    atomic_write_bytes(path, f"{_CHECKSUM}{_checksum(text)}\n{text}".encode("utf-8"), sync=False)


def _read(path: Path) -> str | None:
    """The text that :func:`_write` stored in ``path``; None when there is no such file, and None with a warning
    when it is not a regular file or its checksum line does not match (the file is then written anew)."""
    try:
        if not stat.S_ISREG(os.lstat(path).st_mode):
            raise OSError("not a regular file")
        data = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        return None
    except (OSError, UnicodeDecodeError) as err:
        problem = f"does not read back ({err})"
    else:
        head, _, text = data.partition("\n")
        if head == f"{_CHECKSUM}{_checksum(text)}":
            return text
        problem = "does not match its checksum (altered or truncated)"
    warnings.warn(f"random_pool: the cache file {os.fspath(path)!r} {problem}; ignored and generated again",
                  RuntimeWarning, stacklevel=3)
    return None
