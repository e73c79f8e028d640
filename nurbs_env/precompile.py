"""``python -m nurbs_env.precompile``: compile (or load) the CPU kernels once, so that later processes start fast.

One evaluation of ``paper-obstacle`` under each time law (``speed`` and ``topp``) reaches every kernel group;
the compiled code lands in the kernels' disk cache (:func:`nurbs_env.kernels.compiled_code_dir`). ``install.sh``
runs it, so that the README's first command does not compile inside its timed runs.
"""

from __future__ import annotations

import dataclasses
import sys
import time

__all__ = ["main", "precompile"]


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


def main(argv=None) -> int:
    from . import kernels

    if not kernels.available():
        print("nurbs-env: the compiled kernels are not available here (numba missing or no cache folder); "
              "the torch path runs", file=sys.stderr)
        return 0
    seconds = precompile()
    print("nurbs-env: kernels ready in " + ", ".join(f"{k} {v:.1f} s" for k, v in seconds.items())
          + f" (cache {kernels.compiled_code_dir()})", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
