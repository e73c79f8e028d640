"""Rank statistics over a suite (Demšar 2006): mean ranks, the Friedman test, Holm-corrected pairwise
Wilcoxon signed-rank tests and the Nemenyi critical difference.

The table is ``values (N, k)``: one row (block) per scenario, one column per optimiser, each entry a
performance to MAXIMISE (here the median final best fitness over the seeds). Rank 1 is the best;
ties get the average rank.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np


def _check(values) -> np.ndarray:
    v = np.asarray(values, dtype=np.float64)
    if v.ndim != 2 or v.shape[0] < 1 or v.shape[1] < 2 or not np.all(np.isfinite(v)):
        raise ValueError(f"values must be a finite (N blocks, k >= 2 optimisers) table; got shape {v.shape}")
    return v


def ranks(values) -> np.ndarray:
    """(N, k) rank of each optimiser within each block: 1 = highest value, ties averaged."""
    from scipy.stats import rankdata

    return rankdata(-_check(values), axis=1)


def friedman(values) -> dict:
    """Friedman's chi-square test of ``values (N, k)``, with the correction for ties.

    ``chi2 = (12 / (N k (k + 1)) sum_j R_j^2 - 3 N (k + 1)) / (1 - sum (t^3 - t) / (N (k^3 - k)))``
    with R_j the rank sums and t the sizes of the tied groups; p from chi-square with k - 1 degrees
    of freedom. Returns ``statistic``, ``p``, ``mean_ranks`` (k,), ``n_blocks``, ``k``.
    """
    from scipy.stats import chi2

    v = _check(values)
    n, k = v.shape
    r = ranks(v)  # (N, k)
    rank_sums = r.sum(axis=0)  # (k,)
    ties = 0.0
    for row in v:
        _, counts = np.unique(row, return_counts=True)
        ties += float((counts ** 3 - counts).sum())
    correction = 1.0 - ties / (n * (k ** 3 - k))
    stat = (12.0 / (n * k * (k + 1)) * float((rank_sums ** 2).sum()) - 3.0 * n * (k + 1))
    stat = stat / correction if correction > 0 else math.nan
    return {"statistic": float(stat), "p": float(chi2.sf(stat, k - 1)) if math.isfinite(stat) else math.nan,
            "mean_ranks": r.mean(axis=0), "n_blocks": n, "k": k}


def holm(p_values: Sequence[float]) -> np.ndarray:
    """Holm's step-down adjustment: ``p_(i) -> max_{j <= i} min(1, (m - j + 1) p_(j))`` in sorted order."""
    p = np.asarray(p_values, dtype=np.float64)
    order = np.argsort(p, kind="stable")
    m = p.size
    adjusted = np.minimum(1.0, np.maximum.accumulate((m - np.arange(m)) * p[order]))
    out = np.empty(m)
    out[order] = adjusted
    return out


def pairwise_wilcoxon(values, labels: Sequence[str]) -> list[dict]:
    """Two-sided Wilcoxon signed-rank test (scipy) of every pair of columns over the blocks, with
    Holm-adjusted p-values; rows ``a, b, wins_a, wins_b, ties, p, p_holm``."""
    from scipy.stats import wilcoxon

    v = _check(values)
    rows = []
    for i in range(v.shape[1]):
        for j in range(i + 1, v.shape[1]):
            d = v[:, i] - v[:, j]
            p = 1.0 if np.all(d == 0) else float(wilcoxon(v[:, i], v[:, j], zero_method="wilcox").pvalue)
            rows.append({"a": labels[i], "b": labels[j], "wins_a": int((d > 0).sum()), "wins_b": int((d < 0).sum()),
                         "ties": int((d == 0).sum()), "p": p})
    for row, adj in zip(rows, holm([r["p"] for r in rows])):
        row["p_holm"] = float(adj)
    return rows


def critical_difference(k: int, n_blocks: int, alpha: float = 0.05) -> float:
    """Nemenyi's critical difference of mean ranks: ``q_alpha sqrt(k (k + 1) / (6 N))`` with ``q_alpha``
    the studentized range quantile over sqrt(2) (Demšar's Table 5: 2.343 for k = 3 at 0.05)."""
    from scipy.stats import studentized_range

    q = float(studentized_range.ppf(1.0 - alpha, k, np.inf)) / math.sqrt(2.0)
    return q * math.sqrt(k * (k + 1) / (6.0 * n_blocks))
