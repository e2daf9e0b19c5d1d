"""`core._summation`: the fixed-order sum over a block's realizations."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rocket_jax.core._summation import pairwise_reduce, pairwise_sum


def reference_sum(rows: list) -> np.ndarray:
    """The order the module documents, one level at a time in NumPy float64: row i of a
    level with m rows becomes rows[i] + rows[i + m // 2]; an odd last row passes on."""
    while len(rows) > 1:
        half = len(rows) // 2
        rows = [rows[i] + rows[i + half] for i in range(half)] + rows[2 * half :]
    return rows[0]


@pytest.mark.parametrize("n", [1, 2, 3, 7, 50, 100, 128, 129])
def test_the_sum_is_the_documented_tree_bit_for_bit(n):
    """Compiled, for block sizes odd, even and powers of two, the sum equals an
    independent NumPy evaluation of the documented order exactly (a running sum or
    XLA's own reduction order differ from it in the last bits from n = 7 on)."""
    x = np.random.default_rng(n).standard_normal((n, 5, 3)) * 10.0 ** np.arange(3)
    total = np.asarray(jax.jit(pairwise_sum)(jnp.asarray(x)))
    assert total.shape == (5, 3)
    assert np.array_equal(total, reference_sum(list(x)))


def test_the_sum_is_accurate_to_its_error_bound():
    """Against the exactly rounded sum (math.fsum), the error stays within the pairwise
    bound ceil(log2 n) u sum|x_i| (u = 2^-53) for 100 rows of mixed signs and scales."""
    x = np.random.default_rng(3).standard_normal((100, 200)) * 1e6
    total = np.asarray(jax.jit(pairwise_sum)(jnp.asarray(x)))
    exact = np.array([math.fsum(column) for column in x.T])
    bound = math.ceil(math.log2(100)) * 2.0**-53 * np.abs(x).sum(axis=0)
    assert np.all(np.abs(total - exact) <= bound)


@pytest.mark.slow
def test_minima_and_maxima_keep_the_sign_of_zero_in_the_fixed_order():
    """Over +0 and -0 (equal, so either may come out) the minimum and maximum carry the
    sign the documented order gives, combine(combine(x0, x1), x2) for three rows; XLA's
    own reduction gave +0 or -0 by thread count. Otherwise they are NumPy's."""
    x = jnp.array([[0.0], [-0.0], [-0.0]])
    for combine in (jnp.minimum, jnp.maximum):
        reduced = jax.jit(lambda a, c=combine: pairwise_reduce(a, c))(x)
        expected = combine(combine(x[0], x[1]), x[2])
        assert np.signbit(reduced) == np.signbit(expected)
    values = np.random.default_rng(2).standard_normal((100, 7))
    assert np.array_equal(pairwise_reduce(jnp.asarray(values), jnp.minimum), values.min(axis=0))


def test_no_rows_is_an_error_and_the_sum_is_differentiable():
    with pytest.raises(ValueError, match="at least one row"):
        pairwise_sum(jnp.zeros((0, 4)))
    gradient = jax.grad(lambda x: pairwise_sum(x**2).sum())(jnp.arange(5.0))
    assert np.array_equal(gradient, 2.0 * np.arange(5.0))
