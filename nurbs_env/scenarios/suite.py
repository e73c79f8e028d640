"""Named, versioned scenario suites: the paper's two scenarios and seeded random ones by difficulty.

    >>> from nurbs_env.scenarios import suite
    >>> suite.names()
    ['small-v1', 'small-v2', 'standard-v1']
    >>> [s.name for s in suite.scenarios("small-v1")]                               # doctest: +SKIP
    ['paper-free', 'paper-obstacle', 'random-easy-1', 'random-medium-1', 'random-hard-1']

A suite is a pure function of its name: the same name gives the same scenarios (the random ones are
drawn by :func:`nurbs_env.scenarios.random_scenario` from fixed integer seeds on the KR15), and
:func:`fingerprints` hashes each member's TOML text, so a study can refuse a suite whose members
changed (a new generator version gets a new suite version, e.g. ``small-v2``).

The ``-v1`` suites name their difficulty levels (:data:`LEVELS`) by the generator's obstacle count:
``easy`` none (the via points only), ``medium`` one cylinder across a chord, ``hard`` two. That count
is not a difficulty (a member with one obstacle can be harder than one with two). The ``-v2`` suites
are *calibrated*: their members, ``random-<setting>-<K>via-<seed>`` (a generator setting of
:data:`~nurbs_env.scenarios.random.DIFFICULTIES`, K via points, so 2 K + 2 weights), were chosen from
a seeded candidate pool by a measured difficulty, the share of uniform weight vectors that are
feasible, and are listed from easy to hard by it; they vary the number of via points (5, 7, 10, 14:
12, 16, 22, 30 weights). :mod:`nurbs_env.scenarios.difficulty` holds the measure, the pool, the
selection rule and the command that reproduces the choice (``nurbs-env difficulty --select small-v2``);
``nurbs_env/scenarios/data/difficulty.json`` the measurements.

Every via configuration is collision-free; a collision-free *path* need not exist (see
``random_scenario``). :func:`generate` is the one place that calls the generator, so a change of its
API is met here.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass

from .files import load, to_toml
from .random import random_scenario
from .scenario import Scenario

__all__ = ["LEVELS", "SUITES", "Suite", "fingerprints", "generate", "generated_member", "generated_name", "names",
           "random_member", "scenarios"]

LEVELS: dict[str, int] = {"easy": 0, "medium": 1, "hard": 2}  # level -> obstacles across the chords

#: The members of ``small-v2``, (generator setting, via points, seed), easy to hard: the output of
#: ``nurbs-env difficulty --select small-v2`` (a test checks them against ``data/difficulty.json``).
SMALL_V2_MEMBERS: tuple[tuple[str, int, int], ...] = (
    ("free", 5, 1), ("easy", 7, 3), ("medium", 10, 3), ("hard", 14, 1),
    ("hard", 14, 2), ("medium", 5, 2), ("hard", 10, 3), ("medium", 7, 3))


@dataclass(frozen=True)
class Suite:
    """A named set of scenarios: built-in names, ``(level, seed)`` random members of the ``-v1`` kind
    (:func:`random_member`) and ``(setting, n_via, seed)`` generated members of the ``-v2`` kind
    (:func:`generated_member`), in that order."""

    name: str
    description: str
    builtin: tuple[str, ...]
    random: tuple[tuple[str, int], ...]
    generated: tuple[tuple[str, int, int], ...] = ()

    @property
    def members(self) -> tuple[str, ...]:
        """Scenario names in suite order."""
        return (self.builtin + tuple(f"random-{level}-{seed}" for level, seed in self.random)
                + tuple(generated_name(*g) for g in self.generated))


SUITES: dict[str, Suite] = {
    "small-v1": Suite("small-v1", "the two paper scenarios and one random scenario per level",
                      ("paper-free", "paper-obstacle"), tuple((lv, 1) for lv in LEVELS)),
    "standard-v1": Suite("standard-v1", "the two paper scenarios and four random scenarios per level",
                         ("paper-free", "paper-obstacle"), tuple((lv, s) for lv in LEVELS for s in (1, 2, 3, 4))),
    # chosen by `nurbs-env difficulty --select small-v2` (nurbs_env.scenarios.difficulty.select), easy to hard
    "small-v2": Suite("small-v2", "eight generated scenarios with 5, 7, 10 and 14 via points (12-30 weights), "
                      "easy to hard by the measured share of feasible uniform weight vectors", (), (),
                      SMALL_V2_MEMBERS),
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


def generate(seed: int, robot=None, *, n_via: int = 7, n_obstacles=(0, 2), config=None, name: str) -> Scenario:
    """:func:`~nurbs_env.scenarios.random_scenario` on the KR15 (default ``robot``): every suite
    member and difficulty candidate is generated here."""
    if robot is None:
        from ..robots import kr15

        robot = kr15()
    return random_scenario(int(seed), robot, n_via=n_via, n_obstacles=n_obstacles, config=config, name=name)


def random_member(level: str, seed: int, robot=None) -> Scenario:
    """The random scenario ``random-<level>-<seed>`` of a ``-v1`` suite."""
    if level not in LEVELS:
        raise ValueError(f"level must be one of {list(LEVELS)}; got {level!r}")
    return generate(seed, robot, n_obstacles=LEVELS[level], name=f"random-{level}-{seed}")


def generated_name(setting: str, n_via: int, seed: int) -> str:
    """``random-<setting>-<n_via>via-<seed>``, the name of a generated (``-v2``) member."""
    return f"random-{setting}-{n_via}via-{seed}"


def generated_member(setting: str, n_via: int, seed: int, robot=None) -> Scenario:
    """The generated scenario :func:`generated_name` of a ``-v2`` suite: ``random_scenario`` with the
    obstacle count and configuration of ``DIFFICULTIES[setting]``, ``n_via`` via points and ``seed``."""
    from .random import DIFFICULTIES

    if setting not in DIFFICULTIES:
        raise ValueError(f"setting must be one of {list(DIFFICULTIES)}; got {setting!r}")
    n_obstacles, config = DIFFICULTIES[setting]
    return generate(seed, robot, n_via=n_via, n_obstacles=n_obstacles, config=config,
                    name=generated_name(setting, n_via, seed))


def scenarios(name: str, robot=None, members=None) -> list[Scenario]:
    """The members of suite ``name`` in order, or only those named in ``members`` (built, not cached:
    the same name, the same scenarios)."""
    spec = get(name)
    wanted = set(spec.members if members is None else members)
    unknown = sorted(wanted - set(spec.members))
    if unknown:
        raise ValueError(f"{unknown} are not members of suite {name!r} ({', '.join(spec.members)})")
    if (spec.random or spec.generated) and robot is None:
        from ..robots import kr15

        robot = kr15()
    return ([load(n) for n in spec.builtin if n in wanted]
            + [random_member(lv, s, robot) for lv, s in spec.random if f"random-{lv}-{s}" in wanted]
            + [generated_member(*g, robot) for g in spec.generated if generated_name(*g) in wanted])


def fingerprints(members: list[Scenario]) -> dict[str, str]:
    """Scenario name -> SHA-256 of its TOML text (:func:`~nurbs_env.scenarios.to_toml`)."""
    return {s.name: hashlib.sha256(to_toml(s).encode("utf-8")).hexdigest() for s in members}
