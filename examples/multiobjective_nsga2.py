"""NSGA-II on the multi-objective path problem (f_t, f_q, f_dis; IK and collisions as constraints), with a figure.

    python examples/multiobjective_nsga2.py --scenario paper-obstacle --pop-size 100 --n-gen 100 --out front.png

Needs ``pip install nurbs-env[pymoo,plot]``. Prints the front's size, its ideal and nadir, its hypervolume with
the scenario's reference point (:data:`nurbs_env.integrations.FRONT_ESTIMATES`, the paper scenarios) and three
points of it: the fastest path, the one with the least joint travel, and the one nearest the ideal point in
objectives scaled to [0, 1] over the front (a compromise). The figure shows the front in objective space (its
three projections, the three points marked) and the end-effector paths of the three points with the arm, the
via points and the obstacles (plan view, x-y).
"""

from __future__ import annotations

import argparse

import numpy as np

from nurbs_env import PathProblem
from nurbs_env.integrations import FRONT_ESTIMATES, OBJECTIVES, MultiObjectivePathProblem

LABELS = {"time": "f_t [s]", "joint_distance": "f_q [rad]", "cartesian_distance": "f_dis [m]"}
PICKS = ("fastest", "least joint travel", "compromise")
COLORS = ("#d62728", "#2ca02c", "#1f77b4")


def run(scenario="paper-obstacle", pop_size: int = 100, n_gen: int = 100, seed: int = 0):
    """NSGA-II's final front: (problem, F (P, 3), X (P, 16)) sorted by f_t; P = 0 when nothing feasible was found."""
    from pymoo.algorithms.moo.nsga2 import NSGA2
    from pymoo.optimize import minimize

    problem = MultiObjectivePathProblem(scenario)
    result = minimize(problem, NSGA2(pop_size=pop_size), ("n_gen", n_gen), seed=seed, verbose=False)
    if result.F is None:
        return problem, np.empty((0, 3)), np.empty((0, problem.n_var))
    F, X = np.atleast_2d(result.F), np.atleast_2d(result.X)
    order = np.argsort(F[:, 0], kind="stable")
    return problem, F[order], X[order]


def picks(F: np.ndarray) -> list[int]:
    """Rows of the front F (P, 3): least f_t, least f_q, and nearest the ideal after scaling each objective
    to [0, 1] over the front."""
    span = np.where(np.ptp(F, axis=0) > 0, np.ptp(F, axis=0), 1.0)
    scaled = (F - F.min(axis=0)) / span
    return [int(np.argmin(F[:, 0])), int(np.argmin(F[:, 1])), int(np.argmin(np.linalg.norm(scaled, axis=1)))]


def hypervolume(F: np.ndarray, reference) -> float:
    from pymoo.indicators.hv import HV

    return float(HV(ref_point=np.asarray(reference, dtype=np.float64))(F)) if len(F) else 0.0


def figure(problem: PathProblem, F: np.ndarray, X: np.ndarray, out: str) -> None:
    """Write the figure (see the module docstring) to ``out`` (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from nurbs_env.plotting import draw_scene

    chosen = picks(F)
    details = problem.evaluate(X[chosen], details=True)
    fig, axes = plt.subplots(2, 3, figsize=(15, 9.5))
    for ax, (i, j) in zip(axes[0], ((0, 1), (0, 2), (1, 2))):
        ax.scatter(F[:, i], F[:, j], s=10, color="0.55", label=f"front ({len(F)} points)")
        for row, name, color in zip(chosen, PICKS, COLORS):
            ax.scatter(F[row, i], F[row, j], s=70, color=color, edgecolor="k", zorder=3, label=name)
        ax.set_xlabel(LABELS[OBJECTIVES[i]])
        ax.set_ylabel(LABELS[OBJECTIVES[j]])
        ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=8)
    obstacles = problem.obstacles if problem.obstacles.shape[0] else None
    for k, (ax, row, name, color) in enumerate(zip(axes[1], chosen, PICKS, COLORS)):
        draw_scene(ax, path=details.poses[k], via_points=problem.via_poses, obstacles=obstacles,
                   robot=problem.robot, joints=details.joints[k], n_poses=3, plane="xy", path_color=color)
        f = F[row]
        ax.set_title(f"{name}: f_t {f[0]:.3f} s, f_q {f[1]:.2f} rad, f_dis {f[2]:.3f} m", fontsize=10)
    fig.suptitle(f"NSGA-II on {problem.scenario.name}: the front in objective space and three of its paths (x-y)")
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="paper-obstacle")
    parser.add_argument("--pop-size", type=int, default=100)
    parser.add_argument("--n-gen", type=int, default=100)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default="nsga2_front.png", help="the figure (PNG)")
    args = parser.parse_args(argv)
    problem, F, X = run(args.scenario, args.pop_size, args.n_gen, args.seed)
    print(f"{args.scenario}: NSGA-II, pop_size {args.pop_size}, {args.n_gen} generations, seed {args.seed}: "
          f"{len(F)} feasible non-dominated points")
    if not len(F):
        print("no feasible path found; try more generations")
        return
    print("ideal", np.round(F.min(axis=0), 4), "nadir", np.round(F.max(axis=0), 4), "(f_t [s], f_q [rad], f_dis [m])")
    estimate = FRONT_ESTIMATES.get(problem.path_problem.scenario.name) if problem.front_estimate else None
    if estimate is not None:
        print(f"hypervolume {hypervolume(F, estimate.reference_point):.4f} at the reference point "
              f"{estimate.reference_point} (the stored front's: {estimate.hypervolume})")
    for name, row in zip(PICKS, picks(F)):
        print(f"  {name:>18}: f_t {F[row, 0]:.4f} s, f_q {F[row, 1]:.3f} rad, f_dis {F[row, 2]:.4f} m")
    figure(problem.path_problem, F, X, args.out)
    print("wrote", args.out)


if __name__ == "__main__":
    main()
