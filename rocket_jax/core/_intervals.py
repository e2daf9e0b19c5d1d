"""Exact binomial intervals: Clopper-Pearson for a proportion, order statistics for a
quantile (distribution-free). NumPy only, so that every layer may use them."""

from __future__ import annotations

import math

import numpy as np


def _log_binomial_pmf(n: int, p: float) -> np.ndarray:
    """log P(B = i), i = 0..n, for B ~ Binomial(n, p), 0 < p < 1."""
    log_factorial = np.concatenate([[0.0], np.cumsum(np.log(np.arange(1, n + 1)))])
    i = np.arange(n + 1)
    combinations = log_factorial[n] - log_factorial[i] - log_factorial[n - i]
    return combinations + i * math.log(p) + (n - i) * math.log1p(-p)


def binomial_cdf(k: int, n: int, p: float) -> float:
    """P(B <= k) for B ~ Binomial(n, p)."""
    if k < 0:
        return 0.0
    if k >= n or p <= 0.0:
        return 1.0
    if p >= 1.0:
        return 0.0
    log_pmf = _log_binomial_pmf(n, p)[: k + 1]
    top = log_pmf.max()
    return float(min(1.0, math.exp(top) * np.sum(np.exp(log_pmf - top))))


def binomial_cdfs(n: int, p: float) -> np.ndarray:
    """P(B <= k) for k = 0..n, B ~ Binomial(n, p), 0 < p < 1."""
    return np.minimum(np.cumsum(np.exp(_log_binomial_pmf(n, p))), 1.0)


def _solve_p(function, target: float) -> float:
    """p in [0, 1] with function(p) = target, for a function decreasing in p."""
    low, high = 0.0, 1.0
    for _ in range(64):
        middle = 0.5 * (low + high)
        if function(middle) > target:
            low = middle
        else:
            high = middle
    return 0.5 * (low + high)


def proportion_interval(k: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """The Clopper-Pearson (exact) interval of a proportion from k successes in n
    trials: P(B >= k; lower) = P(B <= k; upper) = (1 - confidence) / 2."""
    tail = 0.5 * (1.0 - confidence)
    lower = 0.0 if k == 0 else _solve_p(lambda p: binomial_cdf(k - 1, n, p), 1.0 - tail)
    upper = 1.0 if k == n else _solve_p(lambda p: binomial_cdf(k, n, p), tail)
    return lower, upper


def quantile_interval(samples, q: float, confidence: float = 0.95) -> dict:
    """The q-quantile of `samples` (linear interpolation, NumPy's default) and its
    distribution-free interval [x_(l), x_(u)] from order statistics: the ranks with
    P(l <= B <= u - 1) >= confidence for B ~ Binomial(n, q), each tail at most
    (1 - confidence) / 2. An end is `None` when n is too small for it."""
    x = np.sort(np.asarray(samples, dtype=float))
    n = x.size
    tail = 0.5 * (1.0 - confidence)
    cdf = binomial_cdfs(n, q)[:n]  # cdf[j] = F(j), j = l - 1 or u - 1 (ranks 1..n)
    lows = np.nonzero(cdf <= tail)[0]
    highs = np.nonzero(cdf >= 1.0 - tail)[0]
    lower = float(x[lows[-1]]) if lows.size else None  # x_(l) with the largest such l
    upper = float(x[highs[0]]) if highs.size else None  # x_(u) with the smallest such u
    return {"value": float(np.quantile(x, q)), "lower": lower, "upper": upper}
