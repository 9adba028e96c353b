"""Shape-level statistics: bootstrap confidence intervals, permutation tests, multiple testing.

A study's unit of replication is the run (one seed of one shape); these functions take the
per-run values. All resampling is seeded (numpy's default generator) and vectorised.

* :func:`mean_std`: mean and sample standard deviation (ddof = 1) of per-run values.
* :func:`bootstrap_ci`: percentile bootstrap interval of a statistic (default the mean).
* :func:`permutation_test`: two-sample test of a difference in means, by relabelling the runs;
  exact (every relabelling) when there are at most ``n_perm`` of them.
* :func:`correlation_test`: permutation test of Spearman's rank correlation (a trend of a measure
  against a shape parameter such as I), exact for few points.
* :func:`spearman_range`: the smallest and largest Spearman rho that values each moved by at
  most a given shift can have (is a trend robust to a systematic error of that size?).
* :func:`trend`: Spearman's rank correlation (asymptotic p) and the least-squares slope with its
  standard error, for tables of many measures against one shape parameter.
* :func:`holm` and :func:`benjamini_hochberg`: p-values adjusted for the number of tests
  (family-wise error and false discovery rate).

p-values of sampled permutations are (1 + #{T* at least as extreme}) / (1 + n_perm), never 0.
"""
from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np
from scipy import stats


@dataclass(frozen=True)
class Interval:
    """A point estimate with its confidence interval."""

    estimate: float
    low: float
    high: float
    level: float


def _sample(values, name: str, minimum: int = 1) -> np.ndarray:
    x = np.asarray(values, float).ravel()
    if len(x) < minimum or not np.all(np.isfinite(x)):
        raise ValueError(f"{name}: need at least {minimum} finite values, got {len(x)} "
                         f"({np.count_nonzero(~np.isfinite(x))} not finite)")
    return x


def mean_std(values: Sequence[float | None]) -> tuple[float, float]:
    """Mean and sample standard deviation (ddof = 1; 0 for one value) of the values that are not None.

    Both are NaN when no value is given: a measure no run recorded.
    """
    v = np.array([x for x in values if x is not None], float)
    if not len(v):
        return math.nan, math.nan
    return float(v.mean()), float(v.std(ddof=1)) if len(v) > 1 else 0.0


def bootstrap_ci(values, statistic: Callable[[np.ndarray], np.ndarray] = np.mean, *, level: float = 0.95,
                 n_boot: int = 10_000, seed: int = 0) -> Interval:
    """Percentile bootstrap confidence interval.

    Parameters
    ----------
    values : array-like, shape (n,)
        Per-run values (n >= 2).
    statistic : callable
        Takes an array (..., n) and reduces the last axis (numpy style, ``axis=-1`` given).
    level : float
        Confidence level in (0, 1).
    n_boot, seed
        Resamples and the generator's seed.
    """
    x = _sample(values, "bootstrap_ci values", 2)
    if not 0 < level < 1:
        raise ValueError(f"level = {level!r} must be in (0, 1)")
    rng = np.random.default_rng(seed)
    boot = statistic(x[rng.integers(0, len(x), (n_boot, len(x)))], axis=-1)
    lo, hi = np.quantile(boot, [(1 - level) / 2, (1 + level) / 2])
    return Interval(float(statistic(x, axis=-1)), float(lo), float(hi), level)


def _p_value(observed: float, null: np.ndarray, alternative: str, exact: bool) -> float:
    if alternative == "greater":
        hits = np.count_nonzero(null >= observed - 1e-12 * abs(observed))
    elif alternative == "less":
        hits = np.count_nonzero(null <= observed + 1e-12 * abs(observed))
    elif alternative == "two-sided":
        hits = np.count_nonzero(np.abs(null) >= abs(observed) * (1 - 1e-12))
    else:
        raise ValueError(f"alternative = {alternative!r}: expected 'two-sided', 'greater' or 'less'")
    return hits / len(null) if exact else (1 + hits) / (1 + len(null))


def permutation_test(a, b, *, alternative: str = "two-sided", n_perm: int = 10_000, seed: int = 0) -> float:
    """p-value of the difference in means mean(a) - mean(b) under random relabelling of the runs.

    ``alternative``: "two-sided", "greater" (mean(a) > mean(b)) or "less". Exact when the
    number of relabellings C(n_a + n_b, n_a) is at most ``n_perm``.
    """
    x, y = _sample(a, "permutation_test a"), _sample(b, "permutation_test b")
    pooled, na = np.concatenate([x, y]), len(x)
    n = len(pooled)
    if math.comb(n, na) <= n_perm:
        idx = np.array(list(itertools.combinations(range(n), na)))
        mask = np.zeros((len(idx), n), dtype=bool)
        mask[np.arange(len(idx))[:, None], idx] = True
        exact = True
    else:
        rng = np.random.default_rng(seed)
        mask = np.argsort(rng.random((n_perm, n)), axis=1) < na
        exact = False
    total = pooled.sum()
    sa = mask @ pooled
    null = sa / na - (total - sa) / (n - na)
    return _p_value(float(x.mean() - y.mean()), null, alternative, exact)


def correlation_test(x, y, *, alternative: str = "two-sided", n_perm: int = 10_000, seed: int = 0
                     ) -> tuple[float, float]:
    """Spearman's rank correlation of ``y`` against ``x`` and its permutation p-value.

    Exact (every permutation of ``y``) for n! <= ``n_perm``. Ties get average ranks.
    """
    u, v = _sample(x, "correlation_test x", 3), _sample(y, "correlation_test y", 3)
    if len(u) != len(v):
        raise ValueError(f"correlation_test: x has {len(u)} values, y {len(v)}")
    ru, rv = stats.rankdata(u), stats.rankdata(v)
    ru, rv = (ru - ru.mean()) / np.linalg.norm(ru - ru.mean()), rv - rv.mean()
    scale = np.linalg.norm(rv)
    if scale == 0 or not np.isfinite(ru).all():
        raise ValueError("correlation_test: x or y is constant")
    rv = rv / scale
    n = len(u)
    if math.factorial(n) <= n_perm:
        perms = np.array(list(itertools.permutations(range(n))))
        exact = True
    else:
        perms = np.argsort(np.random.default_rng(seed).random((n_perm, n)), axis=1)
        exact = False
    null = rv[perms] @ ru
    rho = float(ru @ rv)
    return rho, _p_value(rho, null, alternative, exact)


def spearman_range(x, y, shift: float) -> tuple[float, float]:
    """The smallest and largest Spearman rho of ``y`` against ``x`` over every ordering of ``y``
    that moving each value by at most ``shift`` (>= 0, same units as ``y``) can give.

    Two values keep their order unless they are within ``2 shift`` of each other; an ordering is
    reachable exactly when every pair it puts in order ``i`` before ``j`` has
    ``y_i - shift <= y_j + shift`` (the orderings of intervals), and all of those are searched
    (at most n! of them). Ties in ``x`` get average ranks; ``y``'s reachable orderings are strict.
    """
    u, v = _sample(x, "spearman_range x", 3), _sample(y, "spearman_range y", 3)
    if len(u) != len(v):
        raise ValueError(f"spearman_range: x has {len(u)} values, y {len(v)}")
    if not shift >= 0:
        raise ValueError(f"spearman_range: shift = {shift} must be >= 0")
    ru = stats.rankdata(u)
    ru = (ru - ru.mean()) / np.linalg.norm(ru - ru.mean())
    n = len(v)
    ranks = np.arange(n) - (n - 1) / 2.0
    ranks /= np.linalg.norm(ranks)
    lo, hi = np.inf, -np.inf
    order: list[int] = []
    left = set(range(n))

    def place() -> None:  # depth-first over the reachable orderings, lowest value first
        nonlocal lo, hi
        if not left:
            rho = float(ranks @ ru[order])
            lo, hi = min(lo, rho), max(hi, rho)
            return
        for j in sorted(left):  # j next: below every value still left, once each is moved
            if all(v[j] - shift <= v[i] + shift for i in left):
                order.append(j), left.remove(j)
                place()
                order.pop(), left.add(j)

    place()
    return lo, hi


def trend(x: Sequence[float], y: Sequence[float]) -> dict:
    """Spearman's rank correlation of ``y`` on ``x`` with scipy's p-value, and the least-squares
    slope of ``y`` on ``x`` with its standard error and p-value; pairs with a non-finite member are
    dropped.

    Returns ``n``, ``spearman``, ``spearman_p``, ``slope``, ``slope_se``, ``slope_p``; all but
    ``n`` are NaN with fewer than 3 pairs or a constant ``x``.
    """
    u, v = np.asarray(x, float), np.asarray(y, float)
    ok = np.isfinite(u) & np.isfinite(v)
    u, v = u[ok], v[ok]
    if len(u) < 3 or np.ptp(u) == 0:
        return {"n": int(len(u)), "spearman": math.nan, "spearman_p": math.nan, "slope": math.nan,
                "slope_se": math.nan, "slope_p": math.nan}
    rho, p = stats.spearmanr(u, v)
    fit = stats.linregress(u, v)
    return {"n": int(len(u)), "spearman": float(rho), "spearman_p": float(p), "slope": float(fit.slope),
            "slope_se": float(fit.stderr), "slope_p": float(fit.pvalue)}


def holm(pvalues) -> np.ndarray:
    """Holm's step-down adjusted p-values (family-wise error rate), in the given order."""
    p = _sample(pvalues, "holm p-values")
    m = len(p)
    order = np.argsort(p)
    adjusted = np.minimum(1.0, np.maximum.accumulate((m - np.arange(m)) * p[order]))
    out = np.empty(m)
    out[order] = adjusted
    return out


def benjamini_hochberg(pvalues) -> np.ndarray:
    """Benjamini-Hochberg adjusted p-values (false discovery rate), in the given order."""
    p = _sample(pvalues, "benjamini_hochberg p-values")
    m = len(p)
    order = np.argsort(p)
    scaled = p[order] * m / np.arange(1, m + 1)
    adjusted = np.minimum(1.0, np.minimum.accumulate(scaled[::-1])[::-1])
    out = np.empty(m)
    out[order] = adjusted
    return out
