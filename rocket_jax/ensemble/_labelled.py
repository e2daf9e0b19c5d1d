"""An `EnsembleResult` as a labelled `xarray.Dataset` (named dimensions, units, long
names); xarray is imported only here, when asked for (`pip install 'rocket_jax[netcdf]'`)."""

from __future__ import annotations

import numpy as np

from ..core._errors import ParameterError
from ..model._state import VARIABLES
from ._faults import FAULTS

LONG_NAMES = {
    "X_m": ("altitude X", "m"),
    "Y_m": ("lateral position Y", "m"),
    "Z_m": ("lateral position Z", "m"),
    "vX_m_s": ("vertical velocity vX", "m/s"),
    "vY_m_s": ("lateral velocity vY", "m/s"),
    "vZ_m_s": ("lateral velocity vZ", "m/s"),
    "phi_rad": ("roll angle phi", "rad"),
    "theta_rad": ("pitch angle theta", "rad"),
    "psi_rad": ("yaw angle psi", "rad"),
    "wx_rad_s": ("roll rate w_x", "rad/s"),
    "wy_rad_s": ("pitch rate w_y", "rad/s"),
    "wz_rad_s": ("yaw rate w_z", "rad/s"),
    "alpha_rad": ("total angle of attack", "rad"),
    "dynamic_pressure_Pa": ("dynamic pressure", "Pa"),
    "gimbal_1_rad": ("gimbal angle delta_1", "rad"),
    "gimbal_2_rad": ("gimbal angle delta_2", "rad"),
    "gimbal_1_rate_rad_s": ("gimbal rate delta_1'", "rad/s"),
    "gimbal_2_rate_rad_s": ("gimbal rate delta_2'", "rad/s"),
}
"""Long name and unit of each output variable (`VARIABLES`, then the aerodynamic and the
gimbal ones)."""


def xarray_module():
    """`xarray`, or a `ParameterError` naming the extra to install."""
    try:
        import xarray
    except ImportError:
        raise ParameterError(
            "labelled output needs xarray (and netCDF4 to write files): "
            "pip install 'rocket_jax[netcdf]'"
        ) from None
    return xarray


def _attrs(long_name: str, units: str | None = None) -> dict:
    return {"long_name": long_name} | ({} if units is None else {"units": units})


def _variable_coords(dimension: str, units: str, names, long_name: str) -> dict:
    """The coordinates of a dimension of variables: their `names` and their `units`."""
    return {
        dimension: (dimension, np.asarray(names), _attrs(long_name)),
        units: (dimension, np.asarray([LONG_NAMES[v][1] for v in names])),
    }


def _kept_dimension(result, coords: dict) -> str:
    """The dimension of the kept trajectories' columns (the 12 state variables): the
    statistics' `variable` where it holds just those, else `state_variable`, added to
    `coords` (runs with aerodynamics or control add columns the trajectories lack)."""
    if tuple(result.variables) == VARIABLES:
        return "variable"
    coords |= _variable_coords("state_variable", "state_units", VARIABLES, "state variable")
    return "state_variable"


def to_dataset(result, attrs: dict | None = None):
    """The `xarray.Dataset` of `result` (`EnsembleResult.to_xarray`)."""
    xr = xarray_module()
    usable = np.flatnonzero(result.usable)
    coords = {
        "time": ("time", result.moments.t, _attrs("time since lift-off", "s")),
        **_variable_coords("variable", "units", result.variables, "output variable"),
        "slice_time": ("slice_time", result.slices.times, _attrs("time slice", "s")),
        "sample": ("sample", usable, _attrs("realization index of each slice sample")),
        "realization": ("realization", np.arange(result.n), _attrs("realization index")),
        "fault": ("fault", np.asarray(FAULTS), _attrs("numerical fault kind")),
    }
    statistic = ("time", "variable")
    data = {
        "mean": (
            statistic,
            result.moments.mean,
            _attrs("ensemble mean of the usable realizations"),
        ),
        "std": (statistic, result.moments.std, _attrs("ensemble standard deviation (ddof 1)")),
        "min": (statistic, result.moments.min, _attrs("ensemble minimum")),
        **{
            name: (statistic, getattr(result, name), _attrs(f"standard error of {what}"))
            for name, what in (("mean_stderr", "mean"), ("std_stderr", "std"))
            if getattr(result, name) is not None
        },
        "max": (statistic, result.moments.max, _attrs("ensemble maximum")),
        "slices": (
            ("slice_time", "sample", "variable"),
            result.slices.states,
            _attrs("state of every usable realization at the time slices"),
        ),
        "usable": (
            "realization",
            result.usable,
            _attrs("realization is in the statistics (no numerical fault)"),
        ),
        "fault_time": (
            "faulty",
            result.faults.times,
            _attrs("first saved time of a numerical fault", "s"),
        ),
        "fault_kind": (("faulty", "fault"), result.faults.kinds, _attrs("fault kinds")),
    }
    coords["faulty"] = ("faulty", result.faults.indices, _attrs("faulty realization index"))
    if result.dispersed:
        coords["parameter"] = ("parameter", np.asarray(result.dispersed), _attrs("dispersed"))
        data["draws"] = (
            ("realization", "parameter"),
            result.draws,
            _attrs("each realization's draw of each dispersed parameter (its unit)"),
        )
    if result.kept is not None:
        coords["kept"] = ("kept", result.kept_indices, _attrs("kept realization index"))
        coords["component"] = ("component", np.asarray(["F_sy", "F_sz"]))
        data["kept_state"] = (
            ("kept", "time", _kept_dimension(result, coords)),
            result.kept_states(),
            _attrs("whole trajectories of the kept realizations"),
        )
        data["kept_side_force"] = (
            ("kept", "time", "component"),
            np.asarray(result.kept.side_force),
            _attrs("side force held over the step from each saved time (body axes)", "N"),
        )
        data["kept_mass"] = (
            ("kept", "time"),
            np.asarray(result.kept.mass),
            _attrs("mass of the kept realizations", "kg"),
        )
    dataset = xr.Dataset(data, coords=coords)
    dataset.attrs.update({"title": "rocket_jax ensemble", "n": result.n, "seed": result.seed})
    dataset.attrs.update(attrs or {})
    return dataset
