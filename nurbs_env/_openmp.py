"""OpenMP's wait policy in a process that runs torch ops and the compiled kernels.

torch's CPU wheels bundle their own GNU OpenMP runtime and numba's ``omp`` threading layer loads the system's: a
process with the kernels holds two runtimes, two thread teams. By default GNU OpenMP lets a team's idle threads spin
for 300,000 pause instructions after each parallel region (about 13 ms on a core whose pause takes ~140 cycles, as
on Sapphire Rapids), so on a machine with few cores each team's spinners take the cores the other team's next
region needs. Measured on 2 cores (3 in-place multiplies of 200,000 floats; the joint-path kernel at B = 128): the
multiplies take 0.3 ms alone and 35-60 ms right after a kernel with the default policy, 0.25-0.33 ms with
``OMP_WAIT_POLICY=PASSIVE``; ``evaluate`` at batch 20 took 23-46 ms against 5-10 ms (a machine loaded by other
processes, whose own spinners the passive policy also removes).

:func:`prefer_passive_wait` sets ``OMP_WAIT_POLICY=PASSIVE`` in the environment unless the user set
``OMP_WAIT_POLICY`` or ``GOMP_SPINCOUNT``; a runtime reads it when it is loaded. ``import nurbs_env`` calls it,
before anything imports torch: torch's runtime takes it if torch was not imported before ``nurbs_env``, numba's
always (it loads with the first parallel kernel), and so do child processes. Set ``OMP_WAIT_POLICY=ACTIVE`` to keep
OpenMP's spinning.
"""

from __future__ import annotations

import os
import sys

__all__ = ["prefer_passive_wait", "torch_runtime_policy"]

_USER_SET = ("OMP_WAIT_POLICY", "GOMP_SPINCOUNT")
_torch_first: list[bool] = []  # whether torch was imported before the policy was set


def prefer_passive_wait() -> None:
    """Set ``OMP_WAIT_POLICY=PASSIVE`` unless ``OMP_WAIT_POLICY`` or ``GOMP_SPINCOUNT`` is set (once per process)."""
    if _torch_first:
        return
    _torch_first.append("torch" in sys.modules)
    if not any(name in os.environ for name in _USER_SET):
        os.environ["OMP_WAIT_POLICY"] = "PASSIVE"


def torch_runtime_policy() -> str:
    """What torch's OpenMP runtime took: the environment's setting, or ``"default (torch imported before
    nurbs_env)"``."""
    if _torch_first and _torch_first[0]:
        return "default (torch imported before nurbs_env)"
    for name in _USER_SET:
        if name in os.environ:
            return f"{name}={os.environ[name]}"
    return "default"
