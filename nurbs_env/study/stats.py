"""Comparison statistics over the runs of a study: quartiles, bands, targets, significance.

All functions take plain numpy arrays (one value per run, or ``(R, T)`` curves of R runs over T
iterations) and return plain floats / dicts, so tables, figures and the report share one source.
Fitness is maximised here (fitness = 1 / (1 + f)); the optimisers minimise f.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np


def summary(values: Sequence[float]) -> dict[str, float]:
    """``n, median, q1, q3, iqr, mean, std, min, max`` of ``values`` (R,); NaN entries when R = 0."""
    x = np.asarray(values, dtype=np.float64).ravel()
    if x.size == 0:
        nan = float("nan")
        return dict(n=0, median=nan, q1=nan, q3=nan, iqr=nan, mean=nan, std=nan, min=nan, max=nan)
    q1, med, q3 = np.percentile(x, [25.0, 50.0, 75.0])
    return dict(n=int(x.size), median=float(med), q1=float(q1), q3=float(q3), iqr=float(q3 - q1),
                mean=float(x.mean()), std=float(x.std(ddof=1)) if x.size > 1 else 0.0,
                min=float(x.min()), max=float(x.max()))


def band(curves: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Median and inter-quartile band over runs of ``curves`` (R, T) -> three arrays (T,)."""
    c = np.asarray(curves, dtype=np.float64)
    if c.ndim != 2 or c.shape[0] == 0:
        raise ValueError(f"curves must have shape (R, T) with R >= 1; got shape {c.shape}")
    q1, med, q3 = np.percentile(c, [25.0, 50.0, 75.0], axis=0)  # (T,) each
    return med, q1, q3


def first_reach(x: Sequence[float], y: Sequence[float], target: float) -> float:
    """The first ``x`` at which ``y`` reaches ``target`` (``y >= target``); ``inf`` if it never does.

    Args:
        x: (T,) e.g. evaluations or iterations, increasing.
        y: (T,) e.g. best-so-far fitness.
    """
    xs, ys = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
    if xs.shape != ys.shape:
        raise ValueError(f"x and y must have the same shape; got {xs.shape} and {ys.shape}")
    hits = np.flatnonzero(ys >= target)
    return float(xs[hits[0]]) if hits.size else math.inf


def rate(flags: Sequence[bool]) -> float:
    """Fraction of true flags (NaN for none)."""
    f = np.asarray(flags, dtype=bool)
    return float(f.mean()) if f.size else float("nan")


def mann_whitney(a: Sequence[float], b: Sequence[float]) -> dict[str, float]:
    """Two-sided Mann-Whitney U test of ``a`` against ``b`` (scipy); NaN when a side is empty.

    Returns ``U`` (statistic of ``a``), ``p``, and the effect size ``A12`` = P(a > b) + P(a = b) / 2
    (Vargha-Delaney), 0.5 meaning no difference.
    """
    from scipy.stats import mannwhitneyu

    xa, xb = np.asarray(a, dtype=np.float64).ravel(), np.asarray(b, dtype=np.float64).ravel()
    if xa.size == 0 or xb.size == 0:
        return dict(U=float("nan"), p=float("nan"), A12=float("nan"))
    greater = (xa[:, None] > xb[None, :]).mean()  # (Ra, Rb) pairwise comparisons
    ties = (xa[:, None] == xb[None, :]).mean()
    if np.all(xa == xa[0]) and np.all(xb == xa[0]):
        return dict(U=float(xa.size * xb.size / 2), p=1.0, A12=0.5)
    res = mannwhitneyu(xa, xb, alternative="two-sided")
    return dict(U=float(res.statistic), p=float(res.pvalue), A12=float(greater + ties / 2))


def min_p_value(n1: int, n2: int) -> float:
    """The smallest two-sided p-value an exact Mann-Whitney test can give for samples n1, n2."""
    if n1 < 1 or n2 < 1:
        return float("nan")
    return min(1.0, 2.0 / math.comb(n1 + n2, n1))


def largest_gap_split(values: Sequence[float]) -> dict[str, float] | None:
    """Split sorted ``values`` at their largest gap, to describe a bimodal distribution.

    Returns ``None`` for fewer than 4 values, else ``threshold`` (midpoint of the gap), ``gap``,
    ``gap_ratio`` (the gap over the median spacing of the sorted values; large means two clusters),
    and the size and median of the ``low`` and ``high`` groups.
    """
    x = np.sort(np.asarray(values, dtype=np.float64).ravel())
    if x.size < 4:
        return None
    gaps = np.diff(x)  # (R - 1,)
    i = int(np.argmax(gaps))
    spacing = float(np.median(gaps))
    low, high = x[: i + 1], x[i + 1:]
    return dict(threshold=float((x[i] + x[i + 1]) / 2), gap=float(gaps[i]),
                gap_ratio=float(gaps[i] / spacing) if spacing > 0 else math.inf,
                n_low=int(low.size), median_low=float(np.median(low)),
                n_high=int(high.size), median_high=float(np.median(high)))
