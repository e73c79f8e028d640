"""Named, versioned scenario suites: the paper's two scenarios and seeded random ones by difficulty.

    >>> from nurbs_env.scenarios import suite
    >>> suite.names()
    ['small-v1', 'standard-v1']
    >>> [s.name for s in suite.scenarios("small-v1")]                               # doctest: +SKIP
    ['paper-free', 'paper-obstacle', 'random-easy-1', 'random-medium-1', 'random-hard-1']

A suite is a pure function of its name: the same name gives the same scenarios (the random ones are
drawn by :func:`nurbs_env.scenarios.random_scenario` from fixed integer seeds on the KR15), and
:func:`fingerprints` hashes each member's TOML text, so a study can refuse a suite whose members
changed (a new generator version gets a new suite version, e.g. ``small-v2``).

Difficulty levels (:data:`LEVELS`) are the generator's obstacle count: ``easy`` none (the via points
only), ``medium`` one cylinder across a chord, ``hard`` two. Every via configuration is collision-free;
a collision-free *path* need not exist (see ``random_scenario``). :func:`random_member` is the one
place that calls the generator, so a change of its API is met here.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass

from .files import load, to_toml
from .random import random_scenario
from .scenario import Scenario

__all__ = ["LEVELS", "SUITES", "Suite", "fingerprints", "names", "random_member", "scenarios"]

LEVELS: dict[str, int] = {"easy": 0, "medium": 1, "hard": 2}  # level -> obstacles across the chords


@dataclass(frozen=True)
class Suite:
    """A named set of scenarios: built-in names and ``(level, seed)`` random members."""

    name: str
    description: str
    builtin: tuple[str, ...]
    random: tuple[tuple[str, int], ...]

    @property
    def members(self) -> tuple[str, ...]:
        """Scenario names in suite order."""
        return self.builtin + tuple(f"random-{level}-{seed}" for level, seed in self.random)


SUITES: dict[str, Suite] = {
    "small-v1": Suite("small-v1", "the two paper scenarios and one random scenario per level",
                      ("paper-free", "paper-obstacle"), tuple((lv, 1) for lv in LEVELS)),
    "standard-v1": Suite("standard-v1", "the two paper scenarios and four random scenarios per level",
                         ("paper-free", "paper-obstacle"), tuple((lv, s) for lv in LEVELS for s in (1, 2, 3, 4))),
}


def names() -> list[str]:
    """The suite names, sorted."""
    return sorted(SUITES)


def get(name: str) -> Suite:
    """The :class:`Suite` called ``name``; ``ValueError`` naming the known suites otherwise."""
    if name not in SUITES:
        import difflib

        close = difflib.get_close_matches(name, list(SUITES), n=1, cutoff=0.5)
        hint = f" Did you mean {close[0]!r}?" if close else ""
        raise ValueError(f"unknown suite {name!r}.{hint} Known: {', '.join(names())}")
    return SUITES[name]


def random_member(level: str, seed: int, robot=None) -> Scenario:
    """The random scenario ``random-<level>-<seed>`` of a suite."""
    if level not in LEVELS:
        raise ValueError(f"level must be one of {list(LEVELS)}; got {level!r}")
    if robot is None:
        from ..robots import kr15

        robot = kr15()
    return random_scenario(int(seed), robot, n_obstacles=LEVELS[level], name=f"random-{level}-{seed}")


def scenarios(name: str, robot=None) -> list[Scenario]:
    """The members of suite ``name`` in order (built, not cached: the same name, the same scenarios)."""
    spec = get(name)
    if spec.random and robot is None:
        from ..robots import kr15

        robot = kr15()
    return [load(n) for n in spec.builtin] + [random_member(lv, s, robot) for lv, s in spec.random]


def fingerprints(members: list[Scenario]) -> dict[str, str]:
    """Scenario name -> SHA-256 of its TOML text (:func:`~nurbs_env.scenarios.to_toml`)."""
    return {s.name: hashlib.sha256(to_toml(s).encode("utf-8")).hexdigest() for s in members}
