"""Flights: convergence order, an independent scipy integration, closed-form cases,
the paper's reference figures, gradients and compile-once behaviour."""

import dataclasses

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.optimize import brentq
from scipy.special import fresnel

import rocket_jax as rj
from rocket_jax.integrate import _flight as flight
from rocket_jax.integrate._flight import final_state, simulate
from rocket_jax.model import _attitude as attitude
from rocket_jax.model import _state as states

NO_DRAG = rj.DragTable(mach=[0.0, 10.0], cd=[0.0, 0.0])


def coasting(params):
    """Thrust, mass flow, drag and gravity off."""
    return dataclasses.replace(params, flight=rj.Flight(burn_time=0.0, gravity=0.0), drag=NO_DRAG)


@pytest.fixture(scope="module")
def reference_flight(paper):
    return simulate(paper, rj.TimeGrid(dt=1e-3, t_final=25.0, save_every=100))


# --------------------------------------------------------------------------------------
# An independent implementation of Eqs. 4, 7, 8, 12-15, 22-26 in NumPy for solve_ivp.
# It shares no code with rocket_jax: matrices are multiplied out, Eq. 15 is solved as a
# linear system, the exit Mach comes from brentq and the mass is integrated as a state.
# --------------------------------------------------------------------------------------


def glenn(h):
    if h < 11000:
        t = 15.04 - 0.00649 * h
        p = 101.29 * ((t + 273.1) / 288.08) ** 5.256
    elif h < 25000:
        t = -56.46
        p = 22.65 * np.exp(1.73 - 0.000157 * h)
    else:
        t = -131.21 + 0.00299 * h
        p = 2.488 * ((t + 273.1) / 216.6) ** -11.388
    return p * 1e3, p / (0.2869 * (t + 273.1)), np.sqrt(1.4 * 287.0 * (t + 273.1))


def engine(gamma=1.34, r=355.47, t0=3600.0, p0=7e6, rt=0.05, re=0.25):
    eps = (re / rt) ** 2

    def area(m):
        return (2 / (gamma + 1) * (1 + (gamma - 1) / 2 * m * m)) ** (
            (gamma + 1) / (2 * (gamma - 1))
        ) / m

    me = brentq(lambda m: area(m) - eps, 1.0 + 1e-12, 50.0, xtol=1e-15, rtol=1e-15)
    te = t0 / (1 + (gamma - 1) / 2 * me**2)
    pe = p0 * (te / t0) ** (gamma / (gamma - 1))
    ve = me * np.sqrt(gamma * r * te)
    mdot = (
        p0
        * np.pi
        * rt**2
        / np.sqrt(r * t0)
        * np.sqrt(gamma)
        * (2 / (gamma + 1)) ** ((gamma + 1) / (2 * (gamma - 1)))
    )
    return dict(pe=pe, ve=ve, mdot=mdot, ae=np.pi * re**2)


def reference_rhs(side_force, drag_mach, drag_cd, re=0.25, burn_time=25.0):
    e = engine(re=re)
    m0, ixx0, i0, length, b, ri, g = 1200.0, 135.0, 10_000.0, 10.0, 5.0, 0.2, 9.80665
    lever = length - b
    fy, fz = side_force

    def rhs(t, y):
        pos, vel, (phi, theta, psi), (wx, wy, wz), m = y[0:3], y[3:6], y[6:9], y[9:12], y[12]
        mdot = e["mdot"] if t < burn_time else 0.0
        pa, rho, a = glenn(pos[0])
        speed2 = vel @ vel
        cd = np.interp(np.sqrt(speed2) / a, drag_mach, drag_cd)
        thrust = mdot * e["ve"] + (e["pe"] - pa) * e["ae"] if t < burn_time else 0.0
        rz = np.array([[np.cos(psi), np.sin(psi), 0], [-np.sin(psi), np.cos(psi), 0], [0, 0, 1]])
        ry = np.array(
            [[np.cos(theta), 0, -np.sin(theta)], [0, 1, 0], [np.sin(theta), 0, np.cos(theta)]]
        )
        rx = np.array([[1, 0, 0], [0, np.cos(phi), np.sin(phi)], [0, -np.sin(phi), np.cos(phi)]])
        r = rz @ ry @ rx  # inertial -> body
        f_body = np.array(
            [
                thrust - 0.5 * cd * rho * speed2 * np.pi * ri**2,
                fy + 2 * mdot * lever * wz,
                fz - 2 * mdot * lever * wy,
            ]
        )
        acc = r.T @ f_body / m - np.array([g, 0.0, 0.0])
        ixx, i = ixx0 * m / m0, i0 * m / m0
        dixx, di = -ixx0 * mdot / m0, -i0 * mdot / m0
        gyro = mdot * length * ri**4 / (10 * e["ve"] * re**2)
        damp = mdot * (lever**2 + 0.25 * re**2)
        dwx = -(dixx + 0.4 * mdot * re**2) * wx / ixx
        dwy = (lever * fz - (ixx - i) * wx * wz - di * wy - damp * wy + gyro * wx * wz) / i
        dwz = (-lever * fy + (ixx - i) * wx * wy - di * wz - damp * wz - gyro * wx * wy) / i
        eq15 = np.array(
            [
                [np.cos(theta) * np.cos(psi), np.sin(psi), 0.0],
                [-np.cos(theta) * np.sin(psi), np.cos(psi), 0.0],
                [np.sin(theta), 0.0, 1.0],
            ]
        )
        euler_dot = np.linalg.solve(eq15, np.array([wx, wy, wz]))
        return np.concatenate([vel, acc, euler_dot, [dwx, dwy, dwz], [-mdot]])

    return rhs


def flat(state, mass):
    return np.concatenate(
        [
            np.asarray(state.position),
            np.asarray(state.velocity),
            np.asarray(state.euler),
            np.asarray(state.omega),
            [float(mass)],
        ]
    )


@pytest.mark.slow
@pytest.mark.parametrize("side_force", [(0.0, 0.0), (2.0, -1.0)])
def test_flight_agrees_with_independent_dop853(paper, side_force):
    v2 = rj.DragTable()
    rhs = reference_rhs(side_force, np.asarray(v2.mach), np.asarray(v2.cd))
    sol = solve_ivp(
        rhs, (0.0, 25.0), np.r_[np.zeros(12), 1200.0], method="DOP853", rtol=1e-10, atol=1e-10
    )
    assert sol.success
    expected = sol.y[:, -1]
    trajectory = simulate(
        paper, rj.TimeGrid(dt=1e-3, t_final=25.0, save_every=100), side_force=side_force
    )
    got = flat(final_state(trajectory), trajectory.mass[-1])
    scale = np.maximum(np.abs(expected), 1e-3 * np.max(np.abs(expected[6:12])) + 1e-30)
    np.testing.assert_array_less(np.abs(got - expected) / scale, 1e-6)


def _smooth_problem(paper):
    """Smooth right-hand side: constant C_D, below 11 km, constant side force."""
    return dataclasses.replace(paper, drag=rj.DragTable(mach=[0.0, 10.0], cd=[0.3, 0.3]))


@pytest.mark.slow
def test_rk4_converges_with_order_four(paper):
    """Final states of a 10 s flight at four step sizes: the error halves 16-fold per
    halving. One compiled program flies all four (step size and step count traced, one
    saved interval), as the dt study does."""
    params = _smooth_problem(paper)
    steps = [0.1, 0.05, 0.025, 0.0125]  # measured orders 4.0002, 3.9994
    to_the_end = eqx.filter_jit(flight.flight)
    force, start = rj.ConstantSideForce(jnp.asarray([20.0, -10.0])), states.launch_state(params)
    finals = [
        flat(
            final_state(
                to_the_end(params, force, start, jnp.asarray(h), 1, jnp.asarray(round(10.0 / h)))
            ),
            0.0,
        )
        for h in steps
    ]
    errors = [
        np.max(np.abs(finals[k] - finals[k + 1]) / (np.abs(finals[-1]) + 1e-3)) for k in range(3)
    ]
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert np.all(np.abs(orders - 4.0) < 0.3), orders


@pytest.mark.slow
def test_constant_force_in_free_space_matches_fresnel_closed_form(paper):
    """Thrust, drag and gravity off, a constant body-frame F_sy. The moment
    M_z = -(L-b) F_sy spins the body up about z at alpha = -(L-b) F_sy / I, so
    psi = alpha t^2 / 2 and the inertial force F_sy (-sin psi, cos psi, 0) integrates
    to Fresnel integrals."""
    params = coasting(paper)
    fy, m, inertia, lever, t_end = 100.0, 1200.0, 10_000.0, 5.0, 10.0
    trajectory = simulate(
        params, rj.TimeGrid(dt=1e-3, t_final=t_end, save_every=100), side_force=(fy, 0.0)
    )
    t = np.asarray(trajectory.t)
    alpha = -lever * fy / inertia
    k = np.sqrt(abs(alpha) / np.pi)
    s, c = fresnel(k * t)
    sign = np.sign(alpha)
    vx = -(fy / m) * sign * s / k
    vy = (fy / m) * c / k
    x = -(fy / m) * sign * (k * t * s + (np.cos(np.pi * (k * t) ** 2 / 2) - 1) / np.pi) / k**2
    y = (fy / m) * (k * t * c - np.sin(np.pi * (k * t) ** 2 / 2) / np.pi) / k**2
    st = trajectory.state
    np.testing.assert_allclose(st.omega[:, 2], alpha * t, atol=1e-12)
    np.testing.assert_allclose(st.euler[:, 2], alpha * t**2 / 2, atol=1e-10)
    np.testing.assert_allclose(st.velocity[:, 0], vx, atol=1e-9)
    np.testing.assert_allclose(st.velocity[:, 1], vy, atol=1e-9)
    np.testing.assert_allclose(st.position[:, 0], x, atol=1e-8)
    np.testing.assert_allclose(st.position[:, 1], y, atol=1e-8)
    np.testing.assert_array_equal(st.position[:, 2], 0.0)
    np.testing.assert_allclose(trajectory.mass, m)


@pytest.mark.slow
def test_torque_free_axisymmetric_body_precesses_at_the_analytic_rate(paper):
    """Euler's equations for I_yy = I_zz: (w_y, w_z) rotate at Omega = (I_xx - I) w_x / I,
    w_x stays constant, and the inertial angular momentum R^T (I_xx w_x, I w_y, I w_z)
    is conserved (a check of the Euler-angle kinematics)."""
    params = coasting(paper)
    wx0, wy0 = 5.0, 0.01
    initial = rj.State(jnp.zeros(3), jnp.zeros(3), jnp.zeros(3), jnp.array([wx0, wy0, 0.0]))
    trajectory = simulate(
        params, rj.TimeGrid(dt=1e-3, t_final=10.0, save_every=50), initial_state=initial
    )
    t = np.asarray(trajectory.t)
    omega = np.asarray(trajectory.state.omega)
    rate = (135.0 - 10_000.0) * wx0 / 10_000.0
    np.testing.assert_allclose(omega[:, 0], wx0, rtol=1e-13)
    np.testing.assert_allclose(omega[:, 1], wy0 * np.cos(rate * t), atol=1e-10)
    np.testing.assert_allclose(omega[:, 2], wy0 * np.sin(rate * t), atol=1e-10)
    rotations = jax.vmap(attitude.rotation_matrix)(trajectory.state.euler)
    body_h = omega * np.array([135.0, 10_000.0, 10_000.0])
    inertial_h = np.einsum("nji,nj->ni", np.asarray(rotations), body_h)
    # RK4 truncation drift measured at 4e-11 of |H| over 10 s at dt = 1 ms.
    drift = np.linalg.norm(inertial_h - inertial_h[0], axis=1) / np.linalg.norm(inertial_h[0])
    assert np.max(drift) < 1e-9


def test_no_side_force_gives_exactly_no_lateral_motion(reference_flight):
    st = reference_flight.state
    for leaf in (st.position[:, 1:], st.velocity[:, 1:], st.euler, st.omega):
        assert np.all(np.asarray(leaf) == 0.0)


def test_paper_reference_figures(paper, reference_flight):
    """About 3.66 km at 11 s and 24.7 km at 25 s (+-2 %; docs/model.md#reference-figures)."""
    t = np.asarray(reference_flight.t)
    altitude = np.asarray(reference_flight.state.position[:, 0])
    assert altitude[np.argmin(np.abs(t - 11.0))] == pytest.approx(3660.0, rel=0.02)
    assert altitude[-1] == pytest.approx(24_700.0, rel=0.02)
    assert float(flight.mass_flow(paper)) == pytest.approx(32.78, abs=0.005)
    mass_burned = 1200.0 - float(reference_flight.mass[-1])
    assert mass_burned == pytest.approx(32.7754 * 25.0, rel=1e-4)


@pytest.mark.parametrize("force", [(0.0, 50.0), (50.0, 0.0), (0.0, -50.0), (-50.0, 0.0)])
def test_constant_side_force_pitches_and_yaws_with_eq_26_signs(paper, force):
    trajectory = simulate(
        paper, rj.TimeGrid(dt=1e-3, t_final=2.0, save_every=100), side_force=force
    )
    omega = np.asarray(trajectory.state.omega)
    fy, fz = force
    assert np.all(omega[:, 0] == 0.0)  # roll rate stays exactly zero
    assert np.all(np.sign(omega[1:, 1]) == np.sign(fz))  # M_y = (L - b) F_sz
    assert np.all(np.sign(omega[1:, 2]) == -np.sign(fy))  # M_z = -(L - b) F_sy


@pytest.mark.slow
def test_altitude_gradient_wrt_exit_radius_matches_finite_differences(paper):
    """Reverse mode through an 8 s flight (8000 steps, the side loads and the thrust's
    separated phase included) against central differences of `simulate`. Reverse mode's
    cost grows with the steps; 8 s shows the same property as 25 s did at a third of it."""

    def altitude(exit_radius):
        params = rj.with_value(paper, "nozzle.exit_radius", exit_radius)
        trajectory = rj.fly(params, rj.ConstantSideForce(), rj.State.at_rest(), 1e-3, 8_000, 8_000)
        return trajectory.state.position[-1, 0]

    def flown(exit_radius):
        params = rj.with_value(paper, "nozzle.exit_radius", exit_radius)
        grid = rj.TimeGrid(dt=1e-3, t_final=8.0, save_every=100)
        return simulate(params, grid, initial_state=rj.State.at_rest()).state.position[-1, 0]

    value, grad = eqx.filter_jit(jax.value_and_grad(altitude))(jnp.asarray(0.25))
    h = 1e-5
    fd = (flown(0.25 + h) - flown(0.25 - h)) / (2 * h)
    assert float(value) == pytest.approx(float(flown(0.25)), rel=1e-12)
    assert np.isfinite(float(grad))
    assert float(grad) == pytest.approx(float(fd), rel=1e-4)


@pytest.mark.slow
@pytest.mark.parametrize("theta", [np.pi / 2, np.pi / 2 - 1e-9, -np.pi / 2 + 1e-4])
def test_start_near_theta_half_pi_integrates_without_nan(paper, theta):
    initial = rj.State.at_rest(euler=(0.0, theta, 0.0))
    trajectory = simulate(
        paper,
        rj.TimeGrid(dt=1e-3, t_final=5.0, save_every=100),
        side_force=(30.0, 20.0),
        initial_state=initial,
    )
    for leaf in jax.tree_util.tree_leaves(trajectory):
        assert np.all(np.isfinite(np.asarray(leaf)))


@pytest.mark.slow
def test_compiled_once_per_configuration(paper, literal):
    counted = eqx.filter_jit(eqx.debug.assert_max_traces(flight._fly, max_traces=1))
    for params in (paper, literal, rj.with_value(paper, "nozzle.exit_radius", 0.3)):
        for force in ((0.0, 0.0), (10.0, 5.0)):
            counted(
                params, rj.ConstantSideForce(force), rj.State.at_rest(), jnp.asarray(1e-3), 200, 10
            )


@pytest.mark.parametrize(
    "kwargs, fragment",
    [
        (dict(dt=0.0), "dt = 0.0"),
        (dict(dt=-1e-3), "dt = -0.001"),
        (dict(dt=float("nan")), "dt = nan"),
        (dict(t_final=1.0, dt=3e-3), "whole number of steps"),
        (dict(t_final=1.0, save_every=7), "does not divide"),
        (dict(t_final=-1.0), "t_final"),
        (dict(t_final=1e9), "at most 2147483647 steps"),
        (dict(save_every=0), "save_every = 0"),
        (dict(save_every=2.5), "save_every = 2.5"),
        (dict(dt="fast"), "dt = fast"),
    ],
)
def test_bad_time_grids_are_refused(kwargs, fragment):
    with pytest.raises(rj.ParameterError, match=fragment.replace(".", r"\.")):
        rj.TimeGrid(**kwargs)


def test_time_grid_counts_steps_and_saves():
    grid = rj.TimeGrid(dt=2e-3, t_final=3.0, save_every=25)
    assert (grid.n_steps, grid.n_saved) == (1500, 61)
    assert grid.save_dt == pytest.approx(0.05, rel=1e-15)
    assert rj.TimeGrid(dt=np.float32(0.5), t_final=np.int64(2), save_every=np.int64(2)).n_steps == 4
