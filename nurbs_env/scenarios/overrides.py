"""Scenario fields replaced for a study (``--set FIELD=VALUE``) and the content hash of a scenario.

Overrides are a mapping of field names to values; a nested setting is written either dotted
(``{"ik.method": "iterative"}``) or as a mapping (``{"ik": {"method": "iterative"}}``), both the same
override once :func:`nest` has normalised them. Every value goes through the scenario's own checks, so
an override fails exactly as the same value in a TOML file would, the field named.

>>> from nurbs_env import scenarios
>>> s = apply_overrides(scenarios.load("paper-free"), {"ik.method": "iterative", "n_samples": 40})
>>> s.ik.method, s.n_samples
('iterative', 40)
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from collections.abc import Mapping
from typing import Any

from .files import did_you_mean
from .scenario import IKSettings, Scenario, ScenarioError

__all__ = ["apply_overrides", "content_hash", "nest"]

_NESTED = {"ik": IKSettings}  # scenario fields that are settings dataclasses of their own


def _field_names(cls) -> list[str]:
    return [f.name for f in dataclasses.fields(cls)]


def nest(overrides: Mapping[str, Any]) -> dict[str, Any]:
    """``{"ik.method": v, "n_samples": 40}`` -> ``{"ik": {"method": v}, "n_samples": 40}``, keys checked.

    Raises:
        ScenarioError: an unknown field (with a "did you mean"), or one given twice.
    """
    out: dict[str, Any] = {}
    fields = _field_names(Scenario)
    for key, value in overrides.items():
        if not isinstance(key, str):
            raise ScenarioError(repr(key), "is not a scenario field name")
        head, _, tail = key.partition(".")
        if head not in fields:
            raise ScenarioError(key, f"is not a scenario field{did_you_mean(head, fields)} (fields: {', '.join(fields)})")
        if head in _NESTED and (tail or isinstance(value, Mapping)):
            sub = {tail: value} if tail else dict(value)
            known = _field_names(_NESTED[head])
            for name in sub:
                if name not in known:
                    raise ScenarioError(f"{head}.{name}", f"is not a known setting{did_you_mean(str(name), known)} "
                                        f"(known: {', '.join(known)})")
            target = out.setdefault(head, {})
            if not isinstance(target, dict) or set(target) & set(sub):
                raise ScenarioError(key, "is given twice")
            target.update(sub)
        elif tail:
            raise ScenarioError(key, f"names a setting of {head!r}, which has none (give {head}=VALUE)")
        else:
            if head in out:
                raise ScenarioError(key, "is given twice")
            out[head] = value
    return out


def apply_overrides(scenario: Scenario, overrides: Mapping[str, Any] | None) -> Scenario:
    """``scenario`` with the fields of ``overrides`` replaced (see the module docstring), re-validated.

    Raises:
        ScenarioError: an unknown field or a value the scenario refuses; the field is named.
    """
    if not overrides:
        return scenario
    changes = nest(overrides)
    for head, cls in _NESTED.items():
        if isinstance(changes.get(head), Mapping):
            changes[head] = dataclasses.replace(getattr(scenario, head), **changes[head])
    return dataclasses.replace(scenario, **changes)


def content_hash(scenario: Scenario) -> str:
    """SHA-256 (hex) of every field of ``scenario``: equal exactly when the scenarios are equal."""
    text = json.dumps(dataclasses.asdict(scenario), sort_keys=True, default=repr)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()
