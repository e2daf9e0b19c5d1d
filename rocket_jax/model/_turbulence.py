"""Wind turbulence: Dryden gusts on top of the mean wind, an option beside it
(`docs/aerodynamics.md#turbulence`; `None`, off, by default).

**Spectra** (MIL-F-8785C, the Dryden forms). A vehicle flying at airspeed V through a
frozen turbulence field of intensity sigma and scale length L meets, along its path, a
longitudinal gust of one-sided spectrum

    Phi_u(w) = sigma^2 (2 L / (pi V)) / (1 + (L w / V)^2)

and transverse gusts of

    Phi_v(w) = sigma^2 (L / (pi V)) (1 + 3 (L w / V)^2) / (1 + (L w / V)^2)^2,

both of variance sigma^2, with autocorrelations sigma^2 exp(-xi / L) and
sigma^2 exp(-xi / L) (1 - xi / (2 L)) at the distance xi = V t flown.

**Axes** (a choice for a vehicle that climbs near vertically): the longitudinal gust acts
along the body axis, the two transverse ones along the body's y and z axes. Below
1000 ft MIL-F-8785C gives the vertical component its own intensity and scale
(sigma_w = 0.1 W_20, L_w = h) and the horizontal ones theirs
(sigma_u = sigma_v = sigma_w / (0.177 + 0.000823 h)^0.4, L_u = L_v = h /
(0.177 + 0.000823 h)^1.2, h in ft, at least 10 ft); the body axis is then vertical, so the
longitudinal gust takes (sigma_w, L_w) and the transverse ones (sigma_u, L_u). Above
2000 ft the turbulence is isotropic: L = 1750 ft, sigma from the high-altitude
probability-of-exceedance table; between, both are interpolated linearly in altitude.
The severities: light (W_20 = 15 kt, exceedance 1e-2), moderate (30 kt, 1e-3) and
severe (45 kt, 1e-5).

**Discretisation, exact at the step.** The gusts are unit-variance shaping-filter states
times sigma. The longitudinal state is an Ornstein-Uhlenbeck process of rate a = V / L:
x <- d x + sqrt(1 - d^2) n with d = exp(-a dt). A transverse one is the pair
x1' = -a x1 + sqrt(2 a) white, x2' = a (x1 - x2), read as (sqrt 3 x1 + (1 - sqrt 3) x2)
/ sqrt 2: its transfer function is the Dryden (1 + sqrt 3 s / a) / (1 + s / a)^2.
Over a step at a held, the pair moves by exp(A dt) = d [[1, 0], [a dt, 1]] plus a normal
of covariance Q = 2 int_0^(a dt) exp(-2 r) [[1, r], [r, r^2]] dr (closed form, and a
series for small a dt where the closed form cancels), so the states keep their
stationary covariance [[1, 1/2], [1/2, 1/2]] for any dt and any history of V; V -> 0
freezes them. The gust is sampled between updates from the state at the end of one
step (altitude, and the airspeed against the mean wind) and held until the next, like
the side force; its draws come from the realization's gust key (`gust_key`), a stream
of its own.

**Update rate** (`DrydenTurbulence.update_hz`, 100 Hz by default). The filters advance
every round(1 / (update_hz dt)) steps, exactly over that period, and the gust is held
between: at dt = 1 ms, every 10th step. The filters' rate a = V / L stays below
6.2 rad/s (1 Hz) along `examples/budget.toml`'s ascent (6.1 rad/s 3 m above the pad,
4.9 at burn-out: `docs/aerodynamics.md#turbulence`), so over a 10 ms hold a T <= 0.06:
each held value is an exact sample (the variance stays exact), and the hold scales the
gust's spectrum by sinc^2(f T), less than 1 % below 5 Hz, above the vehicle's and its
controller's bandwidths. A rate of 1 / dt or more advances the filters every step
(measured cost: `docs/benchmarks.md#budget-sources`).
"""

from __future__ import annotations

from typing import ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from ..core._errors import ParameterError, check_range, optional_float, optional_float_field
from ._kernels import (
    components,
    computed_once,
    normal_of_words,
    piecewise_linear,
    raw_key,
    threefry2x32,
)

FOOT = 0.3048
"""[m] per ft."""
KNOT = 1852.0 / 3600.0
"""[m/s] per kt."""
SEVERITIES = ("light", "moderate", "severe")
WIND_AT_20_FT_KT = {"light": 15.0, "moderate": 30.0, "severe": 45.0}
"""W_20, the mean wind 20 ft above the ground that sets the low-altitude intensity [kt]."""
HIGH_ALTITUDE_FT = (500, 1750, 3750, 7500, 15000, 25000, 35000, 45000, 55000, 65000, 75000, 80000)
"""The altitudes of the high-altitude intensity table [ft]."""
HIGH_ALTITUDE_SIGMA_FT_S = {
    "light": (6.6, 6.9, 7.4, 6.7, 4.6, 2.7, 0.4, 0.0, 0.0, 0.0, 0.0, 0.0),
    "moderate": (8.6, 9.6, 10.6, 10.1, 8.0, 6.6, 5.0, 4.2, 2.7, 0.0, 0.0, 0.0),
    "severe": (15.6, 17.6, 23.0, 23.6, 22.1, 20.0, 16.0, 15.1, 12.1, 7.9, 6.2, 5.1),
}
"""sigma [ft/s] against `HIGH_ALTITUDE_FT` at the exceedance probabilities 1e-2, 1e-3 and
1e-5 (MIL-F-8785C's figure, as tabulated by MATLAB's and JSBSim's Dryden models); held
above 80 000 ft."""
LOW_ALTITUDE_FT = 1000.0
HIGH_ALTITUDE_START_FT = 2000.0
HIGH_ALTITUDE_SCALE_FT = 1750.0
MIN_ALTITUDE_FT = 10.0
"""The low-altitude forms are used from 10 ft up; below, as at 10 ft."""
DEFAULT_UPDATE_HZ = 100.0
"""[Hz] The filters' default update rate (module docstring)."""
SERIES_BELOW = 0.25
"""2 a dt below which Q comes from its series (10 terms: relative error below 1e-14;
above, the closed forms lose at most 3 digits to cancellation)."""


class DrydenTurbulence(eqx.Module):
    """Dryden gusts (module docstring), on top of the mean wind.

    **Fields:** `severity` (static): `"light"`, `"moderate"` (default) or `"severe"`,
    the MIL-F-8785C intensities and scale lengths against altitude; `sigma` [m/s] >= 0
    and `scale_length` [m] > 0 (each optional): given values for all three components
    at every altitude, in place of the severity's; `update_hz` [Hz] > 0, default 100:
    the filters advance, exactly, every round(1 / (update_hz dt)) steps (at least 1)
    and the gust is held between (a `lax.cond`, so the other steps draw nothing); 1 / dt
    or more: every step (module docstring).
    """

    section: ClassVar[str] = "turbulence"
    severity: str = eqx.field(static=True, default="moderate")
    sigma: jax.Array | None = optional_float_field()
    scale_length: jax.Array | None = optional_float_field()
    update_hz: jax.Array = eqx.field(default=DEFAULT_UPDATE_HZ, converter=optional_float)

    def __check_init__(self):
        if self.severity not in SEVERITIES:
            raise ParameterError(
                f"turbulence.severity = {self.severity!r} is not allowed: choose one of "
                f"{', '.join(repr(s) for s in SEVERITIES)}",
                field="turbulence.severity",
            )
        if self.sigma is not None:
            check_range("turbulence.sigma", self.sigma, ge=0.0)
        if self.scale_length is not None:
            check_range("turbulence.scale_length", self.scale_length, gt=0.0)
        if self.update_hz is None:
            raise ParameterError(
                "turbulence.update_hz = None is not allowed: give a rate [Hz] > 0 (1 / dt "
                f"or more advances the gusts every step; default {DEFAULT_UPDATE_HZ})",
                field="turbulence.update_hz",
            )
        check_range("turbulence.update_hz", self.update_hz, gt=0.0)

    def update_steps(self, dt) -> jax.Array:
        """The update period in whole steps of `dt` [s]: round(1 / (update_hz dt)) >= 1
        (`jnp.round`: halves to even)."""
        return jnp.maximum(jnp.round(1.0 / (self.update_hz * dt)), 1.0).astype(jnp.int32)

    def intensities_and_scales(self, altitude) -> tuple[Float[Array, "2"], Float[Array, "2"]]:
        """(sigma, L) at `altitude` [m]: each (longitudinal, transverse), [m/s] and [m]."""
        sigma, scale = mil_intensities_and_scales(self.severity, altitude)
        if self.sigma is not None:
            sigma = jnp.broadcast_to(self.sigma, (2,)).astype(sigma.dtype)
        if self.scale_length is not None:
            scale = jnp.broadcast_to(self.scale_length, (2,)).astype(scale.dtype)
        return sigma, scale


def mil_intensities_and_scales(severity: str, altitude) -> tuple[Array, Array]:
    """MIL-F-8785C's (sigma, L) at `altitude` [m] for `severity` (module docstring):
    (longitudinal = vertical, transverse = horizontal), [m/s] and [m]."""
    h = jnp.maximum(jnp.asarray(altitude) / FOOT, MIN_ALTITUDE_FT)
    low_h = jnp.minimum(h, LOW_ALTITUDE_FT)
    factor = 0.177 + 0.000823 * low_h
    fifth = jnp.exp(0.2 * jnp.log(factor))  # factor^0.2: one power for both below
    sigma_w = 0.1 * WIND_AT_20_FT_KT[severity] * KNOT / FOOT  # [ft/s]
    low_sigma = jnp.stack([sigma_w, sigma_w / fifth**2])
    low_scale = jnp.stack([low_h, low_h / (factor * fifth)])
    table = np.asarray(HIGH_ALTITUDE_SIGMA_FT_S[severity])
    high_h = jnp.maximum(h, HIGH_ALTITUDE_START_FT)
    high_sigma = piecewise_linear(high_h, np.asarray(HIGH_ALTITUDE_FT, float), table)
    blend = jnp.clip((h - LOW_ALTITUDE_FT) / (HIGH_ALTITUDE_START_FT - LOW_ALTITUDE_FT), 0, 1)
    sigma = (1.0 - blend) * low_sigma + blend * high_sigma
    scale = (1.0 - blend) * low_scale + blend * HIGH_ALTITUDE_SCALE_FT
    return sigma * FOOT, scale * FOOT


class Gust(eqx.Module):
    """The turbulence's state in a flight (`State.gust`): `filters` (5,), the
    unit-variance shaping-filter states (longitudinal x; transverse y: x1, x2;
    transverse z: x1, x2), and `velocity` (3,), the gust in body axes [m/s], held over
    a step."""

    filters: Float[Array, "5"]
    velocity: Float[Array, "3"]


def gust_key(key) -> jax.Array:
    """A realization's gust key from its side-load key `key`: Threefry of the counter
    (2, 0) under it, a word pair apart from every `fold_in` of the key (counters (0, i)),
    from `jax.random.split` ((0, 0) and (0, 1)) and from `model._control.sensor_key`
    ((1, 0))."""
    two, zero = jnp.full((), 2, jnp.uint32), jnp.zeros((), jnp.uint32)
    return components(*threefry2x32(raw_key(key), two, zero))


def _transverse_output(x1, x2):
    return (np.sqrt(3.0) * x1 + (1.0 - np.sqrt(3.0)) * x2) / np.sqrt(2.0)


def gust_velocity(turbulence: DrydenTurbulence, filters, altitude) -> Float[Array, "3"]:
    """The body-axis gust [m/s] of the filter states `filters` at `altitude` [m]."""
    sigma, _ = turbulence.intensities_and_scales(altitude)
    return _velocity(filters, sigma)


def _velocity(filters, sigma) -> Float[Array, "3"]:
    lateral = _transverse_output(filters[1::2], filters[2::2])
    return jnp.concatenate([sigma[:1] * filters[:1], sigma[1] * lateral])


def stationary_gust(turbulence: DrydenTurbulence, key, altitude) -> Gust:
    """A `Gust` drawn from the filters' stationary distribution (draw 0 of `key`, a
    `gust_key`): the field the vehicle starts in."""
    n = step_draws(key, 0)
    # Cholesky factor of the transverse pair's covariance [[1, 1/2], [1/2, 1/2]]
    filters = jnp.stack([n[0], n[1], 0.5 * (n[1] + n[2]), n[3], 0.5 * (n[3] + n[4])])
    return Gust(filters, gust_velocity(turbulence, filters, altitude))


def _tail(x, e, order: int, terms: int = 10):
    """e^-x sum_(j > order) x^j / j! = 1 - e^-x sum_(j <= order) x^j / j!, by its series
    (Horner), for small x where the difference cancels; `e` = e^-x."""
    total = jnp.ones_like(x)
    for j in range(order + terms, order + 1, -1):
        total = 1.0 + x / j * total
    return e * x ** (order + 1) / float(np.prod(np.arange(1, order + 2))) * total


def transverse_covariance(x, e=None) -> tuple[Array, Array, Array]:
    """(Q11, Q12, Q22) of a transverse pair's step noise at x = 2 a dt (module
    docstring): 1 - e^-x, (1 - e^-x (1 + x)) / 2, (1 - e^-x (1 + x + x^2 / 2)) / 2;
    `e` = e^-x if known (`advance_gust` has it)."""
    e = jnp.exp(-x) if e is None else e
    small = x < SERIES_BELOW
    xs = jnp.where(small, x, 0.0)
    xl = jnp.where(small, SERIES_BELOW, x)
    q11 = jnp.where(small, _tail(xs, e, 0), 1.0 - e)
    q12 = jnp.where(small, 0.5 * _tail(xs, e, 1), 0.5 * (1.0 - e * (1.0 + xl)))
    closed22 = 0.5 * (1.0 - e * (1.0 + xl + 0.5 * xl**2))
    q22 = jnp.where(small, 0.5 * _tail(xs, e, 2), closed22)
    return q11, q12, q22


def _safe_sqrt(value):
    positive = value > 0.0
    return jnp.where(positive, jnp.sqrt(jnp.where(positive, value, 1.0)), 0.0)


def advance_gust(turbulence: DrydenTurbulence, gust: Gust, altitude, airspeed, dt, draws) -> Gust:
    """The `Gust` one step of `dt` [s] on from `gust`, at `altitude` [m] and `airspeed`
    [m/s] (against the mean wind), held over the step; `draws` are 5 standard normals
    (module docstring: exact for any dt).

    The draws, the intensities and scales, the step's coefficients and the new states
    each pass `computed_once`: XLA would otherwise fuse each into every reader, and the
    hash of the draws alone into five (measured: the step's operations doubled)."""
    draws = computed_once(draws)
    sigma, scale = turbulence.intensities_and_scales(altitude)
    sigma_scale = computed_once(jnp.concatenate([sigma, scale]))
    sigma, scale = sigma_scale[:2], sigma_scale[2:]
    rate_dt = jnp.maximum(airspeed, 0.0) * dt / scale  # a dt (longitudinal, transverse)
    below_one = jnp.expm1(-rate_dt)  # the only exponentials: d = 1 + this, d^2 = e^-2a dt
    decay = 1.0 + below_one
    q11, q12, q22 = transverse_covariance(2.0 * rate_dt[1], decay[1] ** 2)
    l11 = _safe_sqrt(q11)
    l21 = jnp.where(l11 > 0.0, q12 / jnp.where(l11 > 0.0, l11, 1.0), 0.0)
    l22 = _safe_sqrt(q22 - l21**2)
    shock = _safe_sqrt(-below_one[0] * (2.0 + below_one[0]))  # sqrt(1 - d^2)
    c = computed_once(jnp.stack([decay[0], shock, decay[1], rate_dt[1], l11, l21, l22]))
    f = gust.filters
    x1, x2 = f[1::2], f[2::2]
    n1, n2 = draws[1::2], draws[2::2]
    longitudinal = c[0] * f[0] + c[1] * draws[0]
    new_x1 = c[2] * x1 + c[4] * n1
    new_x2 = c[2] * (c[3] * x1 + x2) + c[5] * n1 + c[6] * n2
    filters = jnp.stack([longitudinal, new_x1[0], new_x2[0], new_x1[1], new_x2[1]])
    filters = computed_once(filters)
    return Gust(filters, _velocity(filters, sigma))


def step_draws(key, step) -> Float[Array, "5"]:
    """The 5 standard normals of step `step` under a `gust_key` (step 0: the initial
    field's, `stationary_gust`): Threefry of the counters (step, 0), (step, 1) and
    (step, 2) under the key, each of the first five 32-bit words one normal through a
    uniform of 32 bits, sqrt(2) erfinv(2 u - 1) (tails to 6.2 sigma). Three hashes, where
    `_kernels.normal` takes one per draw and one more for the key: measured, that
    cost the step a quarter of its operations. Each hash and each normal is computed on
    one scalar per realization and the five stacked last: under `vmap` the
    realizations are then the inner dimension of every elementwise kernel, which
    vectorises; hashing a (3,) counter and slicing its words made one (block, 5)
    kernel that did not (profiled: that kernel took 21.5 of the gusts' 61.5 us per
    100-realization block-step, this layout 9.8 of 40.5;
    `docs/benchmarks.md#budget-sources`)."""
    key, step = raw_key(key), jnp.asarray(step).astype(jnp.uint32)
    pairs = [threefry2x32(key, step, jnp.uint32(i)) for i in range(3)]
    words = [pairs[0][0], pairs[1][0], pairs[2][0], pairs[0][1], pairs[1][1]]
    return jnp.stack([normal_of_words(word) for word in words])
