"""Variance attribution (analysis._attribution, ensemble._derivatives): a closed-form case,
the AD derivatives against finite differences, and the issue's acceptance case: mass
(normal, 12 kg) and chamber pressure (normal, 70 kPa), side loads off, from a parameter
file through `rocket-jax ensemble`."""

import json

import numpy as np
import pytest

import rocket_jax as rj
from rocket_jax.analysis._attribution import attribute_variance
from rocket_jax.cli import main
from rocket_jax.io._attribution import attribution_summary
from rocket_jax.model._state import VARIABLES

X = VARIABLES.index("X_m")
VX = VARIABLES.index("vX_m_s")
GRID = rj.TimeGrid(0.01, 25.0, 10)
N = 2000
"""Realizations of the acceptance case. The relative standard error of a variance from N
normal samples is sqrt(2 / N) = 3.2 %; the test allows 4 combined standard errors (13 %
of the variance), while leaving out either input (43 % and 57 % of it) or a factor 1.1
on a derivative (a 20 % change) would fail."""


def test_closed_form_linear_effects():
    """y = a p_1 + b p_2 + c xi (independent normal p_1, p_2, xi): the linearized
    variance is a^2 var(p_1) + b^2 var(p_2) with the sample variances, the shares follow,
    the regression finds a and b, the Monte Carlo variance adds c^2, and its standard
    error matches sqrt(2 / N) var for normal outputs."""
    rng = np.random.default_rng(0)
    n, a, b, c = 40_000, 3.0, -0.5, 2.0
    draws = rng.normal([10.0, 100.0], [1.0, 4.0], size=(n, 2))
    noise = rng.normal(size=n)
    y = a * draws[:, 0] + b * draws[:, 1] + c * noise
    outputs = np.stack([y, 2 * draws[:, 0]], axis=1)
    derivatives = np.tile(np.array([[a, b], [2.0, 0.0]]), (50, 1, 1))
    result = attribute_variance(
        outputs, draws, derivatives, time=1.0, parameters=("p1", "p2"), variables=("y", "w")
    )
    var = draws.var(axis=0, ddof=1)
    terms = np.array([a**2 * var[0], b**2 * var[1]])
    np.testing.assert_allclose(result.linearized_variance[0], terms.sum(), rtol=1e-12)
    np.testing.assert_allclose(result.share[0], terms / terms.sum(), rtol=1e-12)
    np.testing.assert_allclose(result.share[1], [1.0, 0.0])
    np.testing.assert_allclose(result.derivative_stderr, 0.0, atol=1e-12)
    se_slope = c / np.sqrt(n * var)  # OLS standard errors of the slopes
    assert np.all(np.abs(result.regression_coefficient[0] - [a, b]) < 4 * se_slope)
    expected_var = terms.sum() + c**2
    se = np.sqrt(2 / n) * expected_var
    assert abs(result.monte_carlo_variance[0] - expected_var) < 4 * se
    np.testing.assert_allclose(result.monte_carlo_variance_stderr[0], se, rtol=0.05)
    assert result.regression_r2[1] == pytest.approx(1.0)
    summary = attribution_summary(result)
    assert summary["variance_share_at_end"]["w"] == {"p1": 1.0, "p2": 0.0}


def test_derivatives_that_change_sign_still_count():
    """y = s a p with s = +-1 at random (a derivative whose sign depends on the
    realization, like dY/dp with side loads): Var(y) = a^2 var(p) although the mean
    derivative is about 0; the linearized variance, from the mean square, equals it."""
    rng = np.random.default_rng(1)
    n, a = 40_000, 2.0
    sign = rng.choice([-1.0, 1.0], size=n)
    draws = rng.normal(0.0, 3.0, size=(n, 1))
    outputs = (sign * a * draws[:, 0])[:, None]
    derivatives = (sign[:200] * a)[:, None, None]
    result = attribute_variance(
        outputs, draws, derivatives, time=1.0, parameters=("p",), variables=("y",)
    )
    np.testing.assert_allclose(result.linearized_variance, a**2 * draws.var(ddof=1), rtol=1e-12)
    se = np.sqrt(2 / n) * a**2 * 9.0
    assert abs(result.monte_carlo_variance[0] - a**2 * 9.0) < 4 * se
    assert abs(result.derivative[0, 0]) < 4 * a / np.sqrt(200)
    assert abs(result.regression_coefficient[0, 0]) < 0.1  # a regression sees no effect


@pytest.mark.slow
def test_derivatives_match_finite_differences(paper):
    """The AD Jacobian of one realization (side loads off) against central differences
    of `simulate` with the mass and the chamber pressure moved by h. The fixed-step flight
    is piecewise smooth in its inputs (C_D(M) has knots; a knot crossing moves from one
    step to the next): differences over 0.5 kg were off by 3e-4 relative, over 0.02 kg
    they agreed to 1e-8 (measured), so h is small."""
    dispersion = rj.Dispersion(
        ("vehicle.mass", "chamber.pressure"), (rj.Normal(12.0), rj.Normal(7e4))
    )
    draws = dispersion.sample(paper, 0, 3)
    jac = rj.dispersion_derivatives(
        paper,
        dispersion,
        draws,
        [1],
        seed=0,
        grid=GRID,
        side_load=rj.SideLoadSpec(spatial=rj.Off()),
    )[0]
    at = paper
    for k, name in enumerate(dispersion.fields):
        at = rj.with_value(at, name, draws[1, k])
    for k, (name, h) in enumerate([("vehicle.mass", 0.01), ("chamber.pressure", 50.0)]):
        ends = [
            np.asarray(
                rj.simulate(rj.with_value(at, name, draws[1, k] + s * h), GRID).state.as_array()[-1]
            )
            for s in (1, -1)
        ]
        fd = (ends[0] - ends[1]) / (2 * h)
        np.testing.assert_allclose(jac[[X, VX], k], fd[[X, VX]], rtol=1e-6)


@pytest.mark.slow
def test_derivative_blocks_and_the_flight_to_one_time(paper):
    """m = 60 realizations (two derivative blocks, the second one padded) with side
    loads and a closure-changing input, at a time before the end: the Jacobians equal
    `jax.jacfwd` of the whole saved flight, one realization at a time (the path before
    the flights stopped at the requested time and the blocks were spread over devices)
    to 1e-8 relative (a single lane rounds differently from a vmapped block: measured
    1.6e-10 on the attitude's derivatives, whose values are near 1e-8 rad/kg), and are the
    same numbers whether the blocks run on one replica or two."""
    import jax
    import jax.numpy as jnp

    from rocket_jax.ensemble._derivatives import DERIVATIVE_BLOCK
    from rocket_jax.ensemble._engine import BLOCK, make_runner
    from rocket_jax.ensemble._realizations import Realizations

    grid = rj.TimeGrid(0.01, 4.0, 10)
    dispersion = rj.Dispersion(
        ("vehicle.mass", "chamber.pressure"), (rj.Normal(12.0), rj.Normal(7e4))
    )
    draws = dispersion.sample(paper, 3, 80)
    indices = np.arange(5, 65)
    assert DERIVATIVE_BLOCK < indices.size < 2 * DERIVATIVE_BLOCK
    spec = rj.SideLoadSpec()
    common = dict(seed=3, grid=grid, side_load=spec, time=2.5)
    jac = rj.dispersion_derivatives(paper, dispersion, draws, indices, **common)
    device = jax.devices()[0]
    twice = rj.LocalDevices((device, device))
    again = rj.dispersion_derivatives(paper, dispersion, draws, indices, executor=twice, **common)
    np.testing.assert_array_equal(jac, again)

    runner = make_runner(
        paper, Realizations.of_seed(spec, 80, 3, BLOCK), grid, dispersion=dispersion
    )

    @jax.jit  # one compiled reference for the three realizations
    def reference_jacobian(values, i):
        return jax.jacfwd(lambda v: runner.realization(i, v).state.as_array()[25])(values)

    for row, i in [(0, 5), (37, 42), (59, 64)]:
        reference = reference_jacobian(jnp.asarray(draws[i]), jnp.asarray(i))
        np.testing.assert_allclose(jac[row], np.asarray(reference), rtol=1e-8)


@pytest.fixture(scope="module")
def acceptance(tmp_path_factory):
    folder = tmp_path_factory.mktemp("attribution")
    config = folder / "dispersion.toml"
    config.write_text(
        "[dispersion]\n"
        '"vehicle.mass" = { distribution = "normal", std = 12.0 }\n'
        '"chamber.pressure" = { distribution = "normal", std = 70000.0 }\n'
    )
    out = folder / "out"
    argv = ["ensemble", "--config", str(config), "--side-load", "off", "--n", str(N)]
    argv += ["--dt", "0.01", "--no-progress", "--out", str(out)]
    assert main(argv) == 0
    return json.loads((out / "summary.json").read_text()), out


@pytest.mark.slow
def test_mass_and_pressure_dispersion_matches_the_linearized_estimate(acceptance):
    """The issue's acceptance case: std X(25 s) of the ensemble equals the linearized
    estimate from the model's own AD derivatives within sampling error (N = 2000), and
    the variance shares are reported (they sum to 1, AD and regression agree)."""
    summary, out = acceptance
    entry = summary["dispersion"]
    assert entry["time_s"] == 25.0 and entry["usable_realizations"] == N
    for name in ("X_m", "vX_m_s"):
        variance = entry["variance_at_end"][name]
        se = np.hypot(variance["monte_carlo_stderr"], variance["linearized_stderr"])
        assert abs(variance["monte_carlo"] - variance["linearized"]) < 4 * se, name
        assert variance["monte_carlo_stderr"] / variance["monte_carlo"] < 0.05
        shares = entry["variance_share_at_end"][name]
        regression = entry["regression_share_at_end"][name]
        assert sum(shares.values()) == pytest.approx(1.0)
        assert all(0.3 < share < 0.7 for share in shares.values())  # both inputs matter
        for parameter in shares:
            assert abs(shares[parameter] - regression[parameter]) < 0.05
        assert variance["regression_r2"] > 0.99  # side loads off: nearly linear
    statistics = np.load(out / "statistics.npz")
    std_x = statistics["std"][-1, X]
    assert std_x**2 == pytest.approx(entry["variance_at_end"]["X_m"]["monte_carlo"], rel=1e-9)
    lateral = entry["variance_share_at_end"]["Y_m"]
    assert lateral == {"vehicle.mass": None, "chamber.pressure": None}  # Y does not vary
    assert (out / "tornado.png").stat().st_size > 10_000
