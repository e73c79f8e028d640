"""One small call of torch's float64 cos, sin and atan2, made when this module is imported.

On the machines this package was first built on, the first multi-threaded float64 cos/sin call of
a fresh process was seen to return values off by ~7e-9 (then never again); the kernels take cos and
sin of joint angles and the tests hold them to pinocchio at 1e-9, so the first call is made here, on
a throw-away input, before any result depends on it. It runs when :mod:`nurbs_env.robots` is
imported (every FK, Jacobian, IK and RNEA goes through it), not at ``import nurbs_env``.
"""

from __future__ import annotations

import torch


def warm_up_transcendentals() -> None:
    """Call float64 cos, sin and atan2 once on 4096 values (about 0.1 ms)."""
    x = torch.linspace(0.0, 6.3, 4096, dtype=torch.float64)
    torch.cos(x)
    torch.sin(x)
    torch.atan2(x, x + 1.0)


warm_up_transcendentals()
