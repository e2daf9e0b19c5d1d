"""Variable-mass 6-DOF rigid-rocket dynamics (Sec. II: Eqs. 4, 7, 8, 11-16, 22-26).

Frames: inertial XYZ with X vertical (altitude) and gravity along -X; body xyz with x
along the rocket axis towards the apex. Euler angles follow Eq. 11,
R = Rz(psi) Ry(theta) Rx(phi) maps inertial to body components, and the rows of R are the
body axes i, j, k in inertial components (`docs/model.md#euler-angles`).

Translation (Eqs. 12-14, the vector form of Eq. 10):

    M a = [T - D] i + [F_sy + 2|Mdot|(L-b) w_z] j + [F_sz - 2|Mdot|(L-b) w_y] k - M g I,

with thrust T = |Mdot| v_e + (p_e - p_a) A_e (Eq. 8) and drag D = 0.5 C_D rho |v|^2 A_R
along the body axis (Eq. 4). Rotation (Eqs. 23-25, with the gyroscopic term of Eq. 22
and the side-load moment of Eq. 26, M_y = (L-b) F_sz, M_z = -(L-b) F_sy,
`docs/model.md#external-moment`):

    I_xx w_x' = -(I_xx' + 2/5 |Mdot| R_e^2) w_x
    I w_y' = M_y - (I_xx - I) w_x w_z - I' w_y - |Mdot|((L-b)^2 + R_e^2/4) w_y + G w_x w_z
    I w_z' = M_z + (I_xx - I) w_x w_y - I' w_z - |Mdot|((L-b)^2 + R_e^2/4) w_z - G w_x w_y

with G = |Mdot| L R_i^4 / (10 v_e R_e^2). Euler rates invert Eq. 15
(`docs/model.md#euler-angles`):
phi' = (w_x cos psi - w_y sin psi)/cos theta, theta' = w_x sin psi + w_y cos psi,
psi' = w_z - sin theta phi'; within `EULER_BRANCH_TOL` of |cos theta| = 0 Eq. 16 is used.

Options add forces and moments (each off by default): the aerodynamic load
(`model._air_load`), the gimbaled thrust (`model._control`), a thrust line misaligned
with the nozzle (its direction cosines added to the gimbal's, or a fixed nozzle's
thrust tilted by it at the exit) and a centre of mass d off the body axis (every body
force acts on the axis, so the moment -d x F adds to Eqs. 23-25;
`docs/control.md#static-sources`).

Mass and inertia (the paper leaves them open; `docs/model.md#unstated-inputs`):
M(t) = M_0 - |Mdot| min(t, t_b) and I_xx, I scale with M. After burn-out (t >= t_b) the
mass flow, thrust and all jet terms are zero; the integrator decides "burning" once per
step, at its start. The state and its updates between steps are `model._state`.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

from . import _attitude as attitude
from ._air_load import AirLoad, air_load
from ._attitude import rotation_from_trig
from ._control import GimbalLoad, gimbal_load, gimbal_setting
from ._drag import drag_force
from ._gasdynamics import ExitState, thrust
from ._kernels import components, computed_once, sin_small, sincos
from ._state import State

EULER_BRANCH_TOL = 1.0e-6
"""|cos theta| below which the Euler rates come from Eq. 16 instead of inverting Eq. 15."""


class MassProperties(eqx.Module):
    """Mass, inertias and their rates at one time (kg, kg m^2, kg/s, kg m^2/s)."""

    mass: jax.Array
    roll_inertia: jax.Array
    pitch_inertia: jax.Array
    roll_inertia_rate: jax.Array
    pitch_inertia_rate: jax.Array
    mass_flow: jax.Array


def mass_properties(
    t: Float[ArrayLike, ""], params, nozzle_exit: ExitState, burning: ArrayLike | None = None
) -> MassProperties:
    """M(t), I_xx(t), I(t) and their rates; inertias proportional to mass.

    The proportionality is the documented default (`docs/model.md#unstated-inputs`).

    `burning` (default `t < burn_time`) says whether the engine runs; the integrator
    samples it at the start of each step (see `state_derivative`).
    """
    vehicle, burn_time = params.vehicle, params.flight.burn_time
    if burning is None:
        burning = t < burn_time
    mass_flow = jnp.where(burning, nozzle_exit.mass_flow, 0.0)
    mass = vehicle.mass - nozzle_exit.mass_flow * jnp.clip(t, 0.0, burn_time)
    scale = mass / vehicle.mass
    rate = -mass_flow / vehicle.mass
    return MassProperties(
        mass=mass,
        roll_inertia=vehicle.roll_inertia * scale,
        pitch_inertia=vehicle.pitch_inertia * scale,
        roll_inertia_rate=vehicle.roll_inertia * rate,
        pitch_inertia_rate=vehicle.pitch_inertia * rate,
        mass_flow=mass_flow,
    )


def _safe_divide(numerator, denominator, keep):
    """numerator / denominator where `keep`, else 0, with finite gradients everywhere."""
    safe = jnp.where(keep, denominator, 1.0)
    return jnp.where(keep, numerator / safe, 0.0)


def euler_rates(
    euler: Float[ArrayLike, "3"],
    omega: Float[ArrayLike, "3"],
    omega_dot: Float[ArrayLike, "3"],
    branch_tol: float = EULER_BRANCH_TOL,
    trig: tuple[Array, Array] | None = None,
) -> Float[Array, "3"]:
    """(phi', theta', psi') from body rates: Eq. 15 inverted, or Eq. 16 near theta = +-pi/2.

    Eq. 16 gives |theta'| = sqrt(w_x^2 + w_y^2); this code gives it the sign of
    w_x sin psi + w_y cos psi, which makes it continuous with the regular branch (the
    paper's theta' >= 0 is the special case of a positive sign). Where w_x = w_y = 0 on
    the singular branch, psi' is set to 0. Both branches are guarded with the
    double-`where` pattern, so neither values nor gradients become NaN. `trig` may pass
    precomputed `(sin(euler), cos(euler))`.
    """
    sin, cos = sincos(euler) if trig is None else trig
    wx, wy, wz = omega[0], omega[1], omega[2]
    st, ct = sin[1], cos[1]
    ss, cs = sin[2], cos[2]
    regular = jnp.abs(ct) >= branch_tol

    theta_dot_regular = wx * ss + wy * cs
    phi_dot_regular = _safe_divide(wx * cs - wy * ss, ct, regular)
    psi_dot_regular = wz - st * phi_dot_regular

    planar2 = wx**2 + wy**2
    has_planar = planar2 > 0.0
    theta_dot_singular = jnp.sign(theta_dot_regular) * jnp.sqrt(jnp.where(has_planar, planar2, 1.0))
    theta_dot_singular = jnp.where(has_planar, theta_dot_singular, 0.0)
    psi_dot_singular = _safe_divide(wy * omega_dot[0] - wx * omega_dot[1], planar2, has_planar)
    phi_dot_singular = (wz - psi_dot_singular) * jnp.sign(st)

    return components(
        jnp.where(regular, phi_dot_regular, phi_dot_singular),
        jnp.where(regular, theta_dot_regular, theta_dot_singular),
        jnp.where(regular, psi_dot_regular, psi_dot_singular),
    )


def _speed_squared_and_mach(velocity, speed_of_sound):
    speed2 = jnp.sum(velocity**2)
    moving = speed2 > 0.0
    speed = jnp.where(moving, jnp.sqrt(jnp.where(moving, speed2, 1.0)), 0.0)
    return speed2, speed / speed_of_sound


def angular_acceleration(
    omega: Float[ArrayLike, "3"],
    side_force: Float[ArrayLike, "2"],
    params,
    nozzle_exit: ExitState,
    mp: MassProperties,
    air: AirLoad | None = None,
    gimbal: GimbalLoad | None = None,
    offset_moment: Float[Array, "3"] | None = None,
) -> Float[Array, "3"]:
    """Body angular accelerations (w_x', w_y', w_z') of Eqs. 22-26, plus the
    aerodynamic moment `air.moment` when the aerodynamics are on (`model._air_load`), the
    gimbaled or misaligned thrust's `gimbal.moment` when the control or a thrust
    misalignment is on (`model._control`), and the body forces' moment about a centre
    of mass off the axis, `offset_moment` (M_x, M_y, M_z) (`cg_offset_moment`)."""
    vehicle, exit_radius = params.vehicle, params.nozzle.exit_radius
    wx, wy, wz = omega[0], omega[1], omega[2]
    lever = vehicle.nozzle_lever_arm
    moment_y = lever * side_force[1]
    moment_z = -lever * side_force[0]
    if air is not None:
        moment_y = moment_y + air.moment_y
        moment_z = moment_z + air.moment_z
    if gimbal is not None:
        moment_y = moment_y + gimbal.moment_y
        moment_z = moment_z + gimbal.moment_z
    if offset_moment is not None:
        moment_y = moment_y + offset_moment[1]
        moment_z = moment_z + offset_moment[2]
    jet_damping = mp.mass_flow * (lever**2 + 0.25 * exit_radius**2)
    gyroscopic = (
        mp.mass_flow
        * vehicle.length
        * vehicle.body_radius**4
        / (10.0 * nozzle_exit.velocity * exit_radius**2)
    )
    inertia_difference = mp.roll_inertia - mp.pitch_inertia
    roll_damping = (mp.roll_inertia_rate + 0.4 * mp.mass_flow * exit_radius**2) * wx
    if offset_moment is None:
        wx_dot = -roll_damping / mp.roll_inertia
    else:
        wx_dot = (offset_moment[0] - roll_damping) / mp.roll_inertia
    wy_dot = (
        moment_y
        - inertia_difference * wx * wz
        - (mp.pitch_inertia_rate + jet_damping) * wy
        + gyroscopic * wx * wz
    ) / mp.pitch_inertia
    wz_dot = (
        moment_z
        + inertia_difference * wx * wy
        - (mp.pitch_inertia_rate + jet_damping) * wz
        - gyroscopic * wx * wy
    ) / mp.pitch_inertia
    return components(wx_dot, wy_dot, wz_dot)


def linear_acceleration(
    state: State,
    side_force: Float[ArrayLike, "2"],
    params,
    nozzle_exit: ExitState,
    mp: MassProperties,
    trig: tuple[Array, Array] | None = None,
    axes: Float[Array, "3 3"] | None = None,
    air: AirLoad | None = None,
    ambient=None,
    gimbal: GimbalLoad | None = None,
    engine_thrust=None,
) -> Float[Array, "3"]:
    """Inertial acceleration of the centre of mass (Eqs. 12-14); `axes`: the rotation
    matrix R when it is known (quaternion kinematics), else R from the Euler angles;
    `air`: the aerodynamic load when the aerodynamics are on (`model._air_load`: its drag at
    the air-relative speed replaces Eq. 4's, its normal force adds to the lateral ones);
    `ambient`: the atmosphere at the altitude when it is known; `gimbal`: the split of
    the thrust `engine_thrust` by the gimbal when the control is on (`model._control`)."""
    force = body_force(
        state, side_force, params, nozzle_exit, mp, air, ambient, gimbal, engine_thrust
    )
    return inertial_acceleration(force, state, params, mp, trig, axes)


def body_force(
    state: State,
    side_force: Float[ArrayLike, "2"],
    params,
    nozzle_exit: ExitState,
    mp: MassProperties,
    air: AirLoad | None = None,
    ambient=None,
    gimbal: GimbalLoad | None = None,
    engine_thrust=None,
) -> tuple[Array, Array, Array]:
    """(axial, lateral y, lateral z) [N]: every force on the body but gravity, in body
    axes (`linear_acceleration` for the arguments). Each acts on the body axis: the
    thrust at the nozzle exit or the pivot, the side load and the jet reaction at the
    exit, the drag and the normal force at the centre of pressure."""
    if ambient is None:
        ambient = params.atmosphere(state.position[0])
    if air is None:
        speed2, mach = _speed_squared_and_mach(state.velocity, ambient.speed_of_sound)
        drag = drag_force(params.drag(mach), ambient.density, speed2, params.vehicle.drag_area)
    else:
        drag = air.drag
    if engine_thrust is None:
        engine_thrust = thrust_while_burning(mp, nozzle_exit, ambient)
    coriolis = 2.0 * mp.mass_flow * params.vehicle.nozzle_lever_arm
    if gimbal is None:
        axial = engine_thrust - drag
    else:
        axial = engine_thrust * gimbal.axial_fraction - drag
    lateral_y = side_force[0] + coriolis * state.omega[2]
    lateral_z = side_force[1] - coriolis * state.omega[1]
    if air is not None:
        lateral_y = lateral_y + air.normal_y
        lateral_z = lateral_z + air.normal_z
    if gimbal is not None:
        lateral_y = lateral_y + gimbal.force_y
        lateral_z = lateral_z + gimbal.force_z
    return axial, lateral_y, lateral_z


def inertial_acceleration(force, state: State, params, mp: MassProperties, trig=None, axes=None):
    """The centre of mass's inertial acceleration [m/s^2] under the body-axis `force`
    (`body_force`) and gravity."""
    axial, lateral_y, lateral_z = force
    if axes is None:
        sin, cos = sincos(state.euler) if trig is None else trig
        axes = rotation_from_trig(sin, cos)
    total = axial * axes[0] + lateral_y * axes[1] + lateral_z * axes[2]
    gravity = jnp.array([params.flight.gravity, 0.0, 0.0])
    return total / mp.mass - gravity


def cg_offset_moment(offset, force) -> Float[Array, "3"]:
    """(M_x, M_y, M_z) [N m] of the body-axis `force` (axial, lateral y, lateral z) about
    a centre of mass at `offset` (d_y, d_z) off the axis: every force acts on the axis
    (`body_force`), its arm from the centre of mass has the lateral part -d, so the
    moment adds -d x F = (d_z F_y - d_y F_z, -d_z F_x, d_y F_x)."""
    axial, lateral_y, lateral_z = force
    d_y, d_z = offset[0], offset[1]
    return components(d_z * lateral_y - d_y * lateral_z, -d_z * axial, d_y * axial)


def thrust_while_burning(mp: MassProperties, nozzle_exit: ExitState, ambient) -> jax.Array:
    """The thrust [N] of Eq. 8 while the engine burns (`mp.mass_flow` > 0), else 0."""
    return jnp.where(mp.mass_flow > 0.0, thrust(nozzle_exit, ambient.pressure), 0.0)


def _gimbal(state: State, axes, params, mp, nozzle_exit, ambient):
    """(the thrust [N], the `GimbalLoad`, delta' [rad/s]) with the control on."""
    control = params.control
    setting = gimbal_setting(control, axes, state.omega, state.gimbal, params.launch, state.held)
    # computed once: read by the force, the moments and the state derivative (XLA
    # would evaluate the controller in each of them, `computed_once`)
    sines = sin_small(setting.angles)  # |delta| <= 30 degrees
    packed = computed_once(jnp.concatenate([sines, setting.rate]))
    engine_thrust = thrust_while_burning(mp, nozzle_exit, ambient)
    sines = packed[:2]
    misalignment = params.vehicle.thrust_misalignment
    if misalignment is not None:  # the thrust line's direction cosines off the nozzle's
        sines = sines + misalignment
    load = gimbal_load(sines, engine_thrust, control.lever(params.vehicle))
    return engine_thrust, load, packed[2:]


def _misaligned_thrust(params, mp, nozzle_exit, ambient):
    """(the thrust [N], its `GimbalLoad`) for a fixed nozzle whose thrust line is
    misaligned (`Vehicle.thrust_misalignment`), acting at the nozzle exit."""
    engine_thrust = thrust_while_burning(mp, nozzle_exit, ambient)
    vehicle = params.vehicle
    load = gimbal_load(vehicle.thrust_misalignment, engine_thrust, vehicle.nozzle_lever_arm)
    return engine_thrust, load


def _air_load(state: State, axes, params):
    """(the atmosphere at the altitude, the aerodynamic load `model._air_load.air_load`);
    `(None, None)` with the aerodynamics off (the paper's code path, unchanged)."""
    if params.aero is None:
        return None, None
    ambient = params.atmosphere(state.position[0])
    return ambient, air_load(state, axes, state.omega, params, ambient, params.drag)


def _accelerations(state, side_force, params, nozzle_exit, mp, axes, trig=None):
    """(v', omega', delta'): the accelerations with the optional loads (aerodynamics,
    gimbal, thrust misalignment, centre-of-mass offset) when they are on; delta' is
    `None` without the control. `axes`: R when the aerodynamics or the control need it
    (else `None`); `trig`: the Euler angles' sin and cos when known."""
    ambient, air = _air_load(state, axes, params)
    thrust_value, gimbal, gimbal_rate = None, None, None
    vehicle = params.vehicle
    if params.control is not None or vehicle.thrust_misalignment is not None:
        if ambient is None:
            ambient = params.atmosphere(state.position[0])
        if params.control is not None:
            thrust_value, gimbal, gimbal_rate = _gimbal(
                state, axes, params, mp, nozzle_exit, ambient
            )
        else:
            thrust_value, gimbal = _misaligned_thrust(params, mp, nozzle_exit, ambient)
    force = body_force(
        state, side_force, params, nozzle_exit, mp, air, ambient, gimbal, thrust_value
    )
    offset = None if vehicle.cg_offset is None else cg_offset_moment(vehicle.cg_offset, force)
    omega_dot = angular_acceleration(
        state.omega, side_force, params, nozzle_exit, mp, air, gimbal, offset
    )
    velocity_dot = inertial_acceleration(force, state, params, mp, trig, axes)
    return velocity_dot, omega_dot, gimbal_rate


def _quaternion_derivative(state, side_force, params, nozzle_exit, mp) -> State:
    """d(state)/dt with quaternion kinematics: the attitude from the quaternion, the
    Euler angles held (they are read back after the step, `model._state.refresh_attitude`)."""
    axes = attitude.rotation_from_quaternion(state.quaternion)
    velocity_dot, omega_dot, gimbal_rate = _accelerations(
        state, side_force, params, nozzle_exit, mp, axes
    )
    return State(
        position=state.velocity,
        velocity=velocity_dot,
        euler=jnp.zeros_like(state.euler),
        omega=omega_dot,
        quaternion=attitude.quaternion_rate(state.quaternion, state.omega),
        gimbal=gimbal_rate,
        held=_held_rate(state.held),
        gust=_held_rate(state.gust),
    )


def _held_rate(part):
    """The rate of a part of the state held over a step (a sampled controller's memory,
    the gust): 0, it changes between steps only; `None` without the part."""
    return None if part is None else jax.tree_util.tree_map(jnp.zeros_like, part)


def state_derivative(
    t: Float[ArrayLike, ""],
    state: State,
    side_force: Float[ArrayLike, "2"],
    params,
    nozzle_exit: ExitState,
    burning: ArrayLike | None = None,
) -> State:
    """d(state)/dt for the lateral nozzle force `side_force` = (F_sy, F_sz) [N].

    **Arguments:**

    - `t`: time since lift-off [s].
    - `state`: the `State`.
    - `side_force`: body-frame side load (F_sy, F_sz) [N], acting at the nozzle exit.
    - `params`: `RocketParams`.
    - `nozzle_exit`: `exit_state(params.nozzle, params.chamber)`, constant per
      configuration and computed once outside the integrator loop.
    - `burning`: whether the engine runs; default `t < params.flight.burn_time`. The
      integrator samples it at the start of each step and holds it over the RK stages,
      so that burn-out falls on a step boundary instead of inside a step's last stage
      (burn-out is thereby rounded up to the step grid).
    """
    side_force = jnp.asarray(side_force, dtype=float)
    mp = mass_properties(t, params, nozzle_exit, burning)
    if state.quaternion is not None:
        return _quaternion_derivative(state, side_force, params, nozzle_exit, mp)
    # sin and cos computed once per stage: XLA would otherwise evaluate the polynomial
    # again in every fused kernel that reads them (R's elements, the Euler rates;
    # `computed_once`)
    trig = tuple(computed_once(part) for part in sincos(state.euler))
    axes = None
    if params.aero is not None or params.control is not None:
        axes = rotation_from_trig(*trig)
    velocity_dot, omega_dot, gimbal_rate = _accelerations(
        state, side_force, params, nozzle_exit, mp, axes, trig
    )
    # read by the next stage's state and by the RK4 sum, each in kernels of its own:
    # computed once, not in each; with a dispersed mass XLA repeated the whole force
    # sum in every reader (`benchmarks/bench_step.py`, `docs/benchmarks.md#speed-ii`)
    velocity_dot = computed_once(velocity_dot)
    return State(
        position=state.velocity,
        velocity=velocity_dot,
        euler=euler_rates(state.euler, state.omega, omega_dot, trig=trig),
        omega=omega_dot,
        gimbal=gimbal_rate,
        held=_held_rate(state.held),
        gust=_held_rate(state.gust),
    )
