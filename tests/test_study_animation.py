"""The GIF of a path's time-optimal trajectory: real-time frames, the right length, bad input."""

from __future__ import annotations

import numpy as np
import pytest

from nurbs_env import PathProblem
from nurbs_env.study.animation import animate_path

pytest.importorskip("matplotlib")
Image = pytest.importorskip("PIL.Image")


def test_animation_plays_the_topp_trajectory_in_real_time(tmp_path):
    problem = PathProblem("paper-free")
    w = np.linspace(1.0, 10.0, 16)
    gif = animate_path(problem, w, tmp_path / "sub" / "path.gif", fps=2)
    import dataclasses

    duration = float(PathProblem(dataclasses.replace(problem.scenario, time_law="topp")).evaluate(w).terms["time"][0])
    with Image.open(gif) as im:
        assert im.n_frames == int(np.ceil(duration * 2)) + 1
        assert im.info["duration"] == 500  # ms per frame: 2 frames per second of motion
    with pytest.raises(ValueError, match="fps"):
        animate_path(problem, w, tmp_path / "x.gif", fps=0)
