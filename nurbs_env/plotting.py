"""Scene drawing shared by the env's renderer and the study's path figures (matplotlib).

:func:`draw_scene` draws, on a given matplotlib axes, the arm at a few poses (its links as the
polyline through ``robot.joint_origins``), the sampled path, the via points and the obstacle
cylinders. A 3-D axes (``projection="3d"``) gets the 3-D scene; a 2-D axes gets its projection on
one coordinate plane (``plane="xy"``, ``"xz"`` or ``"yz"``), as in the paper's 2-D path figures.

matplotlib is an optional dependency (``pip install nurbs-env[plot]``), imported by the caller
who makes the axes; this module imports it only inside its functions. It never selects a
backend, never calls pyplot and never writes files.
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["ARM_COLOR", "OBSTACLE_COLOR", "PATH_COLOR", "VIA_COLOR", "draw_scene", "scene_limits"]

PATH_COLOR = "#ff00ff"  # pure magenta: appears nowhere else in a scene (the env's render test looks for it)
VIA_COLOR = "#1f3bb3"
ARM_COLOR = "#404040"
OBSTACLE_COLOR = "#f28e2b"

_PLANES = {"xy": (0, 1), "xz": (0, 2), "yz": (1, 2)}


def draw_scene(
    ax: Any,
    *,
    path=None,
    via_points=None,
    obstacles=None,
    robot: Any = None,
    joints=None,
    n_poses: int = 4,
    plane: str = "xy",
    path_color: str = PATH_COLOR,
    label: str | None = None,
    set_limits: bool = True,
) -> dict[str, list]:
    """Draw the arm, the path, the via points and the obstacles on ``ax``.

    Every argument but ``ax`` is optional: draw only what is given. Arrays may be numpy or torch
    (moved to the CPU), any float dtype.

    Args:
        ax: a matplotlib axes: 3-D (``fig.add_subplot(projection="3d")``) or 2-D.
        path: (n, 3) path positions [m], or (n, 7) poses (xyz + quaternion; xyz are drawn).
        via_points: (K, 3) via positions [m], or (K, 7) via poses.
        obstacles: (M, 5) cylinders (x0, y0, r, z_min, z_max) [m], their axes along z.
        robot: a :class:`~nurbs_env.robots.Robot`; with ``joints``, the arm is drawn.
        joints: (n, 6) joint angles [rad] along the path; the arm is drawn at ``n_poses`` of them,
            evenly spaced from first to last (all of them if n <= n_poses), darker later.
        n_poses: how many arm poses to draw (>= 1).
        plane: for a 2-D axes, the coordinate plane to project on: "xy", "xz" or "yz".
        path_color: the path's colour (default :data:`PATH_COLOR`).
        label: legend label of the path (None: no label).
        set_limits: fit equal-scale axis limits around everything drawn.

    Returns:
        The artists drawn, by kind: {"arm": [...], "path": [...], "via": [...], "obstacles": [...]}.

    Raises:
        ValueError: a wrong shape, ``joints`` without ``robot``, ``n_poses`` < 1 or an unknown plane.
    """
    is_3d = hasattr(ax, "get_zlim")
    if not is_3d and plane not in _PLANES:
        raise ValueError(f"plane must be one of {tuple(_PLANES)}; got {plane!r}")
    if isinstance(n_poses, bool) or not isinstance(n_poses, (int, np.integer)) or n_poses < 1:
        raise ValueError(f"n_poses must be an int >= 1; got {n_poses!r}")
    axes = (0, 1, 2) if is_3d else _PLANES[plane]
    path_xyz = _points("path", path)
    via_xyz = _points("via_points", via_points)
    cylinders = _array("obstacles", obstacles, (None, 5))
    arm = _arm_points(robot, joints, n_poses)  # (P, dof + 1, 3) or None
    artists: dict[str, list] = {"arm": [], "path": [], "via": [], "obstacles": []}
    extent: list[np.ndarray] = []  # (., 3) points to fit the limits to

    if cylinders is not None:
        for x0, y0, r, z0, z1 in cylinders:
            artists["obstacles"] += _draw_cylinder(ax, is_3d, axes, x0, y0, r, z0, z1)
            extent.append(np.array([[x0 - r, y0 - r, z0], [x0 + r, y0 + r, z1]]))
    if arm is not None:
        shades = np.linspace(0.35, 1.0, arm.shape[0])  # (P,) later poses darker
        for pose, shade in zip(arm, shades):
            (line,) = ax.plot(
                *(pose[:, a] for a in axes), "-o", color=ARM_COLOR, alpha=float(shade),
                linewidth=2.5, markersize=3, zorder=2,
            )
            artists["arm"].append(line)
        extent.append(arm.reshape(-1, 3))
    if path_xyz is not None:
        (line,) = ax.plot(*(path_xyz[:, a] for a in axes), "-", color=path_color, linewidth=2.0, zorder=4, label=label)
        artists["path"].append(line)
        extent.append(path_xyz)
    if via_xyz is not None:
        (line,) = ax.plot(
            *(via_xyz[:, a] for a in axes), "D", color=VIA_COLOR, markersize=5, linestyle="none", zorder=5
        )
        artists["via"].append(line)
        extent.append(via_xyz)
    names = "xyz"
    ax.set_xlabel(f"{names[axes[0]]} [m]")
    ax.set_ylabel(f"{names[axes[1]]} [m]")
    if is_3d:
        ax.set_zlabel("z [m]")
    if set_limits and extent:
        lo, hi = scene_limits(np.concatenate(extent))
        ax.set_xlim(lo[axes[0]], hi[axes[0]])
        ax.set_ylim(lo[axes[1]], hi[axes[1]])
        if is_3d:
            ax.set_zlim(lo[2], hi[2])
            ax.set_box_aspect((1.0, 1.0, 1.0))
        else:
            ax.set_aspect("equal", adjustable="box")
    return artists


def scene_limits(points, margin: float = 0.05) -> tuple[np.ndarray, np.ndarray]:
    """Equal-scale axis limits (lower (3,), upper (3,)) [m] around points (N, 3): a cube.

    The cube is centred on the points' bounding box, its side the box's largest side plus
    ``margin`` [m] on each end.
    """
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    lo, hi = p.min(axis=0), p.max(axis=0)  # (3,)
    centre = 0.5 * (lo + hi)
    half = 0.5 * float((hi - lo).max()) + margin
    return centre - half, centre + half


def _draw_cylinder(ax, is_3d: bool, axes: tuple[int, ...], x0, y0, r, z0, z1) -> list:
    from matplotlib.patches import Circle, Rectangle

    if is_3d:
        theta = np.linspace(0.0, 2.0 * np.pi, 33)  # (33,)
        z = np.array([z0, z1])  # (2,)
        xs = x0 + r * np.cos(theta)[None, :].repeat(2, axis=0)  # (2, 33)
        ys = y0 + r * np.sin(theta)[None, :].repeat(2, axis=0)  # (2, 33)
        zs = z[:, None].repeat(theta.size, axis=1)  # (2, 33)
        surface = ax.plot_surface(xs, ys, zs, color=OBSTACLE_COLOR, alpha=0.35, linewidth=0, shade=False, zorder=1)
        rims = [ax.plot(xs[i], ys[i], zs[i], color=OBSTACLE_COLOR, linewidth=1.0, zorder=1)[0] for i in range(2)]
        return [surface, *rims]
    if axes == (0, 1):
        patch = Circle((x0, y0), r, color=OBSTACLE_COLOR, alpha=0.35, zorder=1)
    else:
        centre = x0 if axes[0] == 0 else y0
        patch = Rectangle((centre - r, z0), 2.0 * r, z1 - z0, color=OBSTACLE_COLOR, alpha=0.35, zorder=1)
    ax.add_patch(patch)
    return [patch]


def _arm_points(robot, joints, n_poses: int):
    if joints is None:
        return None
    if robot is None:
        raise ValueError("joints were given without robot: the arm needs robot.joint_origins")
    q = _array("joints", joints, (None, None))
    pick = np.unique(np.linspace(0, q.shape[0] - 1, min(n_poses, q.shape[0])).round().astype(int))  # (P,)
    import torch

    if q.shape[1] != robot.dof:
        raise ValueError(f"joints must have shape (n, {robot.dof}) for this robot; got shape {q.shape}")
    qt = torch.as_tensor(q[pick], dtype=robot.dtype, device=robot.device)  # (P, dof)
    origins = robot.joint_origins(qt)  # (P, dof + 1, 3)
    return origins.detach().to("cpu", torch.float64).numpy()


def _points(name: str, x):
    a = _array(name, x, (None, None))
    if a is None:
        return None
    if a.shape[1] not in (3, 7):
        raise ValueError(f"{name} must have shape (N, 3) positions or (N, 7) poses; got shape {a.shape}")
    return a[:, :3]


def _array(name: str, x, shape: tuple[int | None, ...]):
    if x is None:
        return None
    if hasattr(x, "detach"):
        x = x.detach().cpu().numpy()
    a = np.asarray(x, dtype=np.float64)
    if a.ndim != len(shape) or any(s is not None and s != d for s, d in zip(shape, a.shape)):
        want = "(" + ", ".join("N" if s is None else str(s) for s in shape) + ")"
        raise ValueError(f"{name} must have shape {want}; got shape {a.shape}")
    return a
