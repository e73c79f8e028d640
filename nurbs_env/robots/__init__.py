"""Robot models: the :class:`Robot` dataclass (batched FK, Jacobian, IK, RNEA) and the paper's KR15."""

from __future__ import annotations

from . import _warm_up  # noqa: F401  first: one cos/sin call before any kernel runs (see there)
from .kr15 import PAPER_VIA_JOINTS, kr15, kr15_urdf
from .robot import IKResult, Robot

__all__ = ["Robot", "IKResult", "kr15", "kr15_urdf", "PAPER_VIA_JOINTS"]
