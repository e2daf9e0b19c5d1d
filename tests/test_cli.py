"""The `rocket-jax` command line, run as a user would (subprocess)."""

import subprocess
import sys

import numpy as np
import pytest

from rocket_jax.output import TRAJECTORY_COLUMNS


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
