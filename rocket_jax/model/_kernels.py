"""Vectorisable float64 kernels for the integrator's hot loop: `sincos` and Threefry-2x32.

Both exist for one measured reason: on XLA's CPU backend the generic versions do not
vectorise (`benchmarks/README.md` gives the profile).

- `jnp.sin` / `jnp.cos` in float64 call scalar libm: 8 ns per element each on the
  development machine, against 1.4 ns for *both* from `sincos` below, which is plain
  arithmetic that XLA fuses and vectorises. The flight needs sin and cos of the three Euler
  angles at every RK stage, so with libm this would be a third of the ensemble's time.
- `jax.random`'s Threefry hash is lowered on CPU as a rolled `while` loop (5 iterations),
  i.e. two extra loops with their own launches per step and realization block. `fold_in`
  and `normal` here unroll the same hash and return *bit-identical* results to
  `jax.random.fold_in` and `jax.random.normal` (float64, raw `uint32[2]` keys, the default
  `jax_threefry_partitionable` mode; tested), so every random number is `jax.random`'s.

`sincos` is Cephes' `sin.c` / `cos.c` scheme: reduce by the nearest multiple q of pi/2 with
a three-part Cody-Waite constant (exact products for |q| < 2^29), evaluate the degree-13 /
degree-14 minimax polynomials on [-pi/4, pi/4] and rotate by the quadrant q mod 4. The
absolute error is at most 2.3e-16 for |x| <= 1e4 (tested against NumPy). Its derivative is
defined exactly (d sin = cos dx, d cos = -sin dx), not by differentiating the polynomials.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float, Int, UInt32

# Cephes sin.c / cos.c coefficients (highest power first) and pi/2 in three parts.
_SIN_COEFFICIENTS = (
    1.58962301576546568060e-10,
    -2.50507477628578072866e-8,
    2.75573136213857245213e-6,
    -1.98412698295895385996e-4,
    8.33333333332211858878e-3,
    -1.66666666666666307295e-1,
)
_COS_COEFFICIENTS = (
    -1.13585365213876817300e-11,
    2.08757008419747316778e-9,
    -2.75573141792967388112e-7,
    2.48015872888517045348e-5,
    -1.38888888888730564116e-3,
    4.16666666666665929218e-2,
)
_HALF_PI_PARTS = (
    2.0 * 7.85398125648498535156e-1,
    2.0 * 3.77489470793079817668e-8,
    2.0 * 2.69515142907905952645e-15,
)


def _horner(coefficients, z):
    value = coefficients[0]
    for c in coefficients[1:]:
        value = value * z + c
    return value


@jax.custom_jvp
def sincos(x: Float[ArrayLike, "*n"]) -> tuple[Float[Array, "*n"], Float[Array, "*n"]]:
    """(sin x, cos x), elementwise, by one fused polynomial evaluation (module docstring)."""
    x = jnp.asarray(x, dtype=float)
    quadrant = jnp.round(x * (2.0 / math.pi))
    r = x
    for part in _HALF_PI_PARTS:
        r = r - quadrant * part
    z = r * r
    sin_r = r + r * z * _horner(_SIN_COEFFICIENTS, z)
    cos_r = 1.0 - 0.5 * z + z * z * _horner(_COS_COEFFICIENTS, z)
    q = quadrant.astype(int) & 3  # int64, or int32 in a float32 program
    sin = jnp.where(q == 0, sin_r, jnp.where(q == 1, cos_r, jnp.where(q == 2, -sin_r, -cos_r)))
    cos = jnp.where(q == 0, cos_r, jnp.where(q == 1, -sin_r, jnp.where(q == 2, -cos_r, sin_r)))
    return sin, cos


@sincos.defjvp
def _sincos_jvp(primals, tangents):
    (x,), (dx,) = primals, tangents
    sin, cos = sincos(x)
    return (sin, cos), (cos * dx, -sin * dx)


# ----------------------------------------------------------------------------- Threefry

_ROTATIONS = ((13, 15, 26, 6), (17, 29, 16, 24))
_KEY_PARITY = np.uint32(0x1BD11BDA)


def _rotate_left(x, distance: int):
    return (x << np.uint32(distance)) | (x >> np.uint32(32 - distance))


def threefry2x32(key: UInt32[Array, "2"], x1, x2):
    """The Threefry-2x32 hash (20 rounds) of the counter words (x1, x2), unrolled."""
    schedule = (key[0], key[1], key[0] ^ key[1] ^ _KEY_PARITY)
    x1, x2 = x1 + schedule[0], x2 + schedule[1]
    for block in range(5):
        for distance in _ROTATIONS[block % 2]:
            x1 = x1 + x2
            x2 = x1 ^ _rotate_left(x2, distance)
        x1 = x1 + schedule[(block + 1) % 3]
        x2 = x2 + schedule[(block + 2) % 3] + np.uint32(block + 1)
    return x1, x2


def components(*values) -> jax.Array:
    """`jnp.stack(values)` of scalars (a 3-vector, a key).

    In a float32 program (64-bit types off) it is built by concatenation, so that under
    `vmap` the result is laid out (batch, k) like the state: `jnp.stack` batches to
    (k, batch) plus a transpose, and the integrator's step then moves data between the
    two layouts (measured on one core: 340 -> 295 ns per float32 realization-step). The
    values are the same, but XLA fuses the step differently and float64 results would
    change in the last bit, so float64 programs keep `jnp.stack`, the layout of the
    float64 reference results."""
    if jax.config.jax_enable_x64:
        return jnp.stack(values)
    return jnp.concatenate([jnp.expand_dims(value, 0) for value in values])


def raw_key(key) -> UInt32[Array, "2"]:
    """The `uint32[2]` data of a Threefry key (typed `jax.random.key` or raw `PRNGKey`)."""
    if jnp.issubdtype(key.dtype, jax.dtypes.prng_key):
        return jax.random.key_data(key)
    return key


def fold_in(key: UInt32[Array, "2"], data: Int[ArrayLike, ""]) -> UInt32[Array, "2"]:
    """`jax.random.fold_in(key, data)` for 0 <= data < 2^32, as a raw key."""
    low = jnp.asarray(data).astype(jnp.uint32)
    return components(*threefry2x32(raw_key(key), jnp.zeros_like(low), low))


def normal(key: UInt32[Array, "2"], count: int) -> Float[Array, " count"]:
    """`jax.random.normal(key, (count,))` in float64: 64 random bits per draw, the
    mantissa of a uniform on [nextafter(-1, 0), 1), then sqrt(2) erfinv(u).

    Traced with 64-bit types off (a float32 program, `core._precision`), the same draw in
    float32: the uniform from the top 23 of the same bits (the float64 uniform truncated
    to float32), then erfinv in float32.
    """
    counter = jnp.arange(count, dtype=jnp.uint32)
    high, low = threefry2x32(raw_key(key), jnp.zeros_like(counter), counter)
    if jax.config.jax_enable_x64:
        bits = (high.astype(jnp.uint64) << np.uint64(32)) | low.astype(jnp.uint64)
        one_to_two = (bits >> np.uint64(12)) | np.uint64(0x3FF0000000000000)
        unit = jax.lax.bitcast_convert_type(one_to_two, jnp.float64) - 1.0
        low_end = np.nextafter(-1.0, 0.0)
    else:
        one_to_two = (high >> np.uint32(9)) | np.uint32(0x3F800000)
        unit = jax.lax.bitcast_convert_type(one_to_two, jnp.float32) - np.float32(1.0)
        low_end = np.nextafter(np.float32(-1.0), np.float32(0.0))
    uniform = jnp.maximum(low_end, unit * (1.0 - low_end) + low_end)
    return math.sqrt(2.0) * jax.scipy.special.erfinv(uniform)
