"""Mean flow-separation line in the over-expanded conical nozzle (Sec. IV, Eqs. 49-50).

At ambient pressure P_a the nozzle pressure ratio factors as (Eq. 49)

    NPR = P_0 / P_a = g(M_i) f(M_i, beta) c,

with g = P_0 / P_i the isentropic stagnation-pressure ratio at the incipient-separation
Mach number M_i, f = P_i / P_2 the inverse oblique-shock pressure ratio at the weak
shock angle beta(M_i, theta) of Eq. 50 (theta the flow deflection angle), and
c = P_2 / P_a. Solving for M_i gives P_i = P_0 / g(M_i), the nozzle radius R(x_s) from
the area-Mach relation, and the axial position x_s in the cone R(x) = r_t + x tan(alpha).
The side load acts while M_i is below the exit Mach number M_e, i.e. while the shock is
inside the nozzle.

**Thrust while separated** (option `RocketParams.thrust_model = "separated"`; the
default `"isentropic"` is Eq. 8 with the isentropic exit state throughout,
`docs/model.md#unstated-inputs`). Downstream of the separation line the detached jet no
longer pushes on the wall, whose pressure recovers to about ambient; to first order the
nozzle then works as one truncated at the line (Sutton, Rocket Propulsion Elements,
over-expanded nozzles):
T = |Mdot| v_i + (P_i - P_a) A_i, with v_i and A_i the isentropic velocity and area at
M_i. It equals Eq. 8 when the line reaches the exit, and exceeds it while P_i < P_a.
`SeparatedThrust` tabulates |Mdot| v_i + P_i A_i and A_i on a uniform grid of P_a.

Choice where the paper is silent: `pressure_rise` c is a parameter; the paper's stated
0.85 puts the exit at about 1.84 km, while the published figures (exit at about 3.85 km,
11 s) need c of about 1.096 (`docs/model.md#separation-criterion`). `presets.paper()` uses
1.096, `presets.literal()` 0.85.
"""

from __future__ import annotations

import dataclasses

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

from . import _gasdynamics as gd

Scalar = Float[ArrayLike, ""]

TABLE_SIZE = 1024
TABLE_TOP_ALTITUDE = -1_000.0  # tables cover ambient pressures up to that at -1 km


class UniformTable(eqx.Module):
    """Columns tabulated on a uniform grid `low + k step`, k = 0..n-1, read by linear
    interpolation (clamped to the grid's ends): O(1), no search in the hot loop.

    **Fields:** `low`, `step` (grid), `values` (n, columns).
    """

    low: jax.Array
    step: jax.Array
    values: Float[Array, "n columns"]

    @classmethod
    def build(cls, fn, low, high, size: int = TABLE_SIZE) -> UniformTable:
        """Tabulate `fn(x) -> (columns,)` at `size` points from `low` to `high`."""
        grid = jnp.linspace(low, high, size)
        return cls(low=low, step=(high - low) / (size - 1), values=jax.vmap(fn)(grid))

    def __call__(self, x: Scalar) -> Float[Array, " columns"]:
        position = (x - self.low) / self.step
        index = jnp.clip(jnp.floor(position), 0, self.values.shape[0] - 2).astype(jnp.int32)
        weight = jnp.clip(position - index, 0.0, 1.0)
        return self.values[index] * (1.0 - weight) + self.values[index + 1] * weight


def pressure_grid_bounds(params) -> tuple[jax.Array, jax.Array]:
    """(P_exit, P_a at -1 km) [Pa]: the ambient pressures over which the mean separation
    line lies inside the nozzle during a flight."""
    return exit_ambient_pressure(params), params.atmosphere.pressure(TABLE_TOP_ALTITUDE)


class SeparationState(eqx.Module):
    """Mean separation line at one ambient pressure.

    **Fields:**

    - `mach`: incipient separation Mach number M_i [-].
    - `shock_angle`: weak oblique-shock angle beta [rad].
    - `upstream_pressure`: P_i, wall pressure just upstream of the shock [Pa].
    - `downstream_pressure`: P_2 = c P_a [Pa].
    - `radius`: nozzle radius R(x_s) at the mean separation line [m].
    - `axial_position`: x_s, distance of the line downstream of the throat [m].
    - `inside`: whether the mean separation line is inside the nozzle (M_i < M_e).

    Once the shock has left the nozzle (`inside` false) the geometric fields continue
    the cone beyond the exit and carry no meaning for the flow.
    """

    mach: jax.Array
    shock_angle: jax.Array
    upstream_pressure: jax.Array
    downstream_pressure: jax.Array
    radius: jax.Array
    axial_position: jax.Array
    inside: jax.Array


def log_npr(mach: Scalar, separation, gamma: Scalar) -> jax.Array:
    """log(g(M) f(M, beta(M)) c): log of the NPR at which separation happens at M (Eq. 49)."""
    deflection = jnp.deg2rad(separation.deflection_angle_deg)
    beta = gd.weak_shock_angle(mach, deflection, gamma)
    return (
        jnp.log(gd.stagnation_pressure_ratio(mach, gamma))
        - jnp.log(gd.oblique_shock_pressure_ratio(mach, beta, gamma))
        + jnp.log(separation.pressure_rise)
    )


def incipient_mach(ambient_pressure: Scalar, params) -> jax.Array:
    """M_i solving Eq. 49 for ambient pressure P_a [Pa].

    The bracket runs from just above the detachment Mach number of the deflection angle
    to Mach 200; an NPR outside what the bracket covers is clipped to its ends.
    """
    gamma = params.chamber.gamma
    deflection = jnp.deg2rad(params.separation.deflection_angle_deg)
    lower = gd.detachment_mach(deflection, gamma) * (1.0 + 1.0e-6)
    upper = gd.MACH_UPPER
    target = jnp.log(params.chamber.pressure / ambient_pressure)
    target = jnp.clip(
        target,
        jax.lax.stop_gradient(log_npr(lower, params.separation, gamma)),
        jax.lax.stop_gradient(log_npr(upper, params.separation, gamma)),
    )

    def residual(mach, args):
        target, separation, gamma = args
        return log_npr(mach, separation, gamma) - target

    return gd.increasing_root(residual, lower, upper, (target, params.separation, gamma))


def separation_state(ambient_pressure: Scalar, params) -> SeparationState:
    """The mean separation line at ambient pressure `ambient_pressure` [Pa] (Eqs. 49-50)."""
    gamma = params.chamber.gamma
    nozzle = params.nozzle
    mach = incipient_mach(ambient_pressure, params)
    beta = gd.weak_shock_angle(mach, jnp.deg2rad(params.separation.deflection_angle_deg), gamma)
    upstream = params.chamber.pressure / gd.stagnation_pressure_ratio(mach, gamma)
    radius = nozzle.throat_radius * jnp.sqrt(gd.area_ratio(mach, gamma))
    axial = (radius - nozzle.throat_radius) / jnp.tan(jnp.deg2rad(nozzle.half_angle_deg))
    exit_mach = gd.supersonic_mach(nozzle.area_ratio, gamma)
    return SeparationState(
        mach=mach,
        shock_angle=beta,
        upstream_pressure=upstream,
        downstream_pressure=params.separation.pressure_rise * ambient_pressure,
        radius=radius,
        axial_position=axial,
        inside=mach < exit_mach,
    )


def truncated_nozzle_thrust(ambient_pressure: Scalar, params) -> jax.Array:
    """|Mdot| v_i + (P_i - P_a) A_i [N]: the thrust of the nozzle truncated at the mean
    separation line (module docstring), from the root solve."""
    jet, area = _jet_and_area(ambient_pressure, params)
    return jet - ambient_pressure * area


def _jet_and_area(ambient_pressure: Scalar, params) -> jax.Array:
    state = separation_state(ambient_pressure, params)
    velocity = gd.isentropic_velocity(state.mach, params.chamber)
    mass_flow = gd.nozzle_mass_flow(params.nozzle, params.chamber)
    area = jnp.pi * state.radius**2
    return jnp.stack([mass_flow * velocity + state.upstream_pressure * area, area])


class SeparatedThrust(eqx.Module):
    """Thrust with the truncated-nozzle credit while separated (module docstring).

    **Fields:** `exit_pressure` P_exit [Pa] (the line reaches the exit), `table`
    (`UniformTable` of |Mdot| v_i + P_i A_i [N] and A_i [m^2] over P_a).
    """

    exit_pressure: jax.Array
    table: UniformTable

    @classmethod
    def build(cls, params) -> SeparatedThrust:
        low, high = pressure_grid_bounds(params)
        return cls(low, UniformTable.build(lambda pa: _jet_and_area(pa, params), low, high))

    def thrust(self, ambient_pressure: Scalar, isentropic_thrust: Scalar) -> jax.Array:
        """The truncated-nozzle thrust while P_a > P_exit, else `isentropic_thrust`."""
        jet, area = self.table(ambient_pressure)
        separated = jet - ambient_pressure * area
        return jnp.where(ambient_pressure > self.exit_pressure, separated, isentropic_thrust)


def engine_state(params) -> gd.ExitState:
    """The exit state for the thrust (Eq. 8), with the `SeparatedThrust` table attached
    when `params.thrust_model` is `"separated"`."""
    nozzle_exit = gd.exit_state(params.nozzle, params.chamber)
    if params.thrust_model == "separated":
        nozzle_exit = dataclasses.replace(nozzle_exit, separated=SeparatedThrust.build(params))
    return nozzle_exit


def exit_ambient_pressure(params) -> jax.Array:
    """Ambient pressure [Pa] at which the mean separation line reaches the nozzle exit:
    P_0 / (g(M_e) f(M_e, beta) c). The shock is inside while P_a exceeds it."""
    gamma = params.chamber.gamma
    exit_mach = gd.supersonic_mach(params.nozzle.area_ratio, gamma)
    return params.chamber.pressure / jnp.exp(log_npr(exit_mach, params.separation, gamma))


def exit_altitude(params) -> jax.Array:
    """Altitude [m] at which the shock leaves the nozzle (side loads end)."""
    return params.atmosphere.altitude_from_pressure(exit_ambient_pressure(params))
