"""Dispersions (model._dispersion): distributions, their key stream, range checks, the
parameter-file and command-line forms, the ensemble with draws, launch attitude,
drag.scale and side loads off. The variance attribution is in test_attribution.py."""

import json
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import rocket_jax as rj
from rocket_jax.io import _config as config
from rocket_jax.io._dispersion import distribution_from_text
from rocket_jax.model import _kernels as kernels
from rocket_jax.model._attitude import rotation_matrix
from rocket_jax.model._dispersion import (
    Dispersion,
    LogNormal,
    Normal,
    TruncatedNormal,
    Uniform,
    dispersion_root,
)
from rocket_jax.model._spatial import Off

GRID = rj.TimeGrid(0.01, 2.0, 10)
NO_OUTPUT = rj.EnsembleOutput((), ())
DRAWS = 20_000
MASS_AND_LENGTH = Dispersion(
    ("vehicle.mass", "separation.interaction_length"), (Normal(5.0), LogNormal(0.3))
)
"""The dispersion of the common-random-numbers test and of the ensemble command (its
parameter file's mass, its --disperse'd L_s), flown on `GRID` with slices at 1 and 2 s
and the first 6 realizations kept by both: one compiled block program."""
SIX_KEPT = rj.EnsembleOutput(slice_times=(1.0, 2.0), keep=tuple(range(6)))


def sample(distribution, n=DRAWS, field="vehicle.mass", params=None):
    params = rj.presets.paper() if params is None else params
    return Dispersion((field,), (distribution,)).sample(params, 3, n)[:, 0]


# ------------------------------------------------------------------ distributions


@pytest.mark.slow
def test_normal_moments_around_the_nominal_value_or_the_given_mean():
    """N = 20 000: the sample mean's standard error is std / 141, the std's std / 200;
    4 standard errors either way (a false alarm about once in 16 000)."""
    for mean, centre in [(None, 1200.0), (1100.0, 1100.0)]:
        draws = sample(Normal(12.0, mean))
        assert abs(draws.mean() - centre) < 4 * 12.0 / np.sqrt(DRAWS)
        assert abs(draws.std(ddof=1) / 12.0 - 1) < 4 / np.sqrt(2 * DRAWS)


@pytest.mark.slow
def test_uniform_lognormal_and_truncated_normal_laws():
    draws = sample(Uniform(1000.0, 1400.0))
    assert draws.min() >= 1000.0 and draws.max() < 1400.0
    width = 400.0
    assert abs(draws.mean() - 1200.0) < 4 * width / np.sqrt(12 * DRAWS)
    # lognormal: log of the draws is normal(log median, sigma)
    logs = np.log(sample(LogNormal(0.2, 0.03), field="separation.interaction_length"))
    assert abs(logs.mean() - np.log(0.03)) < 4 * 0.2 / np.sqrt(DRAWS)
    assert abs(logs.std(ddof=1) / 0.2 - 1) < 4 / np.sqrt(2 * DRAWS)
    # truncated normal, symmetric bounds at +-1 std: mean at the centre, std known in
    # closed form: sqrt(1 - 2 phi(1) / (2 Phi(1) - 1)) std = 0.5377 std
    draws = sample(TruncatedNormal(0.05, 0.95, 1.05), field="drag.scale")
    assert draws.min() >= 0.95 and draws.max() <= 1.05
    phi1 = np.exp(-0.5) / np.sqrt(2 * np.pi)
    std = 0.05 * np.sqrt(1 - 2 * phi1 / 0.6826894921370859)
    assert abs(draws.mean() - 1.0) < 4 * std / np.sqrt(DRAWS)
    assert abs(draws.std(ddof=1) / std - 1) < 0.02


def test_distribution_checks():
    for build in (
        lambda: Normal(0.0),
        lambda: Normal(-1.0),
        lambda: Uniform(2.0, 1.0),
        lambda: LogNormal(0.2, -0.03),
        lambda: TruncatedNormal(0.1, 1.1, 0.9),
        lambda: Normal(float("nan")),
    ):
        with pytest.raises(rj.ParameterError):
            build()


# --------------------------------------------------------------------- key stream


@pytest.mark.slow
def test_the_dispersion_root_is_no_realization_key():
    """Side-load keys are fold_in(root, i) = Threefry(root; (0, i)); the dispersion root
    is Threefry(root; (1, 0)): a permutation of the counter, so it differs from every
    realization key (checked for the first 10^5 and with jax.random's own fold_in)."""
    root = jax.random.PRNGKey(11)
    mine = np.asarray(dispersion_root(root))
    keys = np.asarray(jax.vmap(lambda i: kernels.fold_in(root, i))(jnp.arange(100_000)))
    assert not np.any(np.all(keys == mine, axis=1))
    assert np.array_equal(keys[7], np.asarray(jax.random.fold_in(root, 7)))


@pytest.mark.slow
def test_a_fields_draws_do_not_depend_on_the_other_dispersed_fields():
    params = rj.presets.paper()
    alone = Dispersion(("vehicle.mass",), (Normal(12.0),)).sample(params, 5, 300)
    both = Dispersion(("chamber.pressure", "vehicle.mass"), (Normal(7e4), Normal(12.0))).sample(
        params, 5, 300
    )
    assert np.array_equal(alone[:, 0], both[:, 1])
    other_seed = Dispersion(("vehicle.mass",), (Normal(12.0),)).sample(params, 6, 300)
    assert not np.any(other_seed == alone)


@pytest.mark.slow
def test_common_random_numbers_with_and_without_dispersion(paper):
    """L_s scales the side load and nothing else: at lift-off (the same state with or
    without dispersion; the mass, dispersed too, does not enter the side load) each
    realization's side force is its nominal force times L_s,i / L_s: the same standard
    normals, with the realization's own draw."""
    dispersion = MASS_AND_LENGTH
    plain = rj.run_ensemble(paper, 150, 4, grid=GRID, output=SIX_KEPT)
    dispersed = rj.run_ensemble(paper, 150, 4, grid=GRID, output=SIX_KEPT, dispersion=dispersion)
    ratio = np.asarray(dispersed.kept.side_force[:, 0]) / np.asarray(plain.kept.side_force[:, 0])
    expected = dispersed.draws[:6, 1] / float(paper.separation.interaction_length)
    np.testing.assert_allclose(ratio, expected[:, None] * np.ones(2), rtol=1e-12)
    assert np.ptp(expected) > 0.1  # the draws differ between realizations
    np.testing.assert_array_equal(
        dispersed.draws, dispersion.sample(paper, 4, 150)
    )  # the saved draws are the flown ones


# ------------------------------------------------------------------- range checks


def test_a_bad_draw_names_the_field_the_distribution_and_the_first_bad_realization(paper):
    dispersion = Dispersion(("nozzle.half_angle_deg",), (Uniform(60.0, 95.0),))
    draws = dispersion.sample(paper, 0, 500)[:, 0]
    first = int(np.argmax(draws >= 90.0))
    assert draws[first] >= 90.0 and first > 0
    with pytest.raises(rj.ParameterError) as error:
        rj.run_ensemble(paper, 500, 0, grid=GRID, output=NO_OUTPUT, dispersion=dispersion)
    message = str(error.value)
    assert message.startswith(f"dispersion: realization {first} draws nozzle.half_angle_deg = ")
    assert "from uniform(low=60, high=95)" in message
    assert "nozzle.half_angle_deg" in message.split(": ", 2)[2] and "< 90.0" in message


def test_draws_that_burn_the_whole_mass_are_an_error_not_a_nan(paper):
    dispersion = Dispersion(("vehicle.mass",), (Normal(300.0),))
    with pytest.raises(rj.ParameterError, match=r"realization \d+ draws vehicle.mass = .* burns"):
        rj.run_ensemble(paper, 1000, 0, grid=GRID, output=NO_OUTPUT, dispersion=dispersion)


def test_an_unknown_field_is_an_error(paper):
    with pytest.raises(rj.ParameterError, match="unknown parameter 'vehicle.mas'"):
        rj.run_ensemble(
            paper,
            10,
            grid=GRID,
            output=NO_OUTPUT,
            dispersion=Dispersion(("vehicle.mas",), (Normal(1.0),)),
        )
    with pytest.raises(rj.ParameterError, match="repeat"):
        Dispersion(("vehicle.mass", "vehicle.mass"), (Normal(1.0), Normal(2.0)))


# ----------------------------------------------------------------- files and flags


def test_parameter_file_table(tmp_path, paper):
    path = tmp_path / "d.toml"
    path.write_text(
        "[dispersion]\n"
        '"vehicle.mass" = { distribution = "normal", std = 12.0 }\n'
        '"chamber.pressure" = { distribution = "uniform", low = 6.9e6, high = 7.1e6 }\n'
        '"separation.interaction_length" = { distribution = "lognormal", median = 0.03, '
        "sigma = 0.2 }\n"
        '"drag.scale" = { distribution = "truncnormal", std = 0.05, low = 0.9, high = 1.1 }\n'
    )
    table = config.read(path)
    assert config.load_params(path) == paper  # the parameters are untouched
    dispersion = config.dispersion_from_table(table, paper)
    assert dispersion.as_table() == {
        "vehicle.mass": {"distribution": "normal", "std": 12.0},
        "chamber.pressure": {"distribution": "uniform", "low": 6.9e6, "high": 7.1e6},
        "separation.interaction_length": {
            "distribution": "lognormal",
            "sigma": 0.2,
            "median": 0.03,
        },
        "drag.scale": {"distribution": "truncnormal", "std": 0.05, "low": 0.9, "high": 1.1},
    }


@pytest.mark.parametrize(
    "entry, match",
    [
        ('"vehicle.mass" = { distribution = "gauss", std = 1.0 }', "distribution = 'gauss'"),
        ('"vehicle.mass" = { distribution = "normal", sd = 1.0 }', "unknown key 'sd'"),
        ('"vehicle.mass" = { distribution = "normal", std = "a" }', "must be a number"),
        ('"vehicle.mass" = { distribution = "normal" }', "normal needs std"),
        ('"vehicle.mas" = { distribution = "normal", std = 1.0 }', "unknown parameter"),
        ('"vehicle.mass" = 3.0', "must be an inline table"),
        ('"vehicle.mass" = { distribution = "normal", std = -1.0 }', "normal std = -1.0"),
    ],
)
def test_parameter_file_errors(tmp_path, paper, entry, match):
    path = tmp_path / "d.toml"
    path.write_text(f"[dispersion]\n{entry}\n")
    with pytest.raises(rj.ParameterError, match=match) as error:
        config.dispersion_from_table(config.read(path), paper, source=f"parameter file {path}")
    assert str(error.value).startswith(f"parameter file {path}: ")


def test_command_line_forms():
    assert distribution_from_text("normal:12", "x") == Normal(12.0)
    assert distribution_from_text("normal:12:1100", "x") == Normal(12.0, 1100.0)
    assert distribution_from_text("uniform:1:2", "x") == Uniform(1.0, 2.0)
    assert distribution_from_text("lognormal:0.2:0.03", "x") == LogNormal(0.2, 0.03)
    assert distribution_from_text("truncnormal:0.05:0.9:1.1", "x") == TruncatedNormal(
        0.05, 0.9, 1.1
    )
    for text, match in [
        ("normal", "expected normal:STD"),
        ("uniform:1", "expected uniform:LOW:HIGH"),
        ("normal:a", "std 'a' is not a number"),
        ("beta:1:2", "distribution 'beta'"),
        ("normal:1:2:3", "expected normal:STD"),
    ]:
        with pytest.raises(rj.ParameterError, match=match):
            distribution_from_text(text, "x")


# ------------------------------------------------------- launch, drag scale, no load


def test_launch_attitude_points_the_body_axis(paper):
    for elevation, azimuth in [(0.0, 0.0), (10.0, 0.0), (10.0, 90.0), (30.0, 200.0), (80.0, 45.0)]:
        launch = rj.Launch(elevation, azimuth)
        axis = np.asarray(rotation_matrix(launch.initial_euler()))[0]
        e, a = np.deg2rad(elevation), np.deg2rad(azimuth)
        expected = [np.cos(e), np.sin(e) * np.cos(a), np.sin(e) * np.sin(a)]
        np.testing.assert_allclose(axis, expected, atol=1e-15)
    with pytest.raises(rj.ParameterError, match="launch.elevation_deg"):
        rj.Launch(90.0)


@pytest.mark.slow
def test_a_tilted_launch_flies_in_its_azimuth_plane(paper):
    """No side load: gravity turns the flight in the vertical plane of the azimuth, so
    Z / Y = tan(azimuth) all along, and the tilt grows (a gravity turn). 2 s (`GRID`)."""
    params = rj.with_value(
        rj.with_value(paper, "launch.elevation_deg", 5.0), "launch.azimuth_deg", 30.0
    )
    trajectory = rj.simulate(params, GRID)
    y, z = (
        np.asarray(trajectory.state.position[1:, 1]),
        np.asarray(trajectory.state.position[1:, 2]),
    )
    np.testing.assert_allclose(z / y, np.tan(np.deg2rad(30.0)), rtol=1e-9)
    velocity = np.asarray(trajectory.state.velocity[-1])
    tilt = np.degrees(np.arctan2(np.hypot(velocity[1], velocity[2]), velocity[0]))
    assert tilt > 5.0
    vertical = rj.simulate(paper, GRID)
    assert np.all(np.asarray(vertical.state.position[:, 1:]) == 0.0)


@pytest.mark.slow
def test_drag_scale_multiplies_the_whole_curve(paper):
    mach = jnp.linspace(0.0, 6.0, 61)
    table = rj.DragTable()
    np.testing.assert_array_equal(rj.DragTable(scale=1.7)(mach), 1.7 * np.asarray(table(mach)))
    no_drag = rj.with_value(paper, "drag.scale", 0.0)
    zero_table = rj.with_value(paper, "drag.scale", 1.0)
    zero_table = zero_table.__class__(
        **{
            **{
                f: getattr(paper, f)
                for f in (
                    "vehicle",
                    "nozzle",
                    "chamber",
                    "separation",
                    "flight",
                    "launch",
                    "atmosphere",
                )
            },
            "drag": rj.DragTable(cd=(0.0, 0.0, 0.0, 0.0, 0.0)),
        }
    )
    grid = GRID  # the module's one `simulate` program
    np.testing.assert_array_equal(
        rj.simulate(no_drag, grid).state.as_array(), rj.simulate(zero_table, grid).state.as_array()
    )
    with pytest.raises(rj.ParameterError, match="drag.scale"):
        rj.with_value(paper, "drag.scale", -0.1)


@pytest.mark.slow
def test_side_loads_off_fly_the_deterministic_flight(paper):
    result = rj.run_ensemble(
        paper,
        100,
        0,
        grid=GRID,
        side_load=rj.SideLoadSpec(spatial=Off()),
        output=rj.EnsembleOutput((2.0,), (0,)),
    )
    assert np.all(result.slices.states[:, :, 1:3] == 0.0)
    np.testing.assert_array_equal(
        result.kept.state.as_array()[0], rj.simulate(paper, GRID).state.as_array()
    )


# -------------------------------------------------------------------- command line


@pytest.mark.slow
def test_ensemble_command_writes_the_draws(tmp_path, paper):
    """`MASS_AND_LENGTH` on `GRID`, 6 kept: the common-random-numbers test's program."""
    from rocket_jax.cli import main

    config_file = tmp_path / "d.toml"
    config_file.write_text(
        '[dispersion]\n"vehicle.mass" = { distribution = "normal", std = 5.0 }\n'
    )
    out = tmp_path / "out"
    argv = [
        "ensemble",
        "--config",
        str(config_file),
        "--n",
        "150",
        "--dt",
        "0.01",
        "--t-final",
        "2",
        "--slice-times",
        "1",
        "--keep",
        "6",
        "--disperse",
        "separation.interaction_length=lognormal:0.3",
        "--gradient-realizations",
        "0",
        "--no-progress",
        "--out",
        str(out),
    ]
    assert main(argv) == 0
    saved = np.load(out / "dispersion.npz", allow_pickle=False)
    assert saved["parameters"].tolist() == ["vehicle.mass", "separation.interaction_length"]
    expected = MASS_AND_LENGTH
    np.testing.assert_array_equal(saved["draws"], expected.sample(paper, 0, 150))
    assert saved["usable"].all()
    summary = json.loads((out / "summary.json").read_text())
    assert summary["time_slices_s"] == [1.0, 2.0]  # the final time is added
    assert summary["dispersion"]["parameters"] == expected.as_table()
    assert "variance_share_at_end" not in summary["dispersion"]  # skipped: 0 realizations
    assert not (out / "tornado.png").exists()
    assert summary["side_load"] == "on"


@pytest.mark.slow
def test_the_example_study_file_loads_and_the_docs_show_it(paper):
    root = Path(__file__).resolve().parents[1]
    path = root / "examples" / "dispersion.toml"
    params = rj.load_params(path)
    assert float(params.launch.elevation_deg) == 1.0
    dispersion = rj.load_dispersion(path, params)
    assert dispersion.size == 6
    Dispersion.check(dispersion, params, dispersion.sample(params, 0, 2000))  # its 2000 draws
    docs = (root / "docs" / "dispersion.md").read_text()
    assert f"```toml\n{path.read_text()}```" in docs


@pytest.mark.slow
def test_the_flights_use_each_realizations_draws(paper):
    """Side loads off, mass, drag scale and launch angles dispersed: every kept
    trajectory is `simulate` of the nominal parameters with that realization's draws
    (an independent path: no dispersion code, one flight at a time)."""
    dispersion = Dispersion(
        ("vehicle.mass", "drag.scale", "launch.elevation_deg", "launch.azimuth_deg"),
        (Normal(12.0), Uniform(0.8, 1.2), TruncatedNormal(1.0, 0.0, 3.0), Uniform(0.0, 360.0)),
    )
    keep = (0, 57, 149)
    result = rj.run_ensemble(
        paper,
        150,
        8,
        grid=GRID,
        side_load=rj.SideLoadSpec(spatial=Off()),
        output=rj.EnsembleOutput((2.0,), keep),
        dispersion=dispersion,
    )
    for slot, index in enumerate(keep):
        params = paper
        for k, name in enumerate(dispersion.fields):
            params = rj.with_value(params, name, result.draws[index, k])
        alone = np.asarray(rj.simulate(params, GRID).state.as_array())
        np.testing.assert_allclose(result.kept_states()[slot], alone, rtol=1e-11, atol=1e-9)
    lateral = np.hypot(result.slices.states[0, :, 1], result.slices.states[0, :, 2])
    assert lateral.std() > 0  # the tilts differ, so do the lateral positions
