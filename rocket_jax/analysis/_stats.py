"""Statistical checks of side loads and ensembles (scipy.stats).

- Side-load amplitude A = |(F_sy, F_sz)|: Rayleigh fit (maximum likelihood) and a
  Kolmogorov-Smirnov test against Rayleigh(sigma) (Eq. 33); direction uniform on
  [0, 2 pi) (Eq. 32, KS); <A^2> against Eq. 48.
- Ensemble slices: Anderson-Darling normality (the paper's test, Sec. IV).
- Ensemble mean against the no-side-load flight, in standard errors.

scipy.stats is imported inside the functions that use it: importing it takes about half
a second, which every process (an ensemble, a flight) would otherwise pay.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..core._intervals import binomial_cdf as binomial_cdf
from ..core._intervals import binomial_cdfs as binomial_cdfs
from ..core._intervals import proportion_interval as proportion_interval
from ..core._intervals import quantile_interval as quantile_interval


@dataclasses.dataclass(frozen=True)
class LoadCheck:
    """Result of `check_loads` (p-values of KS tests; ratio of <A^2> to Eq. 48)."""

    sigma_fit: float
    amplitude_ks_pvalue: float
    direction_ks_pvalue: float
    mean_square_ratio: float


def rayleigh_sigma(amplitudes: np.ndarray) -> float:
    """Maximum-likelihood Rayleigh scale: sqrt(<A^2> / 2) (Eq. 36)."""
    amplitudes = np.asarray(amplitudes, dtype=float)
    return float(np.sqrt(np.mean(amplitudes**2) / 2.0))


def check_loads(forces: np.ndarray, sigma: float) -> LoadCheck:
    """Amplitude and direction statistics of side loads `forces` (n, 2) [N] against the
    closure's per-component `sigma` [N]."""
    from scipy import stats

    forces = np.asarray(forces, dtype=float)
    amplitude = np.hypot(forces[:, 0], forces[:, 1])
    direction = np.mod(np.arctan2(forces[:, 1], forces[:, 0]), 2.0 * np.pi)
    return LoadCheck(
        sigma_fit=rayleigh_sigma(amplitude),
        amplitude_ks_pvalue=float(stats.kstest(amplitude, "rayleigh", args=(0.0, sigma)).pvalue),
        direction_ks_pvalue=float(
            stats.kstest(direction, "uniform", args=(0.0, 2.0 * np.pi)).pvalue
        ),
        mean_square_ratio=float(np.mean(amplitude**2) / (2.0 * sigma**2)),
    )


@dataclasses.dataclass(frozen=True)
class NormalityCheck:
    """Anderson-Darling statistic, and whether normality is accepted at the 5 % level."""

    statistic: float
    normal_at_5pct: bool


def anderson_darling(samples: np.ndarray) -> NormalityCheck:
    """Anderson-Darling test of normality (mean and variance estimated from the data).

    A constant sample (e.g. the roll rate, exactly 0) has no test: statistic NaN, False.
    """
    from scipy import stats

    samples = np.asarray(samples, dtype=float)
    if np.ptp(samples) == 0.0:
        return NormalityCheck(float("nan"), False)
    try:  # SciPy >= 1.17: p-value interpolated from the tables
        result = stats.anderson(samples, dist="norm", method="interpolate")
        return NormalityCheck(float(result.statistic), bool(result.pvalue > 0.05))
    except TypeError:  # older SciPy: compare with the tabulated 5 % critical value
        result = stats.anderson(samples, dist="norm")
        levels = list(result.significance_level)
        critical = float(result.critical_values[levels.index(5.0)])
        return NormalityCheck(float(result.statistic), bool(result.statistic < critical))


def equal_variance_pvalue(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """(var a / var b, two-sided F-test p-value) for two independent samples."""
    from scipy import stats

    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    ratio = float(np.var(a, ddof=1) / np.var(b, ddof=1))
    dfa, dfb = a.size - 1, b.size - 1
    p = 2 * min(stats.f.cdf(ratio, dfa, dfb), stats.f.sf(ratio, dfa, dfb))
    return ratio, float(min(p, 1.0))


def mean_z_scores(mean: np.ndarray, std: np.ndarray, n: int, reference: np.ndarray) -> np.ndarray:
    """(mean - reference) / (std / sqrt(n)); 0 where both the spread and the offset are 0."""
    error = std / np.sqrt(n)
    offset = mean - reference
    safe = np.where(error > 0, error, 1.0)
    return np.where(error > 0, offset / safe, np.where(offset == 0, 0.0, np.inf))


def crossing_time(t: np.ndarray, values: np.ndarray, level: float) -> float | None:
    """First time a rising series reaches `level` (linear interpolation); None if it never
    does or starts there."""
    above = np.nonzero(values >= level)[0]
    if not above.size or above[0] == 0:
        return None
    k = above[0]
    return float(np.interp(level, values[k - 1 : k + 1], t[k - 1 : k + 1]))
