"""`core._moments`: pairwise merges of centred moments and their standard errors."""

import jax.numpy as jnp
import numpy as np
import pytest

from rocket_jax.core._moments import CoMoments, Moments


def parts_of(x, cuts):
    return [Moments.of_samples(part) for part in np.split(x, cuts)]


def merged(parts):
    total = parts[0]
    for part in parts[1:]:
        total = total.merge(part)
    return total


def test_merged_parts_give_the_pooled_central_moment_sums():
    """Pairwise merges of unequal parts (one of a single sample) give NumPy's mean and
    central moment sums M2, M3, M4 of the pooled samples; an empty part drops out."""
    rng = np.random.default_rng(4)
    x = rng.exponential(size=(1000, 3))
    total = merged(parts_of(x, [7, 100, 101, 640]))
    d = x - x.mean(axis=0)
    assert total.count == 1000
    np.testing.assert_allclose(total.mean, x.mean(axis=0), rtol=1e-13)
    for k, moment in zip((2, 3, 4), (total.m2, total.m3, total.m4), strict=True):
        np.testing.assert_allclose(moment, np.sum(d**k, axis=0), rtol=1e-12)
    empty = Moments(0, np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3))
    assert empty.merge(total) is total and total.merge(empty) is total


def test_merge_is_chans_and_pebays_formulas_in_order():
    """The merge of two parts, operation for operation (bit for bit), as written out from
    Chan et al. and Pebay (2008) with the counts as integers."""
    rng = np.random.default_rng(5)
    a, b = parts_of(rng.normal(size=(37, 4)), [13])
    na, nb = 13, 24
    n = na + nb
    delta = b.mean - a.mean
    m3 = (
        a.m3
        + b.m3
        + delta**3 * (na * nb * (na - nb) / n**2)
        + 3.0 * delta * (na * b.m2 - nb * a.m2) / n
    )
    m4 = (
        a.m4
        + b.m4
        + delta**4 * (na * nb * (na * na - na * nb + nb * nb) / n**3)
        + 6.0 * delta**2 * (na * na * b.m2 + nb * nb * a.m2) / n**2
        + 4.0 * delta * (na * b.m3 - nb * a.m3) / n
    )
    total = a.merge(b)
    np.testing.assert_array_equal(total.mean, a.mean + delta * (nb / n))
    np.testing.assert_array_equal(total.m2, a.m2 + b.m2 + delta**2 * (na * nb / n))
    np.testing.assert_array_equal(total.m3, m3)
    np.testing.assert_array_equal(total.m4, m4)


def test_sample_moments_are_numpys_bit_for_bit():
    rng = np.random.default_rng(6)
    x = rng.normal(size=(250, 5)) * 3.0 + 1.0
    moments = Moments.of_samples(x)
    np.testing.assert_array_equal(moments.mean, x.mean(axis=0))
    np.testing.assert_array_equal(moments.variance, x.var(axis=0, ddof=1))
    np.testing.assert_array_equal(moments.std, x.std(axis=0, ddof=1))
    np.testing.assert_allclose(moments.mean_stderr, x.std(axis=0, ddof=1) / np.sqrt(250))
    along = Moments.of_samples(x.T, axis=1)
    np.testing.assert_array_equal(along.m4, moments.m4)


@pytest.mark.slow
def test_block_moments_leave_out_the_rows_not_valid():
    """In JAX, with a mask: the moments of the valid rows only, for an array and for a
    PyTree of arrays."""
    rng = np.random.default_rng(7)
    x = rng.normal(size=(20, 3, 2))
    valid = rng.random(20) < 0.6
    block = Moments.of_block(jnp.asarray(x), jnp.asarray(valid), higher=True)
    reference = Moments.of_samples(x[valid])
    assert int(block.count) == valid.sum()
    for name in ("mean", "m2", "m3", "m4"):
        np.testing.assert_allclose(getattr(block, name), getattr(reference, name), rtol=1e-12)
    tree = Moments.of_block({"a": jnp.asarray(x), "b": jnp.asarray(x[:, 0])}, jnp.asarray(valid))
    np.testing.assert_allclose(tree.m2["b"], reference.m2[0], rtol=1e-12)
    assert tree.m3 is None


def test_std_stderr_is_calibrated_and_guarded():
    """`std_stderr` agrees with the spread of the std over 400 independent samples of
    500 (skewed, heavy-tailed: exponential), to 10 % (the spread of 400 stds is itself
    known to 3.5 %); NaN below 4 samples, 0 for a constant sample."""
    rng = np.random.default_rng(4)
    samples = rng.exponential(size=(400, 500))
    stds = samples.std(axis=1, ddof=1)
    predicted = np.median(Moments.of_samples(samples, axis=1).std_stderr)
    assert predicted == pytest.approx(stds.std(ddof=1), rel=0.10)
    assert np.isnan(Moments(3, np.zeros(2), np.ones(2), None, np.ones(2)).std_stderr).all()
    assert (Moments.of_samples(np.ones((10, 2))).std_stderr == 0.0).all()


def test_variance_stderr_is_the_sampling_spread_of_s2():
    """With a normal population's moments (s^2 = 1, M4 / n = 3) the formula gives
    Var(s^2) = 2 / (n - 1), the exact value for normal draws (the large-n form
    (m_4 - s^4) / n would give 2 / n); from samples of 200 it matches the spread of s^2
    over 2000 of them (known to 1.6 %) to 6 %."""
    n = 20
    normal = Moments(n, np.zeros(1), np.full(1, n - 1.0), np.zeros(1), np.full(1, 3.0 * n))
    np.testing.assert_allclose(normal.variance_stderr, np.sqrt(2.0 / (n - 1)), rtol=1e-14)
    rng = np.random.default_rng(8)
    moments = Moments.of_samples(rng.normal(size=(2000, 200)), axis=1)
    predicted = np.sqrt(np.mean(moments.variance_stderr**2))
    assert predicted == pytest.approx(moments.variance.std(ddof=1), rel=0.06)
    assert np.isnan(Moments(3, np.zeros(1), np.ones(1), None, np.ones(1)).variance_stderr).all()


def test_co_moments_merge_to_the_pooled_covariance():
    """Merged co-moments of x and a PyTree y give the pooled sum of (x - mean x)(y - mean
    y), x broadcast against each leaf from the left; Cov(mean x, mean y) = that / (n-1) n."""
    rng = np.random.default_rng(9)
    x = rng.normal(size=60)
    y = {"v": 2.0 * x[:, None] + rng.normal(size=(60, 3)), "s": -x + rng.normal(size=60)}
    valid = np.ones(20, bool)
    parts = [
        CoMoments.of_block(
            jnp.asarray(x[k : k + 20]),
            {key: jnp.asarray(v[k : k + 20]) for key, v in y.items()},
            jnp.asarray(valid),
        )
        for k in (0, 20, 40)
    ]
    parts = [
        CoMoments(
            Moments(int(p.x.count), np.asarray(p.x.mean), np.asarray(p.x.m2)),
            Moments(
                int(p.y.count),
                {k: np.asarray(v) for k, v in p.y.mean.items()},
                {k: np.asarray(v) for k, v in p.y.m2.items()},
            ),
            {k: np.asarray(v) for k, v in p.xy.items()},
        )
        for p in parts
    ]
    total = parts[0].merge(parts[1]).merge(parts[2])
    dx = x - x.mean()
    np.testing.assert_allclose(
        total.xy["v"], np.sum(dx[:, None] * (y["v"] - y["v"].mean(axis=0)), axis=0), rtol=1e-12
    )
    np.testing.assert_allclose(total.xy["s"], np.sum(dx * (y["s"] - y["s"].mean())), rtol=1e-12)
    np.testing.assert_allclose(total.y.m2["s"], np.sum((y["s"] - y["s"].mean()) ** 2), rtol=1e-12)
    np.testing.assert_allclose(total.mean_covariance["s"], np.cov(x, y["s"])[0, 1] / 60, rtol=1e-12)
