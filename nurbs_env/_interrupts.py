"""Ctrl-C stays ``KeyboardInterrupt``, also when it arrives inside a compiled kernel.

A SIGINT that lands while a numba kernel runs is noticed by the interpreter in a call the kernel makes back
into Python (numba rebuilds the exceptions a kernel raises with such a call): the kernel then returns with the
``KeyboardInterrupt`` set and the caller sees ``SystemError: CPUDispatcher(...) returned a result with an
exception set``, the ``KeyboardInterrupt`` at the end of its ``__cause__`` / ``__context__`` chain. Code that
records ``Exception`` as a failure (a study's runs, an optimiser's loop) would then store an interrupt as a
failed run. :func:`keeps_interrupts` turns such an error back into the ``KeyboardInterrupt`` it carries; it
wraps the public entry points that enter the kernels (``PathProblem.evaluate``, ``ScenarioBatch.evaluate``),
and :func:`interrupt_in` is the test the study's run boundary and the CLI apply to whatever reaches them.

Python also drops a ``KeyboardInterrupt`` raised where it cannot propagate: in a weakref callback, a
``__del__`` or a garbage-collector callback it prints ``Exception ignored in ...`` and goes on, so a Ctrl-C
that lands there is lost. :func:`noticing_interrupts` (around a study) installs a SIGINT handler that also
records the signal and takes the dropped ``KeyboardInterrupt`` off ``sys.unraisablehook`` (it is not an
error to print), and :func:`raise_if_interrupted` (at the study's run boundaries) raises it again.
"""

from __future__ import annotations

import contextlib
import functools
import signal
import sys
import threading
from collections.abc import Callable, Iterator
from typing import TypeVar

F = TypeVar("F", bound=Callable)

_noticed = [0]  # SIGINTs received by the handler of noticing_interrupts; zero outside its block


def interrupt_in(exc: BaseException | None) -> KeyboardInterrupt | None:
    """The ``KeyboardInterrupt`` that ``exc`` is, or that its ``__cause__`` / ``__context__`` chain holds; else
    None. The chain is followed to its end (each exception visited once, so a cycle ends it too)."""
    seen: set[int] = set()
    todo = [exc]
    while todo:
        e = todo.pop()
        if e is None or id(e) in seen:
            continue
        seen.add(id(e))
        if isinstance(e, KeyboardInterrupt):
            return e
        todo.extend((e.__cause__, e.__context__))
    return None


def reraise_interrupt(exc: BaseException) -> None:
    """Raise ``KeyboardInterrupt`` (chained to nothing) if ``exc`` carries one (:func:`interrupt_in`); else
    return, leaving ``exc`` to the caller."""
    if not isinstance(exc, KeyboardInterrupt) and interrupt_in(exc) is not None:
        raise KeyboardInterrupt from None


def keeps_interrupts(fn: F) -> F:
    """Decorator: an ``Exception`` raised by ``fn`` that carries a ``KeyboardInterrupt`` is raised as
    ``KeyboardInterrupt`` instead (:func:`reraise_interrupt`); everything else passes unchanged."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        try:
            return fn(*args, **kwargs)
        except Exception as exc:
            reraise_interrupt(exc)
            raise

    return wrapper  # type: ignore[return-value]


def _noticing_handler(signum, frame):
    _noticed[0] += 1
    raise KeyboardInterrupt


@contextlib.contextmanager
def noticing_interrupts() -> Iterator[None]:
    """Within the block, a SIGINT raises ``KeyboardInterrupt`` as Python's own handler does and is also
    recorded, so that :func:`raise_if_interrupted` raises it again where Python dropped it; such a dropped
    ``KeyboardInterrupt`` is not printed as ``Exception ignored in ...`` (other unraisable errors still are).

    Both are installed only in the main thread and only over Python's default SIGINT handler
    (``signal.default_int_handler``): SIGINT ignored (a process started in the background) stays ignored,
    and a handler the caller installed stays theirs. Both are restored at the end.
    """
    if threading.current_thread() is not threading.main_thread() or \
            signal.getsignal(signal.SIGINT) is not signal.default_int_handler:
        yield
        return
    previous_hook = sys.unraisablehook

    def hook(unraisable):
        if unraisable.exc_type is None or not issubclass(unraisable.exc_type, KeyboardInterrupt):
            previous_hook(unraisable)

    _noticed[0] = 0
    sys.unraisablehook = hook
    signal.signal(signal.SIGINT, _noticing_handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, signal.default_int_handler)
        sys.unraisablehook = previous_hook
        _noticed[0] = 0


def raise_if_interrupted() -> None:
    """Raise ``KeyboardInterrupt`` if a SIGINT arrived within :func:`noticing_interrupts` (whether or not its
    ``KeyboardInterrupt`` propagated); else return."""
    if _noticed[0]:
        raise KeyboardInterrupt
