"""An animated GIF of the arm executing one path's time-optimal (``time_law = "topp"``) trajectory.

The frames are equally spaced in time (``fps`` per second of motion, so the GIF plays in real time):
the arm at q(s(t)) of :class:`nurbs_env.time_law.Trajectory`, the sampled path, the via points, the
obstacles and the time on screen. matplotlib (``pip install nurbs-env[plot]``) writes it with its
Pillow writer; nothing is shown on screen.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import numpy as np
import torch

from .._safe_files import check_regular, replace_with

__all__ = ["animate_path"]


def animate_path(problem, weights, path: str | os.PathLike, *, fps: int = 15, title: str | None = None) -> Path:
    """Write the GIF of the arm following the ``topp`` trajectory of one weight vector.

    Args:
        problem: a :class:`~nurbs_env.PathProblem`; its scenario is timed with ``time_law = "topp"``
            (its limits kept) whatever its own time law.
        weights: (16,) NURBS weights inside ``problem.bounds``.
        path: the GIF to write (its folder is created), atomically; only a missing path or a regular file is
            replaced.
        fps: frames per second of motion (>= 1).
        title: the first title line (default: the scenario's name).

    Returns:
        The path written.

    Raises:
        ValueError: ``fps`` < 1, or a path whose time is not finite (a torque limit below gravity).
        nurbs_env._safe_files.UnsafeOutputError: ``path`` is a link, a device, a folder... (before any work).
    """
    if isinstance(fps, bool) or not isinstance(fps, (int, np.integer)) or fps < 1:
        raise ValueError(f"fps must be an int >= 1; got {fps!r}")
    check_regular(path)
    try:
        from matplotlib.animation import FuncAnimation, PillowWriter
        from matplotlib.figure import Figure
    except ImportError as exc:  # pragma: no cover - matplotlib is in the dev venv
        raise ImportError("the animation needs matplotlib: pip install 'nurbs-env[plot]'") from exc
    from ..plotting import draw_scene, scene_limits
    from ..problem import PathProblem

    if problem.scenario.time_law != "topp":
        problem = PathProblem(dataclasses.replace(problem.scenario, time_law="topp"), robot=problem.robot,
                              dtype=problem.dtype, device=problem.device)
    res = problem.evaluate(np.asarray(weights, dtype=np.float64)[None], details=True)
    traj = problem.time_law(res.refined_u, res.refined_joints).trajectory  # the continuous joint path
    duration = float(traj.duration[0])
    if not np.isfinite(duration):
        raise ValueError("the path cannot be followed under the torque limits (its time is inf): nothing to animate")
    n_frames = max(2, int(np.ceil(duration * fps)) + 1)
    t = torch.linspace(0.0, duration, n_frames, dtype=traj.s.dtype, device=traj.s.device)[None]  # (1, F)
    joints = traj.at_times(t)[0][0].detach().cpu().double().numpy()  # (F, 6)
    poses = res.poses[0].detach().cpu().double().numpy()
    via = problem.via_poses.detach().cpu().double().numpy()
    obstacles = problem.obstacles.detach().cpu().double().numpy().reshape(-1, 5)
    origins = problem.robot.joint_origins(torch.as_tensor(joints, dtype=problem.dtype)).detach().cpu().double().numpy()
    lo, hi = scene_limits(np.concatenate([origins.reshape(-1, 3), poses[:, :3], via[:, :3]]))

    fig = Figure(figsize=(5.0, 5.0), dpi=90)
    ax = fig.add_subplot(projection="3d")
    head = title or problem.scenario.name

    def frame(i: int):
        ax.cla()
        draw_scene(ax, path=poses, via_points=via, obstacles=obstacles if obstacles.size else None,
                   robot=problem.robot, joints=joints[i : i + 1], n_poses=1, set_limits=False)
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        ax.set_zlim(lo[2], hi[2])
        ax.set_box_aspect((1.0, 1.0, 1.0))
        ax.set_title(f"{head}\nt = {float(t[0, i]):.2f} s of {duration:.2f} s (time-optimal, TOPP-RA)", fontsize=9)
        return []

    path = check_regular(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp.gif")  # Pillow picks the format by the suffix
    try:
        FuncAnimation(fig, frame, frames=n_frames, blit=False).save(str(tmp), writer=PillowWriter(fps=fps))
        replace_with(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return path
