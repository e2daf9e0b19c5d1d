"""`rocket-jax paper`: reproduce the paper (figures, summary.json, REPORT.md)."""

from __future__ import annotations

import argparse
import json
import sys

from ..ensemble._realizations import MAX_SEED
from ..integrate._grid import TimeGrid
from ..model._params import ParameterError
from ._options import (
    GRID_FLAGS,
    add_cluster_options,
    add_dispersion_options,
    add_flight_options,
    add_side_load_options,
    check_cluster_options,
    check_count,
    check_folder,
    check_seed,
    dispersion_from_args,
    executor_from_args,
    naming_flags,
    progress_meter,
    read_parameters,
    side_load_options,
    side_load_spec,
)


def register(commands) -> None:
    """Add `paper` to the top-level subparsers."""
    parser = commands.add_parser(
        "paper", help="reproduce the paper: figures, summary.json, REPORT.md"
    )
    add_flight_options(parser, grid=False)
    add_side_load_options(parser, max_seed="2**63 - 2")
    parser.add_argument(
        "--dt-study-n",
        type=int,
        default=200,
        help="realizations per run of the dt study (default 200)",
    )
    parser.add_argument(
        "--dt-study-steps",
        type=float,
        nargs="+",
        default=[5e-4, 1e-3, 2e-3, 4e-3],
        help="steps [s] of the dt study (default 0.0005 0.001 0.002 0.004)",
    )
    add_dispersion_options(parser, attribution=False)
    add_cluster_options(parser)
    parser.add_argument("--out", default="out/paper", help="output folder (default out/paper)")
    parser.set_defaults(run=run)


def _check_grid(dt: float, t_final: float, save_every) -> None:
    """The grid of step `dt` to `t_final` that the computation will fly, saved every
    `save_every(dt)` steps, checked before anything flies (for a step that is not finite
    and > 0, or too small, the library's save interval is not even defined)."""
    TimeGrid(dt, t_final, 1)
    TimeGrid(dt, t_final, max(1, save_every(dt)))


def check_inputs(args: argparse.Namespace) -> None:
    """Everything `paper.compute_paper` would find wrong only after some flying."""
    from ..analysis import _paper as paper

    check_seed(args)
    if args.seed == MAX_SEED:  # the side-load draws use seed + 1
        raise ParameterError(
            f"seed = {args.seed} is not allowed: it must be an integer in [0, 2**63 - 2] (--seed)"
        )
    check_count(args)
    check_folder("--out", args.out)
    check_cluster_options(args)
    with naming_flags(flags=dict.fromkeys(GRID_FLAGS, "--dt")):  # T is fixed: 25 s
        _check_grid(args.dt, paper.T_FINAL, paper._save_every)
    for step in args.dt_study_steps:
        try:
            _check_grid(step, paper.DT_STUDY_TIME, lambda dt: round(paper.DT_STUDY_TIME / dt))
        except ParameterError as error:
            raise ParameterError(f"--dt-study-steps {step:g}: {error}") from error


def run(args: argparse.Namespace) -> int:
    """Compute the reproduction, write it to --out, print a JSON digest."""
    from ..analysis import _paper as paper
    from ..io._paper import summary, write_paper

    parameters = read_parameters(args, disperses=True)
    dispersion = dispersion_from_args(args, parameters)
    check_inputs(args)
    side_load = side_load_options(args, gate_width=0.0)  # paper flies the hard switch
    spec = side_load_spec(side_load)
    with executor_from_args(args) as executor:
        print(
            f"rocket-jax paper: N = {args.n}, seed {args.seed}, preset "
            f"{parameters.choice.preset}, {side_load.describe()}, dt = {args.dt} s -> {args.out}",
            file=sys.stderr,
        )
        reproduction = paper.compute_paper(
            parameters.params,
            parameters.choice.preset,
            n=args.n,
            seed=args.seed,
            side_load=spec,
            dt=args.dt,
            dt_study=paper.DtStudy(args.dt_study_n, args.dt_study_steps),
            progress=progress_meter(args),
            executor=executor,
            dispersion=dispersion,
        )
    print("writing figures, summary.json and REPORT.md", file=sys.stderr)
    data = summary(reproduction)
    paths = write_paper(reproduction, args.out, data)
    print(
        json.dumps(
            {
                "out": str(args.out),
                "files": len(paths),
                "side_load_end_time_s": data["side_load_end_time_s"],
                "side_load_end_altitude_m": data["side_load_end_altitude_m"],
                "no_side_load": data["no_side_load"],
                "std_wy_rad_s_at_slices": data["ensemble"]["wy_rad_s"]["std"],
                "wall_time_s": data["wall_time_s"],
            },
            indent=2,
        )
    )
    return 0
