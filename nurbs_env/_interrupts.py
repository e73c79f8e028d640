"""Ctrl-C stays ``KeyboardInterrupt``, also when it arrives inside a compiled kernel.

A SIGINT that lands while a numba kernel runs is noticed by the interpreter in a call the kernel makes back
into Python (numba rebuilds the exceptions a kernel raises with such a call): the kernel then returns with the
``KeyboardInterrupt`` set and the caller sees ``SystemError: CPUDispatcher(...) returned a result with an
exception set``, the ``KeyboardInterrupt`` at the end of its ``__cause__`` / ``__context__`` chain. Code that
records ``Exception`` as a failure (a study's runs, an optimiser's loop) would then store an interrupt as a
failed run. :func:`keeps_interrupts` turns such an error back into the ``KeyboardInterrupt`` it carries; it
wraps the public entry points that enter the kernels (``PathProblem.evaluate``, ``ScenarioBatch.evaluate``),
and :func:`interrupt_in` is the test the study's run boundary and the CLI apply to whatever reaches them.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import TypeVar

F = TypeVar("F", bound=Callable)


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
