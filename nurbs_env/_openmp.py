"""OpenMP's spinning in a process that runs torch ops and the compiled kernels.

torch's CPU wheels bundle their own GNU OpenMP runtime and numba's ``omp`` threading layer loads the system's: a
process with the kernels holds two runtimes, two thread teams. By default GNU OpenMP lets a team's idle threads spin
for 300,000 pause instructions after each parallel region (about 13 ms on a core whose pause takes ~140 cycles, as
on Sapphire Rapids), so on a machine with few cores each team's spinners take the cores the other team's next
region needs. Measured on 2 cores (3 in-place multiplies of 200,000 floats; the joint-path kernel at B = 128): the
multiplies take 0.3 ms alone and 35-60 ms right after a kernel with the default policy on a machine loaded by
other processes, 0.25-0.33 ms with ``OMP_WAIT_POLICY=PASSIVE``, 3-4 ms with ``GOMP_SPINCOUNT=10000`` and 4-13 ms
with 50,000. Passive waits cost on an idle machine, though: every parallel region then wakes sleeping threads (a
virtual machine's idle vCPU is slow to wake), and ``bench problem`` on paper-obstacle fell from 14,000 to
8,400-9,400 evaluations/s at batch 1,024. A spin bounded at :data:`SPIN_COUNT` pauses (about 1 ms here) keeps the
threads awake between a call's regions: on the idle machine its figures matched the default's within the
run-to-run spread (paper-obstacle 14,100 against 14,000-14,600/s).

:func:`bound_spinning` sets ``GOMP_SPINCOUNT`` to :data:`SPIN_COUNT` in the environment unless the user set
``OMP_WAIT_POLICY`` or ``GOMP_SPINCOUNT``; a runtime reads it when it is loaded. ``import nurbs_env`` calls it,
before anything imports torch: torch's runtime takes it if torch was not imported before ``nurbs_env``, numba's
always (it loads with the first parallel kernel), and so do child processes. Set ``GOMP_SPINCOUNT=300000`` for
OpenMP's default, or ``OMP_WAIT_POLICY=PASSIVE`` on a machine shared with other work.
"""

from __future__ import annotations

import os
import sys

__all__ = ["SPIN_COUNT", "bound_spinning", "torch_runtime_policy"]

SPIN_COUNT = 20_000
"""Pauses an idle OpenMP thread spins before it sleeps (GNU OpenMP's default: 300,000)."""

_USER_SET = ("OMP_WAIT_POLICY", "GOMP_SPINCOUNT")
_torch_first: list[bool] = []  # whether torch was imported before the policy was set


def bound_spinning() -> None:
    """Set ``GOMP_SPINCOUNT`` to :data:`SPIN_COUNT` unless ``OMP_WAIT_POLICY`` or ``GOMP_SPINCOUNT`` is set (once per
    process)."""
    if _torch_first:
        return
    _torch_first.append("torch" in sys.modules)
    if not any(name in os.environ for name in _USER_SET):
        os.environ["GOMP_SPINCOUNT"] = str(SPIN_COUNT)


def torch_runtime_policy() -> str:
    """What torch's OpenMP runtime took: the environment's setting, or ``"default (torch imported before
    nurbs_env)"``."""
    if _torch_first and _torch_first[0]:
        return "default (torch imported before nurbs_env)"
    for name in _USER_SET:
        if name in os.environ:
            return f"{name}={os.environ[name]}"
    return "default"
