"""The quantile derivative (`core._quantile_sensitivity`): exact where the derivative is
a function of the value (X = a(eps) Z), its bootstrap standard error falling as
1/sqrt(N) there and covering the closed form where the derivative scatters, against the
pathwise estimate whose spread does not fall with N."""

from __future__ import annotations

import math
from statistics import NormalDist

import numpy as np
import pytest

from rocket_jax.core._quantile_sensitivity import default_window, quantile_derivative

Q = 0.997
Z_Q = NormalDist().inv_cdf(Q)
A, A_PRIME = 2.0, 0.5
"""X = a(eps) Z with a = 2 and a' = 0.5 at the point: dq/d eps = a' z_q = 1.374."""


def test_x_equal_a_z_gives_a_prime_z_q_exactly_at_the_sample_quantile():
    """D = (a'/a) X: the local linear fit is exact, so the estimate is (a'/a) q-hat,
    within 3 standard errors of a' z_q; the window is round(sqrt(N))."""
    z = np.random.default_rng(5).standard_normal(4000)
    estimate = quantile_derivative(A * z, A_PRIME * z, Q)
    assert estimate.window == default_window(4000) == 63
    assert estimate.quantile == np.quantile(A * z, Q)
    assert estimate.derivative == pytest.approx(A_PRIME / A * estimate.quantile, rel=1e-12)
    assert abs(estimate.derivative - A_PRIME * Z_Q) < 3.0 * estimate.stderr


def test_the_standard_error_falls_as_one_over_sqrt_n():
    """The mean bootstrap standard error over 12 samples each: N = 1000 against N = 4000
    and N = 4000 against N = 16000 both in [1.6, 2.5] (2 for 1/sqrt(N))."""
    rng = np.random.default_rng(11)

    def mean_stderr(n):
        errors = []
        for seed in range(12):
            z = rng.standard_normal(n)
            errors.append(
                quantile_derivative(A * z, A_PRIME * z, Q, resamples=100, seed=seed).stderr
            )
        return np.mean(errors)

    small, middle, large = (mean_stderr(n) for n in (1000, 4000, 16000))
    assert 1.6 < small / middle < 2.5
    assert 1.6 < middle / large < 2.5


def test_with_a_scattered_derivative_the_interval_covers_and_the_pathwise_one_does_not_converge():
    """D = a' Z + 0.3 W (W independent): E[D | X = q] = a' z_q still. Over 150 samples of
    N = 2000, the estimate +- 1.96 SE covers a' z_q in at least 85 % (95 % nominal;
    0.92 here, and 0.89 at N = 1000 and 0.94 at 4000 while sizing the test; an SE half
    its true size would cover about 67 %, 4.6 standard errors below 85 %). The
    estimates' spread (0.09 here) is below half the pathwise estimates' (0.28), which
    stays near the spread of 0.3 W whatever N."""
    rng = np.random.default_rng(3)
    errors, pathwise, covered = [], [], 0
    for seed in range(150):
        z, w = rng.standard_normal((2, 2000))
        estimate = quantile_derivative(A * z, A_PRIME * z + 0.3 * w, Q, resamples=100, seed=seed)
        error = estimate.derivative - A_PRIME * Z_Q
        covered += abs(error) < 1.96 * estimate.stderr
        errors.append(error)
        pathwise.append(estimate.pathwise - A_PRIME * Z_Q)
    assert covered / 150 >= 0.85
    assert np.std(errors) < 0.5 * np.std(pathwise)
    assert np.std(pathwise) > 0.2


def test_small_and_flat_samples():
    one = quantile_derivative([1.0], [2.0], 0.5)
    assert one.derivative == 2.0 and math.isnan(one.stderr) and one.window == 1
    flat = quantile_derivative(np.ones(50), np.arange(50.0), 0.9)
    assert flat.derivative == pytest.approx(np.arange(50.0)[50 - 10 :].mean())
    with pytest.raises(ValueError, match="same length"):
        quantile_derivative([1.0, 2.0], [1.0], 0.5)
    with pytest.raises(ValueError, match=r"\(0, 1\)"):
        quantile_derivative([1.0, 2.0], [1.0, 2.0], 1.0)
