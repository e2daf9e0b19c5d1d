"""`rocket-jax ensemble`: a Monte Carlo ensemble with random side loads.

`run` parses the arguments once into an `EnsembleRun` (`io._ensemble_summary`), runs the
ensemble, has `io` build and write `summary.json` and the result files, and prints
`ensemble_report`, the console lines (a pure function of the run, the result and the
summary).
"""

from __future__ import annotations

import argparse
import contextlib
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from ..analysis._attribution import variance_attribution
from ..analysis._ensemble_statistics import SUMMARY_VARIABLES
from ..core._precision import PRECISIONS
from ..ensemble._engine import run_ensemble
from ..ensemble._faults import DEFAULT_EULER_MARGIN, EnsembleFault
from ..ensemble._options import (
    DEFAULT_SLICE_TIMES,
    EnsembleOutput,
    Execution,
    FaultPolicy,
    UntilStderr,
)
from ..ensemble._result import EnsembleResult
from ..io._dispersion import plot_footprint, plot_tornado, write_draws
from ..io._ensemble_summary import (
    EnsembleRun,
    aero_summary,
    control_summary,
    dispersion_summary,
    ensemble_summary,
)
from ..io._files import NETCDF_FILE, check_netcdf, write_ensemble, write_json, write_netcdf
from ..io._gimbal import plot_gimbal
from ..model._separation import exit_altitude
from ..model._state import VARIABLES
from ._options import (
    Parameters,
    add_cluster_options,
    add_dispersion_options,
    add_flight_options,
    add_gate_option,
    add_side_load_options,
    check_cluster_options,
    check_count,
    check_folder,
    check_gradient_realizations,
    check_seed,
    dispersion_from_args,
    executor_from_args,
    naming_flags,
    progress_meter,
    read_parameters,
    side_load_options,
    side_load_spec,
    time_grid,
)


def until_line(entry: dict | None, n: int) -> list[str]:
    """The console line that says which stopping condition held."""
    if entry is None:
        return []
    reached, target = entry["reached"], entry["target"]
    if reached is None:
        return [f"reached --n {n}: too few usable realizations for a standard error"]
    if entry["stopped_by"] == "stderr":
        return [
            f"stopped at N = {n} of --n {entry['n_requested']}: largest relative standard "
            f"error of the slice stds {reached:.3g} <= --until-stderr {target:g}"
        ]
    return [
        f"reached --n {n}: largest relative standard error of the slice stds {reached:.3g} "
        f"> --until-stderr {target:g}"
    ]


def ensemble_report(
    run: EnsembleRun, result: EnsembleResult, summary: dict, wall_time: float
) -> list[str]:
    """The lines `rocket-jax ensemble` prints on stdout (no I/O): the run, its faults and
    the table of `summary["std_at_slices"]` (one line in place of the rows when there are
    no time slices)."""
    lines = [
        f"{result.n} realizations, {run.side_load.describe()}, dt = {run.grid.dt} s, "
        f"{wall_time:.1f} s ({summary['realization_steps_per_s']:.3g} realization-steps/s)"
    ]
    if result.n_faulty:
        lines.append(
            f"{result.n_faulty} realization(s) flagged for numerical faults and left out of "
            f"the statistics ({summary['fault_counts']}; first at "
            f"{summary['first_fault_time_s']:g} s)"
        )
    lines += until_line(summary.get("until_stderr"), result.n)
    if result.n_impacted:
        times = result.impacts.times
        lines.append(
            f"{result.n_impacted} realization(s) came back to the ground between t = "
            f"{times.min():g} and {times.max():g} s; they stay in the statistics at their "
            "state at impact"
        )
    lines.append("ensemble std at the time slices:")
    if not len(result.slices.times):
        lines.append("  (no time slices)")
        return lines
    lines.append("  t [s]  " + "".join(f"{name:>12}" for name in SUMMARY_VARIABLES))
    std_at_slices = summary["std_at_slices"]
    for k, time_s in enumerate(result.slices.times):
        row = "".join(f"{std_at_slices[name][k]:12.4g}" for name in SUMMARY_VARIABLES)
        lines.append(f"  {time_s:5.1f}  {row}")
    return lines + attribution_report(summary.get("dispersion"))


ATTRIBUTION_VARIABLES = ("X_m", "vX_m_s", "Y_m", "Z_m")
"""The outputs whose variance shares the console shows."""


def attribution_report(entry: dict | None) -> list[str]:
    """Console lines of the variance attribution: per output, the Monte Carlo and
    linearized std and each parameter's share (none without an attribution)."""
    if not entry or "variance_share_at_end" not in entry:
        return []
    lines = [
        f"variance attribution at t = {entry['time_s']:g} s (N = {entry['usable_realizations']}, "
        f"AD derivatives averaged over {entry['gradient_realizations']}):"
    ]
    for name in ATTRIBUTION_VARIABLES:
        variance = entry["variance_at_end"][name]
        shares = entry["variance_share_at_end"][name]
        mc = variance["monte_carlo"]
        lin = variance["linearized"]
        shown = ", ".join(
            f"{p} {'n/a' if v is None else f'{100 * v:.1f} %'}" for p, v in shares.items()
        )
        lines.append(
            f"  {name:>7}: std MC {np.sqrt(mc):.4g}, linearized {np.sqrt(lin):.4g}; {shown}"
        )
    return lines


def default_slice_times(t_final: float) -> tuple[tuple[float, ...], str | None]:
    """The `DEFAULT_SLICE_TIMES` up to `t_final` [s], and a note naming those dropped
    (None when none is)."""
    kept = tuple(s for s in DEFAULT_SLICE_TIMES if s <= t_final)
    dropped = [s for s in DEFAULT_SLICE_TIMES if s not in kept]
    if not dropped:
        return kept, None
    several = len(dropped) > 1
    note = (
        f"default time slice{'s' if several else ''} {', '.join(f'{s:g}' for s in dropped)} s "
        f"{'lie' if several else 'lies'} past --t-final {t_final:g} and "
        f"{'are' if several else 'is'} dropped"
    )
    return kept, note


def write_outputs(args: argparse.Namespace, result, summary: dict) -> list[Path]:
    """The result files of `--format`: the npz files (with `dispersion.npz` for a
    dispersion run) or one `ensemble.nc`, and `summary.json` either way."""
    if args.format == "netcdf":
        folder = Path(args.out)
        return [
            write_netcdf(folder / NETCDF_FILE, result, summary),
            write_json(folder / "summary.json", summary),
        ]
    paths = write_ensemble(args.out, result, summary, kept_variables=args.keep_variables)
    if result.dispersed:
        paths.append(write_draws(Path(args.out) / "dispersion.npz", result))
    return paths


def lateral_driver(attribution) -> str | None:
    """The dispersed input with the largest variance share of Y at the end (None without
    an attribution or when no input moves Y): what the footprint plot is coloured by."""
    if attribution is None:
        return None
    shares = attribution.share[attribution.variables.index("Y_m")]
    return (
        None if not np.isfinite(shares).any() else attribution.parameters[int(np.nanargmax(shares))]
    )


def with_final_slice(slice_times, t_final: float, dispersion):
    """The slices of a dispersion run end at `t_final`, where the variance attribution
    is reported: `(slice_times, note)`, the final time added (with a note) if missing."""
    slice_times = tuple(slice_times)
    if dispersion is None or (slice_times and abs(slice_times[-1] - t_final) < 1e-9):
        return slice_times, None
    if any(abs(s - t_final) < 1e-9 for s in slice_times):
        return tuple(s for s in slice_times if abs(s - t_final) >= 1e-9) + (t_final,), None
    return slice_times + (t_final,), (
        f"time slice {t_final:g} s (--t-final) added: the variance attribution is reported there"
    )


def register(commands) -> None:
    """Add `ensemble` to the top-level subparsers."""
    parser = commands.add_parser("ensemble", help="Monte Carlo ensemble with random side loads")
    add_flight_options(parser)
    add_side_load_options(parser)
    add_gate_option(parser, 0.0)
    _add_kept_options(parser)
    _add_run_options(parser)
    add_dispersion_options(parser)
    add_cluster_options(parser)
    _add_output_options(parser)
    parser.set_defaults(run=run)


def _add_kept_options(parser: argparse.ArgumentParser) -> None:
    """--slice-times, --keep and --keep-variables: what is kept of every realization."""
    defaults = " ".join(f"{s:g}" for s in DEFAULT_SLICE_TIMES)
    parser.add_argument(
        "--slice-times",
        type=float,
        nargs="+",
        default=None,
        help=f"times [s] at which all samples are kept; saved times up to --t-final (default "
        f"{defaults}, those of them up to --t-final, with a note naming the ones dropped)",
    )
    parser.add_argument(
        "--keep",
        type=int,
        default=1,
        help="keep the whole trajectory of the first K realizations (default 1)",
    )
    parser.add_argument(
        "--keep-variables",
        nargs="+",
        choices=VARIABLES,
        default=None,
        metavar="NAME",
        help="variables of the kept trajectories (default all: " + " ".join(VARIABLES) + ")",
    )


def _add_run_options(parser: argparse.ArgumentParser) -> None:
    """--chunk-size, --euler-margin, --fail-fast, --checkpoint and --precision."""
    parser.add_argument(
        "--chunk-size",
        type=int,
        default=None,
        help="realizations per chunk (multiple of 100; default from 1 GiB)",
    )
    parser.add_argument(
        "--euler-margin",
        type=float,
        default=DEFAULT_EULER_MARGIN,
        help="flag a realization once |theta| > pi/2 - margin [rad] (default "
        f"{DEFAULT_EULER_MARGIN}); non-finite states and X < 0 are flagged too",
    )
    parser.add_argument(
        "--fail-fast",
        action="store_true",
        help="stop (exit 3) at the first flagged realization instead of leaving it out",
    )
    parser.add_argument(
        "--checkpoint",
        metavar="DIR",
        default=None,
        help="write each finished chunk's partial statistics to DIR; the same command run "
        "again resumes there (bit-identical results)",
    )
    parser.add_argument(
        "--precision",
        choices=PRECISIONS,
        default="float64",
        help="floating-point precision of the flights: float64 (default, the reference) or "
        "float32 (1.5x to 2x faster on CPU, same random draws; agreement measured in "
        "docs/benchmarks.md)",
    )


def _add_output_options(parser: argparse.ArgumentParser) -> None:
    """--until-stderr, --format and --out."""
    parser.add_argument(
        "--until-stderr",
        type=float,
        metavar="REL",
        default=None,
        help="stop after the first chunk at which the relative standard error of every "
        "reported slice std (Y, Z, vY, wy, wz) is at most REL, else at --n; set the "
        "granularity with --chunk-size",
    )
    parser.add_argument(
        "--format",
        choices=("npz", "netcdf"),
        default="npz",
        help="npz (default: statistics.npz, slices.npz, kept.npz, dispersion.npz; NumPy "
        "only) or netcdf (one labelled ensemble.nc through xarray; needs the netcdf extra)",
    )
    parser.add_argument(
        "--out", default="out/ensemble", help="output folder (default out/ensemble)"
    )


def _check_before_work(args: argparse.Namespace) -> None:
    """--seed, --n, the folders, the cluster options and the netcdf extra: checked
    before any work."""
    check_seed(args)
    check_count(args)
    check_folder("--out", args.out)
    check_folder("--checkpoint", args.checkpoint)
    check_cluster_options(args)
    if args.format == "netcdf":
        check_netcdf()


def _slice_times(args: argparse.Namespace, dispersion) -> tuple[tuple[float, ...], list[str]]:
    """The time slices of --slice-times (default `default_slice_times`) with the final
    time of a dispersion run (`with_final_slice`), and the notes that say what changed."""
    slice_times, note = args.slice_times, None
    if slice_times is None:
        slice_times, note = default_slice_times(args.t_final)
    slice_times, final_note = with_final_slice(slice_times, args.t_final, dispersion)
    return slice_times, [text for text in (note, final_note) if text]


@contextlib.contextmanager
def _naming_fail_fast() -> Iterator[None]:
    """Re-raise an `EnsembleFault` that names the library's option fail_fast with the
    flag --fail-fast in its place."""
    try:
        yield
    except EnsembleFault as fault:
        message = str(fault)
        if message.endswith("(fail_fast)"):
            message = message.removesuffix("(fail_fast)") + "(--fail-fast)"
            raise EnsembleFault(message) from fault
        raise


def _fly(args, params, ensemble: EnsembleRun, side_load, output, dispersion):
    """`(result, wall time [s])` of the ensemble `ensemble` of `params` on the executor
    of the cluster options, with --chunk-size and --checkpoint."""
    with executor_from_args(args) as executor:
        start = time.perf_counter()
        result = run_ensemble(
            params,
            ensemble.n,
            ensemble.seed,
            grid=ensemble.grid,
            side_load=side_load,
            output=output,
            faults=ensemble.faults,
            execution=Execution(
                chunk_size=args.chunk_size, checkpoint=args.checkpoint, executor=executor
            ),
            progress=progress_meter(args),
            precision=ensemble.precision,
            dispersion=dispersion,
            until=ensemble.until,
        )
        return result, time.perf_counter() - start


def run(args: argparse.Namespace) -> int:
    """Run the ensemble, write statistics.npz, slices.npz, kept.npz and summary.json to
    --out (with dispersion also dispersion.npz and tornado.png), print the report."""
    parameters = read_parameters(args, disperses=True)
    dispersion = dispersion_from_args(args, parameters)
    gradient_realizations = check_gradient_realizations(args)
    _check_before_work(args)
    side_load = side_load_options(args, gate_width=args.gate_width)
    spec = side_load_spec(side_load)
    grid = time_grid(args)
    slice_times, notes = _slice_times(args, dispersion)
    with naming_flags(
        "slice_times", "n", "seed", "chunk_size", "euler_margin", "checkpoint", "until_stderr"
    ):
        output = EnsembleOutput(slice_times, tuple(range(min(args.keep, args.n))))
        ensemble = EnsembleRun(
            parameters=parameters.choice,
            n=args.n,
            seed=args.seed,
            side_load=side_load,
            grid=grid,
            faults=FaultPolicy(args.euler_margin, args.fail_fast),
            precision=args.precision,
            until=None if args.until_stderr is None else UntilStderr(args.until_stderr),
        )
        with _naming_fail_fast():
            result, wall = _fly(args, parameters.params, ensemble, spec, output, dispersion)
    for text in notes:  # once the run is valid: bad input stays one line
        print(f"rocket-jax: note: {text}", file=sys.stderr)
    attribution = None
    if dispersion is not None and gradient_realizations:
        attribution = variance_attribution(
            parameters.params,
            result,
            dispersion,
            grid=grid,
            side_load=spec,
            gradient_realizations=gradient_realizations,
        )
    _write_and_report(args, parameters, ensemble, result, wall, dispersion, attribution)
    return 0


def _write_and_report(
    args, parameters: Parameters, ensemble: EnsembleRun, result, wall, dispersion, attribution
) -> None:
    """Write the result files, the footprint and tornado plots of a dispersion run and
    summary.json to --out; print the report."""
    summary = ensemble_summary(
        ensemble,
        result,
        wall,
        float(exit_altitude(parameters.params)),
        dispersion_summary(dispersion, result, attribution),
    )
    summary |= aero_summary(parameters.params, result)
    summary |= control_summary(parameters.params, result)
    paths = write_outputs(args, result, summary)
    if dispersion is not None:
        paths.append(
            plot_footprint(Path(args.out) / "footprint.png", result, lateral_driver(attribution))
        )
    if attribution is not None:
        paths.append(plot_tornado(Path(args.out) / "tornado.png", attribution))
    if parameters.params.control is not None and result.peaks.values.shape[0]:
        paths.append(plot_gimbal(Path(args.out) / "gimbal.png", result, parameters.params.control))
    for line in ensemble_report(ensemble, result, summary, wall):
        print(line)
    print(f"wrote {args.out}/{', '.join(path.name for path in paths)}", file=sys.stderr)
