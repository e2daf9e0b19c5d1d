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

Choice where the paper is silent: `pressure_rise` c is a parameter; the paper's stated
0.85 puts the exit at about 1.84 km, while the published figures (exit at about 3.85 km,
11 s) need c of about 1.096 (NOTES §4). `presets.paper()` uses 1.096,
`presets.literal()` 0.85.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import ArrayLike, Float

from . import gasdynamics as gd

Scalar = Float[ArrayLike, ""]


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


def exit_ambient_pressure(params) -> jax.Array:
    """Ambient pressure [Pa] at which the mean separation line reaches the nozzle exit:
    P_0 / (g(M_e) f(M_e, beta) c). The shock is inside while P_a exceeds it."""
    gamma = params.chamber.gamma
    exit_mach = gd.supersonic_mach(params.nozzle.area_ratio, gamma)
    return params.chamber.pressure / jnp.exp(log_npr(exit_mach, params.separation, gamma))


def exit_altitude(params) -> jax.Array:
    """Altitude [m] at which the shock leaves the nozzle (side loads end)."""
    return params.atmosphere.altitude_from_pressure(exit_ambient_pressure(params))
