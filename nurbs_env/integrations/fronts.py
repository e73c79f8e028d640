"""The objectives of the multi-objective view and estimates of the paper scenarios' Pareto fronts.

The objectives are three terms of the paper's cost (Eq. 17, :data:`nurbs_env.cost.TERM_TABLE`): f_t [s],
f_q [rad], f_dis [m], all minimised, subject to a collision-free path with a converged IK
(:class:`~nurbs_env.integrations.MultiObjectivePathProblem`).

:data:`FRONT_ESTIMATES` gives, per paper scenario (as built in, n = 100 samples), the ideal and nadir points
of the best front found and a hypervolume reference point: the nadir pushed out by 10 % of the
ideal-to-nadir range in every objective (:func:`reference_point`). They are estimates: the ideal is the least
value of each objective found on a feasible path, an upper bound on the true ideal; the nadir is the
largest value over the front found. :attr:`FrontEstimate.method` says how each was measured
(:func:`nurbs_env.integrations.estimate_front` recomputes them). Lower bounds of the ideal for any path
through the via points are those of :func:`nurbs_env.cost.lower_bound`: f_t >= 1.73 s, f_q >= 6.72 rad
(joints 1-3 only), f_dis >= 4.95 m on the paper's via points.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["FRONT_ESTIMATES", "OBJECTIVES", "FrontEstimate", "reference_point"]

#: the objectives, keys of ``PathResult.terms``: f_t [s], f_q [rad], f_dis [m]
OBJECTIVES: tuple[str, ...] = ("time", "joint_distance", "cartesian_distance")


@dataclass(frozen=True)
class FrontEstimate:
    """Estimates of a Pareto front in the objectives (f_t [s], f_q [rad], f_dis [m]).

    Attributes:
        ideal: (3,) least value of each objective on the front found.
        nadir: (3,) largest value of each objective on the front found.
        reference_point: (3,) a hypervolume reference point, beyond the nadir in every objective.
        method: how the front was found.
        hypervolume: of the front found, with ``reference_point`` [s rad m] (None where not measured).
    """

    ideal: tuple[float, float, float]
    nadir: tuple[float, float, float]
    reference_point: tuple[float, float, float]
    method: str
    hypervolume: float | None = None


def reference_point(ideal, nadir, margin: float = 0.1) -> np.ndarray:
    """``nadir + margin * (nadir - ideal)`` (3,): a hypervolume reference point past the front's extremes."""
    ideal, nadir = np.asarray(ideal, dtype=np.float64), np.asarray(nadir, dtype=np.float64)
    return nadir + margin * (nadir - ideal)


def _estimate(ideal, nadir, method: str, hypervolume: float) -> FrontEstimate:
    return FrontEstimate(tuple(ideal), tuple(nadir), tuple(map(float, reference_point(ideal, nadir))), method,
                         hypervolume)


_METHOD = ("NSGA-II (pymoo 0.6.2 defaults), pop_size 200, n_gen 250, seeds 0, 1, 2 (150,000 evaluations); "
           "the non-dominated feasible points of the three final fronts together ({} points); rounded to 1e-4")

#: scenario name -> its front's estimates (see the module docstring), the built-in scenarios (n = 100)
FRONT_ESTIMATES: dict[str, FrontEstimate] = {
    "paper-free": _estimate((2.6751, 27.2883, 5.0310), (3.6363, 38.1575, 5.1497), _METHOD.format(351), 1.4826),
    "paper-obstacle": _estimate((2.9532, 29.0316, 5.0807), (3.2683, 32.7028, 5.1986), _METHOD.format(377), 0.1433),
}
