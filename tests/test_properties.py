"""Property tests (hypothesis) over valid parameter ranges: the deterministic flight has
no NaN, the mass stays positive, the roll rate stays exactly zero without roll excitation
(also under the random side load), and without a side load there is no lateral motion.

Each example flies 10 s at dt = 5 ms; new parameter values do not recompile (`fly` is
traced once per PyTree structure), so 40 examples per property cost seconds.
"""

import jax
import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

import rocket_jax as rj
from rocket_jax.core._errors import ParameterError
from rocket_jax.integrate._flight import mass_flow, simulate
from rocket_jax.model._fields import with_value

DT, T_FINAL, SAVE_EVERY = 5e-3, 10.0, 20
LATERAL = (1, 2, 4, 5, 6, 7, 8, 10, 11)  # Y, Z, vY, vZ, phi, theta, psi, w_y, w_z
SETTINGS = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@st.composite
def valid_params(draw):
    """Table I perturbed over wide, physically valid ranges (rejects only a burn that
    would consume the whole vehicle, which `simulate` refuses with ParameterError)."""
    values = {
        "vehicle.mass": draw(st.floats(600.0, 3000.0)),
        "vehicle.pitch_inertia": draw(st.floats(2000.0, 30000.0)),
        "vehicle.roll_inertia": draw(st.floats(20.0, 500.0)),
        "vehicle.cg_from_apex": draw(st.floats(2.0, 8.0)),
        "vehicle.body_radius": draw(st.floats(0.1, 0.4)),
        "nozzle.exit_radius": draw(st.floats(0.07, 0.45)),
        "nozzle.half_angle_deg": draw(st.floats(5.0, 25.0)),
        "chamber.pressure": draw(st.floats(2.0e6, 1.5e7)),
        "chamber.temperature": draw(st.floats(2000.0, 4000.0)),
        "chamber.gamma": draw(st.floats(1.15, 1.4)),
        "separation.pressure_rise": draw(st.floats(0.9, 1.4)),
        "separation.interaction_length": draw(st.floats(0.005, 0.1)),
        "flight.burn_time": draw(st.floats(0.0, 25.0)),
    }
    params = rj.presets.paper()
    for name, value in values.items():
        params = with_value(params, name, value)
    flow = float(mass_flow(params))
    assume(flow * float(params.flight.burn_time) < 0.95 * float(params.vehicle.mass))
    return params


def fly(params, side_force):
    try:
        trajectory = simulate(
            params,
            rj.TimeGrid(dt=DT, t_final=T_FINAL, save_every=SAVE_EVERY),
            side_force=side_force,
        )
    except ParameterError:  # pragma: no cover - excluded by `valid_params`
        assume(False)
    return np.asarray(trajectory.state.as_array()), np.asarray(trajectory.mass)


@pytest.mark.slow
@SETTINGS
@given(params=valid_params(), force=st.tuples(st.floats(-500, 500), st.floats(-500, 500)))
def test_deterministic_flight_is_finite_with_positive_mass(params, force):
    states, mass = fly(params, force)
    assert np.all(np.isfinite(states)) and np.all(np.isfinite(mass))
    assert np.all(mass > 0.0)


@pytest.mark.slow
@SETTINGS
@given(params=valid_params())
def test_no_side_load_means_no_lateral_motion(params):
    states, _ = fly(params, (0.0, 0.0))
    np.testing.assert_array_equal(states[:, LATERAL], 0.0)
    np.testing.assert_array_equal(states[:, 9], 0.0)


@pytest.mark.slow
@SETTINGS
@given(params=valid_params(), seed=st.integers(0, 2**31 - 1))
def test_roll_rate_stays_zero_under_the_random_side_load(params, seed):
    load = rj.RandomSideLoad(rj.Direct(), rj.PerStep(), jax.random.PRNGKey(seed))
    states, _ = fly(params, load)
    assert np.all(np.isfinite(states))
    np.testing.assert_array_equal(states[:, 9], 0.0)  # w_x
    lifts_off = states[1:, 0].max() > 0.0  # else it stays on the pad (ground impact at 0)
    if lifts_off and float(params.atmosphere.pressure(0.0)) > float(
        rj.exit_ambient_pressure(params)
    ):  # the shock starts inside the nozzle: the load moves the rocket sideways
        assert np.any(states[:, 1] != 0.0)


def test_strategy_covers_both_sides_of_the_shock_exit():
    """The random-load property sees rockets with and without a side-load period."""
    inside = []
    for exit_radius in (0.07, 0.45):
        params = with_value(rj.presets.paper(), "nozzle.exit_radius", exit_radius)
        inside.append(
            float(params.atmosphere.pressure(0.0)) > float(rj.exit_ambient_pressure(params))
        )
    assert inside == [False, True]
