"""A controller as flown: sample and zero-order hold (`GimbalControl.rate_hz`) and a
delay within the sample period (`delay_s`; `model._control.hold`), and the linear
analysis of the sampled loop (`analysis._control.PitchPlane`): its discrete poles
against the closed-form stability limits of the sampled double integrator and an
independent discretisation, the 6-DOF flight against both, the margins with the hold
and the delay, and the parameter checks."""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.linalg

import rocket_jax as rj
from rocket_jax.analysis._control import PitchPlane, pitch_plane
from rocket_jax.io import _config as config
from rocket_jax.model._attitude import rotation_matrix
from rocket_jax.model._control import GimbalControl, attitude_error, launch_direction
from rocket_jax.model._dynamics import mass_properties
from rocket_jax.model._params import ParameterError
from rocket_jax.model._separation import engine_state
from rocket_jax.model._state import launch_state

MU_C, T = 37.77, 0.02
"""The gimbal example's lift-off authority [s^-2]; a 50 Hz controller [s]."""
E0 = 2e-4
"""The initial pitch error [rad]: small enough that no limit acts at these gains."""
GRID = rj.TimeGrid(dt=1e-3, t_final=2.0, save_every=1)


def discretised(a, b, period, delay, gains, decay=None):
    """The sampled loop's matrix, written here from scratch with SciPy: x_(k+1) =
    e^(A T) x_k + G0 u_k + G1 u_(k-1), u_k = -K x_k (G0 over the part of the period
    after the delay, G1 over the delay, carried to the period's end); with a rate
    filter of pole `decay`, y_k = decay y_(k-1) + (1 - decay) theta'_k and
    u_k = -(K_p theta_k + K_d y_k), the state (x, u_(k-1), y_(k-1)). Returns the matrix
    and the noise matrix (columns: attitude, rate noise)."""
    loop, noise = _discretised(a, b, period, delay, gains, 0.0 if decay is None else decay)
    if decay is None:
        return loop[:-1, :-1]
    return loop, noise


def _discretised(a, b, period, delay, gains, decay):

    def hold(h):
        n = a.shape[0]
        block = np.zeros((n + 1, n + 1))
        block[:n, :n], block[:n, n:] = a * h, b * h
        e = scipy.linalg.expm(block)
        return e[:n, :n], e[:n, n:]

    n = a.shape[0]
    phi, _ = hold(period)
    carry, g0 = hold(period - delay)
    g1 = carry @ hold(delay)[1]
    kp, kd = gains
    matrix = np.zeros((n + 2, n + 2))
    noise = np.zeros((n + 2, 2))
    # u_k = -kp theta - kd (decay y_prev + (1 - decay) theta') - kp n_e - kd (1 - decay) n_w
    u_of_z = np.zeros(n + 2)
    u_of_z[0], u_of_z[1], u_of_z[n + 1] = -kp, -kd * (1 - decay), -kd * decay
    u_of_w = np.array([-kp, -kd * (1 - decay)])
    matrix[:n, :n] = phi
    matrix[:n, n] = g1[:, 0]
    matrix[:n] += np.outer(g0[:, 0], u_of_z)
    noise[:n] = np.outer(g0[:, 0], u_of_w)
    matrix[n] = u_of_z
    noise[n] = u_of_w
    matrix[n + 1, 1], matrix[n + 1, n + 1] = 1 - decay, decay
    noise[n + 1, 1] = 1 - decay
    return matrix, noise


def test_the_sampled_double_integrator_has_its_closed_form_limits():
    """No delay, ideal actuator: the characteristic polynomial is
    z^2 + (mu T^2 K_p / 2 + mu T K_d - 2) z + (1 - mu T K_d + mu T^2 K_p / 2), and Jury's
    conditions give K_p < 2 K_d / T and K_d < 2 / (mu T). The discrete poles cross the
    unit circle there (1 % either side), and equal the polynomial's roots."""
    kd = 0.5
    for kp, stable in ((0.99 * 2 * kd / T, True), (1.01 * 2 * kd / T, False)):
        plane = PitchPlane(MU_C, 0.0, kp, kd, 0.0, T, 0.0)
        assert plane.stable is stable
        roots = np.roots(
            [
                1.0,
                MU_C * T**2 * kp / 2 + MU_C * T * kd - 2,
                1 - MU_C * T * kd + MU_C * T**2 * kp / 2,
            ]
        )
        poles = plane.discrete_poles()
        poles = poles[np.abs(poles) > 1e-12]  # the delay state's pole at 0
        np.testing.assert_allclose(np.sort_complex(poles), np.sort_complex(roots), atol=1e-10)
    kd_limit = 2.0 / (MU_C * T)
    assert PitchPlane(MU_C, 0.0, 1.0, 0.99 * kd_limit, 0.0, T, 0.0).stable
    assert not PitchPlane(MU_C, 0.0, 1.0, 1.01 * kd_limit, 0.0, T, 0.0).stable


@pytest.mark.parametrize("tau, delay", [(0.0, 0.01), (0.05, 0.01), (0.05, 0.02), (0.0, 0.0)])
def test_the_discrete_poles_match_an_independent_discretisation(tau, delay):
    plane = PitchPlane(MU_C, 0.3, 0.953, 0.222, tau, T, delay)
    if tau > 0.0:
        a = np.array([[0.0, 1.0, 0.0], [0.3, 0.0, MU_C], [0.0, 0.0, -1.0 / tau]])
        b = np.array([[0.0], [0.0], [1.0 / tau]])
    else:
        a, b = np.array([[0.0, 1.0], [0.3, 0.0]]), np.array([[0.0], [MU_C]])
    matrix = discretised(a, b, T, delay, (0.953, 0.222))
    expected = np.max(np.abs(np.linalg.eigvals(matrix)))
    assert plane.spectral_radius() == pytest.approx(expected, rel=1e-10)


def test_the_filtered_loop_and_its_noise_match_an_independent_discretisation():
    plane = PitchPlane(MU_C, 0.0, 0.953, 0.222, 0.05, T, 0.01, rate_filter_hz=10.0)
    a = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, MU_C], [0.0, 0.0, -20.0]])
    b = np.array([[0.0], [0.0], [20.0]])
    decay = math.exp(-2 * math.pi * 10.0 * T)
    loop, noise = discretised(a, b, T, 0.01, (0.953, 0.222), decay)
    got_loop, got_noise = plane.discrete_loop()
    np.testing.assert_allclose(got_loop, loop, atol=1e-12)
    np.testing.assert_allclose(got_noise, noise, atol=1e-12)
    # the filter's lag costs phase: less margin than without it
    assert (
        plane.phase_margin_deg() < dataclasses.replace(plane, rate_filter_hz=0.0).phase_margin_deg()
    )


def test_margins_with_the_hold_and_the_delay():
    """The phase margin loses omega_c (D + T / 2); the delay margin is the phase margin
    over omega_c, so it loses D + T / 2 exactly; the high-frequency gain margin is
    infinite for the continuous loop (its phase never reaches -180 degrees: K_d / K_p
    > tau) and finite with the delay, where 1 / |L| at the phase crossover is checked
    against the loop itself; the low one is mu_alpha / (mu_c K_p) for an unstable
    airframe and 0 for a neutral one."""
    continuous = PitchPlane(MU_C, 0.0, 0.953, 0.222, 0.05)
    sampled = dataclasses.replace(continuous, sample_period=T, delay=0.01)
    omega = continuous.crossover()
    assert sampled.crossover() == pytest.approx(omega, rel=1e-9)
    lost = math.degrees(omega * (0.01 + T / 2))
    assert sampled.phase_margin_deg() == pytest.approx(continuous.phase_margin_deg() - lost)
    assert continuous.delay_margin_s() - sampled.delay_margin_s() == pytest.approx(0.02, rel=1e-9)
    assert continuous.gain_margins() == (0.0, math.inf)
    low, high = sampled.gain_margins()
    assert low == 0.0 and 1.0 < high < 20.0
    grid = np.geomspace(1.0, 1e3, 200_001)
    phase = np.unwrap(np.angle(sampled.open_loop(grid)))
    crossing = grid[np.argmax(phase <= -math.pi)]
    assert high == pytest.approx(1.0 / abs(sampled.open_loop(crossing)), rel=1e-3)
    unstable = PitchPlane(25.0, 0.3807, 1.44, 0.336, 0.05)
    assert unstable.gain_margins()[0] == pytest.approx(0.3807 / (25.0 * 1.44))


def controlled(kp, kd, tau, rate=50.0, delay=None):
    control = GimbalControl(
        proportional_gain=kp,
        derivative_gain=kd,
        actuator_time_constant=tau,
        rate_hz=rate,
        delay_s=delay,
        max_rate_deg_s=1e4,
    )
    return dataclasses.replace(rj.presets.paper(), control=control)


def pitch_errors(params, grid=GRID):
    """e_y of the 6-DOF flight from a pitch error E0, no side load, every step."""
    start = dataclasses.replace(launch_state(params), euler=jnp.array([0.0, E0, 0.0]))
    trajectory = rj.simulate(params, grid, initial_state=start)
    axes = jax.vmap(rotation_matrix)(trajectory.state.euler)
    reference = launch_direction(params.launch)
    return np.asarray(jax.vmap(lambda r: attitude_error(r, reference))(axes))[:, 0], trajectory


@pytest.mark.slow
def test_the_6dof_flight_samples_holds_delays_and_follows_the_discrete_loop():
    """The example's gains (K_p 0.953, K_d 0.222 s) behind the 50 ms actuator, sampled
    at 50 Hz with a 10 ms delay: the demand changes only at the samples plus 10 steps,
    and the 6-DOF error at the samples follows the discrete loop (with the jet damping
    and the inertia's rate at 0.25 s) to 1 % of E0 over 1 s; at 0.85 and 1.15 times the
    sampled loop's K_p limit for the ideal actuator it decays and grows."""
    params = controlled(0.953, 0.222, 0.05, delay=0.01)
    errors, trajectory = pitch_errors(params)
    applied = np.asarray(trajectory.state.held.applied[:, 1])
    changes = np.flatnonzero(np.diff(applied) != 0.0) + 1
    assert changes[0] == 10 and np.all(np.diff(changes) == 20)
    plane = pitch_plane(params)
    nozzle_exit = engine_state(params)
    mp = mass_properties(0.25, params, nozzle_exit)
    damping = float(mp.mass_flow) * (5.0**2 + 0.25 * 0.25**2)
    a_damp = (float(mp.pitch_inertia_rate) + damping) / float(mp.pitch_inertia)
    mu = plane.control_authority
    a = np.array([[0.0, 1.0, 0.0], [0.0, -a_damp, mu], [0.0, 0.0, -20.0]])
    b = np.array([[0.0], [0.0], [20.0]])
    matrix = discretised(a, b, T, 0.01, (0.953, 0.222))
    state = np.array([errors[0], 0.0, 0.0, 0.0])
    predicted = [state[0]]
    for _ in range(50):
        state = matrix @ state
        predicted.append(state[0])
    np.testing.assert_allclose(errors[:1001:20], predicted, atol=0.01 * E0)

    limit = _kp_limit(0.222, 0.01)
    for factor, grows in ((0.85, False), (1.15, True)):
        errors, _ = pitch_errors(controlled(factor * limit, 0.222, 0.0, delay=0.01))
        late = np.abs(errors[-200:]).max()
        assert (late > 2.0 * E0) if grows else (late < 0.5 * E0)


def _kp_limit(kd, delay):
    """The K_p at which the sampled loop (ideal actuator) loses stability, by bisection
    on the discrete poles."""
    low, high = 0.1, 100.0
    for _ in range(60):
        middle = 0.5 * (low + high)
        if PitchPlane(MU_C, 0.0, middle, kd, 0.0, T, delay).stable:
            low = middle
        else:
            high = middle
    return low


def test_a_continuous_controller_and_a_fast_sampled_one_agree():
    """At 1 kHz (one sample per step) the held demand is the continuous law's at the
    step start: the flight agrees with the continuous controller's to 2 % of its
    largest gimbal angle over 1 s."""
    grid = rj.TimeGrid(dt=1e-3, t_final=1.0, save_every=10)
    fast = controlled(0.953, 0.222, 0.05, rate=1000.0)
    continuous = controlled(0.953, 0.222, 0.05, rate=None)
    a = rj.simulate(fast, grid, side_force=(100.0, -200.0)).state.gimbal
    b = rj.simulate(continuous, grid, side_force=(100.0, -200.0)).state.gimbal
    np.testing.assert_allclose(a, b, atol=0.02 * float(np.abs(b).max()))


@pytest.mark.parametrize(
    "fields, message",
    [
        (dict(rate_hz=0.0), "control.rate_hz = 0.0"),
        (dict(rate_hz=-5.0), "control.rate_hz = -5.0"),
        (dict(delay_s=0.01), "needs control.rate_hz"),
        (dict(rate_hz=50.0, delay_s=0.03), "control.delay_s = 0.03"),
        (dict(rate_hz=50.0, delay_s=-0.01), "control.delay_s = -0.01"),
        (dict(attitude_noise_deg=0.1), "control.attitude_noise_deg needs control.rate_hz"),
        (dict(rate_filter_hz=10.0), "control.rate_filter_hz needs control.rate_hz"),
        (dict(rate_hz=50.0, rate_noise_deg_s=-1.0), "control.rate_noise_deg_s = -1.0"),
        (dict(rate_hz=50.0, rate_filter_hz=0.0), "control.rate_filter_hz = 0.0"),
    ],
)
def test_bad_sampling_is_refused_with_one_line(fields, message):
    with pytest.raises(ParameterError, match="^[^\n]*$") as caught:
        GimbalControl(**fields)
    assert message in str(caught.value)


def test_the_table_reads_and_dumps_the_sampling_and_leaves_it_out_when_unset(tmp_path):
    path = tmp_path / "sampled.toml"
    path.write_text(
        'preset = "paper"\n[control]\nrate_hz = 50.0\ndelay_s = 0.01\n'
        "attitude_noise_deg = 0.05\nrate_noise_deg_s = 0.5\nrate_filter_hz = 10.0\n"
    )
    params = config.load_params(path)
    assert float(params.control.rate_hz) == 50.0 and float(params.control.delay_s) == 0.01
    text = config.dump(params)
    for line in ("rate_hz = 50.0", "delay_s = 0.01", "rate_filter_hz = 10.0"):
        assert line in text
    again = config.from_table(__import__("tomllib").loads(text))
    assert float(again.control.rate_noise_deg_s) == 0.5
    plain = config.dump(rj.load_params("examples/gimbal.toml"))
    for name in ("rate_hz", "delay_s", "noise", "filter"):
        assert name not in plain


@pytest.mark.slow
def test_sensor_noise_gives_the_discrete_lyapunov_variances():
    """White sensor noise (0.05 degrees on the attitude, 0.5 degrees per second on the
    rate, per 50 Hz sample) through the example's loop with its 50 ms actuator, a 10 ms
    delay and a 10 Hz rate filter, no side load: 300 flights of 3 s (`vmap` of the
    flight over the sensor keys). The variances of the pitch error and of the gimbal
    angle at the samples from 1.5 to 3 s (both axes pooled, averaged over the samples)
    match the stationary solution of the discrete Lyapunov equation
    P = M P M' + N S N' (SciPy; the loop with the jet damping and the authority at
    2.25 s) to 10 %: about 4 standard errors (the variance's relative SE is
    sqrt(2 / 300) = 8 % per sample and axis, and the stationary loop forgets in about
    12 samples: about 12 independent estimates pooled)."""
    from rocket_jax.integrate._flight import fly
    from rocket_jax.model._side_force import ConstantSideForce

    control = GimbalControl(
        proportional_gain=0.953,
        derivative_gain=0.222,
        actuator_time_constant=0.05,
        rate_hz=50.0,
        delay_s=0.01,
        attitude_noise_deg=0.05,
        rate_noise_deg_s=0.5,
        rate_filter_hz=10.0,
    )
    params = dataclasses.replace(rj.presets.paper(), control=control)
    keys = jax.vmap(lambda i: jax.random.fold_in(jax.random.PRNGKey(7), i))(jnp.arange(300))
    start = launch_state(params)

    def one(key):
        side_force = ConstantSideForce(jnp.zeros(2), key=key)
        return fly(params, side_force, start, jnp.asarray(1e-3), 3000, 20)

    trajectory = jax.vmap(one)(keys)
    reference = launch_direction(params.launch)
    axes = jax.vmap(jax.vmap(rotation_matrix))(trajectory.state.euler)
    errors = np.asarray(jax.vmap(jax.vmap(lambda r: attitude_error(r, reference)))(axes))
    gimbal = np.asarray(trajectory.state.gimbal)
    late = slice(75, None)  # samples from 1.5 s
    error_variance = np.mean(np.var(errors[:, late], axis=0))
    gimbal_variance = np.mean(np.var(gimbal[:, late], axis=0))

    quiet = rj.simulate(params, rj.TimeGrid(dt=1e-3, t_final=2.25, save_every=2250))
    middle = jax.tree_util.tree_map(lambda leaf: leaf[-1], quiet.state)
    mu = pitch_plane(params, 2.25, middle).control_authority
    mp = mass_properties(2.25, params, engine_state(params))
    damping = float(mp.mass_flow) * (5.0**2 + 0.25 * 0.25**2)
    a_damp = (float(mp.pitch_inertia_rate) + damping) / float(mp.pitch_inertia)
    a = np.array([[0.0, 1.0, 0.0], [0.0, -a_damp, mu], [0.0, 0.0, -20.0]])
    b = np.array([[0.0], [0.0], [20.0]])
    decay = math.exp(-2 * math.pi * 10.0 * T)
    loop, noise = discretised(a, b, T, 0.01, (0.953, 0.222), decay)
    spectral = np.diag(np.radians([0.05, 0.5]) ** 2)
    covariance = scipy.linalg.solve_discrete_lyapunov(loop, noise @ spectral @ noise.T)
    assert error_variance == pytest.approx(covariance[0, 0], rel=0.10)
    assert gimbal_variance == pytest.approx(covariance[2, 2], rel=0.10)


def test_unset_fields_keep_the_checkpoint_fingerprint_of_before():
    """Checkpoints written before the controller as flown and the static sources resume:
    with those fields unset the parameters' structure reads as that version wrote it
    (the text below, from it); set, it differs."""
    from rocket_jax.ensemble._checkpoint import fingerprint

    gimbal = rj.load_params("examples/gimbal.toml")
    text = fingerprint(params=gimbal)["params"]["structure"]
    assert text.endswith(
        "CustomNode(GimbalControl[(Missing, 'hard', 'square')], [*, *, *, *, *, None])]))"
    )
    assert "CustomNode(Vehicle[(Missing,)], [*, *, *, *, *, *, None])" in text
    sampled = dataclasses.replace(gimbal, control=dataclasses.replace(gimbal.control, rate_hz=50.0))
    assert fingerprint(params=sampled)["params"]["structure"] != text
