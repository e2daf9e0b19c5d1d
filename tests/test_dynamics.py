"""Right-hand side: frames, Euler kinematics (Eqs. 15-16), moment signs (Eq. 26)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import rocket_jax as rj
from rocket_jax.model import _attitude as attitude
from rocket_jax.model import _dynamics as dynamics


def elementary(phi, theta, psi):
    rz = np.array([[np.cos(psi), np.sin(psi), 0], [-np.sin(psi), np.cos(psi), 0], [0, 0, 1]])
    ry = np.array(
        [[np.cos(theta), 0, -np.sin(theta)], [0, 1, 0], [np.sin(theta), 0, np.cos(theta)]]
    )
    rx = np.array([[1, 0, 0], [0, np.cos(phi), np.sin(phi)], [0, -np.sin(phi), np.cos(phi)]])
    return rz @ ry @ rx


def eq15_matrix(theta, psi):
    return np.array(
        [
            [np.cos(theta) * np.cos(psi), np.sin(psi), 0.0],
            [-np.cos(theta) * np.sin(psi), np.cos(psi), 0.0],
            [np.sin(theta), 0.0, 1.0],
        ]
    )


ANGLES = [(0.1, -0.4, 2.0), (-1.2, 1.3, -0.7), (3.0, 0.0, 0.5)]


@pytest.mark.parametrize("euler", ANGLES)
def test_rotation_matrix_is_eq_11(euler):
    r = np.asarray(attitude.rotation_matrix(jnp.asarray(euler)))
    np.testing.assert_allclose(r, elementary(*euler), atol=1e-15)
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-14)


@pytest.mark.parametrize("euler", ANGLES)
def test_euler_rates_invert_eq_15(euler):
    omega = np.array([0.3, -0.2, 0.7])
    rates = dynamics.euler_rates(jnp.asarray(euler), jnp.asarray(omega), jnp.zeros(3))
    np.testing.assert_allclose(
        eq15_matrix(euler[1], euler[2]) @ np.asarray(rates), omega, atol=1e-14
    )


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_singular_branch_eq_16_is_finite_and_consistent(sign):
    """At theta = +-pi/2 with the body rates allowed there, (w_x, w_y) parallel to
    (sin psi, cos psi), Eq. 16's rates map back onto the body rates through Eq. 15."""
    psi = 0.4
    euler = jnp.array([0.2, sign * np.pi / 2, psi])
    omega = jnp.array([0.5 * np.sin(psi), 0.5 * np.cos(psi), 0.3])
    omega_dot = jnp.array([0.1, -0.2, 0.05])
    rates = np.asarray(dynamics.euler_rates(euler, omega, omega_dot))
    assert np.all(np.isfinite(rates))
    np.testing.assert_allclose(
        eq15_matrix(float(euler[1]), psi) @ rates, np.asarray(omega), atol=1e-12
    )
    expected_psi_dot = (omega[1] * omega_dot[0] - omega[0] * omega_dot[1]) / 0.25
    assert rates[2] == pytest.approx(float(expected_psi_dot))


@pytest.mark.slow
def test_gradients_are_finite_at_the_singularity_and_at_rest():
    def speed_of_phi(euler, omega):
        return jnp.sum(dynamics.euler_rates(euler, omega, jnp.ones(3)) ** 2)

    for euler in [jnp.array([0.0, np.pi / 2, 0.0]), jnp.array([0.0, 0.3, 0.0])]:
        for omega in [jnp.zeros(3), jnp.array([0.0, 0.1, 0.2])]:
            grads = jax.grad(speed_of_phi, argnums=(0, 1))(euler, omega)
            assert all(np.all(np.isfinite(g)) for g in grads)

    paper = rj.presets.paper()
    exit = rj.exit_state(paper.nozzle, paper.chamber)

    def altitude_rate(state):
        return dynamics.state_derivative(0.0, state, jnp.zeros(2), paper, exit).velocity[0]

    grads = jax.grad(altitude_rate)(rj.State.at_rest())
    assert all(np.all(np.isfinite(leaf)) for leaf in jax.tree_util.tree_leaves(grads))


def test_side_force_moments_have_the_signs_of_eq_26(paper):
    exit = rj.exit_state(paper.nozzle, paper.chamber)
    mp = dynamics.mass_properties(0.0, paper, exit)
    lever = 5.0
    for force, expected in [
        ((0.0, 100.0), (0.0, lever * 100.0, 0.0)),
        ((100.0, 0.0), (0, 0, -lever * 100.0)),
    ]:
        accel = dynamics.angular_acceleration(jnp.zeros(3), jnp.asarray(force), paper, exit, mp)
        np.testing.assert_allclose(accel * 10_000.0, expected, atol=1e-9)


def test_jet_damping_and_coriolis_terms(paper):
    """Eqs. 23-25 and the Coriolis force of Eq. 10 at lift-off, term by term."""
    exit = rj.exit_state(paper.nozzle, paper.chamber)
    mp = dynamics.mass_properties(0.0, paper, exit)
    mdot, re, ri, length, lever = float(exit.mass_flow), 0.25, 0.2, 10.0, 5.0
    omega = jnp.array([0.2, 0.1, -0.05])
    accel = np.asarray(dynamics.angular_acceleration(omega, jnp.zeros(2), paper, exit, mp))
    ixx, i, dixx, di = 135.0, 10_000.0, -135.0 * mdot / 1200, -10_000.0 * mdot / 1200
    gyro = mdot * length * ri**4 / (10 * float(exit.velocity) * re**2)
    damping = mdot * (lever**2 + 0.25 * re**2)
    wx, wy, wz = np.asarray(omega)
    assert accel[0] == pytest.approx(-(dixx + 0.4 * mdot * re**2) * wx / ixx)
    assert accel[1] == pytest.approx(
        (-(ixx - i) * wx * wz - (di + damping) * wy + gyro * wx * wz) / i
    )
    assert accel[2] == pytest.approx(
        ((ixx - i) * wx * wy - (di + damping) * wz - gyro * wx * wy) / i
    )

    state = rj.State(jnp.zeros(3), jnp.zeros(3), jnp.zeros(3), omega)
    lin = dynamics.linear_acceleration(state, jnp.zeros(2), paper, exit, mp)
    coriolis = 2 * mdot * lever
    assert float(lin[1]) == pytest.approx(coriolis * wz / 1200)
    assert float(lin[2]) == pytest.approx(-coriolis * wy / 1200)


def test_mass_and_inertia_follow_the_burn(paper):
    exit = rj.exit_state(paper.nozzle, paper.chamber)
    for t, burning in [(0.0, True), (12.5, True), (25.0, False), (30.0, False)]:
        mp = dynamics.mass_properties(t, paper, exit)
        burned = float(exit.mass_flow) * min(t, 25.0)
        assert float(mp.mass) == pytest.approx(1200.0 - burned)
        assert float(mp.pitch_inertia) == pytest.approx(10_000.0 * (1200.0 - burned) / 1200.0)
        assert (float(mp.mass_flow) > 0) == burning


@pytest.mark.parametrize("sign", [1.0, -1.0])
@pytest.mark.parametrize("delta", [1e-9, 5e-7, 2e-6, 1e-4, 1e-2])
def test_euler_rates_near_the_singularity_on_both_branches(sign, delta):
    """theta = +-(pi/2 - delta): Eq. 16 where |cos theta| < EULER_BRANCH_TOL (delta 1e-9,
    5e-7), Eq. 15 inverted elsewhere. With body rates the attitude allows, both give
    finite rates that Eq. 15 maps back onto the body rates, and theta' is continuous."""
    assert (delta < dynamics.EULER_BRANCH_TOL) == (delta in (1e-9, 5e-7))
    psi = 0.4
    euler = jnp.array([0.2, sign * (0.5 * np.pi - delta), psi])
    omega = jnp.array([0.5 * np.sin(psi), 0.5 * np.cos(psi), 0.3])
    rates = np.asarray(dynamics.euler_rates(euler, omega, jnp.array([0.1, -0.2, 0.05])))
    assert np.all(np.isfinite(rates)) and np.max(np.abs(rates)) < 10.0
    assert rates[1] == pytest.approx(0.5, abs=1e-12)  # theta' = w_x sin psi + w_y cos psi
    mapped = eq15_matrix(float(euler[1]), psi) @ rates
    np.testing.assert_allclose(mapped, np.asarray(omega), atol=10 * delta + 1e-12)
    grads = jax.grad(lambda e: jnp.sum(dynamics.euler_rates(e, omega, omega)))(euler)
    assert np.all(np.isfinite(np.asarray(grads)))
