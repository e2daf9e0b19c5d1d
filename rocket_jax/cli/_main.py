"""Command-line interface: `rocket-jax simulate ...`.

Bad input (unknown or out-of-range parameters, a bad time grid) prints one line naming
the problem and exits with status 2, without a traceback.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

import jax
import numpy as np

from .._version import __version__
from ..analysis._stats import crossing_time
from ..core._progress import AbstractProgressMeter, NoProgressMeter, TqdmProgressMeter
from ..ensemble._engine import use_all_cores
from ..ensemble._faults import DEFAULT_EULER_MARGIN, FAULTS, EnsembleFault
from ..ensemble._options import EnsembleOutput, Execution, FaultPolicy
from ..integrate._flight import simulate
from ..integrate._grid import TimeGrid
from ..io import _config as config
from ..io._files import plot_flight, write_trajectory_csv
from ..model import _presets as presets
from ..model._dynamics import VARIABLES as VARIABLE_NAMES
from ..model._gasdynamics import thrust
from ..model._params import THRUST_MODELS, ParameterError, RocketParams, field_names, with_value
from ..model._separation import engine_state, exit_altitude
from ..model._sideload import (
    DEFAULT_CORRELATION_TIME,
    SPATIAL_MODELS,
    TEMPORAL_MODELS,
    SideLoadSpec,
)


def _add_parameter_options(parser: argparse.ArgumentParser) -> None:
    """--preset, --thrust, --config and --set: where the model parameters come from."""
    parser.add_argument(
        "--preset",
        choices=sorted(presets.PRESETS),
        default=None,
        help="starting parameters (default: the config file's preset, else paper)",
    )
    parser.add_argument(
        "--thrust",
        choices=THRUST_MODELS,
        default=None,
        help="thrust model: isentropic (Eq. 8 throughout, the paper's; default) or separated "
        "(truncated-nozzle thrust while the flow separates); overrides the config file",
    )
    parser.add_argument(
        "--config",
        metavar="FILE.toml",
        default=None,
        help="parameter file (TOML; `rocket-jax config --dump` writes a complete one), "
        "applied to the preset before --set",
    )
    parser.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="SECTION.FIELD=VALUE",
        help="override a parameter, e.g. nozzle.exit_radius=0.3 (repeatable); "
        "`rocket-jax params` lists them",
    )


def _add_flight_options(parser: argparse.ArgumentParser, grid: bool = True) -> None:
    _add_parameter_options(parser)
    parser.add_argument("--dt", type=float, default=1.0e-3, help="RK4 step [s] (default 0.001)")
    if grid:
        parser.add_argument("--t-final", type=float, default=25.0, help="end time [s] (default 25)")
        parser.add_argument(
            "--save-every", type=int, default=10, help="save every k-th step (default 10)"
        )


def build_params(
    preset: str,
    overrides: list[str],
    thrust_model: str = "isentropic",
    config_table=None,
    source: str = "config",
) -> RocketParams:
    """The preset, then the sections of the parsed config file `config_table` (see
    `rocket_jax.config`; `source` names it in messages), then the `section.field=value`
    overrides, with the thrust model applied (raises `ParameterError`)."""
    params = dataclasses.replace(presets.by_name(preset), thrust_model=thrust_model)
    if config_table:
        sections = {k: v for k, v in config_table.items() if k not in config.TOP_LEVEL_KEYS}
        params = config.from_table(sections, params, source=source)
    for item in overrides:
        name, sep, text = item.partition("=")
        if not sep:
            raise ParameterError(f"--set {item!r}: expected SECTION.FIELD=VALUE")
        try:
            value = float(text)
        except ValueError:
            raise ParameterError(f"--set {item!r}: {text!r} is not a number") from None
        params = with_value(params, name.strip(), value)
    return params


def params_from_args(args: argparse.Namespace) -> RocketParams:
    """The parameters a command runs with: --preset, --config, --set and --thrust, in the
    precedence command line > config file > preset. Fills in `args.preset` and
    `args.thrust` with the values used."""
    table, source = {}, f"--config {args.config}"
    if args.config:
        table = config.read(args.config)
        config.check_top_level(table, source)  # preset and thrust model are read here
    args.preset = args.preset or table.get("preset", "paper")
    args.thrust = args.thrust or table.get("thrust_model", "isentropic")
    return build_params(args.preset, args.overrides, args.thrust, table, source)


def _simulate(args: argparse.Namespace) -> int:
    params = params_from_args(args)
    out = Path(args.out)
    start = time.perf_counter()
    grid = TimeGrid(args.dt, args.t_final, args.save_every)
    trajectory = simulate(params, grid, side_force=tuple(args.side_force))
    jax.block_until_ready(trajectory)
    wall = time.perf_counter() - start
    csv_path = write_trajectory_csv(out / "trajectory.csv", trajectory)
    png_path = plot_flight(
        out / "trajectory.png", trajectory, params, title=f"preset {args.preset}, dt = {args.dt} s"
    )
    exit = engine_state(params)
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
        "mass_flow_kg_s": float(exit.mass_flow),
        "thrust_sea_level_N": float(thrust(exit, params.atmosphere.pressure(0.0))),
        "side_load_end_altitude_m": end_altitude,
        "side_load_end_time_s": end_time,
        "wall_time_s_including_compile": round(wall, 3),
    }
    print(json.dumps(summary, indent=2))
    print(f"wrote {csv_path} and {png_path}", file=sys.stderr)
    return 0


SUMMARY_VARIABLES = ("Y_m", "Z_m", "vY_m_s", "wy_rad_s", "wz_rad_s")


def side_load_spec(args: argparse.Namespace) -> SideLoadSpec:
    """The `SideLoadSpec` of the command-line options (models from the registries
    `SPATIAL_MODELS`, `TEMPORAL_MODELS`)."""
    for name, value in (
        ("--hold-time", args.hold_time),
        ("--correlation-time", args.correlation_time),
    ):
        if not (np.isfinite(value) and value > 0):
            raise ParameterError(f"{name} = {value} is not allowed: it must be finite and > 0")
    options = {
        "line": {"segments": args.segments},
        "held": {"hold_time": args.hold_time},
        "ou": {"correlation_time": args.correlation_time},
    }
    spatial = SPATIAL_MODELS[args.spatial](**options.get(args.spatial, {}))
    temporal = TEMPORAL_MODELS[args.temporal](**options.get(args.temporal, {}))
    return SideLoadSpec(spatial, temporal, getattr(args, "gate_width", 0.0))


def progress_meter(args: argparse.Namespace) -> AbstractProgressMeter:
    """No bar with `--no-progress`, else a tqdm bar on stderr."""
    return NoProgressMeter() if args.no_progress else TqdmProgressMeter()


def _ensemble(args: argparse.Namespace) -> int:
    from ..ensemble._engine import run_ensemble
    from ..ensemble._result import throughput
    from ..io._files import write_ensemble

    params = params_from_args(args)
    side_load = side_load_spec(args)
    start = time.perf_counter()
    result = run_ensemble(
        params,
        args.n,
        args.seed,
        grid=TimeGrid(args.dt, args.t_final, args.save_every),
        side_load=side_load,
        output=EnsembleOutput(args.slice_times, tuple(range(min(args.keep, args.n)))),
        faults=FaultPolicy(args.euler_margin, args.fail_fast),
        execution=Execution(chunk_size=args.chunk_size, checkpoint=args.checkpoint),
        progress=progress_meter(args),
    )
    wall = time.perf_counter() - start
    columns = [result.variable(name) for name in SUMMARY_VARIABLES]
    std_at_slices = {
        name: result.slices[:, :, c].std(axis=1, ddof=1).tolist()
        for name, c in zip(SUMMARY_VARIABLES, columns, strict=True)
    }
    summary = {
        "package_version": __version__,
        "preset": args.preset,
        "thrust_model": args.thrust,
        "overrides": args.overrides,
        "n": args.n,
        "seed": args.seed,
        "spatial": args.spatial,
        "segments": args.segments if args.spatial == "line" else None,
        "temporal": args.temporal,
        "hold_time_s": args.hold_time if args.temporal == "held" else None,
        "correlation_time_s": args.correlation_time if args.temporal == "ou" else None,
        "gate_width": args.gate_width,
        "dt_s": args.dt,
        "t_final_s": args.t_final,
        "save_every": args.save_every,
        "side_load_end_altitude_m": float(exit_altitude(params)),
        "time_slices_s": [float(s) for s in result.slice_times],
        "std_at_slices": std_at_slices,
        "roll_rate_max_abs_rad_s": float(
            np.max(np.abs(result.slices[:, :, result.variable("wx_rad_s")]))
        ),
        "wall_time_s": round(wall, 3),
        "realization_steps_per_s": round(throughput(result, wall, args.dt)),
        "euler_margin_rad": args.euler_margin,
        "faulty_realizations": result.n_faulty,
        "fault_counts": {
            kind: int(result.fault_kinds[:, k].sum()) for k, kind in enumerate(FAULTS)
        },
        "first_fault_time_s": float(result.fault_times.min()) if result.n_faulty else None,
        "fault_indices": result.fault_indices.tolist(),
    }
    write_ensemble(args.out, result, summary, kept_variables=args.keep_variables)
    print(
        f"{args.n} realizations, {args.spatial}/{args.temporal}, dt = {args.dt} s, "
        f"{wall:.1f} s ({summary['realization_steps_per_s']:.3g} realization-steps/s)"
    )
    if result.n_faulty:
        print(
            f"{result.n_faulty} realization(s) flagged for numerical faults and left out of "
            f"the statistics ({summary['fault_counts']}; first at "
            f"{summary['first_fault_time_s']:g} s)"
        )
    print("ensemble std at the time slices:")
    print("  t [s]  " + "".join(f"{name:>12}" for name in SUMMARY_VARIABLES))
    for k, time_s in enumerate(result.slice_times):
        row = "".join(f"{std_at_slices[name][k]:12.4g}" for name in SUMMARY_VARIABLES)
        print(f"  {time_s:5.1f}  {row}")
    print(f"wrote {args.out}/statistics.npz, slices.npz, kept.npz, summary.json", file=sys.stderr)
    return 0


def _paper(args: argparse.Namespace) -> int:
    from ..analysis import _paper as paper
    from ..io._paper import write_paper

    params = params_from_args(args)
    side_load = side_load_spec(args)
    print(
        f"rocket-jax paper: N = {args.n}, seed {args.seed}, preset {args.preset}, "
        f"{args.spatial}/{args.temporal}, dt = {args.dt} s -> {args.out}",
        file=sys.stderr,
    )
    reproduction = paper.compute(
        params,
        args.preset,
        n=args.n,
        seed=args.seed,
        side_load=side_load,
        dt=args.dt,
        dt_study=paper.DtStudy(args.dt_study_n, args.dt_study_steps),
        progress=not args.no_progress,
    )
    print("writing figures, summary.json and REPORT.md", file=sys.stderr)
    paths = write_paper(reproduction, args.out)
    data = paper.summary(reproduction)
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


def _add_side_load_options(parser: argparse.ArgumentParser, n: int = 1000) -> None:
    parser.add_argument("--n", type=int, default=n, help=f"realizations (default {n})")
    parser.add_argument("--seed", type=int, default=0, help="root seed (default 0)")
    parser.add_argument(
        "--spatial",
        choices=tuple(SPATIAL_MODELS),
        default="direct",
        help="side-load spatial model (default direct: same law as line)",
    )
    parser.add_argument("--segments", type=int, default=64, help="line segments (default 64)")
    parser.add_argument(
        "--temporal",
        choices=tuple(TEMPORAL_MODELS),
        default="per_step",
        help="side-load time model (default per_step, the paper's)",
    )
    parser.add_argument("--hold-time", type=float, default=0.01, help="held: hold time [s]")
    parser.add_argument(
        "--correlation-time",
        type=float,
        default=DEFAULT_CORRELATION_TIME,
        help="ou: correlation time tau_s [s] (default 1/(2 pi 54.8 Hz))",
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def _add_gate_option(parser: argparse.ArgumentParser, default: float) -> None:
    parser.add_argument(
        "--gate-width",
        type=float,
        default=default,
        help="relative width w of the smooth side-load end in ambient pressure; 0 is the "
        f"paper's hard switch (default {default:g})",
    )


def _params(args: argparse.Namespace) -> int:
    params = params_from_args(args)
    from ..model._params import get_value

    for name in field_names(params):
        value = get_value(params, name)
        shown = "None" if value is None else f"{float(np.asarray(value)):.10g}"
        print(f"{name} = {shown}")
    print(f"thrust_model = {params.thrust_model}")
    return 0


def _config(args: argparse.Namespace) -> int:
    if not args.dump:
        raise ParameterError("rocket-jax config: nothing to do; use --dump")
    print(config.dump(params_from_args(args)), end="")
    return 0


def make_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="rocket-jax",
        description="Nozzle random side loads on a 6-DOF sounding rocket (JAX).",
    )
    parser.add_argument("--version", action="version", version=f"rocket_jax {__version__}")
    commands = parser.add_subparsers(dest="command", required=True)

    sim = commands.add_parser("simulate", help="fly one (deterministic) trajectory")
    _add_flight_options(sim)
    sim.add_argument(
        "--side-force",
        nargs=2,
        type=float,
        default=(0.0, 0.0),
        metavar=("FY", "FZ"),
        help="constant body-frame side load (F_sy, F_sz) [N], for testing (default 0 0)",
    )
    sim.add_argument("--out", default="out/simulate", help="output folder (default out/simulate)")
    sim.set_defaults(run=_simulate)

    ens = commands.add_parser("ensemble", help="Monte Carlo ensemble with random side loads")
    _add_flight_options(ens)
    _add_side_load_options(ens)
    _add_gate_option(ens, 0.0)
    ens.add_argument(
        "--slice-times",
        type=float,
        nargs="+",
        default=[1.0, 2.5, 7.0, 15.0, 25.0],
        help="times [s] at which all samples are kept",
    )
    ens.add_argument(
        "--keep",
        type=int,
        default=1,
        help="keep the whole trajectory of the first K realizations (default 1)",
    )
    ens.add_argument(
        "--keep-variables",
        nargs="+",
        choices=VARIABLE_NAMES,
        default=None,
        metavar="NAME",
        help="variables of the kept trajectories (default all: " + " ".join(VARIABLE_NAMES) + ")",
    )
    ens.add_argument(
        "--chunk-size",
        type=int,
        default=None,
        help="realizations per chunk (multiple of 100; default from 1 GiB)",
    )
    ens.add_argument(
        "--euler-margin",
        type=float,
        default=DEFAULT_EULER_MARGIN,
        help="flag a realization once |theta| > pi/2 - margin [rad] (default "
        f"{DEFAULT_EULER_MARGIN}); non-finite states and X < 0 are flagged too",
    )
    ens.add_argument(
        "--fail-fast",
        action="store_true",
        help="stop (exit 3) at the first flagged realization instead of leaving it out",
    )
    ens.add_argument(
        "--checkpoint",
        metavar="DIR",
        default=None,
        help="write each finished chunk's partial statistics to DIR; the same command run "
        "again resumes there (bit-identical results)",
    )
    ens.add_argument("--out", default="out/ensemble", help="output folder (default out/ensemble)")
    ens.set_defaults(run=_ensemble)

    rep = commands.add_parser("paper", help="reproduce the paper: figures, summary.json, REPORT.md")
    _add_flight_options(rep, grid=False)
    _add_side_load_options(rep)
    rep.add_argument(
        "--dt-study-n",
        type=int,
        default=200,
        help="realizations per run of the dt study (default 200)",
    )
    rep.add_argument(
        "--dt-study-steps",
        type=float,
        nargs="+",
        default=[5e-4, 1e-3, 2e-3, 4e-3],
        help="steps [s] of the dt study (default 0.0005 0.001 0.002 0.004)",
    )
    rep.add_argument("--out", default="out/paper", help="output folder (default out/paper)")
    rep.set_defaults(run=_paper)

    from ._design import add_design_parser

    add_design_parser(commands)

    show = commands.add_parser("params", help="print every parameter of a preset")
    _add_parameter_options(show)
    show.set_defaults(run=_params)

    dump = commands.add_parser("config", help="print the parameters as a TOML config file")
    dump.add_argument(
        "--dump", action="store_true", help="print every parameter as TOML (the only action)"
    )
    _add_parameter_options(dump)
    dump.set_defaults(run=_config)
    return parser


def main(argv: list[str] | None = None) -> int:
    use_all_cores()
    parser = make_parser()
    args = parser.parse_args(argv)
    try:
        return args.run(args)
    except ParameterError as error:
        print(f"rocket-jax: error: {error}", file=sys.stderr)
        return 2
    except EnsembleFault as error:
        print(f"rocket-jax: numerical fault: {error}", file=sys.stderr)
        return 3


if __name__ == "__main__":
    sys.exit(main())
