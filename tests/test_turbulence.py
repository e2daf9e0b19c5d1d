"""Dryden turbulence (`model._turbulence`): the MIL-F-8785C intensities and scales against
altitude from the formulas and the table written out here, the exact discretisation
against its integral and the stationary covariance, a long sample's variance and
autocorrelation against the Dryden forms, and the gusts in a flight: their own stream,
every chunking the same, differentiable, read from the file and refused with one line."""

from __future__ import annotations

import dataclasses
import math
import tomllib

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.integrate
from conftest import assert_float32_normals_round_float64

import rocket_jax as rj
from rocket_jax.core._precision import traced_in
from rocket_jax.integrate._flight import fly
from rocket_jax.io import _config as config
from rocket_jax.model._control import sensor_key
from rocket_jax.model._params import ParameterError
from rocket_jax.model._side_force import ConstantSideForce
from rocket_jax.model._state import launch_state
from rocket_jax.model._turbulence import (
    DrydenTurbulence,
    Gust,
    advance_gust,
    gust_key,
    mil_intensities_and_scales,
    stationary_gust,
    step_draws,
    transverse_covariance,
)

FT, KT = 0.3048, 1852.0 / 3600.0


def low_altitude(h_ft, w20_kt):
    """MIL-F-8785C below 1000 ft, in ft and ft/s: (sigma_w, sigma_u), (L_w, L_u)."""
    sigma_w = 0.1 * w20_kt * KT / FT
    factor = 0.177 + 0.000823 * h_ft
    return (sigma_w, sigma_w / factor**0.4), (h_ft, h_ft / factor**1.2)


@pytest.mark.parametrize(
    ("severity", "w20"), [("light", 15.0), ("moderate", 30.0), ("severe", 45.0)]
)
def test_the_mil_intensities_and_scales_against_altitude(severity, w20):
    for h_ft in (10.0, 200.0, 500.0, 1000.0):
        (sw, su), (lw, lu) = low_altitude(h_ft, w20)
        sigma, scale = mil_intensities_and_scales(severity, h_ft * FT)
        np.testing.assert_allclose(sigma, np.array([sw, su]) * FT, rtol=1e-12)
        np.testing.assert_allclose(scale, np.array([lw, lu]) * FT, rtol=1e-12)
    # at 1000 ft the low-altitude forms are isotropic: sigma_u = sigma_w, L_u = L_w = h
    sigma, scale = np.asarray(mil_intensities_and_scales(severity, 1000.0 * FT))
    assert sigma[0] == pytest.approx(sigma[1], rel=1e-12)
    assert scale[1] == pytest.approx(1000.0 * FT, rel=1e-12)
    # below 10 ft as at 10 ft
    np.testing.assert_array_equal(
        mil_intensities_and_scales(severity, 0.0)[0], mil_intensities_and_scales(severity, 3.048)[0]
    )
    # above 2000 ft: L = 1750 ft, sigma from the table (1750 -> 3750 ft, 15 000 ft)
    table = {"light": (6.9, 7.4, 4.6), "moderate": (9.6, 10.6, 8.0), "severe": (17.6, 23.0, 22.1)}
    at_1750, at_3750, at_15000 = table[severity]
    at_2000 = at_1750 + (at_3750 - at_1750) * 250.0 / 2000.0
    sigma, scale = mil_intensities_and_scales(severity, 2000.0 * FT)
    np.testing.assert_allclose(sigma, [at_2000 * FT] * 2, rtol=1e-12)
    np.testing.assert_allclose(scale, [1750.0 * FT] * 2, rtol=1e-12)
    sigma, _ = mil_intensities_and_scales(severity, 15000.0 * FT)
    np.testing.assert_allclose(sigma, [at_15000 * FT] * 2, rtol=1e-12)
    # between 1000 and 2000 ft, halfway: the mean of both ends
    (sw, _), _ = low_altitude(1000.0, w20)
    sigma, scale = mil_intensities_and_scales(severity, 1500.0 * FT)
    np.testing.assert_allclose(sigma, [0.5 * (sw + at_2000) * FT] * 2, rtol=1e-12)
    np.testing.assert_allclose(scale, [0.5 * (1000.0 + 1750.0) * FT] * 2, rtol=1e-12)


def test_given_values_replace_the_severity_at_every_altitude():
    turbulence = DrydenTurbulence(sigma=2.0, scale_length=300.0)
    for altitude in (0.0, 500.0, 5000.0):
        sigma, scale = turbulence.intensities_and_scales(altitude)
        np.testing.assert_array_equal(sigma, [2.0, 2.0])
        np.testing.assert_array_equal(scale, [300.0, 300.0])


@pytest.mark.parametrize("x", [1e-9, 1e-4, 0.1, 0.249999, 0.25, 0.250001, 1.0, 3.0, 40.0])
def test_the_step_covariance_is_its_integral_and_keeps_the_stationary_covariance(x):
    """Q = 2 int_0^(x/2) e^(-2r) [[1, r], [r, r^2]] dr (quadrature), and with
    Phi = e^(-x/2) [[1, 0], [x/2, 1]]: Phi P Phi' + Q = P for P = [[1, 1/2], [1/2, 1/2]],
    to 1e-14 on both sides of the series' threshold (x = 0.25)."""
    q11, q12, q22 = (float(v) for v in transverse_covariance(jnp.asarray(x)))
    tau = x / 2
    for value, power in ((q11, 0), (q12, 1), (q22, 2)):
        exact = scipy.integrate.quad(
            lambda r, k=power: 2 * math.exp(-2 * r) * r**k, 0, tau, epsabs=0, epsrel=1e-13
        )[0]
        assert value == pytest.approx(exact, rel=1e-12, abs=1e-300)
    phi = math.exp(-tau) * np.array([[1.0, 0.0], [tau, 1.0]])
    p = np.array([[1.0, 0.5], [0.5, 0.5]])
    q = np.array([[q11, q12], [q12, q22]])
    np.testing.assert_allclose(phi @ p @ phi.T + q, p, rtol=0, atol=1e-14)


CHAINS, STEPS = 4000, 400


@pytest.fixture(scope="module")
def long_sample():
    """4000 independent gust histories of 400 steps at V = 100 m/s, L = 200 m, dt = 20 ms
    (a dt = 0.01), each from the stationary field: their body gusts (chains, steps, 3)."""
    turbulence = DrydenTurbulence(sigma=2.0, scale_length=200.0)
    keys = jax.vmap(lambda i: gust_key(jax.random.fold_in(jax.random.PRNGKey(11), i)))(
        jnp.arange(CHAINS)
    )

    @jax.jit
    def chain(key):
        def step(gust, k):
            gust = advance_gust(turbulence, gust, 1000.0, 100.0, 0.02, step_draws(key, k + 1))
            return gust, gust.velocity

        return jax.lax.scan(step, stationary_gust(turbulence, key, 1000.0), jnp.arange(STEPS))[1]

    return np.asarray(jax.vmap(chain)(keys))


def test_a_long_sample_has_the_dryden_variance_and_autocorrelation(long_sample):
    """Over 4000 independent chains: the variance is sigma^2 = 4 and the autocorrelation
    at the distances xi = 0.5 L, L, 2 L and 3 L flown is exp(-xi / L) (longitudinal) and
    exp(-xi / L) (1 - xi / (2 L)) (transverse), each within 4 standard errors of the
    chains' spread (one product per chain at a fixed pair of steps: independent)."""
    sigma2, start = 4.0, 100
    for lag in (0, 50, 100, 200, 299):
        xi = lag * 0.01  # in units of L
        products = long_sample[:, start] * long_sample[:, start + lag]
        expected = sigma2 * np.array(
            [math.exp(-xi), math.exp(-xi) * (1 - xi / 2), math.exp(-xi) * (1 - xi / 2)]
        )
        mean = products.mean(axis=0)
        stderr = products.std(axis=0, ddof=1) / math.sqrt(CHAINS)
        assert np.all(np.abs(mean - expected) < 4 * stderr), (lag, mean, expected, stderr)


@pytest.mark.parametrize("rate_dt", [1e-4, 0.4, 1.5, 20.0])
def test_the_variance_does_not_depend_on_the_step(rate_dt):
    """Propagating the filters' covariance through `advance_gust` (its linear map and its
    noise, read off by differentiating in the state and the draws) keeps the stationary
    covariance for any a dt: the variance of the gust does not depend on dt."""
    turbulence = DrydenTurbulence(sigma=1.0, scale_length=1.0)
    start = Gust(jnp.zeros(5), jnp.zeros(3))

    def out(filters, draws):
        return advance_gust(turbulence, Gust(filters, start.velocity), 0.0, rate_dt, 1.0, draws)

    a = np.asarray(jax.jacobian(lambda f: out(f, jnp.zeros(5)).filters)(jnp.zeros(5)))
    b = np.asarray(jax.jacobian(lambda n: out(jnp.zeros(5), n).filters)(jnp.zeros(5)))
    p = np.zeros((5, 5))
    p[0, 0] = 1.0
    for i in (1, 3):
        p[i : i + 2, i : i + 2] = [[1.0, 0.5], [0.5, 0.5]]
    np.testing.assert_allclose(a @ p @ a.T + b @ b.T, p, atol=1e-13)


def test_the_step_draws_are_standard_normal_and_independent():
    """40 000 draws (8000 steps x 5) of one gust key: mean 0 and variance 1 within 4
    standard errors, a Kolmogorov-Smirnov test against the normal (p > 1e-3), and no
    correlation between the five draws of a step or successive steps (|r| < 4 / sqrt(n))."""
    import scipy.stats

    key = gust_key(jax.random.PRNGKey(9))
    draws = np.asarray(jax.vmap(lambda k: step_draws(key, k))(jnp.arange(8000)))
    flat = draws.ravel()
    assert abs(flat.mean()) < 4 / math.sqrt(flat.size)
    assert abs(flat.var() - 1.0) < 4 * math.sqrt(2 / flat.size)
    assert scipy.stats.kstest(flat, "norm").pvalue > 1e-3
    bound = 4 / math.sqrt(draws.shape[0])
    correlation = np.corrcoef(draws.T)
    assert np.all(np.abs(correlation - np.eye(5)) < bound)
    lagged = [np.corrcoef(draws[:-1, j], draws[1:, j])[0, 1] for j in range(5)]
    assert np.all(np.abs(lagged) < bound)


def test_the_gust_stream_is_its_own():
    """The gust key differs from the sensor key, from `split` and from the first `fold_in`s
    of the realization key, for several keys."""
    for seed in range(5):
        key = jax.random.fold_in(jax.random.PRNGKey(seed), 3)
        own = np.asarray(gust_key(key)).tolist()
        others = [np.asarray(sensor_key(key)).tolist()]
        others += [np.asarray(k).tolist() for k in jax.random.split(key)]
        others += [np.asarray(jax.random.fold_in(key, i)).tolist() for i in range(64)]
        assert own not in others


GRID = rj.TimeGrid(dt=1e-3, t_final=1.5, save_every=50)


NO_OUTPUT = rj.EnsembleOutput(slice_times=(), keep=())
"""The ensembles' output; with `GRID`, one float64 program for the chunking and precision
tests."""


@pytest.fixture(scope="module")
def gusty():
    params = rj.load_params("examples/finned_gimbal.toml")
    return dataclasses.replace(params, turbulence=DrydenTurbulence(sigma=3.0, scale_length=150.0))


def flight_of(params, key, grid=GRID):
    return fly(
        params,
        ConstantSideForce(jnp.zeros(2), key=key),
        launch_state(params),
        jnp.asarray(grid.dt),
        grid.n_steps,
        grid.save_every,
    )


@pytest.mark.slow
def test_the_flight_carries_unit_variance_filters_and_feels_the_gusts(gusty):
    """300 flights on their own keys: the saved transverse gusts have variance sigma^2
    at every saved time (pooled over 2 axes and 30 times; the filters keep their
    variance whatever the airspeed, 3 standard errors), the first gust is the field the
    flight starts in, and the vehicle drifts with them: a spread about the still air's
    drift, unbiased (gusts of zero mean; within 4 standard errors)."""
    keys = jax.vmap(lambda i: jax.random.fold_in(jax.random.PRNGKey(5), i))(jnp.arange(300))
    trajectory = jax.jit(jax.vmap(lambda k: flight_of(gusty, k)))(keys)
    gusts = np.asarray(trajectory.state.gust.velocity)  # (300, 31, 3)
    per_time = np.var(gusts[:, :, 1:], axis=0).mean(axis=1)  # (31,)
    assert np.mean(per_time) == pytest.approx(9.0, rel=3 * math.sqrt(2 / (300 * 2 * 6)))
    first = stationary_gust(gusty.turbulence, gust_key(keys[0]), 0.0)
    np.testing.assert_allclose(trajectory.state.gust.velocity[0, 0], first.velocity, rtol=1e-14)
    drift = np.asarray(trajectory.state.position[:, -1, 1:])
    quiet = flight_of(dataclasses.replace(gusty, turbulence=None), keys[0])
    quiet_drift = np.asarray(quiet.state.position[-1, 1:])
    spread = np.std(drift, axis=0, ddof=1)
    assert np.all(spread > 1e-3)  # about 1 cm here; the still air's drift is the same for every key
    assert np.all(np.abs(drift.mean(axis=0) - quiet_drift) < 4 * spread / math.sqrt(300))


def _steps_that_change_the_gust(params):
    grid = rj.TimeGrid(dt=1e-3, t_final=0.1, save_every=1)
    gusts = np.asarray(flight_of(params, jax.random.PRNGKey(1), grid).state.gust.velocity)
    return (np.flatnonzero(np.any(np.diff(gusts, axis=0) != 0.0, axis=1)) + 1).tolist()


def test_the_default_update_rate_holds_the_gust_between_updates(gusty):
    """The default `update_hz = 100` at dt = 1 ms: the gust changes at every tenth step
    only (the filters advanced over 10 ms at once, with the draws of the update's
    index); a rate of 1 / dt or more changes it at every step."""
    assert float(gusty.turbulence.update_hz) == 100.0
    assert _steps_that_change_the_gust(gusty) == list(range(10, 101, 10))
    assert float(gusty.turbulence.update_steps(1e-3)) == 10
    every = dataclasses.replace(gusty.turbulence, update_hz=2000.0)
    assert float(every.update_steps(1e-3)) == 1
    assert _steps_that_change_the_gust(dataclasses.replace(gusty, turbulence=every)) == list(
        range(1, 101)
    )


def test_an_unset_update_rate_is_refused():
    with pytest.raises(ParameterError, match="turbulence.update_hz = None is not allowed"):
        DrydenTurbulence(update_hz=None)


@pytest.mark.slow
def test_every_chunking_draws_the_same_gusts(gusty):
    """The ensemble with turbulence gives the same bits in one chunk and in two, and
    other bits with the gusts' intensity at zero (the same program, `GRID`'s
    float64 one of the precision test below)."""
    runs = [
        rj.run_ensemble(
            gusty,
            200,
            seed=3,
            grid=GRID,
            output=NO_OUTPUT,
            execution=rj.Execution(chunk_size=size),
        )
        for size in (200, 100)
    ]
    np.testing.assert_array_equal(runs[0].mean, runs[1].mean)
    np.testing.assert_array_equal(runs[0].std, runs[1].std)
    calm = dataclasses.replace(gusty.turbulence, sigma=0.0)
    quiet = rj.run_ensemble(
        dataclasses.replace(gusty, turbulence=calm),
        200,
        seed=3,
        grid=GRID,
        output=NO_OUTPUT,
    )
    assert not np.array_equal(quiet.std, runs[0].std)


@pytest.mark.slow
def test_the_drift_is_differentiable_in_the_intensity(gusty):
    """d(lateral position at 1 s)/d(sigma) on one key: forward-mode AD against a central
    difference (the gust is linear in sigma, the flight smooth in it)."""
    grid = rj.TimeGrid(dt=1e-3, t_final=1.0, save_every=1000)
    key = jax.random.fold_in(jax.random.PRNGKey(2), 0)

    def drift(sigma):
        params = dataclasses.replace(
            gusty, turbulence=dataclasses.replace(gusty.turbulence, sigma=sigma)
        )
        return flight_of(params, key, grid).state.position[-1, 2]

    drift = jax.jit(drift)
    value, derivative = jax.jvp(drift, (jnp.asarray(3.0),), (jnp.asarray(1.0),))
    h = 1e-3
    difference = (drift(jnp.asarray(3.0 + h)) - drift(jnp.asarray(3.0 - h))) / (2 * h)
    assert abs(float(value)) > 1e-4
    assert float(derivative) == pytest.approx(float(difference), rel=1e-5)


def test_the_table_reads_sets_and_dumps_the_turbulence(tmp_path):
    path = tmp_path / "gusty.toml"
    text = open("examples/finned_gimbal.toml").read()
    path.write_text(text + '\n[turbulence]\nseverity = "severe"\nsigma = 1.5\n')
    params = config.load_params(path)
    assert params.turbulence.severity == "severe" and float(params.turbulence.sigma) == 1.5
    assert "turbulence.sigma" in rj.field_names(params)
    again = config.from_table(tomllib.loads(config.dump(params)))
    assert again.turbulence == params.turbulence
    assert "turbulence" not in config.dump(rj.load_params("examples/finned_gimbal.toml"))


@pytest.mark.parametrize(
    ("table", "message"),
    [
        ('[turbulence]\nseverity = "gale"\n', "turbulence.severity = 'gale' is not allowed"),
        ("[turbulence]\nsigma = -1.0\n", "turbulence.sigma"),
        ("[turbulence]\nscale_length = 0.0\n", "turbulence.scale_length"),
        ("[turbulence]\nupdate_hz = -5.0\n", "turbulence.update_hz"),
        ("[turbulence]\nupdate_hz = 0.0\n", "turbulence.update_hz"),
        ("[turbulence]\ngusts = 1.0\n", "unknown key turbulence.gusts"),
    ],
)
def test_bad_turbulence_is_refused_with_one_line(tmp_path, table, message):
    path = tmp_path / "bad.toml"
    path.write_text(open("examples/finned_gimbal.toml").read() + "\n" + table)
    with pytest.raises(ParameterError, match=message.replace("(", r"\(")):
        config.load_params(path)


def test_turbulence_needs_the_aerodynamics():
    with pytest.raises(ParameterError, match="turbulence acts through the aerodynamic"):
        rj.RocketParams(turbulence=DrydenTurbulence())


def test_float32_draws_the_float64_gusts_rounded():
    """In a float32 program each gust normal comes from the top 23 bits of the same
    32-bit word (`kernels.normal_of_words`): it differs from the float64 normal by that
    truncation of the uniform (below 2^-22 on [-1, 1), at most sqrt(pi / 2)
    exp(x^2 / 2) 2^-22 in x; the bound below takes twice that) and float32 rounding,
    and each of a step's five normals keeps its place."""
    key = gust_key(jax.random.PRNGKey(3))
    draw = jax.jit(jax.vmap(lambda step: step_draws(key, step)))
    steps = np.arange(4000, dtype=np.int32)
    double = np.asarray(draw(steps))
    with traced_in("float32"):
        single = np.asarray(draw(steps))
    assert_float32_normals_round_float64(single, double)


@pytest.mark.slow
def test_a_float32_ensemble_with_gusts_keeps_the_float64_spread(gusty):
    """The same 100 realizations in both precisions (a paired comparison: the same
    draws, rounded): the spread of every varying variable at the saved times agrees
    to 1e-3 relative (measured: 1.7e-5; different draws would differ by about
    1 / sqrt(200), 7 %)."""
    runs = {
        precision: rj.run_ensemble(gusty, 100, 4, grid=GRID, output=NO_OUTPUT, precision=precision)
        for precision in ("float64", "float32")
    }
    double, single = runs["float64"].std, runs["float32"].std
    spread = double > 1e-3 * np.abs(runs["float64"].mean) + 1e-12
    relative = np.abs(single[spread] - double[spread]) / double[spread]
    assert spread.sum() > 100 and relative.max() < 1e-3, relative.max()
