"""Optimiser registry: ``make``, ``names``, ``register`` and the ``nurbs_env.optimizers`` plug-ins.

A factory is any callable ``factory(dim, bounds, popsize, seed, **config) -> optimiser`` (an
:class:`optimizers.Optimizer` subclass is one), or a lazy ``"module:attr"`` string naming it.

Another installed package adds an optimiser without touching this one through an entry point:

.. code-block:: toml

    [project.entry-points."nurbs_env.optimizers"]
    my-de = "my_package.de:DifferentialEvolution"

The entry point's name is the optimiser's name; its object is loaded on the first ``make``.
Names registered here (built-ins and :func:`register`) take precedence over entry points.

Families of outside optimisers are names with a prefix (:data:`PATTERNS`): ``ng:<name>`` is
any optimiser of Nevergrad's registry (``ng:NGOpt``, ``ng:TwoPointsDE``, ...; extra
``[nevergrad]``) and ``optuna:<sampler>`` an Optuna sampler (``optuna:tpe``, ``optuna:cmaes``;
extra ``[optuna]``). :func:`names` lists the tested members of each family; :func:`is_known`
accepts any name of the pattern (the family's factory checks the part after the colon).
"""

from __future__ import annotations

import difflib
import importlib
import importlib.metadata
import warnings
from collections.abc import Callable
from typing import Any

from .base import check_popsize

__all__ = ["ENTRY_POINT_GROUP", "PATTERNS", "is_known", "make", "names", "register"]

ENTRY_POINT_GROUP = "nurbs_env.optimizers"

Factory = Callable[..., Any]

_REGISTRY: dict[str, Factory | str] = {
    "pso": "optimizers.pso:pso",
    "pso-w": "optimizers.pso:pso_w",
    "pso-c": "optimizers.pso:pso_c",
    "pso-wc": "optimizers.pso:pso_wc",
    "cma": "optimizers.cma_es:CMAES",
    "cma-ipop": "optimizers.cma_restarts:ipop",
    "cma-bipop": "optimizers.cma_restarts:bipop",
    "random": "optimizers.random_search:RandomSearch",
    "sb3-ppo": "optimizers.sb3:sb3_ppo",
    "sb3-sac": "optimizers.sb3:sb3_sac",
    "sb3-td3": "optimizers.sb3:sb3_td3",
    "pyswarms": "optimizers.external.pyswarms_:PySwarmsGlobalBest",
}

# prefix -> (factory "module:attr" taking ``name`` after the prefix, the tested names it lists)
PATTERNS: dict[str, tuple[str, tuple[str, ...]]] = {
    "ng:": ("optimizers.external.nevergrad_:make", ("NGOpt", "TwoPointsDE", "PSO", "TBPSA", "CMA")),
    "optuna:": ("optimizers.external.optuna_:make", ("tpe", "cmaes")),
}


def register(name: str, factory: Factory | str | None = None, *, overwrite: bool = False):
    """Register ``factory`` under ``name``; without ``factory``, return a decorator.

    ``factory`` is a callable ``(dim, bounds, popsize, seed, **config)`` or a ``"module:attr"``
    string loaded on first use. Re-registering a name raises ``ValueError`` unless
    ``overwrite=True``.
    """
    if not isinstance(name, str) or not name:
        raise ValueError(f"name must be a non-empty string; got {name!r}")

    def add(f: Factory | str) -> Factory | str:
        if not (callable(f) or (isinstance(f, str) and ":" in f)):
            raise ValueError(f"factory must be callable or a 'module:attr' string; got {f!r}")
        if name in _REGISTRY and not overwrite:
            raise ValueError(f"optimizer {name!r} is already registered; pass overwrite=True")
        _REGISTRY[name] = f
        return f

    return add if factory is None else add(factory)


def _entry_points() -> dict[str, Any]:
    """Entry points of the plug-in group, read afresh each call (cheap, never cached)."""
    eps = importlib.metadata.entry_points(group=ENTRY_POINT_GROUP)
    return {ep.name: ep for ep in eps}


def names() -> tuple[str, ...]:
    """All optimiser names: registered ones, installed plug-ins and the tested members of each
    pattern family (:data:`PATTERNS`, e.g. ``ng:NGOpt``), sorted."""
    listed = {prefix + n for prefix, (_, tested) in PATTERNS.items() for n in tested}
    return tuple(sorted(set(_REGISTRY) | set(_entry_points()) | listed))


def _pattern(name: str) -> tuple[str, str] | None:
    """``(prefix, rest)`` when ``name`` belongs to a pattern family, else None."""
    for prefix in PATTERNS:
        if name.startswith(prefix) and len(name) > len(prefix) and name not in _REGISTRY:
            return prefix, name[len(prefix):]
    return None


def is_known(name: str) -> bool:
    """Whether ``make(name, ...)`` can find a factory: a listed name or a pattern-family name."""
    return isinstance(name, str) and (name in names() or _pattern(name) is not None)


def _load(spec: Factory | str) -> Factory:
    if not isinstance(spec, str):
        return spec
    module, _, attr = spec.partition(":")
    obj: Any = importlib.import_module(module)
    for part in attr.split("."):
        obj = getattr(obj, part)
    return obj


def _lookup(name: str) -> Factory:
    if not isinstance(name, str):
        raise ValueError(f"name must be a string; got {name!r}")
    if name in _REGISTRY:
        return _load(_REGISTRY[name])
    family = _pattern(name)
    if family is not None:
        prefix, rest = family
        make_family = _load(PATTERNS[prefix][0])
        return lambda **kw: make_family(rest, **kw)
    eps = _entry_points()
    if name in eps:
        factory = eps[name].load()
        if not callable(factory):
            raise ValueError(f"entry point {name!r} in group {ENTRY_POINT_GROUP!r} loaded "
                             f"{factory!r}, which is not callable")
        return factory
    known = sorted(set(names()))
    close = _suggest(name, known)
    hint = f" Did you mean {' or '.join(map(repr, close))}?" if close else ""
    families = ", ".join(f"{p}<name>" for p in PATTERNS)
    raise ValueError(f"unknown optimizer {name!r}.{hint} Known: {', '.join(known)}; and the families {families}")


def _suggest(name: str, known: list[str]) -> list[str]:
    """Up to two close names: same letters in another order first, then difflib's closest."""
    key = name.lower()
    swapped = [k for k in known if sorted(k) == sorted(key)]
    rest = [k for k in difflib.get_close_matches(key, known, n=2, cutoff=0.5) if k not in swapped]
    return (swapped + rest)[:2]


def make(name: str, dim: int, bounds: Any, popsize: int = 20, seed: Any = None,
         **config: Any) -> Any:
    """Build optimiser ``name`` for ``dim`` variables in ``bounds=(lower, upper)``.

    Args:
        name: one of :func:`names` (a typo raises ``ValueError`` with "Did you mean").
        dim: D >= 1.
        bounds: ``(lower, upper)``, scalars or (D,) arrays, lower < upper.
        popsize: points per iteration (>= 2; the paper's 20).
        seed: int, None or ``numpy.random.Generator``; same seed, same run.
        **config: the optimiser's own options (e.g. ``iterations=40``, ``topology="ring"`` for
            PSO; ``sigma0`` for CMA); unknown options raise ``ValueError``.

    Returns:
        An :class:`optimizers.Optimizer` (ask/tell), or for ``sb3-*`` a self-driven optimiser
        with ``run(objective, budget, callbacks)`` that :func:`optimizers.minimize` calls.
    """
    factory = _lookup(name)
    check_popsize(popsize)  # before the factory allocates a population
    try:
        opt = factory(dim=dim, bounds=bounds, popsize=popsize, seed=seed, **config)
    except TypeError as e:
        if config and "unexpected keyword" in str(e):
            raise ValueError(f"invalid option for optimizer {name!r}: {e}") from None
        raise
    if not (callable(getattr(opt, "run", None))
            or (callable(getattr(opt, "ask", None)) and callable(getattr(opt, "tell", None)))):
        raise ValueError(f"factory of {name!r} returned {opt!r}, which has neither ask/tell nor run")
    if getattr(opt, "name", None) in (None, "optimizer"):
        try:
            opt.name = name
        except AttributeError:
            warnings.warn(f"could not set the name of optimizer {name!r}", stacklevel=2)
    return opt
