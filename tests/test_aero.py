"""Aerodynamics and wind (`model._air_load`, `model._wind`): Barrowman against OpenRocket,
the weathercock oscillation's closed form, signs, the aero-off and zero-normal-force identities,
AD gradients against central differences, parameter files."""

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import rocket_jax as rj
from rocket_jax.model._air_load import air_load, compressibility_beta
from rocket_jax.model._attitude import rotation_matrix

# RocketPy's unit-test rocket, checked there against OpenRocket 15.03 / 23.09
OPENROCKET_BODY = rj.Vehicle(body_radius=0.0635, length=2.5, cg_from_apex=1.3)
OPENROCKET_FINS = dict(
    nose_shape="vonkarman",
    nose_length=0.55829,
    fin_count=3,
    fin_root_chord=0.100,
    fin_tip_chord=0.050,
    fin_span=0.090,
    fin_sweep_length=0.075,
    fin_position=2.224,
)


def test_barrowman_matches_openrocket_on_rocketpys_case():
    """OpenRocket: fin-set C_N_alpha 3.16 /rad, centre of pressure 1.502 m from the tip."""
    aero = rj.Barrowman(**OPENROCKET_FINS)
    nose, boattail, fins = aero.surfaces(0.0, OPENROCKET_BODY)
    assert abs(float(fins[0]) - 3.16) < 0.005
    assert float(boattail[0]) == 0.0
    assert float(nose[0]) == 2.0 and float(nose[1]) == pytest.approx(0.5 * 0.55829, abs=1e-15)
    _, x_cp = aero.coefficients(0.0, OPENROCKET_BODY)
    assert abs(float(x_cp) - 1.502) < 0.0005


def classic_barrowman_fins(n, span, root, tip, sweep, radius):
    """Barrowman's incompressible fin-set formula, written independently:
    [1 + R/(S + R)] 4 N (S/d)^2 / [1 + sqrt(1 + (2 L_F / (C_R + C_T))^2)], L_F the
    mid-chord line's length."""
    mid_chord = math.hypot(span, sweep + 0.5 * tip - 0.5 * root)
    shape = 4.0 * n * (span / (2.0 * radius)) ** 2
    return (
        (1.0 + radius / (span + radius))
        * shape
        / (1.0 + math.sqrt(1.0 + (2.0 * mid_chord / (root + tip)) ** 2))
    )


@pytest.mark.parametrize(
    "n, span, root, tip, sweep",
    [(3, 0.09, 0.1, 0.05, 0.075), (4, 0.45, 0.6, 0.3, 0.3), (2, 0.2, 0.3, 0.0, 0.3)],
)
def test_fin_lift_at_mach_zero_is_the_classic_barrowman_formula(n, span, root, tip, sweep):
    """Diederich's correlation at beta = 1 is algebraically Barrowman's formula (for
    N <= 4, where the count factor is N/2)."""
    vehicle = rj.Vehicle(body_radius=0.1, length=5.0, cg_from_apex=2.5)
    fins = rj.Barrowman(
        fin_count=n,
        fin_span=span,
        fin_root_chord=root,
        fin_tip_chord=tip,
        fin_sweep_length=sweep,
        fin_position=4.0,
        nose_length=0.5,
    )
    cn_alpha = float(fins.surfaces(0.0, vehicle)[2][0])
    assert cn_alpha == pytest.approx(classic_barrowman_fins(n, span, root, tip, sweep, 0.1), 1e-12)


def test_boat_tail_and_compressibility_closed_forms():
    """Conical transition: 2[(r_aft/R)^2 - 1] at x_t + L/3 (1 + (1 - r)/(1 - r^2)),
    r = R / r_aft; beta piecewise as OpenRocket's; the fin slope scales as 1/beta for
    high aspect ratios and less for low ones."""
    vehicle = rj.Vehicle(body_radius=0.2, length=10.0, cg_from_apex=5.0)
    aero = rj.Barrowman(fin_count=0, boattail_length=0.6, boattail_aft_radius=0.15)
    cn_alpha, x_cp = aero.surfaces(0.0, vehicle)[1]
    r = 0.2 / 0.15
    assert float(cn_alpha) == pytest.approx(2.0 * ((0.15 / 0.2) ** 2 - 1.0), 1e-14)
    assert float(x_cp) == pytest.approx(9.4 + 0.2 * (1.0 + (1.0 - r) / (1.0 - r * r)), 1e-14)
    betas = compressibility_beta(jnp.array([0.0, 0.6, 0.9, 1.05, 2.0]))
    np.testing.assert_allclose(betas, [1.0, 0.8, 0.6, 0.6, math.sqrt(3.0)], rtol=1e-15)
    fins = rj.Barrowman(**OPENROCKET_FINS)
    slope0, slope2 = (float(fins.surfaces(m, OPENROCKET_BODY)[2][0]) for m in (0.0, 2.0))
    assert slope0 / math.sqrt(3.0) < slope2 < slope0


def weathercock_params(cn_alpha, x_cp, damping=0.0):
    """Table I's body at constant speed: no thrust, gravity or drag, a mass so large that
    the path does not turn (a test harness, not a vehicle)."""
    paper = rj.presets.paper()
    return dataclasses.replace(
        paper,
        vehicle=dataclasses.replace(paper.vehicle, mass=1e12),
        flight=rj.Flight(burn_time=0.0, gravity=0.0),
        drag=dataclasses.replace(paper.drag, scale=0.0),
        aero=rj.AeroTable(
            mach=[0.0, 10.0], cn_alpha=[cn_alpha] * 2, x_cp=[x_cp] * 2, pitch_damping=damping
        ),
    )


def angle_of_attack_in_pitch_plane(trajectory):
    """Signed angle of attack in the body x-z plane at every saved time [rad]."""
    body = jax.vmap(lambda e, v: rotation_matrix(e) @ v)(
        trajectory.state.euler, trajectory.state.velocity
    )
    return np.arctan2(np.asarray(body[:, 2]), np.asarray(body[:, 0]))


@pytest.mark.parametrize("damping", [0.0, -400.0])
def test_weathercock_oscillation_has_the_closed_form_frequency_and_decay(damping):
    """Horizontal flight along +Y at 300 m/s, 1 km up, a 0.5 degree initial angle of
    attack in the body x-z plane, no rate: alpha(t) = alpha_0 e^(-s t) (cos w t +
    (s/w) sin w t) with w^2 = k/I - s^2, k = q S C_N_alpha l, s = c / (2I),
    c = q S C_N_alpha l^2 / V - rho V S d^2 C_mq / 4 (l = x_cp - b)."""
    cn_alpha, x_cp = 8.0, 7.0
    params = weathercock_params(cn_alpha, x_cp, damping)
    speed, alpha0 = 300.0, math.radians(0.5)
    state = rj.State(
        position=jnp.array([1000.0, 0.0, 0.0]),
        velocity=speed * jnp.array([0.0, math.cos(alpha0), math.sin(alpha0)]),
        euler=jnp.array([0.0, 0.0, 0.5 * math.pi]),  # body x along +Y, body z along +Z
        omega=jnp.zeros(3),
    )
    grid = rj.TimeGrid(dt=1e-3, t_final=8.0, save_every=10)
    alpha = angle_of_attack_in_pitch_plane(rj.simulate(params, grid, initial_state=state))
    air = params.atmosphere(1000.0)
    area, inertia, arm = params.vehicle.drag_area, 10_000.0, x_cp - 5.0
    q = 0.5 * float(air.density) * speed**2
    stiffness = q * float(area) * cn_alpha * arm
    diameter2 = 4.0 * float(area) / math.pi
    friction = q * float(area) * cn_alpha * arm**2 / speed
    friction -= float(air.density) * speed * float(area) * diameter2 * damping / 4.0
    decay = friction / (2.0 * inertia)
    omega = math.sqrt(stiffness / inertia - decay**2)
    t = np.arange(alpha.size) * 0.01
    expected = alpha0 * np.exp(-decay * t) * (np.cos(omega * t) + decay / omega * np.sin(omega * t))
    assert omega * 8.0 > 6 * math.pi and decay * 8.0 > 0.05  # 3 periods, a visible decay
    np.testing.assert_allclose(alpha, expected, rtol=0, atol=2e-3 * alpha0)


@pytest.fixture(scope="module")
def finned():
    return rj.load_params("examples/finned.toml")


@pytest.mark.slow
def test_with_no_wind_and_the_velocity_on_the_axis_the_flight_is_bit_identical(finned):
    """A vertical flight without side loads or wind: the normal force is exactly zero and
    every state equals the paper model's bit for bit."""
    grid = rj.TimeGrid(dt=2e-3, t_final=4.0, save_every=10)
    paper = rj.presets.paper()
    still = dataclasses.replace(finned, wind=None)
    off = rj.simulate(paper, grid)
    on = rj.simulate(still, grid)
    assert np.array_equal(off.state.as_array(), on.state.as_array())
    state = jax.tree_util.tree_map(lambda a: a[-1], on.state)
    axes = rotation_matrix(state.euler)
    ambient = paper.atmosphere(state.position[0])
    computed = air_load(state, axes, state.omega, still, ambient, still.drag)
    for name in ("normal_y", "normal_z", "moment_y", "moment_z"):
        assert float(getattr(computed, name)) == 0.0, name


def lateral_angle(trajectory):
    """The body axis's angle from the vertical [rad] at every saved time."""
    axis = jax.vmap(lambda e: rotation_matrix(e)[0])(trajectory.state.euler)
    return np.arccos(np.clip(np.asarray(axis[:, 0]), -1.0, 1.0))


@pytest.mark.slow
def test_a_stable_rocket_turns_into_the_wind_and_an_unstable_one_diverges(finned):
    """Wind towards +Z: the finned rocket's axis tilts towards -Z (into the wind) and it
    drifts upwind; the bare body with the same nose (static margin -11 calibers), nudged
    by the same wind, departs from the vertical far faster than the finned one."""
    grid = rj.TimeGrid(dt=2e-3, t_final=4.5, save_every=50)  # saved every 0.1 s
    wind = rj.ConstantWind(speed=5.0, azimuth_deg=90.0)
    stable = rj.simulate(dataclasses.replace(finned, wind=wind), grid)
    axis_z = np.asarray(jax.vmap(lambda e: rotation_matrix(e)[0, 2])(stable.state.euler))
    assert np.all(axis_z[2:] < 0.0)
    assert float(stable.state.position[-1, 2]) < 0.0
    bare_aero = dataclasses.replace(finned.aero, fin_count=0)
    bare = rj.simulate(dataclasses.replace(finned, aero=bare_aero, wind=wind), grid)
    assert float(rj.static_margin(dataclasses.replace(finned, aero=bare_aero))) < -10.0
    tilt_stable, tilt_bare = lateral_angle(stable), lateral_angle(bare)
    assert tilt_bare[-1] > 0.5 and tilt_bare[-1] > 5.0 * tilt_stable[-1]
    # the divergence grows exponentially: e-folds in under a second around 3-4 s
    assert tilt_bare[40] / tilt_bare[30] > 4.0


def test_wind_without_aerodynamics_and_bad_geometry_are_refused(finned):
    with pytest.raises(rj.ParameterError, match="wind acts through"):
        dataclasses.replace(rj.presets.paper(), wind=rj.ConstantWind(speed=3.0))
    with pytest.raises(rj.ParameterError, match="aero.fin_position"):
        rj.with_value(finned, "aero.fin_position", 12.0)
    with pytest.raises(rj.ParameterError, match="nose_shape"):
        rj.Barrowman(nose_shape="round")
    with pytest.raises(rj.ParameterError, match="strictly increasing"):
        rj.AeroTable(mach=[0.0, 0.0], cn_alpha=[1.0, 1.0], x_cp=[1.0, 1.0])
    with pytest.raises(rj.ParameterError, match="no aero"):
        rj.with_value(rj.presets.paper(), "aero.scale", 2.0)


GRADIENT_FIELDS = ("aero.fin_span", "aero.pitch_damping", "wind.speed")
"""The fields both cases differentiate (one gradient program for both); each case checks
its own against central differences."""
GRADIENT_CASES = [
    # off the pad in a cross wind: u = -w at t = 0 (alpha = 90 degrees), then the climb
    (5.0, (0.0, 0.0), ("aero.fin_span", "aero.pitch_damping", "wind.speed")),
    # no wind, a side load: u = 0 exactly at t = 0 (the double-where branches); no
    # central difference in the wind speed at 0 (a negative speed is refused)
    (0.0, (0.0, 200.0), ("aero.fin_span", "aero.pitch_damping")),
]


@pytest.mark.slow
@pytest.mark.parametrize("wind_speed, side_force, names", GRADIENT_CASES)
def test_gradients_through_the_aero_path_match_central_differences(
    finned, wind_speed, side_force, names
):
    """d(Z + 10 m/rad x theta at 0.4 s)/d(fields): `jax.grad` (one program for all the
    `GRADIENT_FIELDS`, and for both cases) against central differences (step 1e-4
    relative; agreement to 1e-5 relative), over the first 400 steps off the pad."""
    base = dataclasses.replace(
        finned,
        wind=rj.ConstantWind(speed=wind_speed, azimuth_deg=90.0),
        aero=dataclasses.replace(finned.aero, pitch_damping=-20.0),
    )
    grid = rj.TimeGrid(dt=1e-3, t_final=0.4, save_every=400)

    def objective(values):
        params = base
        for k, name in enumerate(GRADIENT_FIELDS):
            params = rj.with_value(params, name, values[k])
        trajectory = rj.simulate(params, grid, side_force=side_force)
        return trajectory.state.position[-1, 2] + 10.0 * trajectory.state.euler[-1, 1]

    x0 = np.array([float(rj.get_value(base, name)) for name in GRADIENT_FIELDS])
    value, grad = jax.value_and_grad(objective)(jnp.asarray(x0))
    assert np.all(np.isfinite(np.asarray(grad))) and abs(float(value)) > 0.0
    for name in names:
        k = GRADIENT_FIELDS.index(name)
        step = np.zeros_like(x0)
        step[k] = 1e-4 * abs(x0[k])
        central = (objective(x0 + step) - objective(x0 - step)) / (2.0 * step[k])
        assert float(grad[k]) == pytest.approx(float(central), rel=1e-5, abs=1e-12), name
