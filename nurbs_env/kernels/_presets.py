"""The kernels' numba decorators, one per kind of kernel: every compiled function of :mod:`nurbs_env.kernels` is
declared with one of them.

All of them cache the compiled code on disk (``cache=True``, in :func:`nurbs_env.kernels.compiled_code_dir`) and
use numpy's error model (a division by zero gives inf or NaN, as torch's does, instead of raising; no check per
division). None uses ``fastmath``: the kernels keep torch's operations in torch's order.
"""

from __future__ import annotations

from numba import njit

from . import _require_cache_dir

_require_cache_dir()  # numba picks each function's cache folder as its decorator runs: a vetted one

__all__ = ["batch_kernel", "helper", "row_kernel", "scratch_kernel"]


def helper(function):
    """A small function inlined into each caller (numba's ``inline="always"``: its IR is compiled as part of the
    caller's, so the caller's loop keeps its values in registers); called from Python it is compiled on its own."""
    return njit(cache=True, nogil=True, error_model="numpy", inline="always")(function)


def row_kernel(function):
    """A serial kernel: one path, one stage of a path or one pass over a few paths, called from a
    :func:`batch_kernel`'s loop or from Python (without the GIL). It may allocate (numba's reference-counted
    arrays)."""
    return njit(cache=True, nogil=True, error_model="numpy")(function)


def scratch_kernel(function):
    """A serial kernel that allocates nothing (its work arrays come from its caller) and keeps no reference counts
    (numba's ``_nrt=False``): the per-point and per-path functions of the joint tracking, the closed form, the
    curve points and the forward kinematics, and the per-configuration functions of the arm clearance, called in
    the innermost loops of the parallel kernels. A row kernel that calls one in a loop passes whole arrays and an
    index rather than a view per item, since each view costs the caller a reference count and its release.

    Why the private flag: numba counts references to every array a function holds or hands on (a view per
    point to the function called in a loop, say), by atomic operations on the arrays' shared headers; in these
    functions, which touch a few numbers per array, the counts cost about as much as the arithmetic and make the
    threads contend on the shared inputs. Measured without the flag (the same kernels otherwise; paper
    scenarios, batches 1 to 1,024, one thread, the least CPU time of many calls in alternating processes): the
    joint-path stage takes 7-13 % more, a whole ``PathProblem.evaluate`` 5-10 % more; with the arm clearance's
    per-configuration functions as row kernels (each configuration's origins and bounds passed as views), the
    collision stage took 25 % more and ``evaluate`` on ``paper-obstacle`` 10 % more. Without the runtime a
    function cannot allocate (numba refuses to compile it), which keeps the rule "no allocation per point"
    checked by the compiler. ``tests/test_kernels.py`` shows the counts in the loop of a small kernel of this
    kind compiled with the runtime, and none with this preset."""
    return njit(cache=True, nogil=True, error_model="numpy", _nrt=False)(function)


def batch_kernel(function):
    """A kernel parallel over the batch (``prange`` over paths or shares of the batch, on numba's thread pool;
    :func:`nurbs_env.kernels.match_torch_threads` sets its thread count before the call).

    Inside its ``prange`` loop it stores only into local arrays or through called functions, never into a field
    of a named tuple (``out.length[b] = G``): numba's parallel loop drops such a store silently (numba 0.68;
    ``tests/test_kernels.py`` shows it, ``tests/test_kernel_sources.py`` checks the kernels)."""
    return njit(cache=True, parallel=True, error_model="numpy")(function)
