"""The two forms of the delta method (`design._estimators`) agree on the same sample,
and reduce to the closed forms of a plain mean."""

import numpy as np
import pytest

from rocket_jax.core._moments import Moments
from rocket_jax.design._estimators import from_moments, from_samples

N = 400


@pytest.fixture(scope="module")
def sample():
    """Positive q with a derivative d correlated with it (n,)."""
    rng = np.random.default_rng(5)
    q = rng.gamma(3.0, 2.0, size=N)
    d = 0.4 * q + rng.normal(size=N)
    return q, d


def _by_moments(q, d, root):
    covariance = np.cov(q, d, ddof=1)[0, 1] / q.size
    return from_moments(
        Moments.of_samples(q, higher=False), Moments.of_samples(d, higher=False), covariance, root
    )


@pytest.mark.parametrize("root", [False, True])
def test_moments_and_influence_values_agree(sample, root):
    q, d = sample
    value, value_se, derivative, derivative_se = _by_moments(q, d, root)
    found = from_samples(q[:, None], d[:, None, None], np.ones(1), np.array([root]))
    np.testing.assert_allclose(
        [found.value, found.value_stderr, found.gradient[0], found.gradient_stderr[0]],
        [value, value_se, derivative, derivative_se],
        rtol=1e-12,
    )


def test_a_plain_mean_has_the_textbook_standard_error(sample):
    q, d = sample
    value, value_se, derivative, derivative_se = _by_moments(q, d, False)
    assert value == pytest.approx(q.mean(), rel=1e-14)
    assert value_se == pytest.approx(q.std(ddof=1) / np.sqrt(N), rel=1e-14)
    assert derivative_se == pytest.approx(d.std(ddof=1) / np.sqrt(N), rel=1e-14)


def test_the_root_of_a_mean_follows_the_chain_rule(sample):
    """J = sqrt(m): dJ = dm / (2 J), se(J) = se(m) / (2 J)."""
    q, d = sample
    value, value_se, derivative, _ = _by_moments(q, d, True)
    assert value == pytest.approx(np.sqrt(q.mean()), rel=1e-14)
    assert derivative == pytest.approx(d.mean() / (2.0 * value), rel=1e-14)
    assert value_se == pytest.approx(q.std(ddof=1) / np.sqrt(N) / (2.0 * value), rel=1e-12)


def test_weighted_terms_carry_their_covariance(sample):
    """J = q1 + q2 with q2 = -q1 + noise: the influence values see the cancellation."""
    q, d = sample
    noise = np.random.default_rng(6).normal(scale=0.1, size=N)
    both = np.stack([q, -q + noise], axis=1)
    found = from_samples(both, None, np.ones(2), np.array([False, False]))
    assert found.value_stderr == pytest.approx(noise.std(ddof=1) / np.sqrt(N), rel=1e-10)
    assert found.gradient is None


def test_fewer_than_two_realizations_give_nan_errors():
    found = from_samples(np.ones((1, 2)), None, np.ones(2), np.array([True, False]))
    assert np.isnan(found.value_stderr) and np.all(np.isnan(found.terms_stderr))
    _, value_se, _, derivative_se = from_moments(
        Moments(1, 4.0, 0.0), Moments(1, 1.0, 0.0), 0.0, True
    )
    assert np.isnan(value_se) and np.isnan(derivative_se)
