"""The delta method behind the design studies' Monte Carlo estimates.

Every design objective is a smooth function of sample means: J = g(mean q) for an
objective of `_objectives` (g the identity or the square root, one direction or one
gradient at a time), J = sum_k w_k g_k(mean q_k) for the controller tuning's (`_control`).
Their values, derivatives and standard errors come from the delta method, in the form
that fits what a study keeps:

- `from_moments`: from the merged `Moments` of q and of its derivative d and their
  co-moment. The objectives keep only these, so that memory does not grow with N.
- `from_samples`: from the per-realization q and dq, by each realization's influence
  value (its linearised contribution to J). The controller tuning and the authority
  study keep every realization (divergences, quantiles), and J has several terms whose
  covariances the influence values carry.

On the same sample, the two agree to rounding (`tests/test_estimators.py`). Both give
NaN standard errors for fewer than 2 realizations.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..core._moments import Moments, stderr_of_mean


def root_value(mean, root):
    """g(mean): the square root (of the mean clipped at 0) where `root`, else the mean."""
    return np.where(root, np.sqrt(np.maximum(mean, 0.0)), mean)


def from_moments(q: Moments, d: Moments, covariance, root: bool) -> tuple:
    """`(value, value_stderr, derivative, derivative_stderr)` of J = g(m) and of its
    derivative g'(m) dm, from the `Moments` of q and of its derivative d (one number
    each) and Cov(mean q, mean d); g the square root if `root`, else the identity."""
    n = q.count
    if n < 2:
        nan = np.full_like(np.asarray(d.mean, dtype=float), np.nan)
        se_m, se_d, covariance = np.nan, nan, nan
    else:
        se_m, se_d = q.mean_stderr, d.mean_stderr
    m, dm = q.mean, d.mean
    if not root:
        return m, se_m, dm, se_d
    value = np.sqrt(np.maximum(m, 0.0))
    if not value > 0.0:
        return value, np.nan, np.zeros_like(dm), np.full_like(np.asarray(se_d), np.nan)
    a = -dm / (4.0 * m * value)  # d(dJ)/dm for dJ = dm / (2 sqrt(m))
    b = 1.0 / (2.0 * value)  # d(dJ)/d(dm)
    variance = a**2 * se_m**2 + b**2 * se_d**2 + 2.0 * a * b * covariance
    return value, se_m / (2.0 * value), dm * b, np.sqrt(np.maximum(variance, 0.0))


@dataclasses.dataclass(frozen=True)
class SampleEstimate:
    """J = sum_k w_k g_k(m_k) estimated from samples.

    **Fields:** `terms` g_k(m_k) and `terms_stderr` (K,); `value` J and `value_stderr`;
    `gradient` and `gradient_stderr` (P,) of dJ/dx (`None` without derivatives).
    """

    terms: np.ndarray
    terms_stderr: np.ndarray
    value: float
    value_stderr: float
    gradient: np.ndarray | None
    gradient_stderr: np.ndarray | None


def _link(means: np.ndarray, root: np.ndarray):
    """g(m) of each term (the root where `root`), g' and g''."""
    safe = np.where(means > 0.0, means, 1.0)
    sqrt = np.sqrt(safe)
    g1 = np.where(root, np.where(means > 0.0, 0.5 / sqrt, 0.0), 1.0)
    g2 = np.where(root, np.where(means > 0.0, -0.25 / (safe * sqrt), 0.0), 0.0)
    return root_value(means, root), g1, g2


def from_samples(q, dq, weights, root) -> SampleEstimate:
    """The `SampleEstimate` of J = sum_k w_k g_k(mean q_k) from the per-realization q
    (n, K) and, unless `None`, dq/dx (n, K, P); g_k the square root where `root` (K,).

    J's influence value is sum_k w_k g'_k (q_ik - m_k); the gradient's,
    sum_k w_k [g''_k dm_k (q_ik - m_k) + g'_k (dq_ik - dm_k)], with m and dm the means;
    each standard error is that of the mean of its influence values.
    """
    means = q.mean(axis=0)
    g, g1, g2 = _link(means, root)
    centred = q - means
    value_se = float(stderr_of_mean((centred * g1) @ weights[:, None])[0])
    gradient = gradient_se = None
    if dq is not None:
        dmean = dq.mean(axis=0)  # (K, P)
        gradient = np.einsum("k,kp->p", weights * g1, dmean)
        influence = np.einsum("k,ik,kp->ip", weights * g2, centred, dmean) + np.einsum(
            "k,ikp->ip", weights * g1, dq - dmean
        )
        gradient_se = stderr_of_mean(influence)
    return SampleEstimate(
        g, stderr_of_mean(centred * g1), float(weights @ g), value_se, gradient, gradient_se
    )
