"""The wind: the horizontal velocity of the air against altitude, an option beside the
paper's still air (`docs/aerodynamics.md#wind`). The air load (`model._air_load`) takes
the velocity relative to it."""

from __future__ import annotations

import abc
from typing import ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

from ..core._errors import as_float, check_knots, check_range
from ..core._errors import float_field as _float
from ._kernels import piecewise_linear

Scalar = Float[ArrayLike, ""]


class AbstractWind(eqx.Module):
    """The wind: the horizontal velocity of the air at an altitude."""

    @abc.abstractmethod
    def velocity(self, altitude: Scalar) -> Float[Array, "3"]:
        """The air's inertial velocity (0, w_Y, w_Z) [m/s] at `altitude` [m]."""


def _horizontal(speed, azimuth_deg) -> Float[Array, "3"]:
    azimuth = jnp.deg2rad(azimuth_deg)
    return jnp.stack([jnp.zeros_like(speed), speed * jnp.cos(azimuth), speed * jnp.sin(azimuth)])


class ConstantWind(AbstractWind):
    """The same wind at every altitude.

    **Fields:** `speed` [m/s] >= 0; `azimuth_deg` [deg]: the direction the air moves
    *towards*, measured in the horizontal (Y, Z) plane from +Y towards +Z (as
    `launch.azimuth_deg`).
    """

    section: ClassVar[str] = "wind"
    speed: jax.Array = _float(0.0)
    azimuth_deg: jax.Array = _float(0.0)

    def __check_init__(self):
        check_range("wind.speed", self.speed, ge=0.0)
        check_range("wind.azimuth_deg", self.azimuth_deg)

    def velocity(self, altitude):
        del altitude
        return _horizontal(self.speed, self.azimuth_deg)


class WindProfile(AbstractWind):
    """Speed and direction tabulated against altitude, interpolated linearly (each
    component of the velocity), held at the ends.

    **Fields:** `altitude` [m] (strictly increasing knots), `speed` [m/s] >= 0 and
    `azimuth_deg` [deg] at the knots (`ConstantWind` for the direction), `scale` [-] >= 0:
    a factor on the whole profile (default 1; one number to disperse).
    """

    section: ClassVar[str] = "wind"
    altitude: Float[Array, " knots"] = eqx.field(converter=as_float)
    speed: Float[Array, " knots"] = eqx.field(converter=as_float)
    azimuth_deg: Float[Array, " knots"] = eqx.field(converter=as_float)
    scale: jax.Array = _float(1.0)

    def __check_init__(self):
        check_knots("wind.altitude", self.altitude, self.speed, self.azimuth_deg)
        check_range("wind.altitude", self.altitude)
        check_range("wind.speed", self.speed, ge=0.0)
        check_range("wind.azimuth_deg", self.azimuth_deg)
        check_range("wind.scale", self.scale, ge=0.0)

    def velocity(self, altitude):
        knots = _horizontal(self.speed, self.azimuth_deg)  # (3, knots)
        y = piecewise_linear(altitude, self.altitude, knots[1])
        z = piecewise_linear(altitude, self.altitude, knots[2])
        return self.scale * jnp.stack([jnp.zeros_like(y), y, z])
