"""Side-load closure, spatial and temporal models (Sec. III;
`docs/model.md#discrete-separation-line`, `docs/model.md#time-correlation`)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import rocket_jax as rj
from rocket_jax.analysis._paper import separation_line
from rocket_jax.analysis._stats import check_loads
from rocket_jax.model._closure import SideLoadClosure, side_load_sigma
from rocket_jax.model._spatial import Direct, Line, draw_loads
from rocket_jax.model._temporal import DEFAULT_CORRELATION_TIME, Held, OrnsteinUhlenbeck, PerStep

DRAWS = 100_000


@pytest.fixture(scope="module")
def sea_level(paper):
    pa = float(paper.atmosphere.pressure(0.0))
    return pa, float(side_load_sigma(pa, paper))


def test_closure_is_eq_36_and_48(paper, sea_level):
    pa, sigma = sea_level
    state = rj.separation_state(pa, paper)
    mean_square = (
        2 * np.pi * 0.03**2 * float(state.radius) ** 2 * (float(state.upstream_pressure) - pa) ** 2
    )
    assert sigma == pytest.approx(np.sqrt(mean_square / 2), rel=1e-12)
    # about 0.78 kN at lift-off, docs/model.md#reference-figures
    assert sigma == pytest.approx(780.0, rel=0.01)


@pytest.mark.slow
def test_table_matches_the_root_solve_and_switches_off_at_the_exit(paper):
    closure = SideLoadClosure.build(paper)
    exit_pa = float(rj.exit_ambient_pressure(paper))
    pressures = np.linspace(exit_pa * 1.0001, 113e3, 97)
    exact = np.array([float(side_load_sigma(p, paper)) for p in pressures[::8]])
    table = np.asarray(jax.vmap(closure.sigma)(jnp.asarray(pressures[::8])))
    np.testing.assert_allclose(table, exact, rtol=1e-7)
    assert float(closure.sigma(exit_pa * 0.999)) == 0.0
    assert float(side_load_sigma(exit_pa * 0.999, paper)) == 0.0


@pytest.mark.slow
@pytest.mark.parametrize("segments", [8, 64, 256])
def test_line_and_direct_agree_in_distribution(paper, sea_level, segments):
    """Amplitude Rayleigh(sigma) (KS p > 0.01), <A^2> within 2 % of Eq. 48 (six standard
    errors at 1e5 draws), direction uniform (KS p > 0.01), for the line and the direct model."""
    pa, sigma = sea_level
    for spatial, seed in ((Line(segments=segments), 1), (Direct(), 2)):
        forces = np.asarray(draw_loads(paper, spatial, jax.random.PRNGKey(seed), DRAWS, pa))
        check = check_loads(forces, sigma)
        assert check.amplitude_ks_pvalue > 0.01, (spatial, check)
        assert check.direction_ks_pvalue > 0.01, (spatial, check)
        assert check.mean_square_ratio == pytest.approx(1.0, abs=0.02), (spatial, check)


@pytest.mark.slow
def test_eq_42_literal_scaling_would_fail(paper, sea_level):
    """With variance sigma_s^2 per segment (Eq. 42 read literally) <A^2> shrinks like
    2 pi / N (`docs/model.md#discrete-separation-line`): the check above has the power to see
    the difference."""
    pa, sigma = sea_level
    line = Line(segments=64)
    forces = np.asarray(draw_loads(paper, line, jax.random.PRNGKey(3), 20_000, pa))
    literal = forces * np.sqrt(2 * np.pi / 64)  # sigma_s instead of sigma_s / sqrt(dphi)
    assert check_loads(literal, sigma).mean_square_ratio == pytest.approx(2 * np.pi / 64, rel=0.05)


@pytest.mark.slow
def test_no_load_once_the_shock_has_left(paper):
    pa = float(paper.atmosphere.pressure(5_000.0))
    forces = draw_loads(paper, Direct(), jax.random.PRNGKey(0), 100, pa)
    assert np.all(np.asarray(forces) == 0.0)


def _ou_paths(temporal, dt, steps, chains):
    def chain(key):
        step_key, init_key = jax.random.split(key)
        carry = temporal.init(init_key, 2, dt)

        def body(carry, n):
            xi, carry = temporal.draw(step_key, n, dt, carry, 2)
            return carry, xi

        return jax.lax.scan(body, carry, jnp.arange(steps))[1]

    return np.asarray(jax.vmap(chain)(jax.random.split(jax.random.PRNGKey(7), chains)))


@pytest.mark.slow
def test_ou_autocorrelation_at_tau_is_one_over_e():
    tau, dt = DEFAULT_CORRELATION_TIME, DEFAULT_CORRELATION_TIME / 10
    paths = _ou_paths(OrnsteinUhlenbeck(), dt, 20_000, 16)  # (chains, steps, 2)
    x = paths - paths.mean(axis=1, keepdims=True)
    lag = 10
    acf = np.mean(x[:, lag:] * x[:, :-lag]) / np.mean(x * x)
    assert abs(acf - np.exp(-1.0)) < 0.05
    assert np.var(paths) == pytest.approx(1.0, abs=0.05)  # stationary from the start
    assert tau == pytest.approx(1 / (2 * np.pi * np.sqrt(3000.0)))


@pytest.mark.slow
def test_ou_substeps_sample_the_same_path():
    """(dt, 2 substeps) and (dt/2, 1 substep) share the noise clock dt/2: the coarse
    samples are every other fine sample, bit for bit."""
    coarse = _ou_paths(OrnsteinUhlenbeck(substeps=2), 1e-3, 50, 2)
    fine = _ou_paths(OrnsteinUhlenbeck(substeps=1), 5e-4, 100, 2)
    np.testing.assert_allclose(coarse, fine[:, ::2], rtol=1e-13)


@pytest.mark.slow
def test_held_draws_change_every_hold_time_only():
    held = Held(hold_time=0.01)
    paths = _ou_paths(held, 1e-3, 40, 1)[0]
    for block in range(4):
        assert np.all(paths[10 * block : 10 * block + 10] == paths[10 * block])
    assert not np.allclose(paths[0], paths[10])
    # dt-independent: the same draws at dt = 0.5 ms
    fine = _ou_paths(held, 5e-4, 80, 1)[0]
    np.testing.assert_array_equal(fine[::2], paths)


@pytest.mark.slow
def test_per_step_draws_depend_only_on_key_and_step():
    paths = _ou_paths(PerStep(), 1e-3, 30, 3)
    again = _ou_paths(PerStep(), 2e-3, 30, 3)
    np.testing.assert_array_equal(paths, again)
    assert np.corrcoef(paths[0, :-1, 0], paths[0, 1:, 0])[0, 1] < 0.5


@pytest.mark.slow
def test_separation_line_for_plots(paper):
    pa = float(paper.atmosphere.pressure(1_000.0))
    phi, s, radius, axial, force = separation_line(paper, Line(64), jax.random.PRNGKey(0), pa)
    assert phi.shape == s.shape == (64,)
    dphi = 2 * np.pi / 64
    expected = (
        radius
        * (rj.separation_state(pa, paper).upstream_pressure - pa)
        * dphi
        * np.array([np.sum(s * np.cos(phi)), np.sum(s * np.sin(phi))])
    )
    np.testing.assert_allclose(force, expected, rtol=1e-12)
    assert 0 < float(axial) < float(paper.nozzle.length)


def test_bad_models_are_refused():
    with pytest.raises(rj.ParameterError, match="segments"):
        Line(segments=2)
    with pytest.raises(rj.ParameterError, match="substeps"):
        OrnsteinUhlenbeck(substeps=0)
