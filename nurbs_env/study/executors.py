"""Where runs execute: in this process, in local worker processes, or on a Ray cluster.

An executor maps a picklable top-level function over items and yields ``(item, result)`` pairs
as each one finishes (not in input order), so the study can store every run the moment it is done.
Items are drawn from the iterable lazily, only as many ahead as can execute at once (the workers, the
cluster's CPUs), so the study claims a run just before it starts and processes sharing a study folder
split its runs between them.

- :class:`LocalExecutor` (``--workers N``): ``N = 1`` runs in this process (no pickling, Ctrl-C
  stops at once); ``N > 1`` (workers ignore Ctrl-C; the parent stops and ends them, so an interrupt is never
  a failed run) uses a ``concurrent.futures.ProcessPoolExecutor`` with the ``spawn``
  start method (forking a process that already ran torch's thread pool can hang the child), each
  worker limited to ``cpu_count // N`` torch threads so the workers do not oversubscribe the cores.
  A worker exits when its parent dies, even by ``kill -9`` (Linux: ``PR_SET_PDEATHSIG``; everywhere:
  a thread that watches the parent's pid), so no orphan keeps its memory.
- :class:`RayExecutor` (``--executor ray [--address ADDR] [--cpus-per-run C] [--gpus-per-run G]``):
  one Ray task per item, reserving C CPUs and G GPUs. Ray is imported lazily; without it the error
  names the extra to install, ``nurbs-env[ray]``. The tasks run in the job's runtime environment with
  this package's folders added to ``py_modules`` unless it is installed (:func:`package_runtime_env`).
  A local instance it started is shut down by :meth:`RayExecutor.close`.

Executors are context managers: ``with make_executor(...) as ex:`` closes them.
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import itertools
import math
import multiprocessing
import os
import signal
import socket
import sys
import threading
import time
from collections.abc import Callable, Iterable, Iterator
from typing import Any, Protocol


def default_workers() -> int:
    """The default number of local worker processes: ``min(2, cpu_count)``."""
    return max(1, min(2, os.cpu_count() or 1))


class Executor(Protocol):
    """Maps ``fn`` over ``items`` and yields ``(item, fn(item))`` in completion order."""

    def map_unordered(self, fn: Callable[[Any], Any], items: Iterable[Any]) -> Iterator[tuple[Any, Any]]:
        ...

    def describe(self) -> str:
        ...

    def close(self) -> None:
        ...


class _Closing:
    def close(self) -> None:
        """Release what the executor started (nothing for local processes: each map ends its pool)."""

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _init_worker(threads: int, parent: int) -> None:
    import torch

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's: it stops the study and ends the workers
    exit_with_parent(parent)
    torch.set_num_threads(threads)


def exit_with_parent(parent: int, poll: float = 0.5) -> None:
    """Make this process exit when process ``parent`` dies (it is then re-parented).

    On Linux the kernel sends SIGKILL (``prctl(PR_SET_PDEATHSIG)``); everywhere a daemon thread
    checks ``os.getppid()`` every ``poll`` seconds and calls ``os._exit(1)`` once it changed.
    """
    if sys.platform.startswith("linux"):
        try:
            import ctypes

            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(1, signal.SIGKILL, 0, 0, 0)  # PR_SET_PDEATHSIG = 1
        except (OSError, AttributeError):  # pragma: no cover - a libc without prctl
            pass
    if os.getppid() != parent:  # the parent died before the death signal was armed
        os._exit(1)

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(poll)
        os._exit(1)

    threading.Thread(target=watch, name="exit-with-parent", daemon=True).start()


class LocalExecutor(_Closing):
    """Runs items in this process (``workers=1``) or in ``workers`` spawned processes.

    Args:
        workers: number of processes, >= 1.
        threads_per_worker: torch threads in each worker process; default ``cpu_count // workers``
            (at least 1). Ignored for ``workers=1`` (this process keeps its own setting).
    """

    def __init__(self, workers: int = 1, threads_per_worker: int | None = None):
        if not isinstance(workers, int) or isinstance(workers, bool) or workers < 1:
            raise ValueError(f"workers must be an integer >= 1; got {workers!r}")
        self.workers = workers
        cpus = os.cpu_count() or 1
        self.threads_per_worker = threads_per_worker or max(1, cpus // workers)

    def describe(self) -> str:
        if self.workers == 1:
            return "local, in-process"
        return f"local, {self.workers} worker processes x {self.threads_per_worker} torch threads"

    def map_unordered(self, fn, items):
        items = iter(items)
        first = [] if self.workers == 1 else list(itertools.islice(items, 2))  # one item or none: no pool
        if self.workers == 1 or len(first) <= 1:
            for item in itertools.chain(first, items):
                yield item, fn(item)
            return
        context = multiprocessing.get_context("spawn")
        pool = cf.ProcessPoolExecutor(max_workers=self.workers, mp_context=context,
                                      initializer=_init_worker, initargs=(self.threads_per_worker, os.getpid()))
        def submit(item):
            with _sigint_blocked():  # a worker spawned now inherits the mask: only the parent sees Ctrl-C
                return pool.submit(fn, item)

        try:
            futures = {submit(item): item for item in first}
            yield from _windowed(futures, items, self.workers, submit, _wait_futures)
        except BaseException:
            # Ctrl-C, an error, or the consumer stopped early: what runs now will not be stored, end it.
            _terminate_workers(pool)
            raise
        finally:
            pool.shutdown(wait=False, cancel_futures=True)  # queued items are dropped


@contextlib.contextmanager
def _sigint_blocked():
    """Within the block, SIGINT is blocked in this thread (a Ctrl-C stays pending and is delivered at its
    end); processes started in the block inherit the blocked mask, so Ctrl-C at the terminal reaches only
    the study's own process."""
    if not hasattr(signal, "pthread_sigmask"):  # pragma: no cover - Windows: no signal masks
        yield
        return
    old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


def _terminate_workers(pool: cf.ProcessPoolExecutor) -> None:
    """End the pool's worker processes now (SIGTERM): their runs' results would not be stored."""
    for process in list((getattr(pool, "_processes", None) or {}).values()):
        with contextlib.suppress(Exception):
            process.terminate()


def import_ray():
    """Import ray, or raise ``ImportError`` naming the extra that installs it."""
    try:
        import ray
    except ImportError as exc:  # pragma: no cover - ray is installed in the development venv
        raise ImportError("the Ray executor needs ray: pip install 'nurbs-env[ray]'") from exc
    return ray


class RayExecutor(_Closing):
    """One Ray task per item, on a running cluster (``address``) or a local instance.

    The Ray job it starts (``ray.init``) runs in :func:`package_runtime_env` of ``runtime_env``: the
    user's keys, with this package's folders added to ``py_modules`` where the nodes may not have it;
    Ray uploads them to the cluster, so nodes without a shared filesystem import the same code as the
    driver. A Ray the caller initialised keeps its own runtime environment (give ``ray.init``
    ``runtime_env=package_runtime_env(...)`` there). After a map, :attr:`placements` lists ``(item,
    node id)`` for each finished item, in completion order.

    Args:
        address: a Ray cluster address (``"auto"``, ``"host:6379"``, ``"ray://host:10001"``); ``None``
            starts a local instance unless Ray is already initialised in this process (then that one
            is used).
        num_cpus: CPUs of a local instance started here (default: all).
        cpus_per_task: CPUs Ray reserves for each run, > 0 (default 1).
        gpus_per_task: GPUs Ray reserves for each run, >= 0 (default 0).
        runtime_env: the user's Ray runtime environment for ``ray.init`` (a dict; its keys are kept),
            ignored when Ray is already initialised.
        ship_package: add this package to the job's ``py_modules``: True, False or None (default:
            unless the package is installed, i.e. not run from a source tree).
    """

    def __init__(self, address: str | None = None, num_cpus: int | None = None, cpus_per_task: float = 1,
                 gpus_per_task: float = 0, runtime_env: dict | None = None, ship_package: bool | None = None):
        self.address = address
        self.num_cpus = num_cpus
        self.cpus_per_task = check_resource(cpus_per_task, "cpus_per_task", positive=True)
        self.gpus_per_task = check_resource(gpus_per_task, "gpus_per_task", positive=False)
        if runtime_env is not None and not isinstance(runtime_env, dict):
            raise ValueError(f"runtime_env must be a dict (a Ray runtime environment) or None; got {runtime_env!r}")
        self.runtime_env = runtime_env
        if ship_package not in (None, True, False):
            raise ValueError(f"ship_package must be True, False or None; got {ship_package!r}")
        self.ship_package = ship_package
        self.placements: list[tuple[Any, str]] = []
        self._ray = import_ray()
        self._started = False  # whether this executor started the Ray instance (close() stops it)

    def describe(self) -> str:
        where = self.address or "local instance"
        per_run = f"{self.cpus_per_task:g} CPU" + (f" + {self.gpus_per_task:g} GPU" if self.gpus_per_task else "")
        return f"ray ({where}, {per_run} per run)"

    def describe_placements(self) -> str:
        """One line: how many of the finished items each node ran (node ids shortened to 12 digits)."""
        counts: dict[str, int] = {}
        for _, node in self.placements:
            counts[node] = counts.get(node, 0) + 1
        parts = ", ".join(f"{node[:12]} {n}" for node, n in sorted(counts.items()))
        return f"ray: {len(self.placements)} runs on {len(counts)} nodes ({parts})"

    def _ensure_initialised(self) -> None:
        ray = self._ray
        if ray.is_initialized():
            return
        if self.address is not None:
            check_address_answers(self.address)
        kwargs: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False}
        if self.address is not None:
            kwargs["address"] = self.address
        elif self.num_cpus is not None:
            kwargs["num_cpus"] = self.num_cpus
        runtime_env = self.job_runtime_env()
        if runtime_env:
            kwargs["runtime_env"] = runtime_env
        ray.init(**kwargs)
        self._started = True

    def job_runtime_env(self) -> dict:
        """The runtime environment of the Ray job this executor starts (see :func:`package_runtime_env`)."""
        return package_runtime_env(self.runtime_env, ship=self.ship_package)

    def close(self) -> None:
        """Shut Ray down if this executor started it (a local instance's processes end with it)."""
        if self._started and self._ray.is_initialized():
            self._ray.shutdown()
        self._started = False

    def map_unordered(self, fn, items):
        ray = self._ray
        items = iter(items)
        first = list(itertools.islice(items, 1))
        if not first:
            return
        self._ensure_initialised()
        options: dict[str, Any] = {"num_cpus": self.cpus_per_task, "max_retries": 0}
        if self.gpus_per_task:
            options["num_gpus"] = self.gpus_per_task
        remote = ray.remote(**options)(_run_on_node)
        # runs in flight: as many as the cluster's CPUs (and GPUs) hold now, at least one (an autoscaling
        # cluster adds nodes for a pending task; Ray warns of a task no node can ever run)
        resources = ray.cluster_resources()
        window = int(resources.get("CPU", 1) // self.cpus_per_task)
        if self.gpus_per_task:
            window = min(window, int(resources.get("GPU", 0) // self.gpus_per_task))
        window = max(1, window)

        def submit(item):
            return remote.remote(fn, item)

        pending = {submit(item): item for item in first}

        def wait(refs):
            done, _ = ray.wait(list(refs), num_returns=1)
            return [(ref, lambda ref=ref: ray.get(ref)) for ref in done]

        try:
            for item, (node, result) in _windowed(pending, items, window, submit, wait):
                self.placements.append((item, node))
                yield item, result
        finally:
            for ref in pending:
                ray.cancel(ref, force=True)


def _run_on_node(fn: Callable[[Any], Any], item: Any) -> tuple[str, Any]:
    """A Ray task's body: ``(id of the node it ran on, fn(item))``."""
    import ray

    return ray.get_runtime_context().get_node_id(), fn(item)


def check_resource(value: Any, name: str, positive: bool) -> float:
    """``value`` as a float, refused unless a finite number > 0 (``positive``) or >= 0."""
    bound = "> 0" if positive else ">= 0"
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
    if not ok or (value <= 0 if positive else value < 0):
        raise ValueError(f"{name} must be a finite number {bound}; got {value!r}")
    return float(value)


#: The top-level packages a run imports: this one and the optimisers beside it.
PACKAGES = ("nurbs_env", "optimizers")


def package_installed() -> bool:
    """Whether ``nurbs_env`` is imported from a regular installed distribution: not from a source tree, nor
    from an editable install (``pip install -e``, PEP 610's ``dir_info.editable``), whose code lives in a
    checkout that other nodes need not have."""
    import importlib.metadata
    import json

    here = os.path.realpath(os.path.join(_package_root(), "nurbs_env", "__init__.py"))
    try:
        dist = importlib.metadata.distribution("nurbs-env")
    except importlib.metadata.PackageNotFoundError:
        return False
    if os.path.isfile(os.path.join(_package_root(), "pyproject.toml")):
        return False  # a checkout (run in place, or installed editable, or beside its build's egg-info)
    try:
        if json.loads(dist.read_text("direct_url.json") or "{}").get("dir_info", {}).get("editable"):
            return False
    except (ValueError, AttributeError):
        pass
    return any(os.path.realpath(str(dist.locate_file(file))) == here for file in dist.files or ()
               if file.name == "__init__.py" and file.parent.name == "nurbs_env")


def _package_root() -> str:
    return os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def package_runtime_env(user: dict | None = None, ship: bool | None = None) -> dict:
    """A Ray runtime environment: ``user``'s (every key kept) with this package's folders in ``py_modules``.

    Ray uploads a local folder in ``py_modules`` to the cluster and puts it on each worker's path, so
    nodes import the driver's code without a shared filesystem or an install; nothing is set in
    ``env_vars`` (no ``PYTHONPATH`` naming a driver folder, which need not exist on a node).

    Args:
        user: the user's runtime environment (None: none); not modified.
        ship: add the package folders (:data:`PACKAGES`): True, False, or None (default: unless
            :func:`package_installed`, for a cluster whose nodes install the same release).

    Returns:
        a new dict; ``py_modules`` is ``user``'s list followed by the package folders not yet in it.
    """
    if user is not None and not isinstance(user, dict):
        raise ValueError(f"runtime_env must be a dict (a Ray runtime environment) or None; got {user!r}")
    merged = dict(user or {})
    if ship is None:
        ship = not package_installed()
    if ship:
        root = _package_root()
        modules = list(merged.get("py_modules") or [])
        for name in PACKAGES:
            folder = os.path.join(root, name)
            if os.path.isdir(folder) and folder not in modules:
                modules.append(folder)
        merged["py_modules"] = modules
    return merged


def _wait_futures(futures):
    done, _ = cf.wait(list(futures), return_when=cf.FIRST_COMPLETED)
    return [(f, f.result) for f in done]


def _windowed(pending: dict, items: Iterator, window: int, submit: Callable, wait: Callable):
    """Keep up to ``window`` items of ``items`` in flight (``pending``: handle -> item, filled in
    place), yielding ``(item, result)`` as each finishes; the next item is drawn only after the
    consumer has handled a result."""
    for item in itertools.islice(items, max(0, window - len(pending))):
        pending[submit(item)] = item
    while pending:
        for handle, result in wait(pending):
            item = pending.pop(handle)
            yield item, result()
        for item in itertools.islice(items, max(0, window - len(pending))):
            pending[submit(item)] = item


RAY_CONNECT_TIMEOUT = 10.0
"""Seconds a Ray address of the form ``host:port`` or ``ray://host:port`` has to accept a TCP connection
before the study fails. ``ray.init`` itself retries an address where nothing listens for minutes; a head
node that is up answers a connection at once, so 10 s leaves room for a slow network only."""


def check_address_answers(address: str, timeout: float = RAY_CONNECT_TIMEOUT) -> None:
    """Raise ``ConnectionError`` unless something accepts a TCP connection at ``address`` within ``timeout``
    seconds. ``"auto"``, ``"local"`` and addresses without a port are left to Ray (it finds or starts the
    cluster itself and fails at once where there is none)."""
    target = address[len("ray://"):] if address.startswith("ray://") else address
    host, sep, port = target.rpartition(":")
    if not sep or not port.isdigit() or not host:
        return
    host = host.strip("[]")  # an IPv6 literal, [::1]:6379
    try:
        socket.create_connection((host, int(port)), timeout=timeout).close()
    except OSError as exc:
        raise ConnectionError(f"address {address!r}: no Ray cluster answers at {host}:{port} within "
                              f"{timeout:g} s ({exc.strerror or exc}); start it (ray start --head) or "
                              f"check the address") from None


def make_executor(kind: str = "local", *, workers: int | None = None, address: str | None = None,
                  cpus_per_run: float | None = None, gpus_per_run: float | None = None,
                  runtime_env: dict | None = None) -> Executor:
    """Build an executor by name: ``"local"`` (``workers`` processes) or ``"ray"`` (``address``).

    ``cpus_per_run`` (> 0, default 1), ``gpus_per_run`` (>= 0, default 0) and ``runtime_env`` (the
    user's Ray runtime environment) are Ray's; the local executor refuses them.
    """
    if kind == "local":
        for name, value in (("cpus_per_run", cpus_per_run), ("gpus_per_run", gpus_per_run),
                            ("runtime_env", runtime_env)):
            if value is not None:
                raise ValueError(f"{name} is a Ray setting: it needs executor 'ray'; got executor 'local' "
                                 f"with {name}={value!r}")
        return LocalExecutor(default_workers() if workers is None else workers)
    if kind == "ray":
        return RayExecutor(address=address, num_cpus=workers, runtime_env=runtime_env,
                           cpus_per_task=1 if cpus_per_run is None else cpus_per_run,
                           gpus_per_task=0 if gpus_per_run is None else gpus_per_run)
    raise ValueError(f"executor must be 'local' or 'ray'; got {kind!r}")
