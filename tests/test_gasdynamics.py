"""Gas dynamics against pygasflow (an independent implementation) and closed forms."""

import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
import pytest
from pygasflow.shockwave import max_theta_from_mach
from pygasflow.solvers import isentropic_solver, oblique_shockwave_solver

import rocket_jax as rj
from rocket_jax.model import _gasdynamics as gd

RTOL = 1e-6
GAMMAS = [1.2, 1.34, 1.4, 1.67]


@pytest.mark.parametrize("gamma", GAMMAS)
@pytest.mark.parametrize("area_ratio", [1.01, 1.5, 4.0, 25.0, 100.0, 1000.0])
def test_supersonic_area_mach_inversion_matches_pygasflow(gamma, area_ratio):
    expected = isentropic_solver("crit_area_super", area_ratio, gamma=gamma)[0]
    assert float(gd.supersonic_mach(area_ratio, gamma)) == pytest.approx(expected, rel=RTOL)


@pytest.mark.parametrize("gamma", GAMMAS)
@pytest.mark.parametrize("mach", [0.3, 1.0, 2.0, 4.638, 8.0])
def test_isentropic_ratios_match_pygasflow(gamma, mach):
    _, pr, _, tr, *_ = isentropic_solver("m", mach, gamma=gamma)
    area = isentropic_solver("m", mach, gamma=gamma)[8]
    assert float(gd.stagnation_pressure_ratio(mach, gamma)) == pytest.approx(1 / pr, rel=RTOL)
    assert float(gd.stagnation_temperature_ratio(mach, gamma)) == pytest.approx(1 / tr, rel=RTOL)
    assert float(gd.area_ratio(mach, gamma)) == pytest.approx(area, rel=RTOL)


@pytest.mark.parametrize("gamma", [1.34, 1.4])
@pytest.mark.parametrize("mach", [1.8, 2.5, 3.3, 4.2, 4.638, 10.0])
@pytest.mark.parametrize("theta_deg", [5.0, 10.0, 15.2])
def test_weak_shock_angle_and_pressure_ratio_match_pygasflow(gamma, mach, theta_deg):
    result = oblique_shockwave_solver("mu", mach, "theta", theta_deg, gamma=gamma, flag="weak")
    beta_deg, pressure_ratio = result[4], result[6]
    beta = gd.weak_shock_angle(mach, np.deg2rad(theta_deg), gamma)
    assert float(np.rad2deg(beta)) == pytest.approx(beta_deg, rel=RTOL)
    assert float(gd.oblique_shock_pressure_ratio(mach, beta, gamma)) == pytest.approx(
        pressure_ratio, rel=RTOL
    )
    # Eq. 50 holds at the returned angle.
    assert float(gd.deflection_angle(mach, beta, gamma)) == pytest.approx(np.deg2rad(theta_deg))


@pytest.mark.parametrize("gamma", [1.34, 1.4])
@pytest.mark.parametrize("theta_deg", [5.0, 15.2, 30.0])
def test_detachment_mach_is_where_max_deflection_equals_theta(gamma, theta_deg):
    mach = float(gd.detachment_mach(np.deg2rad(theta_deg), gamma))
    assert float(max_theta_from_mach(mach, gamma)) == pytest.approx(theta_deg, rel=RTOL)


def test_table_one_exit_state_and_thrust(paper):
    exit = rj.exit_state(paper.nozzle, paper.chamber)
    # docs/model.md#reference-figures.
    assert float(exit.mass_flow) == pytest.approx(32.78, abs=0.005)
    assert float(exit.mach) == pytest.approx(4.638, abs=5e-4)
    assert float(exit.pressure) == pytest.approx(16.3e3, rel=3e-3)
    assert float(exit.velocity) == pytest.approx(2814.0, abs=0.5)
    sea_level = rj.thrust(exit, paper.atmosphere.pressure(0.0))
    assert float(sea_level) == pytest.approx(75.5e3, rel=1e-3)
    # Choked flow by its definition: rho* a* A* at the throat.
    g, r, t0, p0 = 1.34, 355.47, 3600.0, 7e6
    t_star, p_star = t0 * 2 / (g + 1), p0 * (2 / (g + 1)) ** (g / (g - 1))
    rho_star = p_star / (r * t_star)
    assert float(exit.mass_flow) == pytest.approx(
        rho_star * np.sqrt(g * r * t_star) * np.pi * 0.05**2, rel=1e-12
    )


@pytest.mark.slow
def test_area_mach_gradient_is_finite_and_implicit():
    ratios = jnp.linspace(1.001, 400.0, 200)
    dmach = jax.vmap(jax.grad(gd.supersonic_mach), in_axes=(0, None))(ratios, 1.34)
    assert np.all(np.isfinite(dmach)) and np.all(dmach > 0)
    # Implicit function theorem: dM/dA = 1 / (dA/dM) at the root.
    mach = jax.vmap(gd.supersonic_mach, in_axes=(0, None))(ratios, 1.34)
    da_dm = jax.vmap(jax.grad(gd.area_ratio), in_axes=(0, None))(mach, 1.34)
    np.testing.assert_allclose(dmach, 1.0 / da_dm, rtol=1e-8)


@pytest.mark.slow
def test_root_derivatives_equal_optimistix_implicit_adjoint_without_a_host_callback(paper):
    """`increasing_root` differentiates its own way (a host callback in a program keeps
    it out of the persistent compilation cache); optimistix's `ImplicitAdjoint`, an
    independent implementation of the same theorem, gives the same forward and reverse
    derivatives of the incipient-separation Mach number in every parameter it sees."""
    from rocket_jax.model import _separation

    def incipient(params, adjoint):
        with pytest.MonkeyPatch.context() as patch:
            if adjoint:
                patch.setattr(gd, "increasing_root", optimistix_root)
            return _separation.incipient_mach(60e3, params)

    def optimistix_root(fn, lower, upper, args):
        """`increasing_root` as it was: the same bisection, optimistix's adjoint."""
        tol = gd._solver_tolerance(jnp.float64)
        lower, upper = (jax.lax.stop_gradient(jnp.asarray(b, float)) for b in (lower, upper))
        return optx.root_find(
            fn,
            optx.Bisection(rtol=tol, atol=tol, flip=False),
            0.5 * (lower + upper),
            args,
            options=dict(lower=lower, upper=upper),
            throw=False,
            adjoint=optx.ImplicitAdjoint(),
        ).value

    ours, theirs = (jax.grad(incipient)(paper, adjoint) for adjoint in (False, True))
    leaves = list(zip(*(jax.tree_util.tree_leaves(g) for g in (ours, theirs)), strict=True))
    assert sum(bool(np.any(b != 0)) for _, b in leaves) >= 3  # gamma, pressure, separation
    for a, b in leaves:
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=0)
    tangent = jax.tree_util.tree_map(jnp.ones_like, paper)
    forward = jax.jvp(lambda p: incipient(p, False), (paper,), (tangent,))[1]
    assert float(forward) == pytest.approx(sum(float(np.sum(b)) for _, b in leaves), rel=1e-12)
    program = jax.jit(jax.grad(lambda p: incipient(p, False))).lower(paper).as_text()
    assert "callback" not in program and "callback" in (
        jax.jit(jax.grad(lambda p: incipient(p, True))).lower(paper).as_text()
    )


@pytest.mark.parametrize("gamma", [1.2, 1.34, 1.6])
def test_gamma_gradients_of_exit_state_match_finite_differences(paper, gamma):
    def exit_velocity(g):
        return rj.exit_state(paper.nozzle, rj.Chamber(gamma=g)).velocity

    h = 1e-6
    fd = (exit_velocity(gamma + h) - exit_velocity(gamma - h)) / (2 * h)
    assert float(jax.grad(exit_velocity)(gamma)) == pytest.approx(float(fd), rel=1e-6)


def test_weak_shock_gradient_matches_finite_differences():
    def beta(mach):
        return gd.weak_shock_angle(mach, np.deg2rad(15.2), 1.34)

    for mach in [1.7, 3.0, 4.6, 9.0]:
        h = 1e-6
        fd = (beta(mach + h) - beta(mach - h)) / (2 * h)
        assert float(jax.grad(beta)(mach)) == pytest.approx(float(fd), rel=1e-6)
