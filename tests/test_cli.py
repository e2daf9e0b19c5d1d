"""The `rocket-jax` command line, run as a user would (subprocess)."""

import dataclasses
import json
import subprocess
import sys

import numpy as np
import pytest

import rocket_jax as rj
from rocket_jax.io._files import TRAJECTORY_COLUMNS
from rocket_jax.model._separation import truncated_nozzle_thrust


def run(*args):
    return subprocess.run(
        [sys.executable, "-m", "rocket_jax", *args], capture_output=True, text=True, timeout=300
    )


def test_simulate_writes_csv_and_plot(tmp_path):
    result = run(
        "simulate",
        "--t-final",
        "5",
        "--save-every",
        "50",
        "--side-force",
        "10",
        "-5",
        "--set",
        "nozzle.exit_radius=0.26",
        "--out",
        str(tmp_path),
    )
    assert result.returncode == 0, result.stderr
    header = (tmp_path / "trajectory.csv").read_text().splitlines()[0]
    assert header == TRAJECTORY_COLUMNS
    table = np.loadtxt(tmp_path / "trajectory.csv", delimiter=",", skiprows=1)
    assert table.shape == (101, 14)
    np.testing.assert_allclose(table[:, 0], np.linspace(0.0, 5.0, 101))
    assert np.all(table[:, 10] == 0.0)  # roll rate
    assert table[-1, 11] < 0 and table[-1, 12] < 0  # F_sz < 0 -> w_y < 0, F_sy > 0 -> w_z < 0
    png = (tmp_path / "trajectory.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 20_000


def test_simulate_with_separated_thrust(tmp_path):
    """The option reaches the flight: the sea-level thrust is the truncated-nozzle thrust
    (checked against pygasflow in test_separation) and the model is named in the summary."""
    common = ("simulate", "--t-final", "2", "--save-every", "100")
    results = [
        json.loads(run(*common, "--thrust", model, "--out", str(tmp_path / model)).stdout)
        for model in ("isentropic", "separated")
    ]
    assert [r["thrust_model"] for r in results] == ["isentropic", "separated"]
    assert results[0]["thrust_sea_level_N"] == pytest.approx(75_532.9, abs=0.5)
    params = dataclasses.replace(rj.presets.paper(), thrust_model="separated")
    sea_level = params.atmosphere.pressure(0.0)
    expected = float(truncated_nozzle_thrust(sea_level, params))
    assert results[1]["thrust_sea_level_N"] == pytest.approx(expected, rel=1e-6)
    assert results[1]["altitude_m"] > results[0]["altitude_m"]


@pytest.mark.parametrize(
    "args, message",
    [
        (["--set", "nozzle.exit_radius=0.01"], "nozzle.exit_radius = 0.01"),
        (["--set", "vehicle.mass=-3"], "vehicle.mass = -3.0"),
        (["--set", "chamber.gamma=nan"], "chamber.gamma = nan"),
        (["--set", "engine.size=2"], "unknown parameter 'engine.size'"),
        (["--set", "vehicle.mass"], "expected SECTION.FIELD=VALUE"),
        (["--set", "vehicle.mass=heavy"], "is not a number"),
        (["--dt", "0"], "dt = 0.0"),
        (["--dt", "0.0007"], "whole number of steps"),
    ],
)
def test_bad_input_exits_2_with_one_clear_line(tmp_path, args, message):
    result = run("simulate", "--out", str(tmp_path), *args)
    assert result.returncode == 2
    assert message in result.stderr
    assert "Traceback" not in result.stderr


def test_ensemble_writes_statistics_slices_and_summary(tmp_path):
    result = run(
        "ensemble",
        "--n",
        "200",
        "--t-final",
        "2",
        "--save-every",
        "100",
        "--slice-times",
        "1",
        "2",
        "--temporal",
        "ou",
        "--spatial",
        "line",
        "--segments",
        "16",
        "--keep",
        "2",
        "--keep-variables",
        "Y_m",
        "wy_rad_s",
        "--no-progress",
        "--out",
        str(tmp_path),
    )
    assert result.returncode == 0, result.stderr
    assert "ensemble std at the time slices" in result.stdout
    stats = np.load(tmp_path / "statistics.npz", allow_pickle=False)
    assert stats["mean"].shape == stats["std"].shape == (21, 12)
    assert int(stats["n"]) == 200 and list(stats["variables"])[10] == "wy_rad_s"
    slices = np.load(tmp_path / "slices.npz", allow_pickle=False)
    assert slices["samples"].shape == (2, 200, 12)
    kept = np.load(tmp_path / "kept.npz", allow_pickle=False)
    assert kept["states"].shape == (2, 21, 2) and kept["side_force_N"].shape == (2, 21, 2)
    assert list(kept["variables"]) == ["Y_m", "wy_rad_s"]
    # the kept realisations are members of the ensemble: within its min and max
    assert np.all(kept["states"][:, :, 1] <= stats["max"][:, 10])
    assert np.all(kept["states"][:, :, 1] >= stats["min"][:, 10])
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["n"] == 200 and summary["temporal"] == "ou" and summary["spatial"] == "line"
    assert summary["roll_rate_max_abs_rad_s"] == 0.0
    assert len(summary["std_at_slices"]["wy_rad_s"]) == 2


@pytest.mark.parametrize(
    "args, message",
    [
        (["--temporal", "ou", "--correlation-time", "-1"], "--correlation-time = -1.0"),
        (["--slice-times", "0.305"], "time slice 0.305"),
        (["--chunk-size", "150"], "chunk_size = 150"),
        (["--n", "1"], "n = 1"),
    ],
)
def test_bad_ensemble_input_exits_2(tmp_path, args, message):
    result = run(
        "ensemble",
        "--t-final",
        "1",
        "--slice-times",
        "1",
        "--no-progress",
        "--out",
        str(tmp_path),
        *args,
    )
    assert result.returncode == 2, result.stderr
    assert message in result.stderr and "Traceback" not in result.stderr


def test_ensemble_fail_fast_exits_3_with_one_line(tmp_path, capsys):
    from rocket_jax.cli import _main as cli

    argv = ["ensemble", "--set", "separation.interaction_length=0.3", "--n", "100"]
    argv += ["--dt", "0.005", "--save-every", "20", "--slice-times", "25", "--no-progress"]
    assert cli.main([*argv, "--fail-fast", "--out", str(tmp_path)]) == 3
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("rocket-jax: numerical fault:"), err
    assert "below_pad" in err[0] and "(--fail-fast)" in err[0]
