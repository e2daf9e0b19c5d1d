"""`rocket-jax simulate`: fly one deterministic trajectory; CSV, plot and a JSON summary."""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import jax
import numpy as np

from ..analysis._stats import crossing_time
from ..integrate._flight import simulate
from ..io._files import plot_flight, write_trajectory_csv
from ..model._gasdynamics import thrust
from ..model._separation import engine_state, exit_altitude
from ._options import add_flight_options, check_folder, params_from_args, time_grid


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
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    """Fly, write trajectory.csv and trajectory.png to --out, print the summary."""
    params = params_from_args(args)
    check_folder("--out", args.out)
    out = Path(args.out)
    start = time.perf_counter()
    grid = time_grid(args)
    trajectory = simulate(params, grid, side_force=tuple(args.side_force))
    jax.block_until_ready(trajectory)
    wall = time.perf_counter() - start
    csv_path = write_trajectory_csv(out / "trajectory.csv", trajectory)
    png_path = plot_flight(
        out / "trajectory.png", trajectory, params, title=f"preset {args.preset}, dt = {args.dt} s"
    )
    nozzle_exit = engine_state(params)
    final = np.asarray(trajectory.state.position[-1])
    end_altitude = float(exit_altitude(params))
    altitude = np.asarray(trajectory.state.position[:, 0])
    end_time = crossing_time(np.asarray(trajectory.t), altitude, end_altitude)
    summary = {
        "preset": args.preset,
        "thrust_model": args.thrust,
        "t_final_s": float(trajectory.t[-1]),
        "altitude_m": float(final[0]),
        "lateral_m": [float(final[1]), float(final[2])],
        "mass_kg": float(trajectory.mass[-1]),
        "mass_flow_kg_s": float(nozzle_exit.mass_flow),
        "thrust_sea_level_N": float(thrust(nozzle_exit, params.atmosphere.pressure(0.0))),
        "side_load_end_altitude_m": end_altitude,
        "side_load_end_time_s": end_time,
        "wall_time_s_including_compile": round(wall, 3),
    }
    print(json.dumps(summary, indent=2))
    print(f"wrote {csv_path} and {png_path}", file=sys.stderr)
    return 0
