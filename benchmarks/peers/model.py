"""The rocket model once more, in plain NumPy, for the peers of `bench_ensemble.py`.

One right-hand side serves three execution strategies, so that they differ only in how
they run: `numpy_vectorized` calls it on arrays of shape (12, N), `python_loop` on one
realization's (12,) array at a time, and `numba_parallel` compiles the very same
functions with `numba.njit` (they are marked `register_jitable`). It shares no code with
rocket_jax's dynamics: only the *configuration* comes from rocket_jax (`constants`), i.e.
the paper preset's numbers, the isentropic exit state (p_e, v_e, |Mdot|) and the side-load
closure table R(x_s), P_i over P_a (setup, outside every timed loop).

Same conventions as rocket_jax (`rocket_jax.integrate`): classic RK4 with the side force
and "engine burning" sampled at the start of each step and held over the four stages;
M(t) = M_0 - |Mdot| min(t, t_b), inertias proportional to M; NASA Glenn atmosphere;
piecewise-linear C_D(M) (`np.interp`); Eq. 15 inverted (the regular Euler branch only:
these flights stay far from theta = +-pi/2). State order: X, Y, Z, vX, vY, vZ, phi,
theta, psi, w_x, w_y, w_z.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


def select(condition, if_true, if_false):
    """`np.where`; compiled by numba as a plain conditional on scalars (no 0-d arrays)."""
    return np.where(condition, if_true, if_false)


try:  # numba compiles these functions for `numba_parallel`; plain Python otherwise
    from numba import types
    from numba.extending import overload, register_jitable

    @overload(select)
    def _select_for_numba(condition, if_true, if_false):
        if isinstance(condition, types.Boolean):
            return lambda condition, if_true, if_false: if_true if condition else if_false
        return lambda condition, if_true, if_false: np.where(condition, if_true, if_false)

except ImportError:  # pragma: no cover - numba is optional for the NumPy peers

    def register_jitable(fn):
        return fn


class Constants(NamedTuple):
    """Configuration as plain floats and arrays (SI units, see `rocket_jax.RocketParams`)."""

    mass: float
    roll_inertia: float
    pitch_inertia: float
    length: float
    lever: float
    body_radius: float
    drag_area: float
    exit_radius: float
    exit_area: float
    exit_pressure: float
    exit_velocity: float
    mass_flow: float
    burn_time: float
    gravity: float
    air_gamma: float
    air_gas_constant: float
    tropopause: float
    stratopause: float
    drag_mach: np.ndarray
    drag_cd: np.ndarray
    table_pressure: np.ndarray
    table_radius: np.ndarray
    table_upstream: np.ndarray
    shock_exit_pressure: float
    interaction_length: float


def constants(params) -> Constants:
    """`Constants` of a `rocket_jax.RocketParams` (isentropic thrust, hard side-load end)."""
    from rocket_jax.model._closure import SideLoadClosure
    from rocket_jax.model._gasdynamics import exit_state

    if params.thrust_model != "isentropic":
        raise ValueError("the peers implement the isentropic thrust (Eq. 8) only")
    vehicle, exit = params.vehicle, exit_state(params.nozzle, params.chamber)
    closure = SideLoadClosure.build(params)
    table = np.asarray(closure.table.values)
    return Constants(
        mass=float(vehicle.mass),
        roll_inertia=float(vehicle.roll_inertia),
        pitch_inertia=float(vehicle.pitch_inertia),
        length=float(vehicle.length),
        lever=float(vehicle.nozzle_lever_arm),
        body_radius=float(vehicle.body_radius),
        drag_area=float(vehicle.drag_area),
        exit_radius=float(params.nozzle.exit_radius),
        exit_area=float(exit.area),
        exit_pressure=float(exit.pressure),
        exit_velocity=float(exit.velocity),
        mass_flow=float(exit.mass_flow),
        burn_time=float(params.flight.burn_time),
        gravity=float(params.flight.gravity),
        air_gamma=float(params.atmosphere.gamma),
        air_gas_constant=float(params.atmosphere.gas_constant),
        tropopause=float(params.atmosphere.tropopause),
        stratopause=float(params.atmosphere.stratopause),
        drag_mach=np.asarray(params.drag.mach, dtype=float),
        drag_cd=np.asarray(params.drag.cd, dtype=float),
        table_pressure=float(closure.table.low)
        + float(closure.table.step) * np.arange(table.shape[0]),
        table_radius=np.ascontiguousarray(table[:, 0]),
        table_upstream=np.ascontiguousarray(table[:, 1]),
        shock_exit_pressure=float(closure.exit_pressure),
        interaction_length=float(closure.interaction_length),
    )


@register_jitable
def atmosphere(h, c):
    """NASA Glenn (pressure [Pa], density [kg/m^3], speed of sound [m/s]) at altitude h.

    Each band's pressure written as s exp(k log(u) + m), one log and one exp per call,
    the same algebra rocket_jax uses (`rocket_jax.NasaGlennAtmosphere`)."""
    low = h < c.tropopause
    high = h >= c.stratopause
    t_low = 15.04 - 0.00649 * np.minimum(h, c.tropopause)
    t_high = -131.21 + 0.00299 * np.maximum(h, c.stratopause)
    kelvin = select(low, t_low, select(high, t_high, -56.46)) + 273.1
    h_mid = np.minimum(np.maximum(h, c.tropopause), c.stratopause)
    scale = select(low, 101.29, select(high, 2.488, 22.65))
    exponent = select(low, 5.256, select(high, -11.388, 0.0))
    base = select(low, (t_low + 273.1) / 288.08, select(high, (t_high + 273.1) / 216.6, 1.0))
    offset = select(low, 0.0, select(high, 0.0, 1.73 - 0.000157 * h_mid))
    pressure = 1.0e3 * scale * np.exp(exponent * np.log(base) + offset)
    density = pressure / (286.9 * kelvin)
    return pressure, density, np.sqrt(c.air_gamma * c.air_gas_constant * kelvin)


@register_jitable
def rhs(t, y, fy, fz, burning, c, out):
    """Write d y / dt into `out` (same shape as `y`: (12,) or (12, N)); Eqs. 4, 8, 12-15,
    22-26 with the side load (fy, fz) [N] and `burning` held over the step."""
    mdot = c.mass_flow * burning
    mass = c.mass - c.mass_flow * min(t, c.burn_time)
    pressure, density, sound = atmosphere(y[0], c)
    speed2 = y[3] * y[3] + y[4] * y[4] + y[5] * y[5]
    cd = np.interp(np.sqrt(speed2) / sound, c.drag_mach, c.drag_cd)
    thrust = burning * (c.mass_flow * c.exit_velocity + (c.exit_pressure - pressure) * c.exit_area)
    axial = thrust - 0.5 * cd * density * speed2 * c.drag_area
    lateral_y = fy + 2.0 * mdot * c.lever * y[11]
    lateral_z = fz - 2.0 * mdot * c.lever * y[10]
    sf, cf = np.sin(y[6]), np.cos(y[6])
    st, ct = np.sin(y[7]), np.cos(y[7])
    ss, cs = np.sin(y[8]), np.cos(y[8])
    # body axes i, j, k in inertial components (rows of Rz(psi) Ry(theta) Rx(phi))
    out[3] = (axial * cs * ct - lateral_y * ss * ct + lateral_z * st) / mass - c.gravity
    out[4] = (
        axial * (cs * st * sf + ss * cf)
        + lateral_y * (cs * cf - ss * st * sf)
        - lateral_z * ct * sf
    ) / mass
    out[5] = (
        axial * (ss * sf - cs * st * cf)
        + lateral_y * (ss * st * cf + cs * sf)
        + lateral_z * ct * cf
    ) / mass
    out[0], out[1], out[2] = y[3], y[4], y[5]
    scale = mass / c.mass
    roll, pitch = c.roll_inertia * scale, c.pitch_inertia * scale
    roll_rate, pitch_rate = -c.roll_inertia * mdot / c.mass, -c.pitch_inertia * mdot / c.mass
    damping = mdot * (c.lever**2 + 0.25 * c.exit_radius**2)
    gyro = mdot * c.length * c.body_radius**4 / (10.0 * c.exit_velocity * c.exit_radius**2)
    wx, wy, wz = y[9], y[10], y[11]
    out[9] = -(roll_rate + 0.4 * mdot * c.exit_radius**2) * wx / roll
    out[10] = (
        c.lever * fz - (roll - pitch) * wx * wz - (pitch_rate + damping) * wy + gyro * wx * wz
    ) / pitch
    out[11] = (
        -c.lever * fy + (roll - pitch) * wx * wy - (pitch_rate + damping) * wz - gyro * wx * wy
    ) / pitch
    phi_dot = (wx * cs - wy * ss) / ct
    out[6] = phi_dot
    out[7] = wx * ss + wy * cs
    out[8] = wz - st * phi_dot


@register_jitable
def _axpy(a, x, y, out):
    for i in range(12):
        out[i] = y[i] + a * x[i]


@register_jitable
def rk4_step(t, y, dt, fy, fz, c, k1, k2, k3, k4, stage):
    """Advance `y` in place by one classic RK4 step (buffers k1..k4, stage like `y`)."""
    burning = 1.0 if t < c.burn_time else 0.0
    rhs(t, y, fy, fz, burning, c, k1)
    _axpy(0.5 * dt, k1, y, stage)
    rhs(t + 0.5 * dt, stage, fy, fz, burning, c, k2)
    _axpy(0.5 * dt, k2, y, stage)
    rhs(t + 0.5 * dt, stage, fy, fz, burning, c, k3)
    _axpy(dt, k3, y, stage)
    rhs(t + dt, stage, fy, fz, burning, c, k4)
    for i in range(12):
        y[i] = y[i] + dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])


@register_jitable
def side_load_scale(altitude, c):
    """sqrt(pi) sigma_s R (P_i - P_a) [N] (Eqs. 36, 48), R and P_i interpolated linearly
    in the closure table, 0 once the shock is outside the nozzle (the paper's hard
    switch)."""
    pressure = atmosphere(altitude, c)[0]
    radius = np.interp(pressure, c.table_pressure, c.table_radius)
    upstream = np.interp(pressure, c.table_pressure, c.table_upstream)
    scale = np.sqrt(np.pi) * c.interaction_length * radius * (upstream - pressure)
    return select(pressure > c.shock_exit_pressure, scale, 0.0)
