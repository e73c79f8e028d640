"""The study's record of each best path under both time laws."""

from __future__ import annotations

import dataclasses

import numpy as np

from nurbs_env import PathProblem
from nurbs_env.study.render import limits_caption
from nurbs_env.study.runs import time_laws


def test_best_path_is_recorded_under_both_laws():
    problem = PathProblem("paper-free")
    w = np.linspace(1.0, 10.0, 16)
    laws, arrays = time_laws(problem, w)
    speed = problem.evaluate(w[None], details=True)
    topp = PathProblem(dataclasses.replace(problem.scenario, time_law="topp")).evaluate(w[None], details=True)
    assert laws["speed"]["time"] == float(speed.terms["time"][0])
    assert laws["topp"]["time"] == float(topp.terms["time"][0]) > laws["speed"]["time"]
    np.testing.assert_array_equal(laws["speed"]["max_torque"], speed.torques[0].abs().amax(0).numpy())
    np.testing.assert_array_equal(arrays["topp_torques"], topp.trajectory_torques[0].numpy())
    assert arrays["topp_times"][-1] == laws["topp"]["time"]
    assert laws["limits"]["torque"] is None
    assert "no torque limits" in limits_caption(laws["limits"]) and "5.45" in limits_caption(laws["limits"])
