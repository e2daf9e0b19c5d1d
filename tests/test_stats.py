"""The statistical checks have power: they reject what they should."""

import numpy as np
import pytest

from rocket_jax.analysis._stats import anderson_darling, check_loads, mean_z_scores, rayleigh_sigma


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
