"""`rocket-jax simulate`: fly one deterministic trajectory; CSV, plot and a summary (JSON
with --json)."""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

import jax
import numpy as np

from ..analysis._control import flight_gimbal_peaks
from ..analysis._flight import flight_digest
from ..ensemble._peaks import peak_observers
from ..integrate._flight import simulate_observed
from ..integrate._grid import TimeGrid
from ..io._files import plot_flight, simulate_summary, write_trajectory_csv
from ..model._params import ParameterError
from ._options import Parameters, add_flight_options, check_folder, read_parameters, time_grid


def register(commands) -> None:
    """Add `simulate` to the top-level subparsers."""
    parser = commands.add_parser("simulate", help="fly one (deterministic) trajectory")
    add_flight_options(parser)
    parser.add_argument(
        "--side-force",
        nargs=2,
        type=float,
        default=(0.0, 0.0),
        metavar=("FY", "FZ"),
        help="constant body-frame side load (F_sy, F_sz) [N], for testing (default 0 0)",
    )
    parser.add_argument(
        "--out", default="out/simulate", help="output folder (default out/simulate)"
    )
    parser.add_argument(
        "--json", action="store_true", help="print the summary as JSON (for scripts)"
    )
    parser.set_defaults(run=run)


def side_force(args: argparse.Namespace) -> tuple[float, float]:
    """--side-force if both components are finite, else `ParameterError`."""
    force = tuple(args.side_force)
    if not np.all(np.isfinite(force)):
        shown = " ".join(f"{f:g}" for f in force)
        raise ParameterError(
            f"--side-force {shown} is not allowed: F_sy and F_sz must be finite",
            field="--side-force",
        )
    return force


@dataclasses.dataclass(frozen=True)
class SimulateRun:
    """What `rocket-jax simulate` flies, parsed once from its arguments (checked before
    any work): the `Parameters`, the `TimeGrid`, the constant `side_force` (F_sy, F_sz)
    [N], the `out` folder and whether to print `json`."""

    parameters: Parameters
    grid: TimeGrid
    side_force: tuple[float, float]
    out: Path
    json: bool


def simulate_run(args: argparse.Namespace) -> SimulateRun:
    """The `SimulateRun` of `args`."""
    parameters = read_parameters(args)
    check_folder("--out", args.out)
    force = side_force(args)
    return SimulateRun(parameters, time_grid(args), force, Path(args.out), args.json)


def run(args: argparse.Namespace) -> int:
    """Fly, write trajectory.csv and trajectory.png to --out, print the summary."""
    job = simulate_run(args)
    params, choice = job.parameters.params, job.parameters.choice
    start = time.perf_counter()
    observers = peak_observers(params, job.grid.dt)  # the gimbal peaks at every step
    trajectory, accumulators = simulate_observed(params, job.grid, job.side_force, observers)
    jax.block_until_ready(trajectory)
    wall = time.perf_counter() - start
    digest = flight_digest(trajectory, params)
    csv_path = write_trajectory_csv(job.out / "trajectory.csv", trajectory, digest.extra_columns())
    title = f"preset {choice.preset}, dt = {job.grid.dt} s"
    png_path = plot_flight(job.out / "trajectory.png", digest, title=title)
    summary = simulate_summary(choice, trajectory, digest, wall)
    if observers:
        summary |= flight_gimbal_peaks(observers, accumulators)
    print(json.dumps(summary, indent=2) if job.json else "\n".join(simulate_report(summary)))
    print(f"wrote {csv_path} and {png_path}", file=sys.stderr)
    return 0


def simulate_report(summary: dict) -> list[str]:
    """The lines `rocket-jax simulate` prints without --json: the headline numbers of
    its `summary`."""
    lateral = ", ".join(f"{v:.4g}" for v in summary["lateral_m"])
    lines = [
        f"preset {summary['preset']}, {summary['thrust_model']} thrust: at "
        f"t = {summary['t_final_s']:g} s altitude {summary['altitude_m']:.1f} m, lateral "
        f"({lateral}) m, mass {summary['mass_kg']:.1f} kg",
    ]
    end = summary["side_load_end_time_s"]
    altitude = summary["side_load_end_altitude_m"]
    lines.append(
        f"the side loads end at {altitude:.0f} m, reached at t = {end:.2f} s"
        if end is not None
        else f"the side loads end at {altitude:.0f} m, not reached in this flight"
    )
    if "alpha_max_deg" in summary:
        lines.append(
            f"angle of attack up to {summary['alpha_max_deg']:.3g} deg, dynamic pressure up "
            f"to {summary['dynamic_pressure_max_Pa']:.4g} Pa"
        )
    if "gimbal_angle_max_deg" in summary:
        lines.append(
            f"gimbal: peak angle {summary['gimbal_angle_max_deg']:.4g} deg, peak rate "
            f"{summary['gimbal_rate_max_deg_s']:.4g} deg/s, "
            f"{summary['gimbal_time_at_limit_s']:g} s at a limit"
        )
    return lines
