"""The NASA Glenn model against its published formulas and the 1976 US Standard Atmosphere."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from ambiance import Atmosphere

import rocket_jax as rj

ATM = rj.NasaGlennAtmosphere()


def glenn_formulas(h):
    """The three bands exactly as NASA Glenn publishes them (22.65, docs/model.md#atmosphere)."""
    h = np.asarray(h, dtype=float)
    t = np.where(h < 11000, 15.04 - 0.00649 * h, np.where(h < 25000, -56.46, -131.21 + 0.00299 * h))
    with np.errstate(invalid="ignore", over="ignore"):
        p = np.where(
            h < 11000,
            101.29 * ((t + 273.1) / 288.08) ** 5.256,
            np.where(
                h < 25000,
                22.65 * np.exp(1.73 - 0.000157 * h),
                2.488 * ((t + 273.1) / 216.6) ** -11.388,
            ),
        )
    rho = p / (0.2869 * (t + 273.1))
    return p * 1e3, rho, t + 273.1


HEIGHTS = np.concatenate([np.linspace(-500.0, 40_000.0, 163), [10_999.0, 11_001.0, 24_999.0]])


@pytest.mark.slow
def test_matches_published_formulas():
    p, rho, t = glenn_formulas(HEIGHTS)
    state = ATM(HEIGHTS)
    np.testing.assert_allclose(state.pressure, p, rtol=1e-12)
    np.testing.assert_allclose(state.density, rho, rtol=1e-12)
    np.testing.assert_allclose(state.temperature, t, rtol=1e-12)
    np.testing.assert_allclose(state.speed_of_sound, np.sqrt(1.4 * 287.0 * t), rtol=1e-12)


def test_continuous_at_11_km_and_the_documented_jump_at_25_km():
    below, above = ATM.pressure(11_000.0 - 1e-6), ATM.pressure(11_000.0 + 1e-6)
    # 22.65 leaves a 0.05 % step from the rounded coefficients; the misprint 22.56 gives 0.35 %.
    assert float(above / below) == pytest.approx(1.0, abs=1e-3)
    assert float(above / below) * 22.56 / 22.65 < 1.0 - 3e-3
    below, above = ATM.pressure(25_000.0 - 1e-6), ATM.pressure(25_000.0 + 1e-6)
    assert float(below) == pytest.approx(2522.0, rel=1e-3)
    assert float(above) == pytest.approx(2483.0, rel=1e-3)


# Tolerances against the 1976 standard (geometric altitude, `ambiance`): the Glenn model
# is a curve fit; its largest deviations below 20 km were measured at 0.13 % in pressure,
# 0.2 % in density and 0.14 K; in 20-30 km (its upper band starts at 25 km) 3.3 %, 5.1 %
# and 5.1 K.
@pytest.mark.parametrize(
    "band, p_tol, rho_tol, t_tol",
    [((0.0, 20_000.0), 2e-3, 3e-3, 0.2), ((20_000.0, 30_000.0), 0.04, 0.06, 6.0)],
)
def test_close_to_us_standard_atmosphere_1976(band, p_tol, rho_tol, t_tol):
    h = np.linspace(band[0], band[1], 201)
    reference = Atmosphere(h)
    state = ATM(h)
    np.testing.assert_allclose(state.pressure, reference.pressure, rtol=p_tol)
    np.testing.assert_allclose(state.density, reference.density, rtol=rho_tol)
    np.testing.assert_allclose(state.temperature, reference.temperature, atol=t_tol)
    np.testing.assert_allclose(state.speed_of_sound, reference.speed_of_sound, rtol=0.012)


@pytest.mark.slow
def test_jit_vmap_and_finite_gradients_everywhere():
    h = jnp.asarray(np.linspace(-5_000.0, 80_000.0, 1001))
    grad_p = jax.vmap(jax.grad(lambda x: ATM.pressure(x)))(h)
    grad_rho = jax.vmap(jax.grad(lambda x: ATM(x).density))(h)
    assert np.all(np.isfinite(grad_p)) and np.all(np.isfinite(grad_rho))
    jitted = jax.jit(jax.vmap(lambda x: ATM(x).pressure))(h)
    np.testing.assert_allclose(jitted, ATM(h).pressure, rtol=1e-14)


@pytest.mark.parametrize("h", [1_000.0, 8_000.0, 15_000.0, 27_000.0])
def test_gradient_matches_finite_differences(h):
    step = 1e-2
    fd = (ATM.pressure(h + step) - ATM.pressure(h - step)) / (2 * step)
    assert float(jax.grad(ATM.pressure)(h)) == pytest.approx(float(fd), rel=1e-7)
    assert float(jax.grad(ATM.pressure)(h)) < 0.0


def test_altitude_from_pressure_inverts_pressure():
    h = np.concatenate([np.linspace(-300.0, 24_990.0, 300), np.linspace(25_010.0, 40_000.0, 50)])
    np.testing.assert_allclose(ATM.altitude_from_pressure(ATM.pressure(h)), h, atol=1e-6)
