"""Observers for :func:`optimizers.minimize`: the optimisers never print, these may.

A callback is ``callback(status: optimizers.Status) -> bool | None`` (``True`` stops the run);
an optional ``close()`` is called once when the run ends.
"""

from __future__ import annotations

from typing import Any

from .base import Status

__all__ = ["ProgressBar", "progress_bar"]


class ProgressBar:
    """A tqdm bar over the evaluation budget, showing the best value so far.

    The bar is created on the first status (its total is the run's budget) and closed by
    ``close()``. ``tqdm_kwargs`` go to ``tqdm.tqdm`` (e.g. ``desc=``, ``file=``, ``disable=``).
    """

    def __init__(self, **tqdm_kwargs: Any) -> None:
        self.tqdm_kwargs = {"unit": "eval", "dynamic_ncols": True, **tqdm_kwargs}
        self.bar = None
        self._n = 0

    def __call__(self, status: Status) -> None:
        if self.bar is None:
            from tqdm import tqdm

            self.bar = tqdm(total=status.budget, **self.tqdm_kwargs)
        self.bar.update(status.evaluations - self._n)
        self._n = status.evaluations
        self.bar.set_postfix(best=f"{status.f_best:.6g}", refresh=False)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
            self.bar = None
        self._n = 0


def progress_bar(**tqdm_kwargs: Any) -> ProgressBar:
    """A :class:`ProgressBar` callback: ``minimize(f, opt, budget, callbacks=[progress_bar()])``."""
    return ProgressBar(**tqdm_kwargs)
