"""Scenarios of the path problem: the :class:`Scenario` data, TOML files, built-ins, a random generator.

    >>> from nurbs_env import scenarios
    >>> scenarios.names()
    ['paper-free', 'paper-obstacle']
    >>> s = scenarios.load("paper-obstacle")
    >>> s.n_via, s.obstacles
    (7, ((1.15, 0.0, 0.06, -0.6, 0.25),))
"""

from __future__ import annotations

from .files import describe, load, loads, names, to_toml
from .overrides import apply_overrides, content_hash
from .pool import random_pool
from .random import RandomScenarioConfig, random_scenario
from .scenario import IKSettings, Scenario, ScenarioError

__all__ = [
    "IKSettings", "RandomScenarioConfig", "Scenario", "ScenarioError",
    "apply_overrides", "content_hash", "describe", "load", "loads", "names", "random_pool", "random_scenario", "to_toml",
]
