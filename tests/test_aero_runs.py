"""The aerodynamics option everywhere the paper model runs: ensembles (the angle of
attack and dynamic pressure columns), dispersed aero and wind fields, the command line
(params, config, simulate, ensemble), Dask's plain-data wire, checkpoint fingerprints,
float32."""

import dataclasses
import json

import jax
import numpy as np
import pytest

import rocket_jax as rj
from rocket_jax.model._state import VARIABLES

GRID = rj.TimeGrid(dt=2e-3, t_final=2.0, save_every=25)
N = 200
WIND_AND_FIN = ("wind.speed", "aero.fin_span")
WIND_AND_FIN_LAWS = (
    rj.TruncatedNormal(std=2.0, low=0.0, high=15.0),
    rj.Uniform(low=0.40, high=0.50),
)
"""The dispersion of `dispersed_run`; the command line's ensemble flies the same (and the
same grid, slices and number of kept slots): one compiled block program for both."""
FLOAT32_GRID = rj.TimeGrid(dt=1e-3, t_final=5.0, save_every=100)
"""The float32 comparison's flight; the command line's `simulate` flies the same grid (one
float64 program)."""


@pytest.fixture(scope="module")
def finned():
    return rj.load_params("examples/finned.toml")


@pytest.fixture(scope="module")
def dispersed_run(finned):
    """A finned ensemble with the wind speed and the fin span dispersed: one program
    serves the tests below."""
    dispersion = rj.Dispersion(WIND_AND_FIN, WIND_AND_FIN_LAWS)
    output = rj.EnsembleOutput(slice_times=(1.0, 2.0), keep=(0, 7))
    return rj.run_ensemble(finned, N, 3, grid=GRID, output=output, dispersion=dispersion)


def elementary_rotation(phi, theta, psi):
    """R = Rz(psi) Ry(theta) Rx(phi) of Eq. 11, written out in NumPy."""
    rz = np.array([[np.cos(psi), np.sin(psi), 0], [-np.sin(psi), np.cos(psi), 0], [0, 0, 1]])
    ry = np.array(
        [[np.cos(theta), 0, -np.sin(theta)], [0, 1, 0], [np.sin(theta), 0, np.cos(theta)]]
    )
    rx = np.array([[1, 0, 0], [0, np.cos(phi), np.sin(phi)], [0, -np.sin(phi), np.cos(phi)]])
    return rz @ ry @ rx


@pytest.mark.slow
def test_ensembles_save_angle_of_attack_and_dynamic_pressure(finned, dispersed_run):
    """14 columns with aero on; the kept realizations' angle of attack and dynamic
    pressure at the slices, recomputed in NumPy from their states, wind and draws."""
    result = dispersed_run
    assert result.variables == (*VARIABLES, "alpha_rad", "dynamic_pressure_Pa")
    assert result.mean.shape == (GRID.n_saved, 14) and result.slices.states.shape == (2, N, 14)
    states = result.kept_states()  # (2, n_saved, 12)
    for k, index in enumerate(result.kept_indices):
        wind_speed = result.draws[index, 0]
        for s, t in enumerate(result.slice_times):
            row = states[k, round(t / GRID.save_dt)]
            relative = row[3:6] - np.array([0.0, 0.0, wind_speed])  # azimuth 90: towards +Z
            body = elementary_rotation(*row[6:9]) @ relative
            alpha = np.arctan2(np.hypot(body[1], body[2]), body[0])
            density = float(finned.atmosphere(row[0]).density)
            sample = result.slices.states[s, index]
            assert sample[12] == pytest.approx(alpha, rel=1e-12)
            assert sample[13] == pytest.approx(0.5 * density * relative @ relative, rel=1e-12)
    assert np.all(result.min[1:, 13] > 0.0)


@pytest.mark.slow
def test_dispersed_wind_moves_the_drift_upwind(dispersed_run):
    """Wind towards +Z, speed drawn per realization: the stable rocket turns into it, so
    the lateral position Z at 2 s falls with the drawn speed. Under the null hypothesis
    of no effect, the correlation of N = 200 pairs has a std of 1/sqrt(N) = 0.07; the
    test asks for < -0.5 (7 std)."""
    z = dispersed_run.slices.states[1, :, VARIABLES.index("Z_m")]
    correlation = np.corrcoef(dispersed_run.draws[:, 0], z)[0, 1]
    assert correlation < -0.5


@pytest.mark.slow
def test_the_paper_model_keeps_its_twelve_columns():
    result = rj.run_ensemble(
        rj.presets.paper(),
        2,
        0,
        grid=rj.TimeGrid(dt=5e-3, t_final=0.01, save_every=1),
        output=rj.EnsembleOutput(slice_times=(), keep=()),
    )
    assert result.variables == VARIABLES and result.mean.shape == (3, 12)


def test_params_with_aero_travel_to_dask_workers_unchanged(finned):
    from rocket_jax.ensemble._wire import digest, from_plain, to_plain

    plain = to_plain(finned)
    again = from_plain(plain)
    assert jax.tree_util.tree_structure(again) == jax.tree_util.tree_structure(finned)
    for a, b in zip(
        jax.tree_util.tree_leaves(again), jax.tree_util.tree_leaves(finned), strict=True
    ):
        assert np.array_equal(np.asarray(a), np.asarray(b))
    assert digest(to_plain(again)) == digest(plain)


def test_checkpoint_fingerprints_keep_the_paper_model_and_tell_aero_apart(finned):
    """Without aero and wind the parameters' structure reads as version 0.1.0 wrote it
    (its checkpoints resume: tests/test_checkpoint.py); with them it differs."""
    from rocket_jax.ensemble._checkpoint import fingerprint

    paper = fingerprint(params=rj.presets.paper())["params"]["structure"]
    assert paper.endswith("CustomNode(DragTable[(Missing,)], [*, *, *])]))")
    assert fingerprint(params=finned)["params"]["structure"] != paper


@pytest.mark.slow
def test_float32_flight_with_aero_agrees_with_float64(finned):
    """A 5 s finned flight in a cross wind and with a side force: float32 against the
    float64 reference (altitude to 1e-5 relative, lateral drift and attitude to 1e-3)."""
    grid = FLOAT32_GRID
    double = rj.simulate(finned, grid, side_force=(50.0, -80.0))
    single = rj.simulate(finned, grid, side_force=(50.0, -80.0), precision="float32")
    x64, x32 = (np.asarray(t.state.as_array(), float) for t in (double, single))
    assert x32[-1, 0] == pytest.approx(x64[-1, 0], rel=1e-5)
    for column in (1, 2, 7, 8):
        scale = np.abs(x64[:, column]).max()
        np.testing.assert_allclose(x32[:, column], x64[:, column], atol=1e-3 * scale)


def cli(capsys, *argv):
    from rocket_jax.cli import main

    code = main(list(argv))
    captured = capsys.readouterr()
    assert code == 0, captured.err
    return captured.out


@pytest.mark.slow
def test_command_line_with_aero(capsys, tmp_path, finned):
    """params prints the static margins (lift-off: the Barrowman value); config --dump
    loads back to the same parameters; --set reaches an aero field; simulate adds the
    angle of attack and dynamic pressure columns; ensemble (with `dispersed_run`'s
    dispersion, grid, slices and two kept realizations: its compiled program) writes 14
    variables and the summary's aero entry."""
    out = cli(capsys, "params", "--config", "examples/finned.toml", "--set", "aero.fin_span=0.5")
    lines = dict(line.split(" = ") for line in out.splitlines() if " = " in line)
    assert lines["aero.fin_span"] == "0.5"
    changed = rj.with_value(finned, "aero.fin_span", 0.5)
    margin = float(lines["static_margin_liftoff_cal"])
    assert margin == pytest.approx(float(rj.static_margin(changed)), rel=1e-3)
    assert float(lines["static_margin_burnout_cal"]) < margin

    dumped = tmp_path / "dumped.toml"
    dumped.write_text(cli(capsys, "config", "--dump", "--config", "examples/finned.toml"))
    again = rj.load_params(dumped)
    assert jax.tree_util.tree_structure(again) == jax.tree_util.tree_structure(finned)
    assert all(
        np.array_equal(a, b)
        for a, b in zip(
            jax.tree_util.tree_leaves(again), jax.tree_util.tree_leaves(finned), strict=True
        )
    )

    config_file = ["--config", "examples/finned.toml"]
    grid = FLOAT32_GRID
    flight = ["--t-final", f"{grid.t_final:g}", "--dt", f"{grid.dt:g}"]
    flight += ["--save-every", str(grid.save_every)]
    cli(capsys, "simulate", *config_file, *flight, "--out", str(tmp_path / "sim"))
    header = (tmp_path / "sim" / "trajectory.csv").read_text().splitlines()[0]
    assert header.endswith("mass_kg,alpha_rad,dynamic_pressure_Pa")

    flight = ["--t-final", f"{GRID.t_final:g}", "--dt", f"{GRID.dt:g}"]
    flight += ["--save-every", str(GRID.save_every), "--slice-times", "1", "2", "--keep", "2"]
    flight += ["--disperse", "wind.speed=truncnormal:2:0:15"]
    flight += ["--disperse", "aero.fin_span=uniform:0.4:0.5", "--gradient-realizations", "0"]
    out = str(tmp_path / "e")
    cli(capsys, "ensemble", *config_file, *flight, "--n", "100", "--no-progress", "--out", out)
    with np.load(tmp_path / "e" / "statistics.npz") as stats:
        assert list(stats["variables"][-2:]) == ["alpha_rad", "dynamic_pressure_Pa"]
        assert stats["mean"].shape[1] == 14
    summary = json.loads((tmp_path / "e" / "summary.json").read_text())
    assert summary["aero"]["model"] == "Barrowman" and summary["aero"]["wind"] == "ConstantWind"
    assert summary["aero"]["alpha_max_rad"] > 0.0


BAD_TABLES = [
    ("[aero]\nmodel = 'wings'\n", "aero.model"),
    ("[aero]\nmach = [0.0, 1.0]\ncn_alpha = [2.0, 2.0]\n", "needs x_cp"),
    ("[aero]\nnose_lenght = 1.0\n", "unknown key aero.nose_lenght"),
    ("[aero]\nfin_count = 2.5\n", "must be an integer"),
    ("[aero]\nfin_span = 'wide'\n", "must be a number"),
    ("[wind]\nspeed = 3.0\n", "wind acts through"),
    ("[aero]\n[wind]\nspeed = -1.0\n", "wind.speed"),
]


@pytest.mark.parametrize("text, message", BAD_TABLES)
def test_bad_aero_and_wind_tables_are_one_clear_error(tmp_path, text, message):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(rj.ParameterError, match=message):
        rj.load_params(path)


def test_a_wind_profile_interpolates_each_component(finned):
    wind = rj.WindProfile(altitude=[0.0, 1000.0], speed=[2.0, 10.0], azimuth_deg=[0.0, 90.0])
    np.testing.assert_allclose(wind.velocity(0.0), [0.0, 2.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(wind.velocity(500.0), [0.0, 1.0, 5.0], atol=1e-12)
    np.testing.assert_allclose(wind.velocity(5000.0), [0.0, 0.0, 10.0], atol=1e-12)
    params = dataclasses.replace(finned, wind=dataclasses.replace(wind, scale=0.5))
    assert rj.get_value(params, "wind.scale") == 0.5


@pytest.mark.slow
def test_design_gradients_reach_the_aero_and_wind_fields(finned):
    """The reverse-mode design gradient (`estimate_with_grad`) of the RMS lateral
    displacement at 2 s with respect to `aero.fin_span`, `wind.speed` and
    `nozzle.exit_radius`, against central differences of the objective's value on the
    same keys (common random numbers; step 1e-4 relative; agreement to 1e-4 relative).
    The perturbed values come from the same compiled program (`estimate_with_grad`'s
    `value`, the forward pass that the reverse-mode gradient differentiates)."""
    from rocket_jax.design._objectives import estimate_with_grad, make_study

    study = make_study(4, 0, grid=rj.TimeGrid(dt=2e-3, t_final=2.0, save_every=1), block=4)
    estimate = estimate_with_grad(finned, "rms_lateral", study)
    for name in ("aero.fin_span", "wind.speed", "nozzle.exit_radius"):
        x0 = float(rj.get_value(finned, name))
        h = 1e-4 * x0
        up, down = (
            estimate_with_grad(rj.with_value(finned, name, x0 + s * h), "rms_lateral", study).value
            for s in (1.0, -1.0)
        )
        central = (up - down) / (2.0 * h)
        derivative = float(rj.get_value(estimate.derivative, name))
        assert derivative == pytest.approx(central, rel=1e-4), name
