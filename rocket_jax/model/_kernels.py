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


def sin_small(x: Float[ArrayLike, "*n"]) -> Float[Array, "*n"]:
    """sin x for |x| <= pi/4: `sincos`'s polynomial without the range reduction (for
    such x the reduction is exact and the quadrant 0, so the value is `sincos`'s, bit
    for bit)."""
    x = jnp.asarray(x, dtype=float)
    z = x * x
    return x + x * z * _horner(_SIN_COEFFICIENTS, z)


# Cephes asin.c: asin x = x + x z P(z) / Q(z), z = x^2, for |x| <= 0.625
_ASIN_P = (
    4.253011369004428248960e-3,
    -6.019598008014123785661e-1,
    5.444622390564711410273e0,
    -1.626247967210700244449e1,
    1.956261983317594739197e1,
    -8.198089802484824371615e0,
)
_ASIN_Q = (
    1.0,
    -1.474091372988853791896e1,
    7.049610280856842141659e1,
    -1.471791292232726029859e2,
    1.395105614657485689735e2,
    -4.918853881490881290097e1,
)
ARCSIN_SMALL_BOUND = 0.625
"""The largest |x| for `arcsin_small`."""


def arcsin_small(x: Float[ArrayLike, "*n"]) -> Float[Array, "*n"]:
    """asin x for |x| <= 0.625 (sin 38.7 degrees) by Cephes' rational approximation,
    within 1 ulp of NumPy's (tested); float64 `jnp.arcsin` calls scalar libm."""
    x = jnp.asarray(x, dtype=float)
    z = x * x
    return x + x * (z * _horner(_ASIN_P, z) / _horner(_ASIN_Q, z))


# Cephes atan.c: a rational approximation on [0, 0.66] after reduction by pi/4 or pi/2
_ATAN_P = (
    -8.750608600031904122785e-1,
    -1.615753718733365076637e1,
    -7.500855792314704667340e1,
    -1.228866684490136173410e2,
    -6.485021904942025371773e1,
)
_ATAN_Q = (
    1.0,
    2.485846490142306297962e1,
    1.650270098316988542046e2,
    4.328810604912902668951e2,
    4.853903996359136964868e2,
    1.945506571482613964425e2,
)
_ATAN_MOREBITS = 6.123233995736765886130e-17
_TAN_3PI_8 = 2.41421356237309504880


def _atan_nonnegative(t):
    """atan(t) for t >= 0 (t = inf gives pi/2), Cephes' `atan.c` scheme."""
    large, middle = t > _TAN_3PI_8, t > 0.66
    safe = jnp.where(large, t, 1.0)
    x = jnp.where(large, -1.0 / safe, jnp.where(middle, (t - 1.0) / (t + 1.0), t))
    base = jnp.where(large, 0.5 * math.pi, jnp.where(middle, 0.25 * math.pi, 0.0))
    extra = jnp.where(large, _ATAN_MOREBITS, jnp.where(middle, 0.5 * _ATAN_MOREBITS, 0.0))
    z = x * x
    z = z * _horner(_ATAN_P, z) / _horner(_ATAN_Q, z)
    return base + (x * z + x + extra)


def angle_from_axis(lateral: Float[ArrayLike, "*n"], axial: Float[ArrayLike, "*n"]):
    """atan2(lateral, axial) for `lateral` >= 0, in [0, pi]: the angle between a vector
    and an axis, from its component along the axis and the norm of the rest; 0 for the
    zero vector. Plain arithmetic that XLA vectorises (float64 `jnp.arctan2` calls scalar
    libm); within 2 ulp of NumPy's (tested)."""
    lateral, axial = jnp.asarray(lateral, dtype=float), jnp.asarray(axial, dtype=float)
    magnitude = jnp.abs(axial)
    defined = (lateral > 0.0) | (magnitude > 0.0)
    ratio = jnp.where(
        magnitude > 0.0, lateral / jnp.where(magnitude > 0.0, magnitude, 1.0), jnp.inf
    )
    angle = _atan_nonnegative(jnp.where(defined, ratio, 0.0))
    return jnp.where(axial < 0.0, math.pi - angle, angle)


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


def computed_once(vector: Float[ArrayLike, " n"]) -> Float[Array, " n"]:
    """`vector` unchanged, as the product I @ vector with the identity matrix: a fusion
    boundary for XLA's CPU backend.

    XLA fuses cheap elementwise producers into *every* consumer, so a value read by several
    fused kernels is computed once in each (the `sincos` polynomial above, for instance,
    inside every element of a rotation matrix). XLA does not fuse through a matrix
    product, so the value behind one is computed once and read from memory (on CPU
    `jax.lax.optimization_barrier` is removed before fusion and does not do this). The
    product is exact for finite values (1 x + 0 y + 0 z), except that -0.0 becomes +0.0.
    Used where it measurably pays (`model._dynamics`, `docs/aerodynamics.md`).
    """
    vector = jnp.asarray(vector)
    return jnp.eye(vector.shape[-1], dtype=vector.dtype) @ vector


def piecewise_linear(
    x: Float[ArrayLike, "*m"], knots: Float[ArrayLike, " k"], values: Float[ArrayLike, " k"]
) -> Float[Array, "*m"]:
    """The piecewise-linear interpolant of `values` at strictly increasing `knots`, held
    constant outside them, as a sum of clipped ramps,
    values_0 + sum_k slope_k clip(x - knot_k, 0, knot_{k+1} - knot_k): exact, no search in
    the hot loop, differentiable almost everywhere (at a knot, the slope of one side)."""
    x = jnp.asarray(x, dtype=float)[..., None]
    widths = jnp.diff(knots)
    slopes = jnp.diff(values) / widths
    ramps = jnp.clip(x - knots[:-1], 0.0, widths)
    return values[0] + jnp.sum(slopes * ramps, axis=-1)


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
    if not jax.config.jax_enable_x64:
        return normal_of_words(high)  # the top 23 bits of the high word
    bits = (high.astype(jnp.uint64) << np.uint64(32)) | low.astype(jnp.uint64)
    one_to_two = (bits >> np.uint64(12)) | np.uint64(0x3FF0000000000000)
    unit = jax.lax.bitcast_convert_type(one_to_two, jnp.float64) - 1.0
    return normal_of_unit(unit, np.nextafter(-1.0, 0.0))


def normal_of_unit(unit, low_end) -> Array:
    """Standard normals from uniforms `unit` on [0, 1): mapped onto [`low_end`, 1)
    (`low_end` = nextafter(-1, 0) in the program's float type), then sqrt(2) erfinv."""
    uniform = jnp.maximum(low_end, unit * (1.0 - low_end) + low_end)
    return math.sqrt(2.0) * jax.scipy.special.erfinv(uniform)


def normal_of_words(words: UInt32[Array, " n"]) -> Float[Array, " n"]:
    """Standard normals from 32-bit words, one each: a uniform of the word's 32 bits in
    float64 (its top 23 in a float32 program), then `normal_of_unit` (tails to 6.2
    sigma in float64)."""
    if jax.config.jax_enable_x64:
        bits = (words.astype(jnp.uint64) << np.uint64(20)) | np.uint64(0x3FF0000000000000)
        unit = jax.lax.bitcast_convert_type(bits, jnp.float64) - 1.0
        return normal_of_unit(unit, np.nextafter(-1.0, 0.0))
    bits = (words >> np.uint32(9)) | np.uint32(0x3F800000)
    unit = jax.lax.bitcast_convert_type(bits, jnp.float32) - np.float32(1.0)
    return normal_of_unit(unit, np.nextafter(np.float32(-1.0), np.float32(0.0)))
