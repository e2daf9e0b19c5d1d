"""The statistical checks have power: they reject what they should."""

import numpy as np
import pytest

from rocket_jax.analysis._stats import (
    anderson_darling,
    binomial_cdf,
    check_loads,
    mean_z_scores,
    proportion_interval,
    quantile_interval,
    rayleigh_sigma,
)


def test_check_loads_accepts_the_model_and_rejects_a_wrong_sigma():
    rng = np.random.default_rng(0)
    forces = rng.normal(scale=700.0, size=(50_000, 2))
    good = check_loads(forces, 700.0)
    assert good.amplitude_ks_pvalue > 0.01 and good.direction_ks_pvalue > 0.01
    assert good.mean_square_ratio == pytest.approx(1.0, abs=0.02)
    assert good.sigma_fit == pytest.approx(700.0, rel=0.01)
    assert check_loads(forces, 730.0).amplitude_ks_pvalue < 1e-6  # 4 % off is seen


def test_direction_test_sees_an_anisotropic_load():
    rng = np.random.default_rng(1)
    forces = rng.normal(size=(50_000, 2)) * np.array([1.0, 0.8])  # 20 % anisotropy
    assert check_loads(forces, 1.0).direction_ks_pvalue < 1e-6


def test_rayleigh_sigma_is_the_maximum_likelihood_scale():
    rng = np.random.default_rng(2)
    assert rayleigh_sigma(rng.rayleigh(scale=3.0, size=200_000)) == pytest.approx(3.0, rel=0.01)


def test_anderson_darling_accepts_normal_and_rejects_skewed():
    rng = np.random.default_rng(3)
    assert anderson_darling(rng.normal(size=1000)).normal_at_5pct
    assert not anderson_darling(rng.exponential(size=1000)).normal_at_5pct
    assert not anderson_darling(np.zeros(10)).normal_at_5pct


def test_mean_z_scores():
    z = mean_z_scores(np.array([1.0, 0.0, 2.0]), np.array([2.0, 0.0, 0.0]), 100, np.zeros(3))
    assert z[0] == pytest.approx(5.0) and z[1] == 0.0 and np.isinf(z[2])


def test_binomial_cdf_against_the_sum_of_the_pmf():
    from math import comb

    n, p = 40, 0.13
    for k in (0, 3, 10, 39):
        exact = sum(comb(n, i) * p**i * (1 - p) ** (n - i) for i in range(k + 1))
        assert binomial_cdf(k, n, p) == pytest.approx(exact, rel=1e-12)


def test_clopper_pearson_closed_forms_and_a_known_case():
    n = 1000
    assert proportion_interval(0, n) == pytest.approx((0.0, 1 - 0.025 ** (1 / n)), rel=1e-12)
    assert proportion_interval(n, n) == pytest.approx((0.025 ** (1 / n), 1.0), rel=1e-12)
    low, high = proportion_interval(3, n)
    # the ends solve P(B >= 3; low) = P(B <= 3; high) = 0.025
    assert 1 - binomial_cdf(2, n, low) == pytest.approx(0.025, rel=1e-9)
    assert binomial_cdf(3, n, high) == pytest.approx(0.025, rel=1e-9)
    assert low < 3 / n < high


def test_order_statistic_interval_covers_the_quantile():
    """2000 samples of n = 200 uniforms: the 95 % interval of the 0.9 quantile covers
    0.9 in at least 95 % of them (minus 3 standard errors of the coverage, 0.005)."""
    rng = np.random.default_rng(11)
    covered, open_ended = 0, 0
    for _ in range(2000):
        interval = quantile_interval(rng.uniform(size=200), 0.9)
        if interval["lower"] is None or interval["upper"] is None:
            open_ended += 1
            continue
        covered += interval["lower"] <= 0.9 <= interval["upper"]
    assert open_ended == 0
    assert covered / 2000 >= 0.95 - 3 * 0.005
    small = quantile_interval(rng.uniform(size=100), 0.997)
    assert small["upper"] is None  # 100 samples cannot bound the 99.7 % point from above
