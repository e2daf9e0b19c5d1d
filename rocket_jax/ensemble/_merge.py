"""Host-side merge of per-block statistics, in block order (the pairwise formulas of Chan
et al. for M2 and of Pebay, 2008, for M3 and M4), so that merged statistics are
bit-identical for any chunking or device count."""

from __future__ import annotations

import numpy as np


def merge_moments(total, block):
    """Pairwise merge of (count, mean, M2, M3, M4, min, max), M_k the sums of k-th powers
    of deviations from the mean; empty parts drop out."""
    if total is None or total[0] == 0:
        return block
    if block[0] == 0:
        return total
    na, ma, m2a, m3a, m4a, mina, maxa = total
    nb, mb, m2b, m3b, m4b, minb, maxb = block
    n = na + nb
    delta = mb - ma
    mean = ma + delta * (nb / n)
    m2 = m2a + m2b + delta**2 * (na * nb / n)
    m3 = (
        m3a
        + m3b
        + delta**3 * (na * nb * (na - nb) / n**2)
        + 3.0 * delta * (na * m2b - nb * m2a) / n
    )
    m4 = (
        m4a
        + m4b
        + delta**4 * (na * nb * (na * na - na * nb + nb * nb) / n**3)
        + 6.0 * delta**2 * (na * na * m2b + nb * nb * m2a) / n**2
        + 4.0 * delta * (na * m3b - nb * m3a) / n
    )
    return n, mean, m2, m3, m4, np.minimum(mina, minb), np.maximum(maxa, maxb)


def std_stderr(count, m2, m4) -> np.ndarray:
    """Standard error of the sample std s from the moment sums: se(s^2) / (2 s), with
    Var(s^2) = (mu_4 - s^4 (n - 3) / (n - 1)) / n and mu_4 = M4 / n; 0 where s = 0, NaN
    for n < 4."""
    if count < 4:
        return np.full(np.shape(m2), np.nan)
    variance = m2 / (count - 1)
    var_of_variance = (m4 / count - variance**2 * (count - 3) / (count - 1)) / count
    std = np.sqrt(variance)
    positive = std > 0
    return np.where(
        positive,
        np.sqrt(np.maximum(var_of_variance, 0.0)) / (2.0 * np.where(positive, std, 1.0)),
        0.0,
    )


def sample_std_stderr(samples: np.ndarray, axis: int = 0) -> np.ndarray:
    """`std_stderr` of samples along `axis`."""
    count = samples.shape[axis]
    deviations = samples - samples.mean(axis=axis, keepdims=True)
    return std_stderr(count, np.sum(deviations**2, axis=axis), np.sum(deviations**4, axis=axis))
