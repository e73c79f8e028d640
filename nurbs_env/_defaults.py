"""Defaults that a higher layer supplies to a lower one: names bound to ``"module:attribute"`` targets by the root
package (:mod:`nurbs_env`), resolved on first use.

A lower layer that needs a service from a higher one (the random scenario generator needs an evaluator to check its
witness, and the problem sits above the scenarios) takes it as an argument; this table holds what such an argument
defaults to, so that the lower layer never imports the higher one. Nothing here imports anything until
:func:`resolve` is called.
"""

from __future__ import annotations

import importlib

__all__ = ["register", "resolve"]

_TARGETS: dict[str, str] = {}


def register(name: str, target: str) -> None:
    """Bind ``name`` to ``target`` (``"package.module:attribute"``)."""
    module, _, attribute = target.partition(":")
    if not module or not attribute:
        raise ValueError(f"target must be 'package.module:attribute'; got {target!r}")
    _TARGETS[name] = target


def resolve(name: str):
    """The object ``name`` is bound to (its module imported now); ``KeyError`` naming the known names."""
    if name not in _TARGETS:
        raise KeyError(f"no default registered for {name!r}; known: {sorted(_TARGETS)}")
    module, _, attribute = _TARGETS[name].partition(":")
    return getattr(importlib.import_module(module), attribute)
