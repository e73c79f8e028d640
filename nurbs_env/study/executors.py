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
- :class:`RayExecutor` (``--executor ray [--address ADDR]``): one Ray task per item. Ray is
  imported lazily; without it the error names the extra to install, ``nurbs-env[ray]``. A local
  instance it started is shut down by :meth:`RayExecutor.close`.

Executors are context managers: ``with make_executor(...) as ex:`` closes them.
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import itertools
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

    Args:
        address: a Ray cluster address (``"auto"``, ``"ray://host:10001"``); ``None`` starts a local
            instance unless Ray is already initialised in this process (then that one is used).
        num_cpus: CPUs of a local instance started here (default: all).
        cpus_per_task: CPUs Ray reserves for each run (default 1).
    """

    def __init__(self, address: str | None = None, num_cpus: int | None = None, cpus_per_task: float = 1):
        self.address = address
        self.num_cpus = num_cpus
        self.cpus_per_task = cpus_per_task
        self._ray = import_ray()
        self._started = False  # whether this executor started the Ray instance (close() stops it)

    def describe(self) -> str:
        return f"ray ({self.address or 'local instance'})"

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
        # Workers must import this package even when it runs from a source tree, not an install.
        package_root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
        kwargs["runtime_env"] = {"env_vars": {"PYTHONPATH": _join_path(package_root)}}
        ray.init(**kwargs)
        self._started = True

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
        remote = ray.remote(num_cpus=self.cpus_per_task, max_retries=0)(fn)
        window = max(1, int(ray.cluster_resources().get("CPU", 1) // self.cpus_per_task))
        pending = {remote.remote(item): item for item in first}

        def wait(refs):
            done, _ = ray.wait(list(refs), num_returns=1)
            return [(ref, lambda ref=ref: ray.get(ref)) for ref in done]

        try:
            yield from _windowed(pending, items, window, remote.remote, wait)
        finally:
            for ref in pending:
                ray.cancel(ref, force=True)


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


def _join_path(first: str) -> str:
    current = os.environ.get("PYTHONPATH", "")
    return first if not current else first + os.pathsep + current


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


def make_executor(kind: str = "local", *, workers: int | None = None, address: str | None = None) -> Executor:
    """Build an executor by name: ``"local"`` (``workers`` processes) or ``"ray"`` (``address``)."""
    if kind == "local":
        return LocalExecutor(default_workers() if workers is None else workers)
    if kind == "ray":
        return RayExecutor(address=address, num_cpus=workers)
    raise ValueError(f"executor must be 'local' or 'ray'; got {kind!r}")
