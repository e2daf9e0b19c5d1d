"""Model parameters as immutable `equinox.Module`s (PyTrees of float64 arrays).

The defaults are the paper's Table I plus the project's documented choices
(`docs/model.md#separation-criterion`, `docs/model.md#unstated-inputs`); `rocket_jax.presets`
builds the named presets.
Every float field is stored as a JAX array, so that changing a value never retraces a
jitted function and every field can be differentiated with `jax.grad`.

Invalid values raise `ParameterError` naming the field, the value and the allowed range.
"""

from __future__ import annotations

from typing import ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from ..core._errors import (
    ParameterError,
    check_range,
    concrete_float,
    optional_float_field,
)
from ..core._errors import float_field as _float
from ._air_load import AbstractAerodynamics, check_geometry
from ._atmosphere import NasaGlennAtmosphere
from ._control import GimbalControl
from ._drag import DragTable
from ._turbulence import DrydenTurbulence
from ._wind import AbstractWind

MAX_MISALIGNMENT_DEG = 5.0
"""The largest thrust misalignment accepted [deg] (real ones are tenths of a degree; the
model adds the misalignment's direction cosines to the gimbal's,
`docs/control.md#static-sources`)."""


class Vehicle(eqx.Module):
    """Rigid cylindrical rocket body (Table I, Fig. 1).

    **Fields:**

    - `mass`: lift-off mass M(0) [kg].
    - `roll_inertia`: I_xx at lift-off [kg m^2].
    - `pitch_inertia`: I = I_yy = I_zz at lift-off [kg m^2].
    - `length`: L, apex to nozzle exit [m].
    - `cg_from_apex`: b, distance of the centre of mass from the apex [m]; the nozzle
      exit lies L - b behind it.
    - `body_radius`: R_i, radius of the body and combustion chamber [m].
    - `reference_area`: A_R of the drag law Eq. 4 [m^2]; `None` means pi R_i^2.

    Static budget sources (`docs/control.md#static-sources`), each `None` by default: off,
    and the flight is the model without them, bit for bit. Each may be set, dispersed and
    differentiated like any other field once given a value.

    - `thrust_misalignment_deg`: epsilon, the thrust line's angle to the nozzle axis [deg],
      0 <= epsilon <= 5 (typically 0.1 to 0.25).
    - `thrust_misalignment_azimuth_deg`: its direction in the body's (y, z) plane [deg],
      from +y towards +z; `None` is 0.
    - `cg_offset_y`, `cg_offset_z`: (d_y, d_z), the centre of mass off the body axis
      [m], inside the body (sqrt(d_y^2 + d_z^2) < R_i); `None` is 0.

    The inertias scale with the mass, I(t) = I(0) M(t)/M(0) (the paper does not say how they
    change; `docs/model.md#unstated-inputs`).
    """

    section: ClassVar[str] = "vehicle"
    mass: jax.Array = _float(1200.0)
    roll_inertia: jax.Array = _float(135.0)
    pitch_inertia: jax.Array = _float(10_000.0)
    length: jax.Array = _float(10.0)
    cg_from_apex: jax.Array = _float(5.0)
    body_radius: jax.Array = _float(0.2)
    reference_area: jax.Array | None = optional_float_field()
    thrust_misalignment_deg: jax.Array | None = optional_float_field()
    thrust_misalignment_azimuth_deg: jax.Array | None = optional_float_field()
    cg_offset_y: jax.Array | None = optional_float_field()
    cg_offset_z: jax.Array | None = optional_float_field()

    def __check_init__(self):
        for name in ("mass", "roll_inertia", "pitch_inertia", "length", "body_radius"):
            check_range(f"vehicle.{name}", getattr(self, name), gt=0.0)
        length = concrete_float(self.length)
        check_range("vehicle.cg_from_apex", self.cg_from_apex, gt=0.0, lt=length)
        if self.reference_area is not None:
            check_range("vehicle.reference_area", self.reference_area, gt=0.0)
        if self.thrust_misalignment_deg is not None:
            check_range(
                "vehicle.thrust_misalignment_deg",
                self.thrust_misalignment_deg,
                ge=0.0,
                le=MAX_MISALIGNMENT_DEG,
            )
        if self.thrust_misalignment_azimuth_deg is not None:
            check_range(
                "vehicle.thrust_misalignment_azimuth_deg", self.thrust_misalignment_azimuth_deg
            )
        self._check_cg_offset()

    def _check_cg_offset(self):
        """Each offset within +-R_i, and the centre of mass inside the body."""
        radius = concrete_float(self.body_radius)
        bounds = {} if radius is None else {"gt": -radius, "lt": radius}  # traced: unchecked
        for name in ("cg_offset_y", "cg_offset_z"):
            if getattr(self, name) is not None:
                check_range(f"vehicle.{name}", getattr(self, name), **bounds)
        given = [v for v in (self.cg_offset_y, self.cg_offset_z) if v is not None]
        values = [concrete_float(v) for v in given]
        if radius is None or not given or any(v is None for v in values):
            return  # unset, or traced
        distance = np.sqrt(sum(np.asarray(v) ** 2 for v in values))
        if np.all(distance < radius):
            return
        raise ParameterError(
            f"vehicle.cg_offset_y and cg_offset_z put the centre of mass "
            f"{np.max(distance):.6g} m off the axis, outside the body: the offset must be "
            f"less than vehicle.body_radius = {np.asarray(radius).tolist()} m",
            field="vehicle.cg_offset_y",
        )

    @property
    def drag_area(self) -> jax.Array:
        """A_R [m^2]: `reference_area`, or pi R_i^2 when that is `None`."""
        if self.reference_area is None:
            return jnp.pi * self.body_radius**2
        return self.reference_area

    @property
    def nozzle_lever_arm(self) -> jax.Array:
        """L - b [m]: centre of mass to nozzle exit, the lever of the side load (Eq. 26)."""
        return self.length - self.cg_from_apex

    @property
    def thrust_misalignment(self) -> Float[Array, "2"] | None:
        """(m_y, m_z) = sin epsilon (cos az, sin az): the lateral direction cosines of the
        thrust line off the nozzle axis, in body axes; `None` while unset."""
        if self.thrust_misalignment_deg is None:
            return None
        azimuth = self.thrust_misalignment_azimuth_deg
        azimuth = jnp.zeros(()) if azimuth is None else jnp.deg2rad(azimuth)
        return jnp.sin(jnp.deg2rad(self.thrust_misalignment_deg)) * jnp.stack(
            [jnp.cos(azimuth), jnp.sin(azimuth)]
        )

    @property
    def cg_offset(self) -> Float[Array, "2"] | None:
        """(d_y, d_z) [m], the centre of mass off the body axis in body axes; `None`
        while both are unset."""
        if self.cg_offset_y is None and self.cg_offset_z is None:
            return None
        return jnp.stack(
            [jnp.zeros(()) if d is None else d for d in (self.cg_offset_y, self.cg_offset_z)]
        )


class Nozzle(eqx.Module):
    """Conical divergent nozzle (Table I).

    **Fields:**

    - `throat_radius`: r_t [m].
    - `exit_radius`: R_e [m]; must exceed `throat_radius`.
    - `half_angle_deg`: divergence half-angle alpha of the cone [deg];
      R(x) = r_t + x tan(alpha), x measured from the throat.
    """

    section: ClassVar[str] = "nozzle"
    throat_radius: jax.Array = _float(0.05)
    exit_radius: jax.Array = _float(0.25)
    half_angle_deg: jax.Array = _float(15.0)

    def __check_init__(self):
        check_range("nozzle.throat_radius", self.throat_radius, gt=0.0)
        throat = concrete_float(self.throat_radius)
        check_range("nozzle.exit_radius", self.exit_radius, gt=throat)
        check_range("nozzle.half_angle_deg", self.half_angle_deg, gt=0.0, lt=90.0)

    @property
    def throat_area(self) -> jax.Array:
        return jnp.pi * self.throat_radius**2

    @property
    def exit_area(self) -> jax.Array:
        return jnp.pi * self.exit_radius**2

    @property
    def area_ratio(self) -> jax.Array:
        """Exit area ratio A_e / A_t (25 for Table I)."""
        return (self.exit_radius / self.throat_radius) ** 2

    @property
    def length(self) -> jax.Array:
        """Axial length of the divergent cone, throat to exit [m]."""
        return (self.exit_radius - self.throat_radius) / jnp.tan(jnp.deg2rad(self.half_angle_deg))


class Chamber(eqx.Module):
    """Combustion chamber (stagnation) state and exhaust gas (Table I).

    **Fields:**

    - `pressure`: P_0 [Pa].
    - `temperature`: T_0 [K].
    - `gamma`: ratio of specific heats of the exhaust gas [-]; must exceed 1.
    - `gas_constant`: specific gas constant of the exhaust [J/(kg K)] (Table I prints the
      unit as J/kg m^2, a typo).
    """

    section: ClassVar[str] = "chamber"
    pressure: jax.Array = _float(7.0e6)
    temperature: jax.Array = _float(3600.0)
    gamma: jax.Array = _float(1.34)
    gas_constant: jax.Array = _float(355.47)

    def __check_init__(self):
        check_range("chamber.pressure", self.pressure, gt=0.0)
        check_range("chamber.temperature", self.temperature, gt=0.0)
        check_range("chamber.gamma", self.gamma, gt=1.0)
        check_range("chamber.gas_constant", self.gas_constant, gt=0.0)


class Separation(eqx.Module):
    """Closure of the mean separation line (Sec. III C, Sec. IV, Eqs. 48-50).

    **Fields:**

    - `pressure_rise`: c = P_2 / P_a of Eq. 49 [-]. The paper states 0.85; 1.096
      reproduces its published side-load end (3.85 km, about 11 s;
      `docs/model.md#separation-criterion`).
    - `deflection_angle_deg`: flow deflection (turning) angle theta of Eq. 50 [deg].
    - `interaction_length`: L_s = sigma_s, length of the shock-boundary-layer interaction
      zone [m] (the paper gives 1-5 cm; default 3 cm, `docs/model.md#unstated-inputs`).
    """

    section: ClassVar[str] = "separation"
    pressure_rise: jax.Array = _float(1.096)
    deflection_angle_deg: jax.Array = _float(15.2)
    interaction_length: jax.Array = _float(0.03)

    def __check_init__(self):
        check_range("separation.pressure_rise", self.pressure_rise, gt=0.0)
        check_range("separation.deflection_angle_deg", self.deflection_angle_deg, gt=0.0, lt=45.0)
        check_range("separation.interaction_length", self.interaction_length, gt=0.0)


class Flight(eqx.Module):
    """Flight-level inputs the paper leaves unstated (`docs/model.md#unstated-inputs`).

    **Fields:**

    - `burn_time`: engine burn time [s]; the mass flow, thrust and jet-damping terms
      stop at this time (25 s: thrust for the whole simulated flight). 0 gives an
      unpowered body.
    - `gravity`: gravitational acceleration g [m/s^2], acting along -X.
    """

    section: ClassVar[str] = "flight"
    burn_time: jax.Array = _float(25.0)
    gravity: jax.Array = _float(9.80665)

    def __check_init__(self):
        check_range("flight.burn_time", self.burn_time, ge=0.0)
        check_range("flight.gravity", self.gravity, ge=0.0)


class Launch(eqx.Module):
    """Launch conditions: the attitude at lift-off (the paper's launch is vertical).

    **Fields:**

    - `elevation_deg`: tilt epsilon of the rocket axis from the vertical [deg], in
      [0, 90); 0 is vertical (default).
    - `azimuth_deg`: direction alpha of the tilt in the horizontal (Y, Z) plane [deg],
      measured from +Y towards +Z (default 0).

    The body axis at lift-off points along (cos epsilon, sin epsilon cos alpha,
    sin epsilon sin alpha) in inertial axes (X up); `initial_euler` gives the Euler
    angles (roll 0) that put it there (`docs/model.md#launch-conditions`).
    """

    section: ClassVar[str] = "launch"
    elevation_deg: jax.Array = _float(0.0)
    azimuth_deg: jax.Array = _float(0.0)

    def __check_init__(self):
        check_range("launch.elevation_deg", self.elevation_deg, ge=0.0, lt=90.0)
        check_range("launch.azimuth_deg", self.azimuth_deg)

    def initial_euler(self) -> jax.Array:
        """(phi, theta, psi) [rad] at lift-off: phi = 0,
        psi = asin(sin epsilon cos alpha), theta = atan2(-sin epsilon sin alpha, cos epsilon),
        so that the first row of R(phi, theta, psi) (Eq. 11) is the tilted body axis."""
        tilt = jnp.deg2rad(self.elevation_deg)
        azimuth = jnp.deg2rad(self.azimuth_deg)
        psi = jnp.arcsin(jnp.sin(tilt) * jnp.cos(azimuth))
        theta = jnp.arctan2(-jnp.sin(tilt) * jnp.sin(azimuth), jnp.cos(tilt))
        return jnp.stack([jnp.zeros_like(psi), theta, psi])


class RocketParams(eqx.Module):
    """All parameters of one configuration; the defaults are `presets.paper()`.

    **Fields:** `vehicle`, `nozzle`, `chamber`, `separation`, `flight`, `launch`,
    `atmosphere` (`NasaGlennAtmosphere`), `drag` (`DragTable`), and the static model choice
    `thrust_model`: `"isentropic"` (default; Eq. 8 with the isentropic exit state
    throughout, `docs/model.md#unstated-inputs`) or `"separated"` (the truncated-nozzle
    thrust while the flow separates; `separation` docstring). A different choice compiles a
    different program. `attitude` (static): `"euler"` (default, the paper's Eq. 15) or
    `"quaternion"` (`docs/model.md#quaternion-attitude`). Options beside the paper's
    model (`docs/aerodynamics.md`): `aero` (an `AbstractAerodynamics`: normal force,
    centre of pressure and pitch damping; `None`, the default, is the paper's axial-only
    model) and `wind` (an `AbstractWind`, acting through `aero`; `None`: still air);
    `control` (a `GimbalControl`: thrust vector control, `docs/control.md`; `None`, the
    default, is the paper's fixed nozzle); `turbulence` (a `DrydenTurbulence`: gusts on
    top of the mean wind, acting through `aero`; `None`, the default: none).
    """

    vehicle: Vehicle = eqx.field(default_factory=Vehicle)
    nozzle: Nozzle = eqx.field(default_factory=Nozzle)
    chamber: Chamber = eqx.field(default_factory=Chamber)
    separation: Separation = eqx.field(default_factory=Separation)
    flight: Flight = eqx.field(default_factory=Flight)
    launch: Launch = eqx.field(default_factory=Launch)
    atmosphere: NasaGlennAtmosphere = eqx.field(default_factory=NasaGlennAtmosphere)
    drag: DragTable = eqx.field(default_factory=DragTable)
    thrust_model: str = eqx.field(static=True, default="isentropic")
    attitude: str = eqx.field(static=True, default="euler")
    aero: AbstractAerodynamics | None = None
    wind: AbstractWind | None = None
    control: GimbalControl | None = None
    turbulence: DrydenTurbulence | None = None

    def __check_init__(self):
        if self.control is not None and not isinstance(self.control, GimbalControl):
            raise ParameterError(
                f"control = {self.control!r} is not a GimbalControl", field="control"
            )
        if self.aero is not None and not isinstance(self.aero, AbstractAerodynamics):
            raise ParameterError(f"aero = {self.aero!r} is not an aerodynamics model", field="aero")
        if self.wind is not None and not isinstance(self.wind, AbstractWind):
            raise ParameterError(f"wind = {self.wind!r} is not a wind model", field="wind")
        if self.wind is not None and self.aero is None:
            raise ParameterError(
                "wind acts through the aerodynamic normal force: give the aerodynamics "
                "too (an [aero] table)",
                field="wind",
            )
        if self.turbulence is not None and not isinstance(self.turbulence, DrydenTurbulence):
            raise ParameterError(
                f"turbulence = {self.turbulence!r} is not a DrydenTurbulence", field="turbulence"
            )
        if self.turbulence is not None and self.aero is None:
            raise ParameterError(
                "turbulence acts through the aerodynamic normal force: give the "
                "aerodynamics too (an [aero] table)",
                field="turbulence",
            )
        check_geometry(self.aero, self.vehicle)
        if self.control is not None:
            check_pivot(self.control, self.vehicle)
        if self.thrust_model not in THRUST_MODELS:
            raise ParameterError(
                f"thrust model {self.thrust_model!r} is not allowed: choose one of "
                f"{', '.join(THRUST_MODELS)}",
                field="thrust_model",
            )
        if self.attitude not in ATTITUDES:
            raise ParameterError(
                f"attitude {self.attitude!r} is not allowed: choose one of {', '.join(ATTITUDES)}",
                field="attitude",
            )


def check_pivot(control: GimbalControl, vehicle: Vehicle) -> None:
    """Raise `ParameterError` unless the gimbal pivot lies on the vehicle behind its
    centre of mass: `vehicle.cg_from_apex < control.pivot_from_apex <= vehicle.length`
    (a pivot at or ahead of the centre of mass has no lever, or the wrong sign). Traced
    values are not checked; per-realization values (a dispersion) each are."""
    if control.pivot_from_apex is None:
        return
    pivot = concrete_float(control.pivot_from_apex)
    cg, length = concrete_float(vehicle.cg_from_apex), concrete_float(vehicle.length)
    if pivot is None or cg is None or length is None:
        return
    if np.all((np.asarray(pivot) > cg) & (np.asarray(pivot) <= length)):
        return
    shown = np.asarray(pivot).tolist()
    raise ParameterError(
        f"control.pivot_from_apex = {shown} m is not on the vehicle behind its centre of "
        f"mass: it must be > vehicle.cg_from_apex and <= vehicle.length (here "
        f"{np.asarray(cg).tolist()} and {np.asarray(length).tolist()} m)",
        field="control.pivot_from_apex",
    )


THRUST_MODELS = ("isentropic", "separated")
ATTITUDES = ("euler", "quaternion")
"""Attitude kinematics: the paper's Euler angles (Eq. 15) or a unit quaternion
(`model._attitude`), whose flights may pitch through +-90 degrees."""


def check_propellant(params: RocketParams, mass_flow) -> None:
    """Raise `ParameterError` if the burn would consume the whole lift-off mass (for
    parameters that hold one value per realization: if any of them would; the message
    names the first)."""
    values = [concrete_float(v) for v in (params.flight.burn_time, mass_flow, params.vehicle.mass)]
    if any(v is None for v in values):
        return
    burn_time, flow, mass = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in values))
    bad = ~(flow * burn_time < mass)
    if bad.any():
        k = np.unravel_index(np.argmax(bad), bad.shape)
        burn_time, flow, mass = float(burn_time[k]), float(flow[k]), float(mass[k])
        raise ParameterError(
            f"flight.burn_time = {burn_time} burns {flow * burn_time:.1f} kg at "
            f"{flow:.3f} kg/s, not less than vehicle.mass = {mass}: "
            f"burn_time must be < {mass / flow:.3f} s",
            field="flight.burn_time",
        )
