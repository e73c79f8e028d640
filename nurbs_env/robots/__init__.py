"""Robot models: the :class:`Robot` dataclass (batched FK, Jacobian, IK, RNEA) and the paper's KR15."""

from __future__ import annotations

from .kr15 import PAPER_VIA_JOINTS, kr15, kr15_urdf
from .robot import IKResult, Robot

__all__ = ["Robot", "IKResult", "kr15", "kr15_urdf", "PAPER_VIA_JOINTS"]
