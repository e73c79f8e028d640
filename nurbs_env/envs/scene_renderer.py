"""Rendering of the path envs with matplotlib: off-screen (Agg) frames or a window.

"rgb_array" draws on a ``matplotlib.figure.Figure`` with its own Agg canvas: no pyplot, no
global backend change, so it works headless and beside a user's own figures. "human" draws in a
pyplot window; where matplotlib has no interactive backend (no display) it draws nothing and
warns once, at the first frame that would show a path (so making, resetting and checking a
"human" env stays silent on a headless machine: ``check_env`` prints nothing).

A frame of an evaluated path carries, in its title, the scenario, the fitness, the number of
samples in collision and the clearance [m], so a video of an agent reads without the logs.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from nurbs_env import plotting

__all__ = ["SceneRenderer"]

_HEADLESS_WARNING = "human rendering needs an interactive matplotlib backend (a display); none is available, so nothing is shown"


class SceneRenderer:
    """Draws a problem's scene and, when given, one evaluated path (see :func:`nurbs_env.plotting.draw_scene`).

    Args:
        mode: "rgb_array" or "human".
        width, height: frame size [pixels].
        fps: frames per second of "human" rendering (the pause after each draw is 1 / fps).
        n_poses: arm poses drawn along the path.
    """

    def __init__(self, mode: str, *, width: int = 640, height: int = 480, fps: float = 4, n_poses: int = 4) -> None:
        if mode not in ("rgb_array", "human"):
            raise ValueError(f"mode must be 'rgb_array' or 'human'; got {mode!r}")
        try:
            import matplotlib  # noqa: F401
        except ImportError as error:  # pragma: no cover - depends on the installed extras
            raise ImportError("rendering needs matplotlib: pip install 'nurbs-env[plot]'") from error
        self.mode = mode
        self.width, self.height, self.fps, self.n_poses = int(width), int(height), float(fps), int(n_poses)
        self._figure = None
        self._axes = None
        self._headless_warned = False

    @property
    def axes(self):
        """The 3-D axes of the last frame (None before the first)."""
        return self._axes

    def _new_figure(self):
        dpi = 100
        size = (self.width / dpi, self.height / dpi)
        if self.mode == "rgb_array":
            from matplotlib.backends.backend_agg import FigureCanvasAgg
            from matplotlib.figure import Figure

            figure = Figure(figsize=size, dpi=dpi)
            FigureCanvasAgg(figure)
        else:
            import matplotlib.pyplot as plt

            figure = plt.figure(figsize=size, dpi=dpi)
        return figure

    def render(self, problem: Any, last: dict[str, np.ndarray] | None) -> np.ndarray | None:
        """Draw the scene; return an (H, W, 3) uint8 frame ("rgb_array") or None ("human").

        Args:
            problem: the PathProblem (its robot, via_poses, via_joints, obstacles, scenario name).
            last: None (draw the arm at the via poses), or one evaluated path:
                {"poses": (n, 7), "joints": (n, 6) [rad], and optionally "fitness", "collisions",
                "clearance" [m] for the title}.
        """
        if self.mode == "human" and not _interactive():
            if last is not None and not self._headless_warned:
                import gymnasium as gym

                gym.logger.warn(_HEADLESS_WARNING)
                self._headless_warned = True
            return None
        if self._figure is None:
            self._figure = self._new_figure()
        figure = self._figure
        figure.clear()
        ax = figure.add_subplot(projection="3d")
        figure.subplots_adjust(left=0.0, right=0.95, bottom=0.02, top=0.95)
        ax.computed_zorder = False  # draw in zorder: the path stays visible over the arm
        joints = problem.via_joints if last is None else last["joints"]
        plotting.draw_scene(
            ax,
            path=None if last is None else last["poses"],
            via_points=problem.via_poses,
            obstacles=problem.obstacles,
            robot=problem.robot,
            joints=joints,
            n_poses=self.n_poses,
        )
        ax.set_title(title(problem, last), fontsize=9)
        self._axes = ax
        if self.mode == "human":
            import matplotlib.pyplot as plt

            plt.figure(figure.number)
            plt.pause(1.0 / self.fps)
            return None
        figure.canvas.draw()
        rgba = np.asarray(figure.canvas.buffer_rgba())  # (H, W, 4) uint8
        return rgba[..., :3].copy()

    def project(self, points) -> np.ndarray:
        """Pixel coordinates (N, 2) as (column, row) in the last frame of 3-D points (N, 3) [m]."""
        if self._axes is None:
            raise RuntimeError("project() needs a rendered frame first")
        from mpl_toolkits.mplot3d import proj3d

        p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        x, y, _ = proj3d.proj_transform(p[:, 0], p[:, 1], p[:, 2], self._axes.get_proj())
        display = self._axes.transData.transform(np.column_stack([x, y]))  # (N, 2), origin bottom-left
        height = self._figure.canvas.get_width_height()[1]
        return np.column_stack([display[:, 0], height - display[:, 1]])

    def close(self) -> None:
        if self._figure is not None and self.mode == "human":
            import matplotlib.pyplot as plt

            plt.close(self._figure)
        self._figure = None
        self._axes = None


def title(problem: Any, last: dict | None) -> str:
    """The frame title: the scenario name, then the path's fitness, collisions and clearance if known."""
    parts = [str(problem.scenario.name)]
    if last is not None and "fitness" in last:
        parts.append(f"fitness {float(last['fitness']):.4f}")
        parts.append(f"{int(last['collisions'])} samples in collision")
        parts.append(f"clearance {float(last['clearance']):.3f} m")
    return "   ".join(parts)


def _interactive() -> bool:
    import matplotlib

    try:
        from matplotlib.backends import BackendFilter, backend_registry

        non_interactive = backend_registry.list_builtin(BackendFilter.NON_INTERACTIVE)
    except ImportError:  # matplotlib < 3.9
        from matplotlib.rcsetup import non_interactive_bk as non_interactive
    return matplotlib.get_backend().lower() not in {name.lower() for name in non_interactive}
