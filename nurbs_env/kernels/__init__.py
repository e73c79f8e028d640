"""Compiled CPU kernels for the hot stages of :meth:`PathProblem.evaluate`.

The torch code in :mod:`nurbs_env.joint_path`, :mod:`nurbs_env.collision` and :mod:`nurbs_env.time_law` is the
reference implementation and the path for CUDA, float32 and autograd. On the CPU in float64 the same stages run as
numba kernels (one compiled loop per path, parallel over the batch), which give the same results (joints to 1e-12
rad, identical verdicts and collision counts) without torch's per-op overhead: the compiled backend
(:mod:`nurbs_env.backend.compiled`), whose glue turns tensors into the kernels' arrays.

Which backend runs is decided once per evaluation by :func:`nurbs_env.backend.select`, from :func:`use_kernels`: the
kernels are used when numba imports, the tensors are float64 on the CPU and need no gradient, and they have not
been switched off. Switch them off for a process with the environment variable ``NURBS_ENV_KERNELS=0``, or for a
block of code (thread- and task-local)::

    with nurbs_env.kernels.enabled(False):
        problem.evaluate(w)          # the torch backend

The package imports without numba; the kernels' modules are imported only when first used. Compilation is cached
on disk (numba's ``cache=True``), so only the first process after an install pays for it: in the kernels'
``__pycache__`` where that is writable, else numba's user-wide cache (``~/.cache/numba``), else a folder in the
temporary directory; ``NUMBA_CACHE_DIR`` overrides all three. A folder is used only when it is private to this
user (owned by them, not writable by group or others; made with mode 0700), ``NUMBA_CACHE_DIR`` included: numba
unpickles its cache's index, so a folder another user can write would run their code here. Where none is, the
code is cached in a folder of this process's own, removed at exit (:func:`cache_dir`).

How a kernel is written: its arguments are grouped into named tuples (:mod:`nurbs_env.kernels.structures`: the
robot's tables, the curves, the scenario tables, the settings, the outputs; each module's own for its work arrays,
whose fields are read by name), which the compiled backend's glue (:mod:`nurbs_env.backend`) builds once where it
builds the tables; each is declared with one decorator of :mod:`nurbs_env.kernels._presets`, one per kind of
kernel (an inlined helper, a serial kernel, a serial kernel that neither allocates nor counts references, a
parallel one); and the fewest items for which a kind of kernel runs on several threads are this module's
``MIN_ITEMS_*`` constants (:func:`match_torch_threads`). ``tests/test_kernel_sources.py`` holds the sources to
these rules.

Threads: the switch is per thread (a new thread starts with the process-wide default). Several Python threads may
call ``evaluate`` at once with the kernels on where numba's threading layer is thread-safe (``omp`` or ``tbb``,
numba's first choices); where it has only ``workqueue``, which aborts the process on concurrent use, the kernels
run in the main thread only and other threads take the torch backend (:func:`threading_layer` says which).
"""

from __future__ import annotations

import atexit
import contextlib
import contextvars
import functools
import os
import shutil
import sys
import tempfile
import threading
import warnings

import torch

from .._private_dirs import private_dir, unsafe_reason

__all__ = ["COMPILE_TIME", "MIN_ITEMS_CLOSED_FORM", "MIN_ITEMS_COLLISIONS", "MIN_ITEMS_DAMPED_IK",
           "MIN_ITEMS_JOINT_PATH", "MIN_ITEMS_TOPP", "PARALLEL_MIN_ITEMS", "available", "cache_dir",
           "compiled_code_dir", "enabled", "is_enabled", "match_torch_threads", "sources_hash", "threading_layer",
           "use_kernels"]

_ENV_VAR = "NURBS_ENV_KERNELS"
_enabled: contextvars.ContextVar[bool] = contextvars.ContextVar(
    "nurbs_env_kernels", default=os.environ.get(_ENV_VAR, "1").strip().lower() not in ("0", "false", "no", "off"))


@functools.cache
def available() -> bool:
    """Whether the kernels can run: numba imports and :func:`cache_dir` found or made a folder for their code."""
    try:
        import numba  # noqa: F401
    except ImportError:
        return False
    return _use_cache_dir()


@functools.cache
def _chosen_cache_dir() -> str | None:
    return cache_dir()  # once per process: the checks and any warning happen once


def sources_hash(folder: str | None = None) -> str:
    """SHA-256 (16 hex digits) of every kernel module's source (the ``.py`` files of ``folder``, by default this
    package's) and numba's version: the compiled code's key.

    numba invalidates a function's cache when its own file changes, not when a function it calls from another
    module does; a folder per hash (:func:`compiled_code_dir`) recompiles everything after any change."""
    import hashlib

    import numba

    digest = hashlib.sha256(numba.__version__.encode())
    here = folder or os.path.dirname(os.path.abspath(__file__))
    for name in sorted(os.listdir(here)):
        if name.endswith(".py"):
            digest.update(name.encode())
            with open(os.path.join(here, name), "rb") as f:
                digest.update(f.read())
    return digest.hexdigest()[:16]


@functools.cache
def compiled_code_dir() -> str | None:
    """The folder numba caches the kernels in: ``<cache_dir()>/kernels-<sources_hash()>`` (mode 0700), or
    None where :func:`cache_dir` found none."""
    base = _chosen_cache_dir()
    if base is None:
        return None
    folder = os.path.join(base, f"kernels-{sources_hash()}")
    try:
        if private_dir(folder) is None:
            return folder
    except OSError:
        pass
    return base if base in _private_tmp else None


def _use_cache_dir() -> bool:
    """Point numba's cache at :func:`compiled_code_dir`; False when there is none. Every kernel module calls this
    (through :func:`_require_cache_dir`) just before its first ``njit(cache=True)``, where numba picks each
    function's cache folder (``NUMBA_CACHE_DIR``'s value, which this sets, vetted by :func:`cache_dir`)."""
    import numba

    folder = compiled_code_dir()
    if folder is None:
        return False
    numba.config.CACHE_DIR = folder
    return True


_announced: list[bool] = []  # whether this process said that it compiles
_listening: list[bool] = []


def _announce_compilation() -> None:
    """Say on stderr, once per process, when numba starts compiling a kernel (a cache miss: loading cached code
    raises no such event)."""
    if _listening:
        return
    from numba.core import event

    class CompileNotice(event.Listener):
        def on_start(self, ev) -> None:
            function = getattr((ev.data or {}).get("dispatcher"), "py_func", None)
            if _announced or not getattr(function, "__module__", "").startswith(__name__ + "."):
                return
            _announced.append(True)
            print(f"nurbs-env: compiling the CPU kernels with numba, once per install and kernel version "
                  f"({COMPILE_TIME}); cached in {compiled_code_dir()}", file=sys.stderr, flush=True)

        def on_end(self, ev) -> None:
            pass

    event.register("numba:compile", CompileNotice())
    _listening.append(True)


def _require_cache_dir() -> None:
    """For the kernel modules, before their decorators run: refuse the import where no cache folder is safe,
    and have the first compilation in this process say so on stderr, in one line."""
    if not _use_cache_dir():
        raise ImportError("nurbs_env.kernels: no folder to cache the compiled kernels in (see kernels.cache_dir)")
    _announce_compilation()


#: what the first compilation costs, as the notice says it (measured on 2 shared cores of an AMD EPYC, empty
#: cache: 2-3 minutes for the speed law's kernels at the first evaluate, 1-2 more for TOPP-RA's)
COMPILE_TIME = "2-3 minutes on 2 cores, TOPP-RA's kernels 1-2 more"


_IN_TREE = os.path.join(os.path.dirname(os.path.abspath(__file__)), "__pycache__")
_private_tmp: list[str] = []  # this process's last-resort cache folder, made once


def _writable(folder: str) -> bool:
    """Whether ``folder`` exists or can be made (mode 0700), and a file can be written in it (numba's own test)."""
    try:
        private_dir(folder)
        tempfile.TemporaryFile(dir=folder).close()
    except OSError:
        return False
    return True


def _user_wide() -> str | None:
    """numba's user-wide cache folder (``$XDG_CACHE_HOME/numba``, ``~/.cache/numba``; the platform's folder on
    macOS and Windows), None where it would not be an absolute path. An empty or relative ``XDG_CACHE_HOME``
    counts as unset (the XDG specification's rule), where numba's own lookup would give ``./numba``."""
    if os.name == "posix" and sys.platform != "darwin":
        xdg = os.environ.get("XDG_CACHE_HOME", "")
        root = xdg if os.path.isabs(xdg) else os.path.join(os.path.expanduser("~"), ".cache")
        folder = os.path.join(root, "numba")
    else:
        from numba.misc.appdirs import AppDirs

        folder = AppDirs(appname="numba", appauthor=False).user_cache_dir
    return folder if os.path.isabs(folder) else None


def _refuse(folder: str, reason: str, then: str) -> None:
    warnings.warn(f"nurbs_env.kernels: the numba cache folder {folder!r} {reason}; {then}", RuntimeWarning,
                  stacklevel=3)


def cache_dir() -> str | None:
    """Where the kernels' compiled code is cached.

    ``NUMBA_CACHE_DIR`` when set, else the first of the kernels' ``__pycache__`` (an install this user can
    write), numba's user-wide cache (:func:`_user_wide`) and ``<tempdir>/nurbs-env-numba-<uid>`` that is
    writable and private: a directory owned by this user and not writable by group or others (made with mode
    0700 where missing; :func:`nurbs_env._private_dirs.private_dir`). A folder that is not private is refused
    with a one-line warning (another user could plant compiled code there, whose index numba unpickles); a
    refused ``NUMBA_CACHE_DIR`` is not replaced by the shared folders, only by the last resort. When none qualifies,
    a folder made for this process alone (``tempfile.mkdtemp``, removed at exit), so nothing is compiled into
    or loaded from a shared place; None only when not even that can be made (the kernels are then
    unavailable and the torch path runs). The path returned is absolute.
    """
    import numba

    if numba.config.CACHE_DIR:
        folder = os.path.abspath(numba.config.CACHE_DIR)
        if folder in _private_tmp:
            return folder
        try:
            reason = private_dir(folder)
        except OSError as err:
            reason = f"cannot be made ({err.strerror or err})"
        if reason is None:
            return folder
        _refuse(folder, reason, "not used (another user could plant compiled code in it); "
                "compiling into a folder of this process only")
        candidates = ()
    else:
        user = os.getuid() if hasattr(os, "getuid") else os.getpid()
        candidates = (_IN_TREE, _user_wide(), os.path.join(tempfile.gettempdir(), f"nurbs-env-numba-{user}"))
    for folder in candidates:
        if folder is None or not _writable(folder):
            continue
        reason = unsafe_reason(folder)
        if reason is None:
            return folder
        _refuse(folder, reason, "not used (another user could plant compiled code in it)")
    if not _private_tmp:
        try:
            _private_tmp.append(tempfile.mkdtemp(prefix="nurbs-env-numba-"))
        except OSError:
            return None
        atexit.register(shutil.rmtree, _private_tmp[0], True)
    return _private_tmp[0]


_layer: list[str] = []  # the threading layer, once numba's thread pool is up
_pool_pid: list[int] = []  # the process that started numba's thread pool (a forked child inherits this list)


def threading_layer() -> str:
    """numba's threading layer for the parallel kernels (``"omp"``, ``"tbb"`` or ``"workqueue"``), starting
    numba's thread pool if it is not yet running. Only ``workqueue`` is unsafe for concurrent callers."""
    if not _layer:
        import numba
        from numba.np.ufunc.parallel import _launch_threads

        threads = torch.get_num_threads()
        _launch_threads()
        # Where numba's omp layer shares torch's OpenMP runtime (both link the same libgomp), the launch sets
        # its thread count to numba's pool size: torch.set_num_threads(1) would silently become 2. Put torch's
        # back. (Where they do not share one, as with torch's CPU wheels, which bundle their own, the two teams
        # spin against each other unless OpenMP waits passively: nurbs_env._openmp.)
        torch.set_num_threads(threads)
        _layer.append(numba.threading_layer())
        _pool_pid.append(os.getpid())
    return _layer[0]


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
    tensor float64 (or integer/bool) on the CPU without ``requires_grad``; not in a forked child of a process whose
    numba thread pool runs (numba terminates such a child when it starts parallel work: the torch path runs
    there); and, under numba's ``workqueue`` threading layer, called from the main thread."""
    if not (_enabled.get() and available()):
        return False
    if _pool_pid and _pool_pid[0] != os.getpid():
        return False
    if threading_layer() == "workqueue" and threading.current_thread() is not threading.main_thread():
        return False  # workqueue aborts on concurrent use: the kernels stay in the main thread
    for t in tensors:  # is_cpu and the dtype first: cheaper than t.device (a new object per access)
        if not t.is_cpu or t.requires_grad or (t.dtype is not torch.float64 and t.is_floating_point()):
            return False
    return True


# The fewest independent items for which :func:`match_torch_threads` lets each kind of kernel run on several
# threads, one per kind of work, with the CPU time of one item it assumes (one thread; the documentation's page
# ``docs/benchmarks.md``, section "Kernel profiles"). Each parallel launch wakes numba's thread team: about 10 us on
# idle cores, but a scheduler time slice (measured 16 ms) when the cores are busy with other processes; the costlier
# the item, the fewer items pay for it. The thresholds change thread counts, never results.

PARALLEL_MIN_ITEMS = 64
"""Per-path passes of a few us (the speed law, the cost pass, the samples' verdicts): the default of
:func:`match_torch_threads`."""

MIN_ITEMS_JOINT_PATH = 2
"""The refined joint path (:func:`nurbs_env.kernels.joint_tracking.track_paths`): about 0.1 ms per path (about
200 refined points of 0.35 us each)."""

MIN_ITEMS_TOPP = 2
"""TOPP-RA (:func:`nurbs_env.kernels.reachability.topp_paths`): about 0.3 ms per path under velocity and
acceleration limits, more with torque limits."""

MIN_ITEMS_COLLISIONS = 4
"""The collision stage (:mod:`nurbs_env.kernels.arm_clearance`): 50-250 us per path."""

MIN_ITEMS_DAMPED_IK = 8
"""The iterative IK of the samples the closed form leaves open (:mod:`nurbs_env.kernels.damped_ik`): a few us
per iteration of an item, up to its ``max_iterations``."""

MIN_ITEMS_CLOSED_FORM = 256
"""One closed-form solve (:func:`nurbs_env.kernels.wrist_ik.closed_form_batch`, the curve solver
:func:`nurbs_env.kernels.joint_tracking.solve_on_curves`): 0.1-0.5 us per pose."""


def match_torch_threads(items: int | None = None, min_items: int = PARALLEL_MIN_ITEMS) -> int:
    """Set numba's thread count for parallel kernels to torch's (capped at numba's pool); returns it.

    Call before a ``prange`` kernel so that ``torch.set_num_threads`` (and the benchmarks' ``--threads``) govern
    both paths alike. With ``items`` (the kernel's independent items, e.g. paths) below ``min_items``
    (default :data:`PARALLEL_MIN_ITEMS`; one ``MIN_ITEMS_*`` constant of this module per kind of kernel, lower
    where an item is expensive) the kernel runs on one thread (the launch would cost more than it saves). numba's
    count is per calling thread, so concurrent callers do not disturb each other.
    """
    import numba

    threading_layer()  # numba's pool up, torch's thread count kept
    n = max(1, min(torch.get_num_threads(), numba.config.NUMBA_NUM_THREADS))
    if items is not None and items < min_items:
        n = 1
    if numba.get_num_threads() != n:
        numba.set_num_threads(n)
    return n
