"""Shape-level statistics on synthetic data with known answers."""
import numpy as np
import pytest
from scipy import stats

from perifem.studies.statistics import (benjamini_hochberg, bootstrap_ci, correlation_test, holm, mean_std,
                                       permutation_test)


def test_bootstrap_interval_covers_the_true_mean_at_its_level():
    rng = np.random.default_rng(7)
    covered = []
    for k in range(300):
        ci = bootstrap_ci(rng.normal(2.0, 1.0, 40), n_boot=2000, seed=k)
        covered.append(ci.low <= 2.0 <= ci.high)
        assert ci.low < ci.estimate < ci.high
    assert 0.90 < np.mean(covered) < 0.98  # nominal 0.95 (percentile bootstrap, n = 40)
    # its width shrinks like 1/sqrt(n): four times the runs, half the width
    w = [np.mean([(lambda c: c.high - c.low)(bootstrap_ci(rng.normal(0, 1, n), n_boot=2000, seed=k))
                  for k in range(40)]) for n in (25, 100)]
    assert w[0] / w[1] == pytest.approx(2.0, rel=0.1)


def test_permutation_test_exact_and_sampled():
    # three runs against three: the observed split is the most extreme of C(6, 3) = 20
    assert permutation_test([4, 5, 6], [1, 2, 3], alternative="greater") == pytest.approx(1 / 20)
    assert permutation_test([4, 5, 6], [1, 2, 3]) == pytest.approx(2 / 20)
    assert permutation_test([1, 2, 3], [4, 5, 6], alternative="less") == pytest.approx(1 / 20)
    # same distribution: p is uniform, so about 5% of the tests fall below 0.05
    rng = np.random.default_rng(3)
    p = np.array([permutation_test(rng.normal(size=10), rng.normal(size=10), n_perm=500, seed=k)
                  for k in range(300)])
    assert 0.02 < np.mean(p < 0.05) < 0.09
    # a shift of 1.5 standard deviations with 10 runs each is found
    assert permutation_test(rng.normal(1.5, 1, 10), rng.normal(0, 1, 10), n_perm=2000) < 0.05


def test_rank_correlation_test():
    rho, p = correlation_test([1, 2, 3, 4, 5, 6], [2, 3, 5, 7, 11, 13], alternative="greater")
    assert rho == pytest.approx(1.0) and p == pytest.approx(1 / 720)  # exact: one of 6! orderings
    rho, p = correlation_test([1, 2, 3, 4, 5, 6], [6, 5, 4, 3, 2, 1])
    assert rho == pytest.approx(-1.0) and p == pytest.approx(2 / 720)
    rng = np.random.default_rng(1)
    x = rng.normal(size=30)
    rho, p = correlation_test(x, x + 0.3 * rng.normal(size=30), n_perm=2000)
    assert rho > 0.8 and p < 0.01
    with pytest.raises(ValueError, match="constant"):
        correlation_test([1, 2, 3], [4, 4, 4])


def test_multiple_test_corrections_on_a_textbook_example():
    p = [0.01, 0.04, 0.03, 0.005]
    np.testing.assert_allclose(holm(p), [0.03, 0.06, 0.06, 0.02])
    np.testing.assert_allclose(benjamini_hochberg(p), [0.02, 0.04, 0.04, 0.02])
    assert holm([0.9, 0.8]).max() == 1.0  # capped at 1
    with pytest.raises(ValueError, match="finite"):
        holm([0.1, np.nan])


def test_design_helpers():
    from perifem.studies.design import box_width, grains_for_aspect, replicate_seed

    seeds = {(s, k): replicate_seed(s, k) for s in ("cross hook=0.5", "cross hook=1", "pacman") for k in range(10)}
    assert len(set(seeds.values())) == 30 and all(0 <= v < 2**31 for v in seeds.values())  # all different
    assert replicate_seed("pacman", 3) == seeds["pacman", 3]  # reproducible
    assert box_width(2e-3, 18) == pytest.approx(0.036)
    n = grains_for_aspect(1.2e-6, 0.036, 1.0, 0.3)
    assert n == round(0.3 * 0.036**2 / 1.2e-6) and abs(n * 1.2e-6 / (0.3 * 0.036) / 0.036 - 1) < 0.01


def test_mean_std_is_the_sample_deviation_and_skips_missing_runs():
    assert mean_std([1.0, None, 3.0]) == (2.0, pytest.approx(np.sqrt(2.0)))  # ddof = 1: ((1)^2 + (1)^2) / 1
    assert mean_std([5.0]) == (5.0, 0.0)
    assert all(np.isnan(mean_std([None])))


def test_spearman_range_is_the_reach_of_bounded_shifts():
    from perifem.studies.statistics import spearman_range
    x = np.arange(5.0)
    y = np.arange(5.0)  # spaced 1: no two can swap while each moves less than 0.5
    assert spearman_range(x, y, 0.0) == pytest.approx((1.0, 1.0))
    assert spearman_range(x, y, 0.49) == pytest.approx((1.0, 1.0))
    # at 0.5 neighbours may swap, at most two disjoint pairs at once: 1 - 6 * 4 / (5 * 24) = 0.8
    assert spearman_range(x, y, 0.5) == pytest.approx((0.8, 1.0))
    assert spearman_range(x, y, 10.0) == pytest.approx((-1.0, 1.0))
    # against sampled shifts: the range holds every sampled rho and is reached
    rng = np.random.default_rng(3)
    u, v = rng.random(6), rng.random(6)
    lo, hi = spearman_range(u, v, 0.08)
    ranks = np.argsort(np.argsort(v + rng.uniform(-0.08, 0.08, (50_000, 6)), axis=1), axis=1) - 2.5
    ru = stats.rankdata(u) - 3.5
    sampled = ranks @ ru / np.sqrt((ranks[0] ** 2).sum() * (ru ** 2).sum())
    assert lo - 1e-12 <= min(sampled) and max(sampled) <= hi + 1e-12
    assert min(sampled) == pytest.approx(lo) and max(sampled) == pytest.approx(hi)
    with pytest.raises(ValueError, match="shift"):
        spearman_range(x, y, -1.0)
