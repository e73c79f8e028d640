"""Compiled CPU kernels for the hot stages of :meth:`PathProblem.evaluate`.

The torch code in :mod:`nurbs_env.joint_path`, :mod:`nurbs_env.collision` and :mod:`nurbs_env.time_law` is the
reference implementation and the path for CUDA, float32 and autograd. On the CPU in float64 the same stages run as
numba kernels (one compiled loop per path, parallel over the batch), which give the same results (joints to 1e-12
rad, identical verdicts and collision counts) without torch's per-op overhead.

Which path runs is decided per call by :func:`use_kernels`: the kernels are used when numba imports, the tensors
are float64 on the CPU and need no gradient, and they have not been switched off. Switch them off for a process
with the environment variable ``NURBS_ENV_KERNELS=0``, or for a block of code (thread- and task-local)::

    with nurbs_env.kernels.enabled(False):
        problem.evaluate(w)          # the torch path

The package imports without numba; the kernels' modules are imported only when first used. Compilation is cached
on disk (numba's ``cache=True``), so only the first process after an install pays for it.
"""

from __future__ import annotations

import contextlib
import contextvars
import functools
import os

import torch

__all__ = ["available", "enabled", "is_enabled", "match_torch_threads", "use_kernels"]

_ENV_VAR = "NURBS_ENV_KERNELS"
_enabled: contextvars.ContextVar[bool] = contextvars.ContextVar(
    "nurbs_env_kernels", default=os.environ.get(_ENV_VAR, "1").strip().lower() not in ("0", "false", "no", "off"))


@functools.cache
def available() -> bool:
    """Whether numba imports (the kernels' only requirement)."""
    try:
        import numba  # noqa: F401
    except ImportError:
        return False
    return True


def is_enabled() -> bool:
    """Whether the kernels are switched on here (``NURBS_ENV_KERNELS`` and :func:`enabled`), whatever numba."""
    return _enabled.get()


@contextlib.contextmanager
def enabled(flag: bool = True):
    """Switch the kernels on or off inside a ``with`` block (local to the thread or asyncio task)."""
    token = _enabled.set(bool(flag))
    try:
        yield
    finally:
        _enabled.reset(token)


def use_kernels(*tensors: torch.Tensor) -> bool:
    """True when these tensors should go through the compiled kernels: switched on, numba importable, and every
    tensor float64 (or integer/bool) on the CPU without ``requires_grad``."""
    if not (_enabled.get() and available()):
        return False
    for t in tensors:
        if t.device.type != "cpu" or t.requires_grad or (t.is_floating_point() and t.dtype != torch.float64):
            return False
    return True


def match_torch_threads() -> int:
    """Set numba's thread count for parallel kernels to torch's (capped at numba's pool); returns it.

    Call before a ``prange`` kernel so that ``torch.set_num_threads`` (and the benchmarks' ``--threads``) govern
    both paths alike.
    """
    import numba

    n = max(1, min(torch.get_num_threads(), numba.config.NUMBA_NUM_THREADS))
    if numba.get_num_threads() != n:
        numba.set_num_threads(n)
    return n
