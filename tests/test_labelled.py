"""Labelled output: `EnsembleResult.to_xarray()` and `rocket-jax ensemble --format netcdf`.

Both run in a subprocess: xarray and netCDF4 (which bundles its own HDF5, zstd and
OpenSSL) are never imported into the test process. After netCDF4 was imported there,
XLA's persistent-cache (de)serialization segfaulted in later tests, twice (once in a
full run in the dev venv, once in `.ci/run`). One subprocess runs the checks after one
setup; each test reads its own check's outcome. The subprocess uses the session's
compilation cache and flies the programs of other modules, which it loads from there:
the ensemble and the command's are `tests/test_dispersion.py`'s block program (the mass
and L_s dispersed, the same grid, slices and 6 kept realizations), the controlled check
is `tests/test_control.py`'s gimbal ensemble (`examples/gimbal.toml`, 2 s, all 100 kept).
It runs the netCDF check last: every program is read from the cache before netCDF4 is
imported."""

import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import CACHE, KERNEL_CACHE_ENV

pytestmark = pytest.mark.skipif(
    importlib.util.find_spec("xarray") is None or importlib.util.find_spec("netCDF4") is None,
    reason="needs the netcdf extra",
)

GIMBAL = Path(__file__).resolve().parent.parent / "examples" / "gimbal.toml"

SETUP = """
import json, sys
import numpy as np
import rocket_jax as rj
from rocket_jax.cli import main
paper = rj.presets.paper()
grid = rj.TimeGrid(0.01, 2.0, 10)
dispersion = rj.Dispersion(
    ("vehicle.mass", "separation.interaction_length"), (rj.Normal(5.0), rj.LogNormal(0.3))
)
output = rj.EnsembleOutput((1.0, 2.0), tuple(range(6)))
result = rj.run_ensemble(paper, 150, 2, grid=grid, output=output, dispersion=dispersion)
"""


DATASET = """
ds = result.to_xarray({"note": "x"})
assert ds["std"].dims == ("time", "variable")
np.testing.assert_array_equal(ds["std"].values, result.std)
np.testing.assert_array_equal(ds["std_stderr"].values, result.std_stderr)
np.testing.assert_array_equal(ds["mean"].sel(variable="Y_m").values, result.mean[:, 1])
np.testing.assert_array_equal(ds["slices"].values, result.slices.states)
assert ds["slices"].dims == ("slice_time", "sample", "variable")
mass = ds["draws"].sel(parameter="vehicle.mass").values
np.testing.assert_array_equal(mass, result.draws[:, 0])
np.testing.assert_array_equal(ds["kept_state"].values, result.kept_states())
assert ds["kept_state"].dims == ("kept", "time", "variable")
np.testing.assert_array_equal(ds["kept"].values, np.arange(6))
assert ds["units"].sel(variable="vX_m_s").item() == "m/s"
assert ds["kept_mass"].attrs["units"] == "kg" and ds["time"].attrs["units"] == "s"
assert ds.attrs["n"] == 150 and ds.attrs["seed"] == 2 and ds.attrs["note"] == "x"
# each kept realization has its own dispersed mass
assert ds["kept_mass"].values[0, 0] != ds["kept_mass"].values[1, 0]
"""

NETCDF = """
import xarray as xr
argv = ["ensemble", "--n", "150", "--seed", "2", "--dt", "0.01", "--t-final", "2"]
argv += ["--slice-times", "1", "2", "--keep", "6", "--disperse", "vehicle.mass=normal:5"]
argv += ["--disperse", "separation.interaction_length=lognormal:0.3"]
argv += ["--gradient-realizations", "0", "--format", "netcdf", "--no-progress"]
assert main([*argv, "--out", "out"]) == 0
import pathlib
out = pathlib.Path("out")
names = sorted(p.name for p in out.iterdir())
assert names == ["ensemble.nc", "footprint.png", "summary.json"], names
with xr.open_dataset(out / "ensemble.nc") as ds:
    np.testing.assert_array_equal(ds["std"].values, result.std)
    np.testing.assert_array_equal(ds["draws"].values, result.draws)
    summary = json.loads(ds.attrs["rocket_jax_summary"])
    assert summary == json.loads((out / "summary.json").read_text())
    assert ds.attrs["seed"] == 2 and ds.attrs["preset"] == "paper"
"""

CONTROLLED = """
from rocket_jax.model._state import VARIABLES
gimbal = rj.load_params(GIMBAL)
grid = rj.TimeGrid(dt=1e-3, t_final=2.0, save_every=10)
every = rj.EnsembleOutput((1.0,), tuple(range(100)))
run = rj.run_ensemble(gimbal, 100, 0, grid=grid, output=every)
assert len(run.variables) > len(VARIABLES)  # the gimbal's columns beside the state's
ds = run.to_xarray()
np.testing.assert_array_equal(ds["mean"].values, run.mean)
assert ds["kept_state"].dims == ("kept", "time", "state_variable")
np.testing.assert_array_equal(ds["kept_state"].values, run.kept_states())
assert tuple(ds["state_variable"].values) == VARIABLES
assert ds["state_units"].sel(state_variable="wy_rad_s").item() == "rad/s"
"""

RUN_CHECKS = """
import traceback
outcomes = {}
for name, check in CHECKS.items():
    try:
        exec(check, dict(globals()))
        outcomes[name] = None
    except Exception:
        outcomes[name] = traceback.format_exc()[-3000:]
print(json.dumps(outcomes))
"""


@pytest.fixture(scope="module")
def outcomes(tmp_path_factory):
    """{check: None if it passed, else its traceback}, from one subprocess."""
    checks = {"dataset": DATASET, "controlled": CONTROLLED, "netcdf": NETCDF}
    code = SETUP + f"GIMBAL = {str(GIMBAL)!r}\nCHECKS = {checks!r}\n" + RUN_CHECKS
    done = subprocess.run(
        [sys.executable, "-c", code],
        cwd=tmp_path_factory.mktemp("labelled"),
        env=os.environ | ({} if CACHE is None else KERNEL_CACHE_ENV),
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    return json.loads(done.stdout.strip().splitlines()[-1])


@pytest.mark.slow
def test_dataset_holds_every_array_under_named_dimensions(outcomes):
    assert outcomes["dataset"] is None, outcomes["dataset"]


@pytest.mark.slow
def test_netcdf_command_round_trip(outcomes):
    assert outcomes["netcdf"] is None, outcomes["netcdf"]


def test_without_netcdf4_the_error_names_the_extra(monkeypatch, capsys):
    from rocket_jax.cli import main

    real_find_spec = importlib.util.find_spec

    def missing(name, *args, **kwargs):
        return None if name == "netCDF4" else real_find_spec(name, *args, **kwargs)

    monkeypatch.setattr(importlib.util, "find_spec", missing)
    assert main(["ensemble", "--n", "2", "--format", "netcdf", "--no-progress"]) == 2
    assert "pip install 'rocket_jax[netcdf]'" in capsys.readouterr().err


@pytest.mark.slow
def test_with_control_the_kept_trajectories_have_their_own_variable_dimension(outcomes):
    """A run with the gimbal has 16 statistics columns and 12 kept-state columns: the
    kept trajectories take `state_variable` (before, building the dataset failed on
    the conflicting sizes of `variable`)."""
    assert outcomes["controlled"] is None, outcomes["controlled"]
