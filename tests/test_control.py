"""Thrust vector control (`model._control`, `analysis._control`, `[control]`): the linear
pitch plane's closed forms, the 6-DOF flight's steady state against them, a locked
gimbal against the fixed nozzle, gradients against central differences, the parameter
table and the command line."""

from __future__ import annotations

import dataclasses
import json
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import rocket_jax as rj
from rocket_jax.analysis._control import PitchPlane, flight_gimbal_peaks
from rocket_jax.cli import main
from rocket_jax.ensemble._peaks import peak_observers
from rocket_jax.io import _config as config
from rocket_jax.model import _kernels as kernels
from rocket_jax.model._attitude import rotation_matrix
from rocket_jax.model._control import PEAKS, GimbalControl, design_gains, launch_direction
from rocket_jax.model._gasdynamics import thrust
from rocket_jax.model._params import ParameterError
from rocket_jax.model._separation import engine_state
from rocket_jax.model._state import output_columns, output_variables

# the worked example: T = 5000 N, l_g = 2 m, I = 400 kg m^2
MU_C, OMEGA_N, ZETA = 5000.0 * 2.0 / 400.0, 6.0, 0.7

ENSEMBLE_GRID = rj.TimeGrid(dt=1e-3, t_final=2.0, save_every=10)
KEEP_ALL = tuple(range(100))
"""The gimbal ensembles below (the example's, its tight limit, the checkpoint resume, the
command line, the white-noise variance) share one compiled block program: the same
parameter structure (the paper with a `GimbalControl`), 201 saved times (only shapes are
static: the white-noise run saves every 25th step of 5 s), one time slice and the first
100 realizations kept."""
STEADY_GRID = rj.TimeGrid(dt=1e-3, t_final=5.0, save_every=25)
"""5 s, 201 saved times: the steady flights and the white-noise run's deterministic flight
(one `simulate` program)."""


def test_design_gains_and_the_pitch_plane_of_the_worked_example():
    kp, kd = design_gains(MU_C, OMEGA_N, ZETA)
    assert (kp, kd) == pytest.approx((1.44, 0.336), rel=1e-14)
    plane = PitchPlane(MU_C, 0.0, kp, kd)
    assert plane.natural_frequency == pytest.approx(OMEGA_N, rel=1e-14)
    assert plane.damping_ratio == pytest.approx(ZETA, rel=1e-14)
    # s^2 + mu_c K_d s + mu_c K_p: poles -zeta omega_n +- j omega_n sqrt(1 - zeta^2)
    expected = -ZETA * OMEGA_N + 1j * OMEGA_N * math.sqrt(1 - ZETA**2)
    assert np.sort_complex(plane.poles())[-1] == pytest.approx(expected, rel=1e-12)
    # a constant moment M_d = F l_g (F = 100 N at the pivot)
    theta = 100.0 * 2.0 / (400.0 * OMEGA_N**2)
    assert math.degrees(theta) == pytest.approx(0.796, abs=5e-4)
    assert math.degrees(-kp * theta) == pytest.approx(-1.146, abs=5e-4)
    assert -kp * theta == pytest.approx(-100.0 / 5000.0, rel=1e-12)  # -F/T for any gains


def test_phase_margins_and_the_lag_stability_boundary():
    kp, kd = design_gains(MU_C, OMEGA_N, ZETA)
    assert PitchPlane(MU_C, 0.0, kp, kd, 0.0).phase_margin_deg() == pytest.approx(65.16, abs=5e-3)
    assert PitchPlane(MU_C, 0.0, kp, kd, 0.05).phase_margin_deg() == pytest.approx(40.25, abs=5e-3)
    boundary = 2.0 * ZETA / OMEGA_N
    assert boundary == pytest.approx(0.2333, abs=5e-5)
    assert PitchPlane(MU_C, 0.0, kp, kd, 0.99 * boundary).stable
    assert not PitchPlane(MU_C, 0.0, kp, kd, 1.01 * boundary).stable
    on_boundary = PitchPlane(MU_C, 0.0, kp, kd, boundary).poles()
    oscillating = on_boundary[np.argmax(on_boundary.imag)]
    assert abs(oscillating.real) < 1e-9 and oscillating.imag == pytest.approx(OMEGA_N, rel=1e-9)


def test_the_broken_bounds_are_the_unstable_loops():
    """Routh-Hurwitz against the poles (`np.roots`): over 2000 random loops (K_p, K_d,
    tau, mu_alpha, stable and unstable airframes), no bound is broken exactly when every
    pole lies in the left half plane; each sentence names the bound and its value."""
    rng = np.random.default_rng(0)
    for _ in range(2000):
        plane = PitchPlane(
            MU_C,
            rng.uniform(-2.0, 2.0),
            rng.uniform(-0.05, 0.3),
            rng.uniform(-0.02, 0.1),
            rng.choice([0.0, rng.uniform(0.0, 0.5)]),
        )
        assert (not plane.broken_bounds()) == plane.stable
    kp, kd = design_gains(MU_C, OMEGA_N, ZETA)
    (lag,) = PitchPlane(MU_C, 0.0, kp, kd, 0.3).broken_bounds()
    assert lag == "the actuator lag tau = 0.3 s must be below 2 zeta / omega_n = 0.2333 s"
    (gain,) = PitchPlane(MU_C, 0.3807, 0.5 * 0.3807 / MU_C, kd).broken_bounds()
    assert (
        gain
        == f"K_p = {0.5 * 0.3807 / MU_C:.4g} must be above mu_alpha / mu_c = {0.3807 / MU_C:.4g}"
    )


def test_an_unstable_loop_is_warned_of_where_the_parameters_are_read(capsys):
    """Any command reading a `[control]` whose linear loop is unstable at lift-off says
    so on stderr, naming the bound (here the lag's: 0.5 s against 2 zeta / omega_n =
    0.2333 s for `examples/gimbal.toml`'s omega_n = 6 rad/s and zeta = 0.7); a stable
    one says nothing."""
    args = ["config", "--dump", "--config", "examples/gimbal.toml"]
    assert main(args) == 0
    assert "warning" not in capsys.readouterr().err
    assert main([*args, "--set", "control.actuator_time_constant=0.5"]) == 0
    assert capsys.readouterr().err.splitlines() == [
        "rocket-jax: warning: the attitude loop is unstable at lift-off (linear pitch plane): "
        "the actuator lag tau = 0.5 s must be below 2 zeta / omega_n = 0.2333 s"
    ]


def test_an_unstable_airframe_needs_kp_above_mu_alpha_over_mu_c():
    mu_alpha = 0.3807  # ARES-I at Mach 1.4 (Du 2010), s^-2
    open_loop = PitchPlane(MU_C, mu_alpha, 0.0, 0.0).poles()
    assert max(open_loop.real) == pytest.approx(math.sqrt(mu_alpha), rel=1e-12)
    threshold = mu_alpha / MU_C
    assert PitchPlane(MU_C, mu_alpha, 1.01 * threshold, 0.1).stable
    assert not PitchPlane(MU_C, mu_alpha, 0.99 * threshold, 0.1).stable
    kp, kd = design_gains(MU_C, OMEGA_N, ZETA, aero_stiffness=mu_alpha)
    assert PitchPlane(MU_C, mu_alpha, kp, kd).natural_frequency == pytest.approx(OMEGA_N, 1e-12)


def test_small_angle_kernels_and_the_launch_direction():
    x = np.linspace(-kernels.ARCSIN_SMALL_BOUND, kernels.ARCSIN_SMALL_BOUND, 20001)
    expected = np.arcsin(x)
    ulp = np.spacing(np.maximum(np.abs(expected), np.finfo(float).tiny))
    assert np.max(np.abs(np.asarray(kernels.arcsin_small(x)) - expected) / ulp) <= 1.0
    assert float(jax.grad(kernels.arcsin_small)(0.0)) == 1.0
    angles = np.linspace(-math.pi / 4, math.pi / 4, 20001)
    same = np.asarray(kernels.sin_small(angles)) == np.asarray(kernels.sincos(angles)[0])
    assert same.all()  # sincos's own polynomial: bit for bit
    paper = rj.presets.paper()
    launch = dataclasses.replace(paper.launch, elevation_deg=12.0, azimuth_deg=33.0)
    np.testing.assert_allclose(
        launch_direction(launch), rotation_matrix(launch.initial_euler())[0], rtol=0, atol=1e-15
    )


def controlled(tau=0.05, kp=0.95, kd=0.22, **fields):
    paper = rj.presets.paper()
    control = GimbalControl(
        proportional_gain=kp, derivative_gain=kd, actuator_time_constant=tau, **fields
    )
    return dataclasses.replace(paper, control=control)


@pytest.fixture(scope="module")
def steady_flights():
    """5 s with a constant side force (100, -200) N at the nozzle exit (the pivot), an
    actuator of 50 ms and an ideal one."""
    flights = {}
    for tau in (0.05, 0.0):
        params = controlled(tau)
        flights[tau] = params, rj.simulate(params, STEADY_GRID, side_force=(100.0, -200.0))
    return flights


@pytest.mark.slow
@pytest.mark.parametrize("tau", [0.05, 0.0])
def test_a_side_force_at_the_pivot_is_cancelled_by_the_gimbal(steady_flights, tau):
    """Steady state: T sin delta = -F for any gains, and the attitude error that commands
    it, e = F / (T K_p) (theta_ss = M_d / (I omega_n^2)); T(t) from the altitude."""
    params, trajectory = steady_flights[tau]
    columns = np.asarray(output_columns(trajectory.state, params))
    names = output_variables(params)
    delta = columns[:, [names.index("gimbal_1_rad"), names.index("gimbal_2_rad")]]
    t = np.asarray(trajectory.t)
    nozzle_exit = engine_state(params)
    force = np.asarray(
        jax.vmap(lambda x: thrust(nozzle_exit, params.atmosphere.pressure(x)))(
            trajectory.state.position[:, 0]
        )
    )
    late = t >= 3.0
    side = np.array([100.0, -200.0])
    expected = -side[None, :] / force[late, None]
    np.testing.assert_allclose(np.sin(delta[late]), expected, rtol=2e-4)
    axes = np.asarray(jax.vmap(rotation_matrix)(trajectory.state.euler))[late]
    error = np.stack([-axes[:, 2, 0], axes[:, 1, 0]], axis=1)  # e = i x r, r vertical
    kp = float(params.control.proportional_gain)
    np.testing.assert_allclose(error[:, 1], side[0] / (force[late] * kp), rtol=5e-3)
    np.testing.assert_allclose(error[:, 0], -side[1] / (force[late] * kp), rtol=5e-3)
    assert np.max(np.abs(np.asarray(trajectory.state.position[:, 1:]))) < 5.0


@pytest.mark.slow
def test_a_locked_gimbal_flies_the_fixed_nozzle():
    """K_p = K_d = 0: delta stays 0, and the flight equals the paper model's up to
    rounding (the controlled program evaluates R once, its operations in another order).
    5 s (`STEADY_GRID`: the controlled flight is the steady flights' program)."""
    grid = STEADY_GRID
    fixed = rj.simulate(rj.presets.paper(), grid, side_force=(50.0, 20.0))
    locked = rj.simulate(controlled(kp=0.0, kd=0.0), grid, side_force=(50.0, 20.0))
    assert np.all(np.asarray(locked.state.gimbal) == 0.0)
    for name in ("position", "velocity", "euler", "omega"):
        np.testing.assert_allclose(
            getattr(locked.state, name), getattr(fixed.state, name), rtol=1e-12, atol=1e-15
        )


@pytest.mark.slow
def test_limits_hold_and_the_rate_limit_acts():
    """A 20 kN side force wants more than 5 degrees: the angle stops at the limit, the
    rate at 30 deg/s, and the summary counts the time at the limit."""
    params = controlled(0.05, kp=3.0, kd=0.5)
    grid = rj.TimeGrid(dt=1e-3, t_final=1.0, save_every=5)
    observers = peak_observers(params, grid.dt)
    trajectory, accumulators = rj.simulate_observed(params, grid, (20_000.0, 0.0), observers)
    columns = np.asarray(output_columns(trajectory.state, params))
    names = output_variables(params)
    data = {name: columns[:, names.index(name)] for name in names[12:]}
    peaks = flight_gimbal_peaks(observers, accumulators)
    same = rj.simulate(params, grid, side_force=(20_000.0, 0.0))  # observing changes nothing
    assert np.asarray(same.state.gimbal).tobytes() == np.asarray(trajectory.state.gimbal).tobytes()
    assert peaks["gimbal_angle_max_deg"] <= 5.0 * (1 + 1e-12)
    assert peaks["gimbal_angle_max_deg"] == pytest.approx(5.0, rel=1e-6)
    assert peaks["gimbal_rate_max_deg_s"] == pytest.approx(30.0, rel=1e-9)
    t = np.asarray(trajectory.t)
    rate = np.degrees(data["gimbal_1_rate_rad_s"])
    rising = (t > 0.01) & (t < 0.09)  # limited until (5 deg - delta) / tau < 30 deg/s
    np.testing.assert_allclose(np.abs(rate[rising]), 30.0, rtol=1e-9)
    # rate-limited to about 0.12 s, then within 0.1 % of 5 degrees after a few tau
    assert 0.5 < peaks["gimbal_time_at_limit_s"] <= 1.0


@pytest.mark.parametrize("limits", ["hard", "smooth"])
def test_conical_limits_have_finite_gradients_that_match_differences(limits):
    """d(command)/d(error) and d(rate)/d(command) with conical limits, against central
    differences (step 1e-7, agreement 1e-6): inside the cone, outside it and at zero
    demand (where the length's gradient needs the double-where)."""
    control = GimbalControl(
        proportional_gain=2.0, derivative_gain=0.0, limits=limits, limit_shape="conical"
    )
    omega = jnp.zeros(3)
    rate = jax.jit(lambda command: control.rate(jnp.zeros(2), command))
    command = jax.jit(lambda error: control.command(error, omega))
    for f, points in (
        (command, [(0.0, 0.0), (0.01, -0.02), (0.05, 0.04)]),  # sin 5 deg / 2 = 0.0436
        (rate, [(0.0, 0.0), (0.001, 0.0005), (0.02, -0.03)]),  # 30 deg/s x 0.05 s = 0.026
    ):
        for point in points:
            x = jnp.asarray(point)
            jacobian = np.asarray(jax.jacfwd(f)(x))
            assert np.all(np.isfinite(jacobian))
            np.testing.assert_allclose(
                np.asarray(jax.jacrev(f)(x)), jacobian, rtol=1e-12, atol=1e-15
            )
            step = 1e-7
            columns = [(f(x + step * e) - f(x - step * e)) / (2 * step) for e in jnp.eye(2)]
            np.testing.assert_allclose(jacobian, np.stack(columns, axis=1), rtol=1e-6, atol=1e-6)


@pytest.mark.slow
def test_a_conical_limit_bounds_the_resultants_along_the_demand():
    """A 20 kN side force on both axes wants more than 5 degrees on each. Square limits
    (each axis): both angles reach 5 degrees, a cone angle of 7.08 (asin of sqrt 2
    sin 5 degrees), and the resultant rate reaches sqrt 2 x 30 deg/s. Conical limits:
    the cone angle stops at 5 degrees and never exceeds it, the angles stay equal (the
    demand's direction; to 1e-6, the axes' coupling apart) at 3.53 degrees each, the
    resultant rate stops at 30 deg/s, and the time at the limit
    counts the resultants. Every step saved; NumPy on the saved columns."""
    grid = rj.TimeGrid(dt=1e-3, t_final=1.0, save_every=1)
    seen = {}
    for shape in ("square", "conical"):
        params = controlled(0.05, kp=3.0, kd=0.5, limit_shape=shape)
        observers = peak_observers(params, grid.dt)
        trajectory, accumulators = rj.simulate_observed(
            params, grid, (20_000.0, 20_000.0), observers
        )
        columns = np.asarray(output_columns(trajectory.state, params))
        first = output_variables(params).index("gimbal_1_rad")
        angles, rates = columns[:, first : first + 2], columns[:, first + 2 : first + 4]
        cone = np.degrees(np.arcsin(np.sqrt((np.sin(angles) ** 2).sum(axis=1))))
        rate = np.degrees(np.hypot(rates[:, 0], rates[:, 1]))
        seen[shape] = angles, cone, rate, flight_gimbal_peaks(observers, accumulators)
    angles, cone, rate, _ = seen["square"]
    np.testing.assert_allclose(np.degrees(np.abs(angles[-1])), 5.0, rtol=1e-3)
    diagonal = np.degrees(np.arcsin(np.sqrt(2) * np.sin(np.radians(5.0))))
    np.testing.assert_allclose(cone.max(), diagonal, rtol=1e-3)
    np.testing.assert_allclose(rate.max(), np.sqrt(2) * 30.0, rtol=1e-9)
    angles, cone, rate, peaks = seen["conical"]
    assert cone.max() <= 5.0 * (1 + 1e-12) and cone[-1] == pytest.approx(5.0, rel=1e-3)
    np.testing.assert_allclose(angles[:, 0], angles[:, 1], rtol=1e-6, atol=1e-12)  # diagonal
    each = np.degrees(np.arcsin(np.sin(np.radians(5.0)) / np.sqrt(2)))  # 3.53 degrees
    np.testing.assert_allclose(np.degrees(np.abs(angles[-1])), each, rtol=1e-3)
    assert rate.max() <= 30.0 * (1 + 1e-12) and rate.max() == pytest.approx(30.0, rel=1e-9)
    assert peaks["gimbal_cone_angle_max_deg"] == pytest.approx(cone.max(), rel=1e-12)
    assert peaks["gimbal_rate_resultant_max_deg_s"] == pytest.approx(rate.max(), rel=1e-12)
    assert 0.5 < peaks["gimbal_time_at_limit_s"] <= 1.0


@pytest.mark.slow
@pytest.mark.parametrize("limits", ["hard", "smooth"])
def test_gradients_through_the_control_match_central_differences(limits):
    """d(lateral position at 2 s)/d(K_p, K_d, tau) under a side force, from the pad. One
    compiled program (`jax.jit` of `jax.value_and_grad`) gives the gradient at the
    nominal gains and the values at the perturbed ones for the central differences."""
    grid = rj.TimeGrid(dt=2e-3, t_final=2.0, save_every=1000)

    def lateral(gains):
        params = controlled(gains[2], gains[0], gains[1], limits=limits)
        final = rj.simulate(params, grid, side_force=(300.0, 100.0)).state.position[-1]
        return final[1] + 0.5 * final[2]

    value_and_grad = jax.jit(jax.value_and_grad(lateral))
    gains = jnp.array([0.9, 0.25, 0.05])
    gradient = np.asarray(value_and_grad(gains)[1])
    for k in range(3):
        h = 1e-5 * float(gains[k])
        step = jnp.zeros(3).at[k].set(h)
        up, down = (float(value_and_grad(gains + s * step)[0]) for s in (1.0, -1.0))
        central = (up - down) / (2 * h)
        assert gradient[k] == pytest.approx(central, rel=1e-5, abs=1e-9)
    assert np.all(np.isfinite(gradient)) and np.all(gradient != 0.0)


def test_the_control_table_designs_gains_and_round_trips(tmp_path):
    params = rj.load_params("examples/gimbal.toml")
    control = params.control
    nozzle_exit = engine_state(params)
    mu_c = float(thrust(nozzle_exit, params.atmosphere.pressure(0.0))) * 5.0 / 10_000.0
    assert float(control.proportional_gain) == pytest.approx(36.0 / mu_c, rel=1e-12)
    assert float(control.derivative_gain) == pytest.approx(2 * 0.7 * 6.0 / mu_c, rel=1e-12)
    dumped = tmp_path / "dumped.toml"
    dumped.write_text(config.dump(params))
    assert "limit_shape" not in dumped.read_text()  # a default option: written as before
    again = rj.load_params(dumped).control
    for field in dataclasses.fields(control):
        assert np.array_equal(getattr(again, field.name), getattr(control, field.name))
    conical = dataclasses.replace(
        params, control=dataclasses.replace(control, limit_shape="conical")
    )
    dumped.write_text(config.dump(conical))
    assert 'limit_shape = "conical"' in dumped.read_text()
    assert rj.load_params(dumped).control.limit_shape == "conical"


def test_the_control_table_refuses_bad_input(tmp_path):
    cases = {
        "natural_frequency = 6.0\nproportional_gain = 1.0\ndamping_ratio = 0.7": "together",
        "natural_frequency = 6.0": "together",
        "natural_frequency = -6.0\ndamping_ratio = 0.7": "must be > 0",
        'natural_frequency = "6"\ndamping_ratio = 0.7': "natural_frequency = '6' has the wrong",
        "max_angle_deg = 31.0": "max_angle_deg",
        "gain = 1.0": "unknown key control.gain",
        'limits = "soft"': "limits",
        'limit_shape = "round"': "limit_shape = 'round' is not allowed: choose one of square",
        "pivot_from_apex = 20.0": "20.0 m is not on the vehicle behind its centre of mass",
        "pivot_from_apex = 5.0": "5.0 m is not on the vehicle",  # at the centre of mass
        "pivot_from_apex = 3.0": r"must be > vehicle.cg_from_apex and <= vehicle.length \(here",
        "proportional_gain = -1.0": "proportional_gain",
    }
    for body, message in cases.items():
        path = tmp_path / "bad.toml"
        path.write_text(f'preset = "paper"\n[control]\n{body}\n')
        with pytest.raises(ParameterError, match=message):
            rj.load_params(path)
    path.write_text('preset = "paper"\n[control]\npivot_from_apex = 10.0\n')  # the exit
    assert float(rj.load_params(path).control.pivot_from_apex) == 10.0


@pytest.mark.slow
def test_an_ensemble_with_a_dispersed_gain_carries_the_gimbal_columns(tmp_path):
    """With aero and control on: 18 variables, the gimbal angle's ensemble mean at a slice
    equal to the mean of the slices themselves; K_p dispersed per realization."""
    finned = rj.load_params("examples/finned.toml")
    params = dataclasses.replace(
        finned, control=GimbalControl(proportional_gain=0.9, derivative_gain=0.2)
    )
    dispersion = rj.Dispersion(("control.proportional_gain",), (rj.Uniform(low=0.6, high=1.2),))
    grid = rj.TimeGrid(dt=2e-3, t_final=2.0, save_every=10)
    output = rj.EnsembleOutput(slice_times=(1.0,), keep=(0,))
    result = rj.run_ensemble(params, 100, 4, grid=grid, output=output, dispersion=dispersion)
    assert len(result.variables) == 18
    assert result.variables[-4:] == (
        "gimbal_1_rad",
        "gimbal_2_rad",
        "gimbal_1_rate_rad_s",
        "gimbal_2_rate_rad_s",
    )
    k = result.variable("gimbal_1_rad")
    samples = result.slices.states[0, :, k]
    assert np.std(samples) > 0.0
    index = int(round(1.0 / (grid.dt * grid.save_every)))
    np.testing.assert_allclose(result.mean[index, k], samples.mean(), rtol=1e-12, atol=1e-15)
    assert result.dispersed == ("control.proportional_gain",)
    assert np.ptp(result.draws[:, 0]) > 0.3


@pytest.mark.slow
def test_command_line_with_control(capsys, tmp_path):
    from rocket_jax.cli import main

    assert (
        main(["params", "--config", "examples/gimbal.toml", "--set", "control.max_angle_deg=7"])
        == 0
    )
    out = capsys.readouterr().out
    pairs = [line.split(" = ", 1) for line in out.splitlines() if not line.startswith("(")]
    lines = dict(pair for pair in pairs if len(pair) == 2)
    assert lines["control.max_angle_deg"] == "7"
    assert float(lines["control_liftoff_natural_frequency_rad_s"]) == pytest.approx(6.0, rel=1e-5)
    assert float(lines["control_liftoff_damping_ratio"]) == pytest.approx(0.7, rel=1e-5)
    assert lines["control_liftoff_stable"] == "true"
    assert float(lines["control_side_load_end_time_s"]) > 5.0
    assert "warning" not in capsys.readouterr().err
    # a lag past 2 zeta / omega_n = K_d / K_p (no aerodynamics): unstable at all three
    # instants (lift-off, the side loads' end, burn-out)
    lagged = [
        "params",
        "--config",
        "examples/gimbal.toml",
        "--set",
        "control.actuator_time_constant=0.3",
    ]
    assert main(lagged) == 0
    warnings = capsys.readouterr().err.splitlines()
    assert len(warnings) == 3 and all("tau = 0.3 s must be below" in w for w in warnings)
    assert "unstable at lift-off" in warnings[0] and "where the side loads end (t = " in warnings[1]
    assert "at burn-out (t = 24.99 s)" in warnings[2]
    folder = tmp_path / "sim"
    # 1 s, every 5th step saved: the program of test_limits_hold_and_the_rate_limit_acts
    flight = ["--config", "examples/gimbal.toml", "--t-final", "1", "--save-every", "5"]
    argv = ["simulate", *flight, "--out", str(folder)]
    assert main([*argv, "--side-force", "100", "0", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert main([*argv, "--side-force", "100", "0"]) == 0  # the lines a person reads
    gimbal = capsys.readouterr().out.splitlines()[-1]
    assert gimbal.startswith(f"gimbal: peak angle {summary['gimbal_angle_max_deg']:.4g} deg")
    header = (folder / "trajectory.csv").read_text().splitlines()[0].split(",")
    assert header[-4:] == [
        "gimbal_1_rad",
        "gimbal_2_rad",
        "gimbal_1_rate_rad_s",
        "gimbal_2_rate_rad_s",
    ]
    assert 0.0 < summary["gimbal_angle_max_deg"] < 5.0
    assert summary["gimbal_time_at_limit_s"] == 0.0


@pytest.fixture(scope="module")
def gimbal_ensemble():
    """The gimbal example under per-step side loads, 100 realizations, 2 s, all kept;
    and the same with a 0.01 degree limit (every realization saturates)."""
    params = rj.load_params("examples/gimbal.toml")
    grid = ENSEMBLE_GRID
    output = rj.EnsembleOutput(slice_times=(1.0,), keep=KEEP_ALL)
    tight = dataclasses.replace(
        params, control=dataclasses.replace(params.control, max_angle_deg=jnp.asarray(0.01))
    )
    return {
        name: (p, rj.run_ensemble(p, 100, 2, grid=grid, output=output))
        for name, p in (("nominal", params), ("tight", tight))
    }


@pytest.mark.slow
def test_per_realization_peaks_are_seen_at_every_step(gimbal_ensemble):
    """The peaks come from every RK4 step, not from the saved states: the same 10
    realizations flown with every step saved give the same peaks, to the bit, and there
    they are the largest |angle| and |rate| of the saved columns (computed here from the
    kept states; the rate in another program, to 1e-12), and the largest cone angle
    asin sqrt(sin^2 delta_1 + sin^2 delta_2) and resultant rate of those columns (NumPy,
    to 1e-12); with every 10th step saved they are at least the saved maxima. The lag
    never takes the gimbal past the largest command, and the rate limit only cuts the
    rate asked for."""
    params, result = gimbal_ensemble["nominal"]
    assert result.peak_names == (
        "gimbal_angle_peak_rad",
        "gimbal_rate_peak_rad_s",
        "gimbal_time_at_limit_s",
        "gimbal_cone_angle_peak_rad",
        "gimbal_cone_angle_command_peak_rad",
        "gimbal_rate_resultant_peak_rad_s",
        "gimbal_rate_resultant_command_peak_rad_s",
    )
    np.testing.assert_array_equal(result.peak_indices, np.arange(100))
    gimbal = np.asarray(result.kept.state.gimbal)  # (100, saved, 2); tau > 0: the angles
    saved_maxima = np.abs(gimbal).max(axis=(1, 2))
    assert np.all(result.peaks.values[:, 0] >= saved_maxima)
    assert np.any(result.peaks.values[:, 0] > saved_maxima)  # seen between two saved states
    assert np.all(result.peaks.values[:, 2] == 0.0)
    every_step = rj.TimeGrid(dt=1e-3, t_final=2.0, save_every=1)
    output = rj.EnsembleOutput(slice_times=(1.0,), keep=tuple(range(10)))
    dense = rj.run_ensemble(params, 10, 2, grid=every_step, output=output)
    np.testing.assert_array_equal(dense.peaks.values, result.peaks.values[:10])
    columns = np.asarray(output_columns(dense.kept.state, params))
    first = output_variables(params).index("gimbal_1_rad")
    angles, rates = columns[:, :, first : first + 2], columns[:, :, first + 2 : first + 4]
    np.testing.assert_array_equal(dense.peaks.values[:, 0], np.abs(angles).max(axis=(1, 2)))
    np.testing.assert_allclose(dense.peaks.values[:, 1], np.abs(rates).max(axis=(1, 2)), rtol=1e-12)
    peak = dict(zip(dense.peak_names, dense.peaks.values.T, strict=True))
    cone = np.arcsin(np.sqrt((np.sin(angles) ** 2).sum(axis=2))).max(axis=1)
    np.testing.assert_allclose(peak["gimbal_cone_angle_peak_rad"], cone, rtol=1e-12)
    resultant_rate = np.hypot(rates[..., 0], rates[..., 1]).max(axis=1)
    np.testing.assert_allclose(peak["gimbal_rate_resultant_peak_rad_s"], resultant_rate, rtol=1e-12)
    assert np.all(cone > np.abs(angles).max(axis=(1, 2)))  # two axes: the cone is wider
    assert np.all(
        peak["gimbal_cone_angle_peak_rad"]
        <= peak["gimbal_cone_angle_command_peak_rad"] * (1 + 1e-12)
    )
    assert np.all(
        peak["gimbal_rate_resultant_peak_rad_s"]
        <= peak["gimbal_rate_resultant_command_peak_rad_s"] * (1 + 1e-12)
    )


@pytest.mark.slow
def test_static_sources_move_the_ensemble_mean_not_its_spread(gimbal_ensemble):
    """A 0.25 degree misalignment in y and a 5 mm centre-of-mass offset in z on the
    gimbal example's ensemble, on the same keys: every realization's gimbal at 2 s
    moves by the same trim (the loop is linear at these angles), -epsilon on axis 1 and
    atan(d_z / l_g) on axis 2 (`tests/test_static_sources.py` for the closed form; the
    drag takes D / T = 1.8e-3 off it at 2 s, `docs/control.md#static-sources`), so the
    mean moves by it and the spread stays."""
    params, reference = gimbal_ensemble["nominal"]
    vehicle = dataclasses.replace(params.vehicle, thrust_misalignment_deg=0.25, cg_offset_z=0.005)
    static = dataclasses.replace(params, vehicle=vehicle)
    output = rj.EnsembleOutput(slice_times=(1.0,), keep=KEEP_ALL)
    shifted = rj.run_ensemble(static, 100, 2, grid=ENSEMBLE_GRID, output=output)
    before = np.asarray(reference.kept.state.gimbal[:, -1])
    after = np.asarray(shifted.kept.state.gimbal[:, -1])
    lever = float(params.control.lever(params.vehicle))
    trim = np.array([-math.radians(0.25), math.atan(0.005 / lever)])
    change = after - before
    assert change.mean(axis=0)[0] == pytest.approx(trim[0], rel=1e-3)
    assert change.mean(axis=0)[1] == pytest.approx(trim[1], rel=4e-3)  # the drag: 1.8e-3
    assert np.all(change.std(axis=0) < 2e-3 * np.abs(trim))
    np.testing.assert_allclose(after.std(axis=0), before.std(axis=0), rtol=2e-3)
    assert np.all(before.std(axis=0) > 0.1 * np.abs(trim))  # a spread to keep


@pytest.mark.slow
def test_a_tight_limit_saturates_every_realization(gimbal_ensemble):
    from rocket_jax.io._ensemble_summary import control_summary

    params, result = gimbal_ensemble["tight"]
    assert np.all(result.peaks.values[:, 0] <= np.radians(0.01) * (1 + 1e-12))
    assert np.all(result.peaks.values[:, 2] > 0.0)
    summary = control_summary(params, result)["control"]
    assert summary["saturation_probability"] == 1.0
    assert summary["saturation_probability_95ci"] == pytest.approx([0.025 ** (1 / 100), 1.0])
    _, nominal = gimbal_ensemble["nominal"]
    loose = control_summary(gimbal_ensemble["nominal"][0], nominal)["control"]
    assert loose["saturation_probability"] == 0.0
    median = loose["peak_angle_percentiles_deg"]["50"]
    assert median["value"] == pytest.approx(np.degrees(np.median(nominal.peaks.values[:, 0])))
    assert median["lower"] <= median["value"] <= median["upper"]


@pytest.mark.slow
def test_ensemble_command_with_control_writes_the_peaks_and_the_figure(capsys, tmp_path):
    from rocket_jax.cli import main

    folder = tmp_path / "ens"
    # 2 s, slices at 1 s, 100 kept: the gimbal ensembles' program (`ENSEMBLE_GRID`)
    argv = ["ensemble", "--config", "examples/gimbal.toml", "--n", "100", "--t-final", "2"]
    assert main([*argv, "--keep", "100", "--no-progress", "--out", str(folder)]) == 0
    summary = json.loads((folder / "summary.json").read_text())["control"]
    peaks = np.load(folder / "peaks.npz", allow_pickle=False)
    assert list(peaks["names"]) == list(PEAKS)
    assert summary["realizations"] == peaks["values"].shape[0] == 100
    angle = np.degrees(peaks["values"][:, 0])
    assert summary["peak_angle_max_deg"] == pytest.approx(angle.max(), rel=1e-12)
    assert summary["saturation_probability"] == 0.0
    assert (folder / "gimbal.png").stat().st_size > 10_000


def test_every_output_variable_has_a_long_name_and_unit():
    from rocket_jax.ensemble._labelled import LONG_NAMES

    finned = rj.load_params("examples/finned.toml")
    both = dataclasses.replace(finned, control=GimbalControl())
    assert set(output_variables(both)) <= set(LONG_NAMES)
    assert len(output_variables(both)) == 18


@pytest.mark.slow
def test_peaks_survive_a_checkpoint_resume(tmp_path, gimbal_ensemble):
    """Chunk files carry the peaks: a run resumed from a complete checkpoint returns
    the same peaks as the run that wrote it (and the same as without a checkpoint). A
    checkpoint whose chunks hold the three sampled peaks of before (its manifest says
    `"peaks": "per_step"`, as those runs wrote) is refused, naming the peaks."""
    params, reference = gimbal_ensemble["nominal"]
    output = rj.EnsembleOutput(slice_times=(1.0,), keep=KEEP_ALL)  # the fixture's program
    execution = rj.Execution(chunk_size=100, checkpoint=tmp_path / "ck")
    run = dict(grid=ENSEMBLE_GRID, output=output, execution=execution)
    first = rj.run_ensemble(params, 200, 2, **run)
    again = rj.run_ensemble(params, 200, 2, **run)
    np.testing.assert_array_equal(first.peaks.values, again.peaks.values)
    np.testing.assert_array_equal(again.peak_indices, np.arange(200))
    np.testing.assert_array_equal(again.peaks.values[:100], reference.peaks.values)
    manifest = tmp_path / "ck" / "manifest.json"
    data = json.loads(manifest.read_text())
    data["fingerprint"]["peaks"] = "per_step"
    manifest.write_text(json.dumps(data))
    with pytest.raises(
        ParameterError,
        match=r'belongs to another run: peaks \(checkpoint "per_step", now \["gimbal_angle_peak',
    ):
        rj.run_ensemble(params, 200, 2, **run)


@pytest.mark.slow
def test_white_noise_side_loads_give_the_closed_form_attitude_variance():
    """Per-step side loads are white noise of intensity q = (l sigma)^2 dt per axis (a
    force of std sigma held over each step, at the lever l). The closed loop
    I theta'' + c theta' + k theta = M, with k = T l K_p and c = T l K_d + I' + jet
    damping (Eqs. 24-25), has var(theta) = q / (2 k c), which is q / (4 zeta omega_n^3 I^2)
    for c = 2 zeta omega_n I and k = I omega_n^2. Ideal actuator, no limits in reach,
    coefficients frozen at t = 5 s (they change by a few per cent per second; the loop
    forgets in 1 / (zeta omega_n) = 0.24 s). N = 600: the pooled variance of both axes
    (2 (N - 1) degrees of freedom) has a relative standard error of 1 / sqrt(N - 1) =
    4.1 %; the tolerance, 16 %, is 3.9 of them, and a 30 % error in the prediction would
    be caught with power above 0.99 (+30 %: the ratio falls below 1.16 with probability
    0.004; -30 %: it exceeds 0.84 with probability below 1e-6). The ensemble is the gimbal
    ensembles' program (`KEEP_ALL`, 201 saved times: every 25th step)."""
    from rocket_jax.model._closure import side_load_sigma
    from rocket_jax.model._dynamics import mass_properties
    from rocket_jax.model._pole_design import control_authority

    paper = rj.presets.paper()
    draft = dataclasses.replace(paper, control=GimbalControl(actuator_time_constant=0.0))
    kp, kd = design_gains(control_authority(draft, 0.0, 0.0), 6.0, 0.7)
    control = GimbalControl(
        proportional_gain=kp,
        derivative_gain=kd,
        actuator_time_constant=0.0,
        max_angle_deg=30.0,
        max_rate_deg_s=1000.0,
    )
    params = dataclasses.replace(paper, control=control)
    grid = STEADY_GRID
    t, dt = grid.t_final, grid.dt
    altitude = float(rj.simulate(params, grid).state.position[-1, 0])
    nozzle_exit = engine_state(params)
    mp = mass_properties(t, params, nozzle_exit)
    lever = float(params.vehicle.nozzle_lever_arm)
    exit_radius = float(params.nozzle.exit_radius)
    force = float(thrust(nozzle_exit, params.atmosphere.pressure(altitude)))
    sigma = float(side_load_sigma(params.atmosphere.pressure(altitude), params))
    jet = float(mp.mass_flow) * (lever**2 + 0.25 * exit_radius**2)
    stiffness = force * lever * kp
    damping = force * lever * kd + float(mp.pitch_inertia_rate) + jet
    predicted = (lever * sigma) ** 2 * dt / (2.0 * stiffness * damping)
    output = rj.EnsembleOutput(slice_times=(t,), keep=KEEP_ALL)
    result = rj.run_ensemble(params, 600, 1, grid=grid, output=output)
    axes = np.asarray(jax.vmap(rotation_matrix)(jnp.asarray(result.slices.states[0][:, 6:9])))
    errors = (-axes[:, 2, 0], axes[:, 1, 0])  # e_y, e_z of e = i x r
    pooled = 0.5 * sum(np.var(e, ddof=1) for e in errors)
    assert pooled / predicted == pytest.approx(1.0, abs=0.16)
