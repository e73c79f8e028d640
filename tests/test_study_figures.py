"""Every figure function of the study on inputs that stress the layout (wide tick labels, long
labels, log axes over a fraction of a decade or over many, many optimisers): no text sticks out
of the figure and no two texts overlap (:func:`study_helpers.layout_problems`). No study is run;
the study tests check the figures of real studies the same way."""

from __future__ import annotations

import numpy as np
import pytest

from nurbs_env.study import figures
from nurbs_env.study.study_sections import _fixed_budget_label

from study_helpers import assert_readable, capture_figures, drawn_texts, layout_problems

LABELS = ("random", "pso-wc", "cma-bipop", "ng:TwoPointsDE", "optuna:cmaes", "pso-wc-alt")
YLABELS = sorted({_fixed_budget_label(k, pooled) for k in ({"reference"}, {"bound"}, {"reference", "bound"})
                  for pooled in (False, True)})


class FakeData:
    """What the figure functions read of a StudyData: labels, scenarios, config, records, runs()."""

    def __init__(self, scale: float, labels=LABELS[:4], iterations: int = 40, popsize: int = 20,
                 scenario: str = "paper-obstacle"):
        rng = np.random.default_rng(0)
        self.labels, self.scenarios = list(labels), [scenario]
        self.config = {"budget": iterations * popsize}
        self._runs = {}
        for lab in self.labels:
            runs = []
            for _ in range(3):
                best = np.maximum.accumulate(scale * rng.uniform(0.2, 1.0, iterations))
                runs.append({"history": {"best_fitness": list(best), "mean_fitness": list(0.5 * best),
                                         "evaluations": list(popsize * np.arange(1, iterations + 1))},
                             "best_fitness": float(best[-1])})
            self._runs[lab] = runs
        self.records = [r for runs in self._runs.values() for r in runs]

    def runs(self, scenario, label):
        return self._runs.get(label, []) if scenario == self.scenarios[0] else []


def anytime_rows(first: float, budget: float, low: float, high: float):
    x = np.unique(np.geomspace(first, budget, 30).round())
    ecdf, fixed = [], []
    for i, lab in enumerate(LABELS[:4]):
        y = np.geomspace(high, low * (1 + i), x.size)
        ecdf += [{"scenario": "s", "optimizer": lab, "evaluations": e, "fraction": f}
                 for e, f in zip(x, np.linspace(0, 1 - 0.1 * i, x.size))]
        fixed += [{"scenario": "s", "optimizer": lab, "evaluations": e, "median": m, "q1": 0.8 * m, "q3": 1.2 * m,
                   "runs": 15} for e, m in zip(x, y)]
    return ecdf, fixed


@pytest.mark.parametrize("first,budget,low,high", [(20, 100, 35.5, 38.2), (20, 800, 1e-5, 1.0),
                                                   (100, 800, 13.5, 37.9), (300, 700, 0.02, 0.05),
                                                   (20, 20000, 1e-3, 3e3), (1, 1e6, 1e-7, 1e7)])
def test_anytime_figures_are_readable(tmp_path, monkeypatch, first, budget, low, high):
    made = capture_figures(monkeypatch)
    ecdf, fixed = anytime_rows(first, budget, low, high)
    title = "all scenarios, pooled: fixed-target ECDF, 21 targets per scenario\n(relative to the reference or bound)"
    figures.ecdf_figure(ecdf, "s", LABELS[:4], tmp_path / "ecdf.png", title,
                        {"random": "3/15 runs infeasible", "cma-bipop": "15/15 runs infeasible"})
    for i, ylabel in enumerate(YLABELS):
        figures.fixed_budget_figure(fixed, "s", LABELS[:4], tmp_path / f"fb{i}.png",
                                    "random-medium-1: best so far, median and IQR over runs", ylabel)
    assert_readable(made)
    # the y label of every fixed-budget figure is drawn whole
    for i, ylabel in enumerate(YLABELS):
        assert ylabel in [t.get_text() for t in drawn_texts(made[f"fb{i}.png"])]


@pytest.mark.parametrize("scale", [0.018, 0.03, 2.5e-6, 1234.5])
def test_study_data_figures_are_readable(tmp_path, monkeypatch, scale):
    made = capture_figures(monkeypatch)
    data = FakeData(scale)
    titles = {"pso-wc-alt": "PSO-WC-alt (switch after 3 stagnant iterations)"}
    figures.convergence(data, "paper-obstacle", "best_fitness", tmp_path / "conv.png", titles)
    figures.convergence(data, "paper-obstacle", "mean_fitness", tmp_path / "conv_mean.png", titles)
    figures.final_distribution(data, "paper-obstacle", tmp_path / "final.png", bound=0.0695 * scale / 0.03)
    figures.best_vs_evaluations(data, tmp_path / "best.png", target=0.7 * scale)
    wide = FakeData(scale, labels=LABELS, scenario="a-scenario-of-the-user-with-a-long-name-7")
    for field in ("best_fitness", "mean_fitness"):
        figures.convergence(wide, wide.scenarios[0], field, tmp_path / f"conv_wide_{field}.png", titles)
    figures.final_distribution(wide, wide.scenarios[0], tmp_path / "final_wide.png", titles=titles)
    figures.best_vs_evaluations(wide, tmp_path / "best_wide.png")
    assert_readable(made)


@pytest.mark.parametrize("k", [2, 3, 6])
def test_critical_difference_figure_is_readable(tmp_path, monkeypatch, k):
    made = capture_figures(monkeypatch)
    ranks = {lab: 1 + (k - 1) * i / max(k - 1, 1) for i, lab in enumerate(LABELS[:k])}
    figures.critical_difference_figure(ranks, 1.48, tmp_path / "cd.png",
                                       "mean rank over 5 scenarios (Nemenyi CD at 0.05)")
    ties = dict.fromkeys(LABELS[:k], (k + 1) / 2)
    figures.critical_difference_figure(ties, 3.1, tmp_path / "cd_ties.png", "mean rank over 2 scenarios")
    assert_readable(made)


def test_path_and_trajectory_figures_are_readable(tmp_path, monkeypatch):
    made = capture_figures(monkeypatch)
    n, t = 60, np.linspace(0.0, 8.6, 60)
    rng = np.random.default_rng(1)
    poses = np.column_stack([np.linspace(0.5, 1.1, n), np.sin(t), 0.5 * np.cos(t), np.ones(n), np.zeros((n, 3))])
    arrays = {"poses": poses, "via_poses": poses[::10], "joints": rng.uniform(-1, 1, (n, 6)),
              "obstacles": np.array([[1.15, 0.0, 0.05, -0.6, 0.25]]), "times": t,
              "torques": 1e4 * rng.standard_normal((n, 6)), "topp_times": t,
              "topp_velocities": rng.standard_normal((n, 6)), "topp_accelerations": 10 * rng.standard_normal((n, 6)),
              "topp_torques": -1000 * rng.uniform(size=(n, 6))}
    title = ("a-scenario-of-the-user-with-a-long-name-7: best path of PSO-WC-alt (switch after 3 stagnant "
             "iterations) (seed 12, fitness 0.0246)")
    figures.path_figure(arrays, tmp_path / "path.png", title)
    figures.dynamics_figure(arrays, tmp_path / "dyn.png", title)
    figures.trajectory_figure(arrays, tmp_path / "topp.png", title + ", time-optimal (topp) trajectory, f_t = 8.60 s",
                              "limits, joints 1-6: velocity 2.72/2.72/2.72/5.76/5.76/10.7 rad/s; acceleration "
                              "5.45/5.45/5.45/11.5/11.5/21.5 rad/s^2; no torque limits")
    assert_readable(made)


def test_the_check_sees_clipped_and_overlapping_texts():
    from matplotlib.figure import Figure

    fig = Figure(figsize=(3, 2))
    ax = fig.add_axes((0.0, 0.0, 1.0, 1.0))  # no room for tick labels or axis labels
    ax.set_ylabel("relative precision")
    assert any("outside the figure" in p for p in layout_problems(fig))
    fig = Figure(figsize=(2, 2), layout="constrained")
    ax = fig.add_subplot()
    ax.set_xticks(range(10), [f"label {i}" for i in range(10)])
    assert any("overlaps" in p for p in layout_problems(fig))
