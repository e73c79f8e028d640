"""The record of one finished run (``runs/<key>.json``), its schema written once.

:func:`~nurbs_env.study.runs.execute_run` builds a :class:`RunRecord` (so a field it does not know
fails where the run is written) and the store keeps its :meth:`RunRecord.to_dict`;
:meth:`~nurbs_env.study.results.StudyData.load` reads every successful record back through
:meth:`RunRecord.from_dict`, so a record that lacks a field fails when the study is read, with the
missing names, rather than somewhere in a table or a figure.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import MISSING, dataclass, fields
from typing import Any

__all__ = ["HISTORY_FIELDS", "RunRecord"]

#: Per-iteration series of :attr:`RunRecord.history`, each (iterations,): the iteration number, the
#: evaluations so far, the best cost and fitness so far, the population's mean and median cost and
#: fitness (fitness NaN where the optimiser drives its own evaluations, e.g. SB3) and the wall time [s].
HISTORY_FIELDS = ("iteration", "evaluations", "best_cost", "best_fitness", "mean_cost", "median_cost",
                  "mean_fitness", "median_fitness", "wall_time")


@dataclass(frozen=True)
class RunRecord:
    """A successful run: its spec, its best path's figures and its history.

    Attributes:
        key: the run's key (``RunSpec.key``). status: ``"ok"``. spec: ``RunSpec.to_dict()``.
        best_weights: (16,) the best weights found. best_fitness, best_cost: of the best path,
            evaluated again in detail. optimizer_best_cost: the best cost the optimiser saw.
        terms: each cost term of the best path (``nurbs_env.cost.TERMS``; units in ``TERM_TABLE``).
        collisions: its samples in collision. clearance: its minimum clearance [m], None without
            obstacles. collision_free, ik_success: bool.
        via_position_error [m], via_orientation_error [-]: the curve at the via parameters against
            the via poses. fitness_bound: the problem's bound on the fitness.
        evaluations, iterations: what the run spent. wall_time [s]: the optimisation loop;
            total_time [s]: with set-up and the detailed evaluation.
        can_switch: the optimiser has a switch (PSO-WC); switch_iteration: when it switched, or None.
        stop: the optimiser's stop reasons. history: :data:`HISTORY_FIELDS` -> (iterations,) series.
        baseline_cost: the cost of equal weights, the anytime targets' baseline (None in studies
            written before it was recorded).
        time_laws: the best path's f_t and largest torque per joint under each time law
            (:func:`nurbs_env.study.runs.time_laws`; None in older studies).
        objective_version: :data:`nurbs_env.objective_version.OBJECTIVE_VERSION` of the code that ran it
            (None in studies written before versions were recorded).
    """

    key: str
    status: str
    spec: Mapping[str, Any]
    best_weights: Any
    best_fitness: float
    best_cost: float
    optimizer_best_cost: float
    terms: Mapping[str, float]
    collisions: int
    clearance: float | None
    collision_free: bool
    ik_success: bool
    via_position_error: float
    via_orientation_error: float
    fitness_bound: float
    evaluations: int
    iterations: int
    wall_time: float
    total_time: float
    can_switch: bool
    switch_iteration: int | None
    stop: Mapping[str, Any]
    history: Mapping[str, Any]
    baseline_cost: float | None = None
    time_laws: Mapping[str, Any] | None = None
    objective_version: int | None = None

    def __post_init__(self) -> None:
        if self.status != "ok":
            raise ValueError(f"a RunRecord is a successful run (status 'ok'); got status {self.status!r}")
        if sorted(self.history) != sorted(HISTORY_FIELDS):
            raise ValueError(f"run record {self.key!r}: history must hold {list(HISTORY_FIELDS)}; got "
                             f"{sorted(self.history)} (schema: nurbs_env.study.record)")

    def to_dict(self) -> dict[str, Any]:
        """The JSON-able mapping the store writes (numpy arrays are converted by the store)."""
        return {f.name: getattr(self, f.name) for f in fields(self)}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> RunRecord:
        """A record read back; fields other than the schema's (a store's own) are ignored.

        Raises:
            ValueError: a field of the schema is missing, naming it.
        """
        required = [f.name for f in fields(cls) if f.default is MISSING]
        missing = [n for n in required if n not in data]
        if missing:
            raise ValueError(f"run record {data.get('key')!r} lacks {missing} (schema: nurbs_env.study.record)")
        return cls(**{f.name: data[f.name] for f in fields(cls) if f.name in data})
