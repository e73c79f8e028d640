"""Comparison statistics against numpy / scipy and hand-computed values."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.stats import mannwhitneyu

from nurbs_env.study import stats


def test_summary_matches_numpy():
    x = np.random.default_rng(0).normal(size=37)
    s = stats.summary(x)
    q1, med, q3 = np.percentile(x, [25, 50, 75])
    assert (s["q1"], s["median"], s["q3"]) == (q1, med, q3)
    assert s["iqr"] == pytest.approx(q3 - q1) and s["n"] == 37
    assert s["std"] == pytest.approx(np.std(x, ddof=1)) and s["max"] == x.max()
    assert math.isnan(stats.summary([])["median"])


def test_band_is_per_iteration_quartiles():
    c = np.arange(12.0).reshape(4, 3)  # 4 runs, 3 iterations
    med, q1, q3 = stats.band(c)
    np.testing.assert_allclose(med, np.median(c, axis=0))
    np.testing.assert_allclose(q1, np.percentile(c, 25, axis=0))
    np.testing.assert_allclose(q3, np.percentile(c, 75, axis=0))
    with pytest.raises(ValueError, match=r"\(R, T\)"):
        stats.band(np.zeros(3))


def test_first_reach_and_rate():
    ev, best = [20, 40, 60, 80], [0.01, 0.02, 0.02, 0.03]
    assert stats.first_reach(ev, best, 0.02) == 40
    assert stats.first_reach(ev, best, 0.031) == math.inf
    assert stats.first_reach(ev, best, 0.0) == 20
    assert stats.rate([True, False, True, True]) == 0.75
    with pytest.raises(ValueError, match="same shape"):
        stats.first_reach([1, 2], [1.0], 1.0)


def test_mann_whitney_and_effect_size():
    a, b = [0.040, 0.041, 0.043, 0.035], [0.034, 0.036, 0.035, 0.033, 0.030]
    res = stats.mann_whitney(a, b)
    ref = mannwhitneyu(a, b, alternative="two-sided")
    assert res["U"] == ref.statistic and res["p"] == ref.pvalue
    # A12 by hand: pairs (a_i > b_j) + ties / 2 over 20 pairs; a=0.035 beats 0.034, 0.033, 0.030, ties one
    assert res["A12"] == pytest.approx((5 + 5 + 5 + 3 + 0.5) / 20)
    same = stats.mann_whitney([1.0, 1.0], [1.0, 1.0, 1.0])
    assert same["p"] == 1.0 and same["A12"] == 0.5
    assert math.isnan(stats.mann_whitney([], [1.0])["p"])


@pytest.mark.parametrize("n1,n2", [(3, 3), (4, 4), (5, 7), (10, 10)])
def test_min_p_value_is_that_of_perfectly_separated_samples(n1, n2):
    exact = mannwhitneyu(np.arange(n1) + 100.0, np.arange(n2), alternative="two-sided", method="exact").pvalue
    assert stats.min_p_value(n1, n2) == pytest.approx(exact, rel=1e-12)


def test_largest_gap_split_finds_two_clusters():
    rng = np.random.default_rng(1)
    x = np.concatenate([0.035 + 0.0005 * rng.random(6), 0.042 + 0.0005 * rng.random(4)])
    split = stats.largest_gap_split(x)
    assert split["n_low"] == 6 and split["n_high"] == 4
    assert 0.0355 < split["threshold"] < 0.042 and split["gap_ratio"] > 10
    assert split["median_low"] == pytest.approx(np.median(x[:6]))
    assert stats.largest_gap_split([1.0, 2.0, 3.0]) is None
