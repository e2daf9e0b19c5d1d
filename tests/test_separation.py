"""Mean separation line (Eq. 49-50) against an independent scipy/pygasflow solve."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from pygasflow.solvers import isentropic_solver, oblique_shockwave_solver
from scipy.optimize import brentq

import rocket_jax as rj
from rocket_jax.model import _separation as sep

GAMMA, THETA_DEG, P0 = 1.34, 15.2, 7.0e6


def reference_incipient_mach(ambient_pressure, c):
    """Solve P0/Pa = (P0/Pi)(Pi/P2) c for M_i with pygasflow's shock and isentropic tables."""

    def residual(mach):
        p_ratio = isentropic_solver("m", mach, gamma=GAMMA)[1]  # P/P0
        shock = oblique_shockwave_solver("mu", mach, "theta", THETA_DEG, gamma=GAMMA)
        return np.log((1 / p_ratio) / shock[6] * c) - np.log(P0 / ambient_pressure)

    return brentq(residual, 1.7, 20.0, xtol=1e-14, rtol=1e-14)


@pytest.mark.parametrize("preset_name, c", [("paper", 1.096), ("literal", 0.85)])
@pytest.mark.parametrize("altitude", [0.0, 1000.0, 1800.0])
def test_incipient_mach_and_geometry_match_independent_solve(preset_name, c, altitude):
    params = rj.presets.by_name(preset_name)
    pa = float(params.atmosphere.pressure(altitude))
    expected_mach = reference_incipient_mach(pa, c)
    state = rj.separation_state(pa, params)
    assert float(state.mach) == pytest.approx(expected_mach, rel=1e-6)
    area = isentropic_solver("m", expected_mach, gamma=GAMMA)[8]
    radius = 0.05 * np.sqrt(area)
    assert float(state.radius) == pytest.approx(radius, rel=1e-6)
    assert float(state.axial_position) == pytest.approx(
        (radius - 0.05) / np.tan(np.deg2rad(15.0)), rel=1e-6
    )
    p_ratio = isentropic_solver("m", expected_mach, gamma=GAMMA)[1]
    assert float(state.upstream_pressure) == pytest.approx(P0 * p_ratio, rel=1e-6)
    assert float(state.downstream_pressure) == pytest.approx(c * pa, rel=1e-12)
    assert bool(state.inside)


def test_sea_level_separation_radius_of_the_rederivation(paper, literal):
    pa = float(paper.atmosphere.pressure(0.0))
    assert float(rj.separation_state(pa, paper).radius) == pytest.approx(0.203, abs=1e-3)
    assert float(rj.separation_state(pa, literal).radius) == pytest.approx(0.227, abs=1e-3)


def test_exit_altitude_of_both_presets(paper, literal):
    # About 3.85 km (calibrated c) and about 1.84 km (literal c = 0.85, NPR 86.3):
    # docs/model.md#separation-criterion.
    assert float(rj.exit_altitude(paper)) == pytest.approx(3850.0, abs=20.0)
    assert float(rj.exit_altitude(literal)) == pytest.approx(1840.0, abs=20.0)
    assert float(7e6 / sep.exit_ambient_pressure(literal)) == pytest.approx(86.3, abs=0.1)


@pytest.mark.slow
def test_line_moves_downstream_with_altitude_and_reaches_the_exit(paper):
    exit_alt = float(rj.exit_altitude(paper))
    heights = jnp.linspace(0.0, exit_alt - 1.0, 50)
    states = jax.vmap(lambda h: rj.separation_state(paper.atmosphere.pressure(h), paper))(heights)
    assert np.all(np.diff(np.asarray(states.axial_position)) > 0)
    assert np.all(np.diff(np.asarray(states.upstream_pressure)) < 0)
    assert np.all(states.inside)
    at_exit = rj.separation_state(sep.exit_ambient_pressure(paper), paper)
    assert float(at_exit.radius) == pytest.approx(0.25, rel=1e-9)
    assert float(at_exit.axial_position) == pytest.approx(float(paper.nozzle.length), rel=1e-9)
    above = rj.separation_state(paper.atmosphere.pressure(exit_alt + 50.0), paper)
    assert not bool(above.inside)


def test_pressure_drop_over_the_side_load_period(paper):
    """Sec. IV: P_i - P_a falls by "roughly 39 %" over the side-load period."""
    sea_level = paper.atmosphere.pressure(0.0)
    start = rj.separation_state(sea_level, paper)
    end_pa = sep.exit_ambient_pressure(paper)
    end = rj.separation_state(end_pa, paper)
    drop = 1 - (end_pa - end.upstream_pressure) / (sea_level - start.upstream_pressure)
    assert float(drop) == pytest.approx(0.39, abs=0.05)


@pytest.mark.slow
def test_gradients_are_finite_and_match_finite_differences(paper):
    def radius(pa, c):
        params = rj.with_value(paper, "separation.pressure_rise", c)
        return rj.separation_state(pa, params).radius

    pa, c = 80e3, 1.096
    g_pa, g_c = jax.grad(radius, argnums=(0, 1))(pa, c)
    fd_pa = (radius(pa + 1.0, c) - radius(pa - 1.0, c)) / 2.0
    fd_c = (radius(pa, c + 1e-6) - radius(pa, c - 1e-6)) / 2e-6
    assert float(g_pa) == pytest.approx(float(fd_pa), rel=1e-6)
    assert float(g_c) == pytest.approx(float(fd_c), rel=1e-6)
    pressures = jnp.linspace(2e3, 120e3, 64)
    grads = jax.vmap(jax.grad(radius), in_axes=(0, None))(pressures, c)
    assert np.all(np.isfinite(grads))


# ------------------------------------------------- thrust while separated (option)


def reference_truncated_thrust(ambient_pressure, params):
    """|Mdot| v_i + (P_i - P_a) A_i from pygasflow's isentropic tables at the M_i of the
    independent solve; the choked mass flow written out (Eq. 7)."""
    c = float(params.separation.pressure_rise)
    r_gas, t0, r_t = 355.47, 3600.0, 0.05
    mach = reference_incipient_mach(ambient_pressure, c)
    state = isentropic_solver("m", mach, gamma=GAMMA, to_dict=True)
    throat_area = np.pi * r_t**2
    flux = np.sqrt(GAMMA / (r_gas * t0)) * (2 / (GAMMA + 1)) ** ((GAMMA + 1) / (2 * (GAMMA - 1)))
    mass_flow = P0 * throat_area * flux
    velocity = mach * np.sqrt(GAMMA * r_gas * t0 * state["tr"])
    area = throat_area * state["ars"]
    return mass_flow * velocity + (P0 * state["pr"] - ambient_pressure) * area


@pytest.fixture(scope="module")
def separated(paper):
    params = dataclasses.replace(paper, thrust_model="separated")
    return params, sep.engine_state(params)


@pytest.mark.slow
@pytest.mark.parametrize("altitude", [0.0, 1500.0, 3500.0])
def test_separated_thrust_is_the_truncated_nozzle(separated, altitude):
    params, engine = separated
    pa = float(params.atmosphere.pressure(altitude))
    expected = reference_truncated_thrust(pa, params)
    assert float(rj.thrust(engine, pa)) == pytest.approx(expected, rel=1e-6)
    assert float(sep.truncated_nozzle_thrust(pa, params)) == pytest.approx(expected, rel=1e-6)


@pytest.mark.slow
def test_separated_thrust_exceeds_eq_8_and_joins_it_at_the_exit(separated):
    params, engine = separated
    isentropic = rj.exit_state(params.nozzle, params.chamber)
    pe = float(sep.exit_ambient_pressure(params))
    for pa in np.linspace(pe * 1.01, 101325.0, 9):
        assert float(rj.thrust(engine, pa)) > float(rj.thrust(isentropic, pa)), pa
    above, below = float(rj.thrust(engine, pe * (1 + 1e-7))), float(rj.thrust(engine, pe))
    assert above == pytest.approx(below, rel=1e-6)
    for pa in (pe, 0.5 * pe, 1000.0):  # shock outside: Eq. 8 exactly
        assert float(rj.thrust(engine, pa)) == float(rj.thrust(isentropic, pa))


@pytest.mark.slow
def test_thrust_model_changes_the_flight_only_while_separated(separated, paper):
    params, _ = separated
    never = rj.with_area_ratio(paper, 10.0)  # shock outside from lift-off
    a = rj.simulate(never, rj.TimeGrid(save_every=1000)).state.position
    b = rj.simulate(
        dataclasses.replace(never, thrust_model="separated"), rj.TimeGrid(save_every=1000)
    )
    np.testing.assert_array_equal(np.asarray(a), np.asarray(b.state.position))
    gained = rj.simulate(params, rj.TimeGrid(save_every=1000)).state.position[11, 0]
    assert float(gained) > float(
        rj.simulate(paper, rj.TimeGrid(save_every=1000)).state.position[11, 0]
    )


def test_unknown_thrust_model_is_refused(paper):
    with pytest.raises(rj.ParameterError, match="thrust model 'magic'"):
        dataclasses.replace(paper, thrust_model="magic")
