"""Peer (c): RocketPy (https://github.com/RocketPy-Team/RocketPy) flying the comparable
deterministic rocket: the time a popular 6-DOF simulator needs per realization, without
side loads (RocketPy has none).

Comparable, not identical: the same lift-off mass (1200 kg), burn (constant thrust at
rocket_jax's sea-level thrust for t_b, propellant |Mdot| t_b), inertias (I = 10^4, I_xx =
135 kg m^2 at lift-off), body radius (0.2 m), nozzle exit radius (0.25 m) and V-2 drag
curve; RocketPy's own standard atmosphere, thrust that does not vary with ambient
pressure, its own mass and inertia model and its adaptive LSODA integrator, launched
vertically from a 1 m rail without wind. Altitudes therefore differ from rocket_jax's by
a few per cent (`fly` returns RocketPy's altitude at t_final for the report).
"""

from __future__ import annotations

import numpy as np


def sea_level_thrust(params) -> float:
    """rocket_jax's thrust (Eq. 8) at the model's sea-level pressure [N]."""
    from rocket_jax.model._gasdynamics import exit_state, thrust

    exit = exit_state(params.nozzle, params.chamber)
    return float(thrust(exit, params.atmosphere.pressure(0.0)))


def fly(c, t_final: float, thrust: float):
    """One RocketPy flight; returns (rocketpy.Flight, altitude at t_final [m])."""
    from rocketpy import Environment, Flight, GenericMotor, Rocket

    propellant = c.mass_flow * c.burn_time
    motor = GenericMotor(
        thrust_source=thrust,
        burn_time=c.burn_time,
        chamber_radius=c.body_radius,
        chamber_height=2.0,
        chamber_position=1.0,
        propellant_initial_mass=propellant,
        nozzle_radius=c.exit_radius,
        dry_mass=0.0,
        dry_inertia=(0.0, 0.0, 0.0),
        nozzle_position=0.0,
    )
    dry = c.mass - propellant
    from rocketpy import Function

    # linear and held at the ends, as rocket_jax's table: a plain list of points would be
    # splined by RocketPy (the V-2 curve's spline goes negative between Mach 2.3 and 4.5)
    points = np.column_stack([c.drag_mach, c.drag_cd]).tolist()
    drag = Function(points, interpolation="linear", extrapolation="constant")
    rocket = Rocket(
        radius=c.body_radius,
        mass=dry,
        inertia=(
            c.pitch_inertia * dry / c.mass,
            c.pitch_inertia * dry / c.mass,
            c.roll_inertia * dry / c.mass,
        ),
        power_off_drag=drag,
        power_on_drag=drag,
        center_of_mass_without_motor=c.lever,
        coordinate_system_orientation="tail_to_nose",
    )
    rocket.add_motor(motor, position=0.0)
    environment = Environment(latitude=0.0, longitude=0.0, elevation=0.0)
    flight = Flight(
        rocket=rocket,
        environment=environment,
        rail_length=1.0,
        inclination=90.0,
        heading=0.0,
        max_time=t_final,
        terminate_on_apogee=False,
    )
    return flight, float(flight.z(t_final))
