"""NASA Glenn Research Center "Earth Atmosphere Model" (the paper's Ref. 32, Sec. II).

Three altitude bands, with h the altitude above sea level in metres:

| band | temperature T [deg C] | pressure p [kPa] |
| --- | --- | --- |
| h < 11 km | 15.04 - 0.00649 h | 101.29 ((T + 273.1) / 288.08)^5.256 |
| 11-25 km | -56.46 | 22.65 exp(1.73 - 0.000157 h) |
| h > 25 km | -131.21 + 0.00299 h | 2.488 ((T + 273.1) / 216.6)^-11.388 |

and rho = p / (0.2869 (T + 273.1)) [kg/m^3]. Departure from the paper's print: its
11-25 km coefficient 22.56 is a typo for NASA's 22.65 (`docs/model.md#atmosphere`); with
22.65 the pressure is continuous at 11 km. The model itself jumps by about 1.6 % at 25 km.

Each band is evaluated at the altitude clipped to that band, so no branch ever sees an
argument outside its domain: values and gradients stay finite for every altitude
(the double-`where` pattern).
"""

from __future__ import annotations

from typing import ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import ArrayLike, Float

from ..core._errors import check_range, concrete_float
from ..core._errors import float_field as _float


class AtmosphereState(eqx.Module):
    """Ambient state at one altitude (or an array of altitudes).

    **Fields:** `pressure` [Pa], `density` [kg/m^3], `temperature` [K],
    `speed_of_sound` [m/s].
    """

    pressure: jax.Array
    density: jax.Array
    temperature: jax.Array
    speed_of_sound: jax.Array


class NasaGlennAtmosphere(eqx.Module):
    """The NASA Glenn model with the constants of its published formulas.

    **Fields:**

    - `gamma`: ratio of specific heats of air [-] (Table I: 1.4), for the speed of sound.
    - `gas_constant`: specific gas constant of air [J/(kg K)] (Table I: 287), for the
      speed of sound. (The density formula uses the model's own 0.2869 kJ/(kg K).)
    - `tropopause`: lower band edge [m] (11 000).
    - `stratopause`: upper band edge [m] (25 000).
    """

    section: ClassVar[str] = "atmosphere"
    gamma: jax.Array = _float(1.4)
    gas_constant: jax.Array = _float(287.0)
    tropopause: jax.Array = _float(11_000.0)
    stratopause: jax.Array = _float(25_000.0)

    def __check_init__(self):
        check_range("atmosphere.gamma", self.gamma, gt=1.0)
        check_range("atmosphere.gas_constant", self.gas_constant, gt=0.0)
        check_range("atmosphere.tropopause", self.tropopause, gt=0.0)
        check_range("atmosphere.stratopause", self.stratopause, gt=concrete_float(self.tropopause))

    def temperature_celsius(self, altitude: Float[ArrayLike, "*h"]) -> Float[jax.Array, "*h"]:
        """Air temperature T [deg C] at `altitude` [m]."""
        h = jnp.asarray(altitude, dtype=float)
        lower = 15.04 - 0.00649 * jnp.minimum(h, self.tropopause)
        upper = -131.21 + 0.00299 * jnp.maximum(h, self.stratopause)
        middle = jnp.full_like(h, -56.46)
        return self._select(h, lower, middle, upper)

    def pressure(self, altitude: Float[ArrayLike, "*h"]) -> Float[jax.Array, "*h"]:
        """Air pressure p_a [Pa] at `altitude` [m].

        All three bands are written as p = c exp(k log(u) + m) (k = 0, u = 1 in the
        isothermal band), so that one log and one exp serve every altitude.
        """
        h = jnp.asarray(altitude, dtype=float)
        h_low = jnp.minimum(h, self.tropopause)
        h_mid = jnp.clip(h, self.tropopause, self.stratopause)
        h_up = jnp.maximum(h, self.stratopause)
        u_low = (15.04 - 0.00649 * h_low + 273.1) / 288.08
        u_up = (-131.21 + 0.00299 * h_up + 273.1) / 216.6
        one, zero = jnp.ones_like(h), jnp.zeros_like(h)
        scale = self._select(h, 101.29 * one, 22.65 * one, 2.488 * one)
        exponent = self._select(h, 5.256 * one, zero, -11.388 * one)
        base = self._select(h, u_low, one, u_up)
        offset = self._select(h, zero, 1.73 - 0.000157 * h_mid, zero)
        return 1.0e3 * scale * jnp.exp(exponent * jnp.log(base) + offset)

    def __call__(self, altitude: Float[ArrayLike, "*h"]) -> AtmosphereState:
        """Pressure, density, temperature and speed of sound at `altitude` [m]."""
        pressure = self.pressure(altitude)
        temperature = self.temperature_celsius(altitude) + 273.1
        density = pressure / (286.9 * temperature)
        speed_of_sound = jnp.sqrt(self.gamma * self.gas_constant * temperature)
        return AtmosphereState(pressure, density, temperature, speed_of_sound)

    def altitude_from_pressure(self, pressure: Float[ArrayLike, "*p"]) -> Float[jax.Array, "*p"]:
        """Inverse of `pressure`: the altitude [m] where p_a equals `pressure` [Pa].

        Closed form in each band. Where the model jumps at 25 km, pressures inside the
        jump map to 25 km.
        """
        p_kpa = jnp.asarray(pressure, dtype=float) / 1.0e3
        p_tropopause = self.pressure(self.tropopause) / 1.0e3
        p_strat_low = 22.65 * jnp.exp(1.73 - 0.000157 * self.stratopause)
        p_low = jnp.maximum(p_kpa, p_tropopause)
        p_mid = jnp.clip(p_kpa, p_strat_low, p_tropopause)
        p_up = jnp.minimum(p_kpa, self.pressure(self.stratopause) / 1.0e3)
        h_low = (15.04 + 273.1 - 288.08 * (p_low / 101.29) ** (1 / 5.256)) / 0.00649
        h_mid = (1.73 - jnp.log(p_mid / 22.65)) / 0.000157
        h_up = (216.6 * (p_up / 2.488) ** (-1 / 11.388) - 273.1 + 131.21) / 0.00299
        return jnp.where(
            p_kpa >= p_tropopause,
            h_low,
            jnp.where(p_kpa >= p_strat_low, h_mid, jnp.maximum(h_up, self.stratopause)),
        )

    def _select(self, h, lower, middle, upper):
        return jnp.where(h < self.tropopause, lower, jnp.where(h < self.stratopause, middle, upper))
