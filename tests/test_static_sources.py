"""The static budget sources (`Vehicle.thrust_misalignment_deg` and its azimuth,
`cg_offset_y`, `cg_offset_z`; `docs/control.md#static-sources`): the moments of a
fixed nozzle in closed form, the trim the gimbal settles at (the thrust line through the
centre of mass), its derivatives against the closed form and central differences, zero
values against unset ones, and the parameter checks, listings and files."""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import rocket_jax as rj
from rocket_jax.analysis._control import static_trim, trim_warnings
from rocket_jax.cli import main
from rocket_jax.io import _config as config
from rocket_jax.model import _dynamics as dynamics
from rocket_jax.model import _state as states
from rocket_jax.model._control import GimbalControl
from rocket_jax.model._fields import with_value
from rocket_jax.model._gasdynamics import thrust
from rocket_jax.model._params import ParameterError
from rocket_jax.model._separation import engine_state
from rocket_jax.model._state import output_columns, output_variables

TRIM_GRID = rj.TimeGrid(dt=1e-3, t_final=5.0, save_every=250)
"""5 s: the loop below (omega_n about 3.8 rad/s, zeta about 0.43) settles to 1e-6."""


def with_vehicle(params, **fields):
    return dataclasses.replace(params, vehicle=dataclasses.replace(params.vehicle, **fields))


def test_a_fixed_nozzle_feels_the_misaligned_thrust_and_the_offset_moment():
    """At rest-free rates (omega = 0) the body accelerations are the moments over the
    inertias, written out here: a misalignment epsilon at azimuth az gives the lateral
    thrust T sin epsilon (cos az, sin az) at the nozzle exit, l = L - b behind the centre
    of mass; an offset d gives -d x F for the body force F (the thrust T - D along the
    axis and the side load F_s): M_x = d_z F_sy - d_y F_sz, M_y = -d_z (T - D),
    M_z = d_y (T - D)."""
    paper = rj.presets.paper()
    nozzle_exit = engine_state(paper)
    state = dataclasses.replace(states.launch_state(paper), velocity=jnp.array([60.0, 0.0, 0.0]))
    t, side = 1.0, np.array([300.0, -500.0])
    base = dynamics.state_derivative(t, state, side, paper, nozzle_exit)
    mp = dynamics.mass_properties(t, paper, nozzle_exit)
    ambient = paper.atmosphere(state.position[0])
    engine_thrust = float(thrust(nozzle_exit, ambient.pressure))
    lever = float(paper.vehicle.nozzle_lever_arm)
    inertia, roll_inertia = float(mp.pitch_inertia), float(mp.roll_inertia)

    epsilon, azimuth = math.radians(0.25), math.radians(30.0)
    misaligned = with_vehicle(
        paper, thrust_misalignment_deg=0.25, thrust_misalignment_azimuth_deg=30.0
    )
    got = dynamics.state_derivative(t, state, side, misaligned, nozzle_exit)
    lateral = engine_thrust * math.sin(epsilon) * np.array([math.cos(azimuth), math.sin(azimuth)])
    extra = np.array([0.0, lever * lateral[1], -lever * lateral[0]]) / inertia
    np.testing.assert_allclose(got.omega - base.omega, extra, rtol=1e-12, atol=1e-15)
    axial_loss = engine_thrust * (1.0 - math.cos(epsilon)) / float(mp.mass)
    np.testing.assert_allclose(
        got.velocity - base.velocity, [-axial_loss, *(lateral / float(mp.mass))], rtol=1e-9
    )

    d_y, d_z = 0.004, -0.003
    offset = with_vehicle(paper, cg_offset_y=d_y, cg_offset_z=d_z)
    got = dynamics.state_derivative(t, state, side, offset, nozzle_exit)
    speed = 60.0
    cd = float(paper.drag(speed / float(ambient.speed_of_sound)))
    drag = 0.5 * cd * float(ambient.density) * speed**2 * math.pi * 0.2**2
    axial = engine_thrust - drag
    moment = np.array([d_z * side[0] - d_y * side[1], -d_z * axial, d_y * axial])
    expected = moment / np.array([roll_inertia, inertia, inertia])
    np.testing.assert_allclose(got.omega - base.omega, expected, rtol=1e-9, atol=1e-15)
    np.testing.assert_array_equal(got.velocity, base.velocity)
    assert engine_thrust > 1e4


@pytest.fixture(scope="module")
def trim_flights():
    """The paper's vehicle without drag, a PD loop with a 50 ms actuator and no side
    load, under a misalignment and an offset: decoupled (the misalignment in y, the
    offset in z) and in general; one compiled flight."""
    paper = rj.presets.paper()
    params = dataclasses.replace(
        paper,
        drag=dataclasses.replace(paper.drag, scale=0.0),
        control=GimbalControl(
            proportional_gain=0.95, derivative_gain=0.22, actuator_time_constant=0.05
        ),
    )
    cases = {
        "decoupled": dict(
            thrust_misalignment_deg=0.25,
            thrust_misalignment_azimuth_deg=0.0,
            cg_offset_y=0.0,
            cg_offset_z=0.005,
        ),
        "general": dict(
            thrust_misalignment_deg=0.2,
            thrust_misalignment_azimuth_deg=130.0,
            cg_offset_y=-0.004,
            cg_offset_z=0.003,
        ),
    }
    flights = {}
    for name, fields in cases.items():
        case = with_vehicle(params, **fields)
        flights[name] = case, rj.simulate(case, TRIM_GRID)
    return flights


def final_gimbal(params, trajectory):
    columns = np.asarray(output_columns(trajectory.state, params))[-1]
    names = output_variables(params)
    return columns[[names.index("gimbal_1_rad"), names.index("gimbal_2_rad")]]


@pytest.mark.slow
def test_the_gimbal_settles_with_the_thrust_line_through_the_centre_of_mass(trim_flights):
    """Held attitude, steady state: no moment, so the thrust line passes through the
    centre of mass: its direction cosines t = sin delta + m equal d / sqrt(l_g^2 + |d|^2).
    Decoupled: delta_1 = -epsilon (the misalignment taken back) and
    tan delta_2 = d_z / l_g. The pitch and yaw rates have died out (the roll rate that the
    offset's roll moment d_z F_y - d_y F_z gave during the transient stays, barely damped:
    about 6e-6 rad/s)."""
    params, trajectory = trim_flights["decoupled"]
    delta = final_gimbal(params, trajectory)
    lever = float(params.control.lever(params.vehicle))
    assert delta[0] == pytest.approx(-math.radians(0.25), rel=1e-6)
    assert delta[1] == pytest.approx(math.atan(0.005 / lever), rel=1e-6)

    params, trajectory = trim_flights["general"]
    delta = final_gimbal(params, trajectory)
    d = np.array([-0.004, 0.003])
    m = math.sin(math.radians(0.2)) * np.array(
        [math.cos(math.radians(130.0)), math.sin(math.radians(130.0))]
    )
    expected = np.arcsin(d / math.hypot(lever, *d) - m)
    np.testing.assert_allclose(delta, expected, rtol=1e-6)
    omega = np.asarray(trajectory.state.omega[-1])
    assert np.max(np.abs(omega[1:])) < 1e-7 and 0.0 < abs(omega[0]) < 1e-4


@pytest.mark.slow
def test_the_printed_trim_is_the_settled_gimbal_and_a_trim_past_the_limit_is_warned_of(
    trim_flights, capsys
):
    """`static_trim` (what `params` prints) equals the flights' settled gimbal to 1e-6;
    a trim beyond the angle limit is warned of, per axis with square limits and by the
    cone angle with conical ones (0.212 degrees per axis: a 0.3 degree cone angle)."""
    for params, trajectory in trim_flights.values():
        np.testing.assert_allclose(static_trim(params), final_gimbal(params, trajectory), rtol=1e-6)
    paper = rj.presets.paper()
    control = GimbalControl(max_angle_deg=0.25)
    sine = math.sin(math.radians(0.3)) / math.sqrt(2.0)
    lever = float(control.lever(paper.vehicle))
    d = sine * lever / math.sqrt(1.0 - 2.0 * sine**2)  # sin delta_i = sine
    params = with_vehicle(dataclasses.replace(paper, control=control), cg_offset_y=d, cg_offset_z=d)
    np.testing.assert_allclose(np.sin(static_trim(params)), [sine, sine], rtol=1e-12)
    assert trim_warnings(params) == []  # each axis 0.212 degrees, within 0.25
    conical = dataclasses.replace(
        params, control=dataclasses.replace(control, limit_shape="conical")
    )
    (line,) = trim_warnings(conical)
    assert "trim of 0.3 deg, beyond control.max_angle_deg = 0.25" in line
    assert (
        main(
            [
                "params",
                "--preset",
                "paper",
                "--set",
                "vehicle.cg_offset_y=0.005",
                "--set",
                "vehicle.thrust_misalignment_deg=4",
                "--config",
                "examples/gimbal.toml",
            ]
        )
        == 0
    )
    captured = capsys.readouterr()
    assert "control_static_trim_1_deg = " in captured.out
    assert "need a gimbal trim of" not in captured.err  # 4 - 0.06 degrees within 5


@pytest.mark.slow
def test_the_trim_derivatives_match_the_closed_form_and_differences(trim_flights):
    """Forward mode through the 5 s flight: d delta_1 / d epsilon = -1 (per radian) and
    d delta_2 / d d_z = l_g / (l_g^2 + d_z^2) at the decoupled case, against the closed
    form (1e-5) and central differences of the flight (1e-6)."""
    params, _ = trim_flights["decoupled"]
    lever = float(params.control.lever(params.vehicle))

    def gimbal_at(epsilon_deg, d_z):
        case = with_vehicle(params, thrust_misalignment_deg=epsilon_deg, cg_offset_z=d_z)
        trajectory = rj.simulate(case, TRIM_GRID)
        return jnp.asarray(trajectory.state.gimbal[-1])

    point = (jnp.asarray(0.25), jnp.asarray(0.005))
    _, d_epsilon = jax.jvp(gimbal_at, point, (jnp.asarray(1.0), jnp.asarray(0.0)))
    _, d_offset = jax.jvp(gimbal_at, point, (jnp.asarray(0.0), jnp.asarray(1.0)))
    per_degree = math.radians(1.0)
    assert float(d_epsilon[0]) == pytest.approx(-per_degree, rel=1e-5)
    assert float(d_offset[1]) == pytest.approx(lever / (lever**2 + 0.005**2), rel=1e-5)
    assert abs(float(d_epsilon[1])) < 1e-7 and abs(float(d_offset[0])) < 1e-7
    h_epsilon, h_offset = 1e-3, 1e-5
    fd_epsilon = (gimbal_at(0.25 + h_epsilon, 0.005) - gimbal_at(0.25 - h_epsilon, 0.005)) / (
        2 * h_epsilon
    )
    fd_offset = (gimbal_at(0.25, 0.005 + h_offset) - gimbal_at(0.25, 0.005 - h_offset)) / (
        2 * h_offset
    )
    assert float(d_epsilon[0]) == pytest.approx(float(fd_epsilon[0]), rel=1e-6)
    assert float(d_offset[1]) == pytest.approx(float(fd_offset[1]), rel=1e-6)


def test_zero_sources_fly_as_unset_ones_and_unset_ones_stay_out_of_listings(capsys):
    """Setting the sources to 0 turns their code on with no effect: the flight equals
    the one without them to rounding. Unset, they are not listed by `params` and not
    written by `config --dump`; set, they are, and the dump loads back."""
    paper = rj.presets.paper()
    grid = rj.TimeGrid(dt=1e-2, t_final=2.0, save_every=50)
    zero = with_vehicle(
        paper,
        thrust_misalignment_deg=0.0,
        thrust_misalignment_azimuth_deg=70.0,
        cg_offset_y=0.0,
        cg_offset_z=0.0,
    )
    a = rj.simulate(paper, grid, side_force=(200.0, 100.0)).state.as_array()
    b = rj.simulate(zero, grid, side_force=(200.0, 100.0)).state.as_array()
    np.testing.assert_allclose(b, a, rtol=1e-13, atol=1e-13)

    assert "vehicle.thrust_misalignment_deg" not in rj.field_names(paper)
    assert "thrust_misalignment" not in config.dump(paper)
    set_one = with_value(paper, "vehicle.thrust_misalignment_deg", 0.25)
    assert "vehicle.thrust_misalignment_deg" in rj.field_names(set_one)
    assert "vehicle.cg_offset_y" not in rj.field_names(set_one)
    text = config.dump(set_one)
    assert "thrust_misalignment_deg = 0.25" in text
    again = config.from_table(__import__("tomllib").loads(text))
    assert float(again.vehicle.thrust_misalignment_deg) == 0.25
    assert again.vehicle.cg_offset_y is None

    assert main(["params", "--set", "vehicle.cg_offset_z=0.005"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert "vehicle.cg_offset_z = 0.005" in lines
    assert not any(line.startswith("vehicle.cg_offset_y") for line in lines)


@pytest.mark.parametrize(
    "fields, message",
    [
        (dict(thrust_misalignment_deg=-0.1), "vehicle.thrust_misalignment_deg = -0.1"),
        (dict(thrust_misalignment_deg=5.5), "<= 5.0"),
        (dict(thrust_misalignment_azimuth_deg=math.inf), "thrust_misalignment_azimuth_deg"),
        (dict(cg_offset_y=0.2), "vehicle.cg_offset_y = 0.2"),
        (dict(cg_offset_z=-0.25), "vehicle.cg_offset_z = -0.25"),
        (dict(cg_offset_y=0.15, cg_offset_z=-0.15), "outside the body"),
    ],
)
def test_bad_static_sources_are_refused_with_one_line(fields, message):
    with pytest.raises(ParameterError, match="^[^\n]*$") as caught:
        with_vehicle(rj.presets.paper(), **fields)
    assert message in str(caught.value)


def test_the_sources_are_read_from_the_file_set_and_dispersed(tmp_path):
    """`[vehicle]` keys, `--set`, and a `[dispersion]` of a source: dispersing an unset
    source is refused; a dispersed azimuth draws per realization, and a draw that puts
    the centre of mass outside the body names its realization."""
    path = tmp_path / "static.toml"
    path.write_text('[vehicle]\nthrust_misalignment_deg = 0.25\ncg_offset_y = "5 mm"\n')
    with pytest.raises(ParameterError, match="cg_offset_y.*must be a number"):
        rj.load_params(path)
    path.write_text(
        "[vehicle]\nthrust_misalignment_deg = 0.25\nthrust_misalignment_azimuth_deg = 0.0\n"
        '[dispersion]\n"vehicle.thrust_misalignment_azimuth_deg" = '
        '{ distribution = "uniform", low = 0.0, high = 360.0 }\n'
    )
    params = rj.load_params(path)
    dispersion = config.load_dispersion(path)
    draws = dispersion.sample(params, 3, 200)
    assert 0.0 <= draws.min() and draws.max() <= 360.0 and np.ptp(draws) > 300.0
    with pytest.raises(ParameterError, match="unset"):
        config.dispersion_from_table(
            {"dispersion": {"vehicle.cg_offset_y": {"distribution": "normal", "std": 0.001}}},
            params,
        )
    offset = with_value(params, "vehicle.cg_offset_y", 0.0)
    wide = rj.Dispersion(("vehicle.cg_offset_y",), (rj.Normal(std=0.1),))
    with pytest.raises(ParameterError, match=r"realization \d+ draws vehicle.cg_offset_y"):
        wide.check(offset, wide.sample(offset, 3, 100))


def test_a_traced_body_radius_passes_the_offset_checks_unchecked():
    """Range checks skip traced values: the gradient of the drag area with respect to
    the body radius goes through the offset's bounds (2 pi R)."""
    params = with_vehicle(rj.presets.paper(), cg_offset_y=0.004)

    def area(radius):
        return with_value(params, "vehicle.body_radius", radius).vehicle.drag_area

    assert float(jax.grad(area)(0.2)) == pytest.approx(2 * math.pi * 0.2)
