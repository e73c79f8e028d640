"""nurbs-env: the NURBS path-planning problem of a KUKA KR15 as a black-box and Gymnasium benchmark."""

from __future__ import annotations

import torch as _torch


def _warm_up_transcendentals() -> None:
    # On these machines the first multi-threaded float64 cos/sin call of a fresh process
    # was seen to return values off by ~7e-9; one small call of the kernels removes it.
    x = _torch.linspace(0.0, 6.3, 4096, dtype=_torch.float64)
    _torch.cos(x)
    _torch.sin(x)
    _torch.atan2(x, x + 1.0)


_warm_up_transcendentals()

__version__ = "0.1.0"

from . import robots, scenarios  # noqa: E402
from .problem import PathProblem, PathResult  # noqa: E402
from .envs import register_envs as _register_envs  # noqa: E402

_register_envs()

__all__ = ["PathProblem", "PathResult", "robots", "scenarios", "__version__"]
