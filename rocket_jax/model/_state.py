"""The rigid-body state and what happens to it between steps.

`State` holds what the integrator advances: position, velocity, Euler angles and body
rates (the 12 variables of Eqs. 12-16), and, with their options on, the attitude
quaternion, the gimbal angles, a sampled controller's memory and the gust. The
derivative of a state is `model._dynamics.state_derivative`; here are its start on the
pad (`launch_state`), the updates made between steps (`sample_controller`,
`sample_gust`, `refresh_attitude`) and the columns read from it (`output_columns`).
"""

from __future__ import annotations

import dataclasses

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

from . import _attitude as attitude
from ._air_load import AIR_VARIABLES, air_columns, mean_air_velocity
from ._attitude import rotation_matrix
from ._control import GIMBAL_VARIABLES, HeldCommand, gimbal_columns, hold
from ._turbulence import Gust, advance_gust, stationary_gust, step_draws

VARIABLES = (
    "X_m",
    "Y_m",
    "Z_m",
    "vX_m_s",
    "vY_m_s",
    "vZ_m_s",
    "phi_rad",
    "theta_rad",
    "psi_rad",
    "wx_rad_s",
    "wy_rad_s",
    "wz_rad_s",
)
"""Names of the 12 state variables, in the column order of `State.as_array` (the
columns of every ensemble statistic and output file)."""


def output_variables(params) -> tuple[str, ...]:
    """The columns of an ensemble's statistics and slices: `VARIABLES`, then, with the
    aerodynamics on, `model._air_load.AIR_VARIABLES` (angle of attack, dynamic pressure),
    then, with the control on, `model._control.GIMBAL_VARIABLES` (angles and rates)."""
    air = () if params.aero is None else AIR_VARIABLES
    gimbal = () if params.control is None else GIMBAL_VARIABLES
    return (*VARIABLES, *air, *gimbal)


def output_columns(states: State, params) -> Float[Array, "*batch v"]:
    """The `output_variables` of `states` (any leading axes), along the last axis."""
    columns = states.as_array()
    if params.aero is None and params.control is None:
        return columns
    flat = jax.tree_util.tree_map(lambda a: a.reshape(-1, a.shape[-1]), states)

    def extra(state):
        axes = body_axes(state)
        parts = [] if params.aero is None else [air_columns(state, axes, params)]
        if params.control is not None:
            parts.append(gimbal_columns(params.control, axes, state, params.launch))
        return jnp.concatenate(parts)

    more = jax.vmap(extra)(flat)
    return jnp.concatenate([columns, more.reshape(*columns.shape[:-1], -1)], axis=-1)


def body_axes(state: State) -> Float[Array, "3 3"]:
    """R of `state` (its rows: the body axes in inertial components), from the quaternion
    when the state carries one, else from the Euler angles."""
    if state.quaternion is not None:
        return attitude.rotation_from_quaternion(state.quaternion)
    return rotation_matrix(state.euler)


class State(eqx.Module):
    """Rigid-body state (leading batch/time axes allowed).

    **Fields:**

    - `position`: (X, Y, Z) of the centre of mass in the inertial frame [m]; X is altitude.
    - `velocity`: its inertial velocity (vX, vY, vZ) [m/s].
    - `euler`: Euler angles (phi, theta, psi) = (roll, pitch, yaw) of Eq. 11 [rad].
    - `omega`: body rates (w_x, w_y, w_z) [rad/s].
    - `quaternion`: with quaternion attitude kinematics (`RocketParams.attitude`), the
      unit quaternion the attitude is integrated as (`model._attitude`); `euler` then
      holds the angles read back from it after every step. `None` (default): the
      paper's Euler-angle kinematics.
    - `gimbal`: with thrust vector control (`RocketParams.control`), the gimbal angles
      (delta_1, delta_2) [rad] (`model._control`); `None` (default): a fixed nozzle.
    - `held`: with a sampled controller (`GimbalControl.rate_hz`), its memory
      (`model._control.HeldCommand`), constant over a step and updated between steps
      (`sample_controller`); `None` (default): a continuous controller.
    - `gust`: with wind turbulence (`RocketParams.turbulence`), its shaping filters and
      the gust they give (`model._turbulence.Gust`), held over a step and updated
      between steps (`sample_gust`); `None` (default): no gusts.
    """

    position: Float[Array, "*batch 3"]
    velocity: Float[Array, "*batch 3"]
    euler: Float[Array, "*batch 3"]
    omega: Float[Array, "*batch 3"]
    quaternion: Float[Array, "*batch 4"] | None = None
    gimbal: Float[Array, "*batch 2"] | None = None
    held: HeldCommand | None = None
    gust: Gust | None = None

    def as_array(self) -> Float[Array, "*batch 12"]:
        """(X, Y, Z, vX, vY, vZ, phi, theta, psi, w_x, w_y, w_z) along the last axis."""
        return jnp.concatenate([self.position, self.velocity, self.euler, self.omega], axis=-1)

    @classmethod
    def at_rest(cls, euler: Float[ArrayLike, "3"] = (0.0, 0.0, 0.0)) -> State:
        """On the pad: everything zero (the paper's initial condition), optional attitude."""
        zeros = jnp.zeros(3)
        return cls(zeros, zeros, jnp.asarray(euler, dtype=float), zeros)


def launch_state(params) -> State:
    """On the pad at rest, with the lift-off attitude of `params.launch` (vertical by
    default: the paper's initial condition), as a quaternion too when
    `params.attitude` is `"quaternion"`."""
    state = State.at_rest(params.launch.initial_euler())
    if params.control is not None:
        state = dataclasses.replace(state, gimbal=jnp.zeros(2))
    state = with_controller_memory(state, params)
    if params.attitude == "euler":
        return state
    quaternion = attitude.quaternion_from_rotation(rotation_matrix(state.euler))
    return dataclasses.replace(state, quaternion=quaternion)


def with_controller_memory(state: State, params) -> State:
    """`state` with a sampled controller's memory (`HeldCommand.zero`) when `params`
    has one and `state` lacks it."""
    control = params.control
    if control is None or not control.sampled or state.held is not None:
        return state
    filtered = control.rate_filter_hz is not None
    return dataclasses.replace(state, held=HeldCommand.zero(state.position, filtered))


def sample_controller(state: State, params, step, dt, noise_key=None) -> State:
    """`state` with the sampled controller's memory for step `step` of size `dt` [s]
    (`model._control.hold`; `noise_key`: the realization's `sensor_key`, or `None`: no
    sensor noise), from the state itself (the step's start); unchanged without a sampled
    controller."""
    control = params.control
    if control is None or not control.sampled:
        return state
    axes = body_axes(state)
    held = hold(control, state.held, axes, state.omega, params.launch, step, dt, noise_key)
    return dataclasses.replace(state, held=held)


def with_gust(state: State, params, gust_key=None) -> State:
    """`state` with the turbulence's initial field (`stationary_gust`, from `gust_key`,
    the realization's `model._turbulence.gust_key`) when `params` has turbulence, a key
    is given and `state` has no gust yet; else unchanged (no key: no gusts)."""
    if params.turbulence is None or gust_key is None or state.gust is not None:
        return state
    gust = stationary_gust(params.turbulence, gust_key, state.position[0])
    return dataclasses.replace(state, gust=gust)


def sample_gust(state: State, params, step, dt, gust_key=None) -> State:
    """`state` with the gust of step `step` of size `dt` [s]
    (`model._turbulence.advance_gust` at the state's altitude and airspeed against the
    mean wind, with the draws of `gust_key`); unchanged without a gust. The filters
    advance over the update period (`DrydenTurbulence.update_hz`) at its first step
    (draws of the update's index) and hold between (`lax.cond`: not batched under
    `vmap` unless the rate is dispersed)."""
    if state.gust is None:
        return state
    turbulence = params.turbulence

    def advanced(period, update):
        airspeed = jnp.sqrt(jnp.sum(mean_air_velocity(state, params) ** 2))
        draws = step_draws(gust_key, update)
        altitude = state.position[0]
        return advance_gust(turbulence, state.gust, altitude, airspeed, period * dt, draws)

    period = turbulence.update_steps(dt)
    gust = jax.lax.cond(
        jnp.mod(step, period) == 0, lambda: advanced(period, step // period), lambda: state.gust
    )
    return dataclasses.replace(state, gust=gust)


def refresh_attitude(state: State) -> State:
    """After a step of quaternion kinematics: the quaternion renormalized and the Euler
    angles read back from it, phi and psi continued from the step's start across
    +-180 degrees (`attitude.continued`); unchanged for Euler kinematics."""
    if state.quaternion is None:
        return state
    quaternion = attitude.normalized(state.quaternion)
    euler = attitude.continued(attitude.euler_from_quaternion(quaternion), state.euler)
    return dataclasses.replace(state, quaternion=quaternion, euler=euler)
