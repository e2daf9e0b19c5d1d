"""The hot-loop kernels: `sincos` against NumPy's libm, the unrolled Threefry against
`jax.random` bit for bit."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rocket_jax.model import _kernels as kernels

sincos = jax.jit(kernels.sincos)


def test_sincos_matches_libm_to_one_rounding():
    rng = np.random.default_rng(0)
    x = np.concatenate(
        [
            np.linspace(-10.0, 10.0, 200_001),
            rng.uniform(-1.0e4, 1.0e4, 200_000),
            np.pi / 2 * np.arange(-2000, 2001),  # quadrant boundaries
            np.pi / 4 * np.arange(-2001, 2002, 2),  # the reduced argument's ends
            [0.0, -0.0, 1e-300, -1e-12, 1e-8],
        ]
    )
    sin, cos = (np.asarray(v) for v in sincos(x))
    assert np.max(np.abs(sin - np.sin(x))) <= 2.3e-16
    assert np.max(np.abs(cos - np.cos(x))) <= 2.3e-16
    small = np.abs(x) < 1e-7  # sin x = x to rounding
    np.testing.assert_array_equal(sin[small], x[small])


def test_sincos_derivative_is_exact_cos_and_minus_sin():
    x = jnp.linspace(-7.0, 7.0, 101)
    (sin, cos), (dsin, dcos) = jax.jvp(kernels.sincos, (x,), (jnp.ones_like(x),))
    np.testing.assert_array_equal(dsin, cos)
    np.testing.assert_array_equal(dcos, -sin)
    second = jax.vmap(jax.grad(jax.grad(lambda v: kernels.sincos(v)[0])))(x)
    np.testing.assert_array_equal(second, -sin)


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1, 2**31 - 1])
def test_fold_in_and_normal_are_bit_identical_to_jax_random(seed):
    key = jax.random.PRNGKey(seed)
    fold = jax.jit(jax.vmap(kernels.fold_in, in_axes=(None, 0)))
    data = jnp.asarray([0, 1, 2, 12345, 2**31 - 1], dtype=jnp.int32)
    expected = jnp.stack([jax.random.fold_in(key, int(d)) for d in data])
    np.testing.assert_array_equal(fold(key, data), expected)
    for count in (1, 2, 3, 64):
        sub = jax.random.fold_in(key, 7)
        np.testing.assert_array_equal(
            jax.jit(kernels.normal, static_argnums=1)(sub, count),
            jax.random.normal(sub, (count,)),
        )


def test_typed_keys_give_the_same_stream_as_raw_keys():
    typed, raw = jax.random.key(3), jax.random.PRNGKey(3)
    np.testing.assert_array_equal(kernels.fold_in(typed, 5), kernels.fold_in(raw, 5))
    np.testing.assert_array_equal(kernels.normal(typed, 4), kernels.normal(raw, 4))


def test_angle_from_axis_matches_numpy_arctan2_to_two_ulp():
    """Random magnitudes over 16 decades, both signs of the axial part, the reduction
    boundaries of the atan scheme (0.66, tan 3pi/8) and the zero cases."""
    rng = np.random.default_rng(0)
    size = 100_000
    lateral = np.abs(rng.normal(size=size)) * 10.0 ** rng.uniform(-8, 8, size)
    axial = rng.normal(size=size) * 10.0 ** rng.uniform(-8, 8, size)
    edges = np.array([0.66, np.nextafter(0.66, 1.0), 2.41421356237309504880, 1.0, 1e-300])
    lateral = np.concatenate([lateral, edges, edges, [0.0, 0.0, 1.0, 5.0]])
    axial = np.concatenate([axial, np.ones(5), -np.ones(5), [0.0, -1.0, 0.0, -5.0]])
    angle = np.asarray(kernels.angle_from_axis(lateral, axial))
    expected = np.arctan2(lateral, axial)
    assert angle[-4] == 0.0  # the zero vector
    ulp = np.spacing(np.maximum(np.abs(expected), np.finfo(float).tiny))
    assert np.max(np.abs(angle - expected) / ulp) <= 2.0


def test_piecewise_linear_is_numpy_interp():
    knots, values = np.array([0.0, 0.8, 1.2, 1.8, 5.0]), np.array([0.15, 0.15, 0.4, 0.25, 0.15])
    x = np.linspace(-1.0, 7.0, 801)
    got = np.asarray(kernels.piecewise_linear(x, jnp.asarray(knots), jnp.asarray(values)))
    np.testing.assert_allclose(got, np.interp(x, knots, values), rtol=0, atol=1e-15)


def test_computed_once_is_the_identity_in_value_and_derivative():
    rng = np.random.default_rng(3)
    x = rng.normal(size=(50, 3)) * 10.0 ** rng.integers(-300, 300, size=(50, 3))
    got = np.asarray(jax.vmap(kernels.computed_once)(jnp.asarray(x)))
    assert np.array_equal(got, x)
    jacobian = jax.jacfwd(kernels.computed_once)(jnp.array([0.3, -2.0, 7.0]))
    assert np.array_equal(np.asarray(jacobian), np.eye(3))
