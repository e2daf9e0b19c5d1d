"""Labelled output: `EnsembleResult.to_xarray()` and `rocket-jax ensemble --format netcdf`."""

import json

import numpy as np
import pytest

import rocket_jax as rj
from rocket_jax.cli import main

xr = pytest.importorskip("xarray")
pytest.importorskip("netCDF4")

GRID = rj.TimeGrid(0.01, 2.0, 10)


@pytest.fixture(scope="module")
def result(paper):
    dispersion = rj.Dispersion(("vehicle.mass",), (rj.Normal(12.0),))
    output = rj.EnsembleOutput((1.0, 2.0), (0, 7))
    return rj.run_ensemble(paper, 150, 2, grid=GRID, output=output, dispersion=dispersion)


def test_dataset_holds_every_array_under_named_dimensions(result):
    ds = result.to_xarray({"note": "x"})
    assert ds["std"].dims == ("time", "variable")
    np.testing.assert_array_equal(ds["std"].values, result.std)
    np.testing.assert_array_equal(ds["mean"].sel(variable="Y_m").values, result.mean[:, 1])
    np.testing.assert_array_equal(ds["slices"].values, result.slices)
    assert ds["slices"].dims == ("slice_time", "sample", "variable")
    np.testing.assert_array_equal(
        ds["draws"].sel(parameter="vehicle.mass").values, result.draws[:, 0]
    )
    np.testing.assert_array_equal(ds["kept_state"].values, result.kept_states())
    np.testing.assert_array_equal(ds["kept"].values, [0, 7])
    assert ds["units"].sel(variable="vX_m_s").item() == "m/s"
    assert ds["kept_mass"].attrs["units"] == "kg" and ds["time"].attrs["units"] == "s"
    assert ds.attrs["n"] == 150 and ds.attrs["seed"] == 2 and ds.attrs["note"] == "x"
    # the kept masses differ: each realization has its own dispersed mass
    assert ds["kept_mass"].values[0, 0] != ds["kept_mass"].values[1, 0]


def test_netcdf_command_round_trip(tmp_path, result):
    out = tmp_path / "out"
    argv = ["ensemble", "--n", "150", "--seed", "2", "--dt", "0.01", "--t-final", "2"]
    argv += ["--slice-times", "1", "2", "--keep", "1", "--disperse", "vehicle.mass=normal:12"]
    argv += ["--gradient-realizations", "0", "--format", "netcdf", "--no-progress"]
    assert main([*argv, "--out", str(out)]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["ensemble.nc", "footprint.png", "summary.json"]
    with xr.open_dataset(out / "ensemble.nc") as ds:
        np.testing.assert_array_equal(ds["std"].values, result.std)
        np.testing.assert_array_equal(ds["draws"].values, result.draws)
        summary = json.loads(ds.attrs["rocket_jax_summary"])
        assert summary == json.loads((out / "summary.json").read_text())
        assert ds.attrs["seed"] == 2 and ds.attrs["preset"] == "paper"


def test_without_xarray_the_error_names_the_extra(monkeypatch, capsys):
    import builtins

    real_import = builtins.__import__

    def no_xarray(name, *args, **kwargs):
        if name == "xarray":
            raise ImportError("no xarray")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_xarray)
    assert main(["ensemble", "--n", "2", "--format", "netcdf", "--no-progress"]) == 2
    assert "pip install 'rocket_jax[netcdf]'" in capsys.readouterr().err
