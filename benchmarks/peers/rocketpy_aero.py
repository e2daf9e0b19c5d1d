"""RocketPy (https://github.com/RocketPy-Team/RocketPy) against rocket_jax's aerodynamics
option: the same finned rocket flown by both in a cross wind (`docs/aerodynamics.md`).

Matched: lift-off mass, dry and propellant mass, burn time and a constant mass flow;
thrust T = T_sl + (p_sl - p_a) A_e exactly as Eq. 8 gives it (RocketPy's constant thrust
with `reference_pressure` = the sea-level pressure and the nozzle exit area); the centre
of mass fixed at b (the propellant's centre of mass placed on it); pitch inertia
proportional to the mass (the propellant a 0.2 m x 9.99 m cylinder whose inertia per
kilogram equals the vehicle's); the V-2 drag curve; the nose and fins of
`examples/finned.toml` (RocketPy computes its own Barrowman coefficients); a constant wind;
the NASA Glenn pressure and temperature profiles; g = 9.80665 m/s^2; latitude 90 deg
(Earth-rotation Coriolis terms smallest: RocketPy keeps them, rocket_jax has none). Both
start at t = 0 on the pad axis, vertical, already moving at `v0` (RocketPy's rail is
bypassed by an initial solution; rocket_jax has no rail).

Not matched (what differs): RocketPy's standard-atmosphere density constant R = 287.05
against NASA Glenn's 286.9, its per-surface damping (each surface at its own
omega x r) against the lumped one, its propellant roll inertia, the Earth's rotation,
and its adaptive LSODA integrator against fixed-step RK4.
"""

from __future__ import annotations

import math
import warnings

import numpy as np

FRAME = "rocket_jax (X up, Y, Z) = RocketPy (z, x, y)"


def linear_drag_curve(params):
    """rocket_jax's C_D(M) as a RocketPy `Function`, interpolated linearly and held at the
    ends as rocket_jax does (a plain list of points would be splined by RocketPy: the V-2
    curve's spline goes negative between Mach 2.3 and 4.5)."""
    from rocketpy import Function

    points = np.column_stack([np.asarray(params.drag.mach), np.asarray(params.drag.cd)])
    return Function(points.tolist(), interpolation="linear", extrapolation="constant")


def _atmosphere_profiles(params, top: float = 40_000.0):
    heights = np.linspace(0.0, top, 801)
    atmosphere = params.atmosphere(heights)
    pressure = np.column_stack([heights, np.asarray(atmosphere.pressure)])
    temperature = np.column_stack([heights, np.asarray(atmosphere.temperature)])
    return pressure.tolist(), temperature.tolist()


def rocketpy_flight(params, t_final: float, v0: float):
    """The matched RocketPy flight of rocket_jax `params` (a `Barrowman` aero and a
    `ConstantWind` blowing towards azimuth 0, +Y = RocketPy's east)."""
    from rocketpy import Environment, Flight, GenericMotor, Rocket

    from rocket_jax.model._gasdynamics import thrust
    from rocket_jax.model._separation import engine_state

    vehicle, aero = params.vehicle, params.aero
    exit_state = engine_state(params)
    sea_level = float(params.atmosphere.pressure(0.0))
    burn_time, mass = float(params.flight.burn_time), float(vehicle.mass)
    propellant = float(exit_state.mass_flow) * burn_time
    dry = mass - propellant
    per_kg = float(vehicle.pitch_inertia) / mass
    radius = float(vehicle.body_radius)
    height = math.sqrt(12.0 * (per_kg - radius**2 / 4.0))
    b, length = float(vehicle.cg_from_apex), float(vehicle.length)
    motor = GenericMotor(
        thrust_source=float(thrust(exit_state, sea_level)),
        burn_time=burn_time,
        chamber_radius=radius,
        chamber_height=height,
        chamber_position=length - b,  # from the nozzle, towards the chamber
        propellant_initial_mass=propellant,
        nozzle_radius=float(params.nozzle.exit_radius),
        dry_mass=0.0,
        dry_inertia=(0.0, 0.0, 0.0),
        nozzle_position=0.0,
        reference_pressure=sea_level,
    )
    drag = linear_drag_curve(params)
    rocket = Rocket(
        radius=radius,
        mass=dry,
        inertia=(per_kg * dry, per_kg * dry, float(vehicle.roll_inertia) * dry / mass),
        power_off_drag=drag,
        power_on_drag=drag,
        center_of_mass_without_motor=b,
        coordinate_system_orientation="nose_to_tail",
    )
    rocket.add_motor(motor, position=length)
    kinds = {
        "vonkarman": "von karman",
        "conical": "conical",
        "ogive": "tangent",
        "lvhaack": "lvhaack",
    }
    rocket.add_nose(length=float(aero.nose_length), kind=kinds[aero.nose_shape], position=0.0)
    rocket.add_trapezoidal_fins(
        n=aero.fin_count,
        root_chord=float(aero.fin_root_chord),
        tip_chord=float(aero.fin_tip_chord),
        span=float(aero.fin_span),
        position=float(aero.fin_position),
        sweep_length=float(aero.fin_sweep_length),
    )
    with warnings.catch_warnings():  # "UTM coordinates are not available" at the pole
        warnings.simplefilter("ignore", UserWarning)
        environment = Environment(
            latitude=90.0, longitude=0.0, elevation=0.0, gravity=float(params.flight.gravity)
        )
    pressure, temperature = _atmosphere_profiles(params)
    wind = params.wind.velocity(0.0)
    environment.set_atmospheric_model(
        type="custom_atmosphere",
        pressure=pressure,
        temperature=temperature,
        wind_u=float(wind[1]),
        wind_v=float(wind[2]),
    )
    initial = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, v0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    return Flight(
        rocket=rocket,
        environment=environment,
        rail_length=1.0,
        initial_solution=initial,
        max_time=t_final,
        max_time_step=0.01,
        terminate_on_apogee=False,
    ), rocket


def compared(params, t_final: float = 20.0, v0: float = 30.0, times=(5.0, 10.0, 15.0, 20.0)):
    """Altitude, drift (Y, Z) and the axis tilt from the vertical of both flights at
    `times`, and both static margins at Mach 0: a dict of arrays."""
    import jax

    import rocket_jax as rj
    from rocket_jax.model._attitude import rotation_matrix

    flight, rocket = rocketpy_flight(params, t_final, v0)
    grid = rj.TimeGrid(dt=1e-3, t_final=t_final, save_every=100)
    start = rj.State(np.zeros(3), np.array([v0, 0.0, 0.0]), np.zeros(3), np.zeros(3))
    ours = rj.simulate(params, grid, initial_state=start)
    index = [round(t / 0.1) for t in times]
    axis = np.asarray(jax.vmap(lambda e: rotation_matrix(e)[0])(ours.state.euler))[index]
    position = np.asarray(ours.state.position)[index]
    theirs_tilt = []
    for t in times:
        e = [flight.e0(t), flight.e1(t), flight.e2(t), flight.e3(t)]
        # the body axis (RocketPy's e3) in RocketPy's inertial frame: third column of K
        up = e[0] ** 2 - e[1] ** 2 - e[2] ** 2 + e[3] ** 2
        theirs_tilt.append(math.degrees(math.acos(max(-1.0, min(1.0, up)))))
    return {
        "times_s": np.asarray(times),
        "altitude_m": (position[:, 0], np.array([flight.z(t) for t in times])),
        "Y_m": (position[:, 1], np.array([flight.x(t) for t in times])),
        "Z_m": (position[:, 2], np.array([flight.y(t) for t in times])),
        "tilt_deg": (np.degrees(np.arccos(np.clip(axis[:, 0], -1, 1))), np.array(theirs_tilt)),
        "static_margin_cal": (float(rj.static_margin(params, 0.0)), float(rocket.static_margin(0))),
    }
