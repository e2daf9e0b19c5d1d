"""Writing results: trajectory CSV and the flight plot (files written atomically)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..analysis._flight import FlightDigest
from ..core._atomic import atomic_write
from ..core._errors import ParameterError
from ..integrate._flight import Trajectory
from ..model._state import VARIABLES

TRAJECTORY_COLUMNS = ",".join(("t_s", *VARIABLES, "mass_kg"))
"""Header of `trajectory.csv`: time, the 12 state variables (`VARIABLES`), mass."""


def trajectory_table(trajectory: Trajectory) -> np.ndarray:
    """The trajectory as an (n_saved, 14) array in the order of `TRAJECTORY_COLUMNS`."""
    return np.column_stack(
        [
            np.asarray(trajectory.t),
            np.asarray(trajectory.state.as_array()),
            np.asarray(trajectory.mass),
        ]
    )


def pyplot():
    """`matplotlib.pyplot` on the non-interactive Agg backend (files only, no display)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig, path: str | os.PathLike, dpi: int = 110) -> Path:
    """Lay out, write as PNG (atomically) and close a matplotlib figure."""
    import matplotlib.pyplot as plt

    fig.tight_layout()
    path = atomic_write(path, lambda tmp: fig.savefig(tmp, dpi=dpi, format="png"))
    plt.close(fig)
    return path


def write_trajectory_csv(
    path: str | os.PathLike, trajectory: Trajectory, extra: dict | None = None
) -> Path:
    """Write `trajectory` as CSV with a header row (columns `TRAJECTORY_COLUMNS`, then
    the columns of `extra`, name -> (n_saved,) array, if given)."""
    table, header = trajectory_table(trajectory), TRAJECTORY_COLUMNS
    if extra:
        table = np.column_stack([table, *extra.values()])
        header = ",".join((header, *extra))
    return atomic_write(
        path,
        lambda tmp: np.savetxt(tmp, table, delimiter=",", header=header, comments="", fmt="%.10g"),
    )


def plot_flight(path: str | os.PathLike, digest: FlightDigest, title: str = "") -> Path:
    """PNG of altitude, speed and Mach number against time; a dashed line marks where the
    mean separation line leaves the nozzle (end of the side-load period).

    **Arguments:** `path` of the PNG, `digest` (the flight's `FlightDigest`), `title`.

    **Returns:** the path written.
    """
    plt = pyplot()
    t, altitude = digest.t, digest.altitude
    end_altitude, end_time = digest.side_load_end_altitude, digest.side_load_end_time
    fig, axes = plt.subplots(3, 1, figsize=(7, 8), sharex=True)
    panels = [
        (altitude / 1e3, "altitude X [km]"),
        (digest.speed, "speed |v| [m/s]"),
        (digest.mach, "Mach number [-]"),
    ]
    for ax, (values, label) in zip(axes, panels, strict=True):
        ax.plot(t, values, color="tab:blue")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        if end_time is not None:
            ax.axvline(end_time, color="tab:red", ls="--", lw=1)
    if end_time is not None:
        axes[0].text(
            end_time,
            altitude.max() / 1e3 * 0.9,
            f"  shock leaves nozzle\n  ({end_altitude / 1e3:.2f} km, t = {end_time:.1f} s)",
            color="tab:red",
            va="top",
        )
    axes[-1].set_xlabel("time since lift-off t [s]")
    axes[0].set_title(title or "rocket_jax flight")
    return save_figure(fig, path, dpi=120)


def _save_npz(path: Path, **arrays) -> Path:
    def write(tmp: Path):
        with open(tmp, "wb") as handle:  # a handle: savez would append ".npz" to a name
            np.savez(handle, **arrays)

    return atomic_write(path, write)


def write_json(path: str | os.PathLike, data) -> Path:
    """Write `data` as indented JSON, atomically."""
    import json

    return atomic_write(path, lambda tmp: tmp.write_text(json.dumps(data, indent=2) + "\n"))


def _stderr_arrays(result) -> dict:
    """`mean_stderr` and `std_stderr` of `statistics.npz`, where the result has them."""
    arrays = {"mean_stderr": result.moments.mean_stderr, "std_stderr": result.moments.std_stderr}
    return {name: value for name, value in arrays.items() if value is not None}


def write_ensemble(
    folder: str | os.PathLike, result, summary: dict, kept_variables=None
) -> list[Path]:
    """Write an `EnsembleResult` as `statistics.npz`, `slices.npz`, `kept.npz` and
    `summary.json` (schema in the README). Load with `np.load(..., allow_pickle=False)`.
    `kept_variables` (names) restricts the kept trajectories to those variables."""
    folder = Path(folder)
    variables = np.asarray(result.variables)
    written = [
        _save_npz(
            folder / "statistics.npz",
            t_s=result.moments.t,
            variables=variables,
            n=np.asarray(result.n),
            mean=result.moments.mean,
            std=result.moments.std,
            **_stderr_arrays(result),
            min=result.moments.min,
            max=result.moments.max,
        ),
        _save_npz(
            folder / "slices.npz",
            slice_times_s=result.slices.times,
            variables=variables,
            samples=result.slices.states,
        ),
    ]
    if result.kept is not None:
        kept = result.kept
        kept_names = VARIABLES if kept_variables is None else tuple(kept_variables)
        states = result.kept_states(kept_names)
        written.append(
            _save_npz(
                folder / "kept.npz",
                indices=result.kept_indices,
                t_s=np.asarray(kept.t[0]),
                variables=np.asarray(kept_names),
                states=states,
                side_force_N=np.asarray(kept.side_force),
                mass_kg=np.asarray(kept.mass[0]),
                masses_kg=np.asarray(kept.mass),
            )
        )
    if result.peaks.names:
        written.append(
            _save_npz(
                folder / "peaks.npz",
                names=np.asarray(result.peaks.names),
                indices=result.peaks.indices,
                values=result.peaks.values,
            )
        )
    written.append(write_json(folder / "summary.json", summary))
    return written


NETCDF_FILE = "ensemble.nc"
"""The one NetCDF file of `--format netcdf`."""


def check_netcdf() -> None:
    """`ParameterError` unless xarray and the netCDF4 engine are installed. Found, not
    imported: both are imported only to write the file, after every flight (in this
    project's test runs, XLA's persistent-cache (de)serialization later crashed in a
    process that had imported netCDF4, which bundles its own HDF5, zstd and OpenSSL)."""
    import importlib.util

    for module in ("xarray", "netCDF4"):
        if importlib.util.find_spec(module) is None:
            raise ParameterError(
                f"--format netcdf needs {module}: pip install 'rocket_jax[netcdf]'"
            )


def write_netcdf(path: str | os.PathLike, result, summary: dict) -> Path:
    """Write `result` as one NetCDF-4 file (`EnsembleResult.to_xarray`), the run's
    configuration in the attributes: every scalar entry of `summary` as an attribute of
    its own, and the whole summary as JSON in `rocket_jax_summary`."""
    import json

    scalars = {
        key: value
        for key, value in summary.items()
        if isinstance(value, str | int | float) and not isinstance(value, bool)
    }
    dataset = result.to_xarray(scalars | {"rocket_jax_summary": json.dumps(summary)})
    return atomic_write(path, lambda tmp: dataset.to_netcdf(tmp, engine="netcdf4"))


def simulate_summary(choice, trajectory, digest, wall_time: float) -> dict:
    """The summary of `rocket-jax simulate` (`docs/output-formats.md#simulate`) of the
    `ParameterChoice` `choice`, its `Trajectory`, its `analysis._flight` `digest` and the
    wall time [s] (compile included); with the aerodynamics on, the largest angle of
    attack and dynamic pressure."""
    final = np.asarray(trajectory.state.position[-1])
    summary = {
        "preset": choice.preset,
        "thrust_model": choice.thrust_model,
        "t_final_s": float(trajectory.t[-1]),
        "altitude_m": float(final[0]),
        "lateral_m": [float(final[1]), float(final[2])],
        "mass_kg": float(trajectory.mass[-1]),
        "mass_flow_kg_s": digest.mass_flow,
        "thrust_sea_level_N": digest.thrust_sea_level,
        "side_load_end_altitude_m": digest.side_load_end_altitude,
        "side_load_end_time_s": digest.side_load_end_time,
        "wall_time_s_including_compile": round(wall_time, 3),
    }
    if digest.air is not None:
        summary["alpha_max_deg"] = float(np.degrees(np.max(digest.air["alpha_rad"])))
        summary["dynamic_pressure_max_Pa"] = float(np.max(digest.air["dynamic_pressure_Pa"]))
    return summary
