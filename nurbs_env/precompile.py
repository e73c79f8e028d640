"""``python -m nurbs_env.precompile``: compile (or load) the CPU kernels once, so that later processes start fast.

One evaluation of ``paper-obstacle`` under each time law (``speed`` and ``topp``) reaches every kernel group;
the compiled code lands in the kernels' disk cache (:func:`nurbs_env.kernels.compiled_code_dir`). ``install.sh``
runs it, so that the README's first command does not compile inside its timed runs.

It then removes the compiled code of earlier kernel versions (:func:`prune`): every other ``kernels-<hash>``
folder in the package's own ``__pycache__`` (no other install reads it), and in a shared cache folder
(``~/.cache/numba``, ``NUMBA_CACHE_DIR``) those not written for :data:`STALE_DAYS` days, which another
install of another version may still be using otherwise.
"""

from __future__ import annotations

import dataclasses
import os
import shutil
import sys
import time

__all__ = ["STALE_DAYS", "main", "precompile", "prune"]

#: days without a write after which another kernel version's compiled code in a shared cache folder is removed
STALE_DAYS = 30


def precompile() -> dict[str, float]:
    """Evaluate ``paper-obstacle`` once per time law; returns the seconds each took (compilation included)."""
    import numpy as np

    from .problem import PathProblem
    from .scenarios import load

    base = load("paper-obstacle")
    laws = {"speed": base, "topp": dataclasses.replace(base, time_law="topp",
                                                       acceleration_limits=(5.0, 5.0, 5.0, 10.0, 10.0, 10.0))}
    seconds = {}
    for name, scenario in laws.items():
        start = time.perf_counter()
        problem = PathProblem(scenario)
        problem.evaluate(np.ones((2, problem.dim)), details=True)
        seconds[name] = time.perf_counter() - start
    return seconds


def prune(base: str, current: str, *, own: bool, now: float | None = None) -> list[str]:
    """Remove the ``kernels-<hash>`` folders of ``base`` other than ``current``: all of them where ``own`` (the
    package's own cache folder), else those whose newest file is older than :data:`STALE_DAYS` days. Returns
    the folders removed. Symbolic links and anything not named ``kernels-*`` are left alone."""
    now = time.time() if now is None else now
    removed = []
    try:
        entries = sorted(os.scandir(base), key=lambda e: e.name)
    except OSError:
        return removed
    for entry in entries:
        if not entry.name.startswith("kernels-") or os.path.abspath(entry.path) == os.path.abspath(current) \
                or entry.is_symlink() or not entry.is_dir(follow_symlinks=False):
            continue
        if not own:
            newest = max([entry.stat(follow_symlinks=False).st_mtime] + [
                f.stat(follow_symlinks=False).st_mtime for f in os.scandir(entry.path)])
            if now - newest < STALE_DAYS * 86400.0:
                continue
        shutil.rmtree(entry.path, ignore_errors=True)
        removed.append(entry.path)
    return removed


def main(argv=None) -> int:
    from . import kernels

    if not kernels.available():
        print("nurbs-env: the compiled kernels are not available here (numba missing or no cache folder); "
              "the torch path runs", file=sys.stderr)
        return 0
    seconds = precompile()
    current = kernels.compiled_code_dir()
    print("nurbs-env: kernels ready in " + ", ".join(f"{k} {v:.1f} s" for k, v in seconds.items())
          + f" (cache {current})", file=sys.stderr)
    base = os.path.dirname(current) if current else None
    if base and os.path.basename(current).startswith("kernels-"):
        own = os.path.abspath(base) == os.path.abspath(os.path.join(os.path.dirname(kernels.__file__), "__pycache__"))
        removed = prune(base, current, own=own)
        if removed:
            print(f"nurbs-env: removed the compiled code of {len(removed)} earlier kernel version(s) from {base}",
                  file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
