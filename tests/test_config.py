"""TOML parameter files: round trip of `config --dump`, one clear error per bad input,
`--config` on every command, precedence command line > file > preset."""

import dataclasses
import subprocess
import sys
import tomllib

import jax
import numpy as np
import pytest

import rocket_jax as rj
from rocket_jax.cli import _main as cli
from rocket_jax.cli import _options
from rocket_jax.core._errors import ParameterError
from rocket_jax.io import _config as config


def leaves_equal(a, b) -> bool:
    left, right = jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b)
    return len(left) == len(right) and all(
        np.array_equal(np.asarray(x), np.asarray(y)) for x, y in zip(left, right, strict=True)
    )


@pytest.mark.parametrize("preset", sorted(rj.presets.PRESETS))
@pytest.mark.parametrize("thrust_model", ["isentropic", "separated"])
def test_dump_loads_back_unchanged(preset, thrust_model):
    params = dataclasses.replace(rj.presets.by_name(preset), thrust_model=thrust_model)
    text = config.dump(params)
    loaded = config.from_table(tomllib.loads(text))
    assert leaves_equal(loaded, params) and loaded.thrust_model == thrust_model
    assert config.dump(loaded) == text


def test_dump_round_trips_values_that_are_not_short_decimals():
    params = rj.presets.paper()
    for name, value in [("nozzle.exit_radius", 0.1 + 0.2), ("chamber.gamma", 1 / 0.7461)]:
        params = rj.with_value(params, name, value)
    params = dataclasses.replace(
        params,
        vehicle=dataclasses.replace(params.vehicle, reference_area=np.pi * 0.21**2),
        drag=rj.DragTable(mach=[0.0, 1.0 / 3.0, 7.0], cd=[0.3, 0.1 / 3.0, 0.2]),
    )
    loaded = config.from_table(tomllib.loads(config.dump(params)))
    assert leaves_equal(loaded, params)


def test_a_partial_file_changes_only_its_keys():
    params = config.from_table(tomllib.loads('preset = "literal"\n[nozzle]\nexit_radius = 0.3\n'))
    expected = rj.with_value(rj.presets.literal(), "nozzle.exit_radius", 0.3)
    assert leaves_equal(params, expected)


BAD_FILES = {
    "unknown section": ("[engine]\nthrust = 1.0\n", ["unknown key 'engine'", "allowed:"]),
    "unknown key": ("[vehicle]\nmas = 1.0\n", ["unknown key vehicle.mas", "mass"]),
    "string value": ('[vehicle]\nmass = "heavy"\n', ["vehicle.mass = 'heavy'", "wrong type"]),
    "boolean value": ("[flight]\ngravity = true\n", ["flight.gravity = True", "wrong type"]),
    "array for a number": ("[vehicle]\nmass = [1.0]\n", ["vehicle.mass = [1.0]", "wrong type"]),
    "nan": ("[chamber]\npressure = nan\n", ["chamber.pressure = nan", "finite"]),
    "infinity": ("[chamber]\npressure = inf\n", ["chamber.pressure = inf", "finite"]),
    "out of range": ("[vehicle]\nmass = -5.0\n", ["vehicle.mass = -5.0", "> 0"]),
    "section not a table": ("vehicle = 3\n", ["vehicle must be a table"]),
    "bad thrust model": ('thrust_model = "ion"\n', ["thrust_model = 'ion'", "'separated'"]),
    "bad preset": ('preset = "moon"\n', ["preset = 'moon'", "'paper'"]),
    "drag not increasing": (
        "[drag]\nmach = [0.0, 2.0, 1.0]\ncd = [0.1, 0.2, 0.3]\n",
        ["drag.mach", "increasing"],
    ),
    "drag entry not a number": (
        '[drag]\nmach = [0.0, "x"]\n',
        ["drag.mach[1] = 'x'", "wrong type"],
    ),
    "invalid TOML": ("[vehicle\nmass = 1\n", ["not valid TOML"]),
}


@pytest.mark.parametrize("case", sorted(BAD_FILES))
def test_bad_file_gives_one_clear_message(tmp_path, case):
    text, fragments = BAD_FILES[case]
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ParameterError) as error:
        config.load_params(path)
    message = str(error.value)
    assert message.startswith(f"parameter file {path}")
    for fragment in fragments:
        assert fragment in message, message


BAD_FIELDS = {
    "unknown section": "engine",
    "unknown key": "vehicle.mas",
    "string value": "vehicle.mass",
    "boolean value": "flight.gravity",
    "array for a number": "vehicle.mass",
    "nan": "chamber.pressure",
    "out of range": "vehicle.mass",
    "section not a table": "vehicle",
    "bad thrust model": "thrust_model",
    "bad preset": "preset",
    "drag entry not a number": "drag.mach[1]",
}
"""The field (`ParameterError.field`) that the error of a `BAD_FILES` case is about."""


@pytest.mark.parametrize("case", sorted(BAD_FIELDS))
def test_bad_file_error_names_its_field(tmp_path, case):
    path = tmp_path / "bad.toml"
    path.write_text(BAD_FILES[case][0])
    with pytest.raises(ParameterError) as error:
        config.load_params(path)
    assert error.value.field == BAD_FIELDS[case]


def test_missing_file_is_a_clear_error(tmp_path):
    with pytest.raises(ParameterError, match="cannot read the file"):
        config.load_params(tmp_path / "nowhere.toml")


@pytest.mark.slow
def test_cli_bad_config_exits_2_with_one_line_and_no_traceback(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text("[nozzle]\nexit_radius = -0.25\n")
    done = subprocess.run(
        [sys.executable, "-m", "rocket_jax", "simulate", "--config", str(path)],
        capture_output=True,
        text=True,
        check=False,
    )
    assert done.returncode == 2
    assert "Traceback" not in done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and "nozzle.exit_radius = -0.25" in lines[0], done.stderr


COMMANDS = [
    ["simulate"],
    ["ensemble"],
    ["paper"],
    ["params"],
    ["config", "--dump"],
    ["design", "gradient", "--param", "nozzle.exit_radius", "--objective", "rms_lateral"],
    ["design", "sensitivity"],
    ["design", "area-ratio"],
]


@pytest.mark.parametrize("command", COMMANDS, ids=lambda c: " ".join(c[:2]))
def test_every_command_takes_config(command, tmp_path):
    path = tmp_path / "p.toml"
    path.write_text('thrust_model = "separated"\n[vehicle]\nmass = 1100.0\n')
    args = cli.make_parser().parse_args(
        [*command, "--config", str(path), "--set", "flight.gravity=9.7"]
    )
    parameters = _options.read_parameters(args)
    params = parameters.params
    assert float(params.vehicle.mass) == 1100.0 and float(params.flight.gravity) == 9.7
    assert params.thrust_model == "separated"
    assert parameters.choice.thrust_model == "separated" and args.thrust is None


def test_command_line_beats_file_beats_preset(tmp_path, capsys):
    path = tmp_path / "p.toml"
    path.write_text('preset = "literal"\nthrust_model = "separated"\n[vehicle]\nmass = 1100.0\n')
    argv = ["config", "--dump", "--config", str(path), "--thrust", "isentropic"]
    assert cli.main([*argv, "--set", "vehicle.mass=1000"]) == 0
    dumped = tomllib.loads(capsys.readouterr().out)
    assert dumped["thrust_model"] == "isentropic" and dumped["vehicle"]["mass"] == 1000.0
    literal = rj.presets.literal()
    assert dumped["separation"]["pressure_rise"] == float(literal.separation.pressure_rise)


def test_config_dump_command_output_loads_back(capsys):
    assert cli.main(["config", "--dump", "--preset", "paper"]) == 0
    loaded = config.from_table(tomllib.loads(capsys.readouterr().out))
    assert leaves_equal(loaded, rj.presets.paper())
