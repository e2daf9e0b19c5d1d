"""`rocket-jax paper`: reproduce the paper (figures, summary.json, REPORT.md)."""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys

from ..ensemble._realizations import MAX_SEED
from ..integrate._grid import TimeGrid
from ..io._run_options import SideLoadOptions
from ..model._dispersion import Dispersion
from ..model._params import ParameterError
from ._options import (
    GRID_FLAGS,
    Parameters,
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
    parser.add_argument(
        "--json", action="store_true", help="print the digest as JSON (for scripts)"
    )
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


@dataclasses.dataclass(frozen=True)
class PaperRun:
    """What `rocket-jax paper` computes, parsed once from its arguments (checked before
    any work): the `Parameters` and `dispersion`, `n` realizations from `seed`, the
    `SideLoadOptions` (the paper's hard switch), the step `dt` [s], the `DtStudy`, the
    `out` folder and whether to print `json`."""

    parameters: Parameters
    dispersion: Dispersion | None
    n: int
    seed: int
    side_load: SideLoadOptions
    dt: float
    dt_study: object
    out: str
    json: bool


def paper_run(args: argparse.Namespace) -> PaperRun:
    """The `PaperRun` of `args`."""
    from ..analysis import _paper as paper

    parameters = read_parameters(args, disperses=True)
    dispersion = dispersion_from_args(args, parameters)
    check_inputs(args)
    return PaperRun(
        parameters=parameters,
        dispersion=dispersion,
        n=args.n,
        seed=args.seed,
        side_load=side_load_options(args, gate_width=0.0),  # the paper's hard switch
        dt=args.dt,
        dt_study=paper.DtStudy(args.dt_study_n, args.dt_study_steps),
        out=args.out,
        json=args.json,
    )


def run(args: argparse.Namespace) -> int:
    """Compute the reproduction, write it to --out, print a short report (the digest as
    JSON with --json)."""
    from ..analysis import _paper as paper
    from ..analysis._claims import evaluate_all
    from ..io._paper import summary, write_paper

    job = paper_run(args)
    spec = side_load_spec(job.side_load)
    with executor_from_args(args) as executor:
        print(
            f"rocket-jax paper: N = {job.n}, seed {job.seed}, preset "
            f"{job.parameters.choice.preset}, {job.side_load.describe()}, dt = {job.dt} s "
            f"-> {job.out}",
            file=sys.stderr,
        )
        reproduction = paper.compute_paper(
            job.parameters.params,
            job.parameters.choice.preset,
            n=job.n,
            seed=job.seed,
            side_load=spec,
            dt=job.dt,
            dt_study=job.dt_study,
            progress=progress_meter(args),
            executor=executor,
            dispersion=job.dispersion,
        )
    print("writing figures, summary.json and REPORT.md", file=sys.stderr)
    data = summary(reproduction)
    paths = write_paper(reproduction, job.out, data)
    digest = paper_digest(job.out, paths, data)
    findings = [finding for _, finding in evaluate_all(reproduction)]
    claims = (sum(finding.agrees for finding in findings), len(findings))
    print(json.dumps(digest, indent=2) if job.json else "\n".join(paper_report(digest, claims)))
    return 0


def paper_digest(out, paths, data: dict) -> dict:
    """The JSON digest `--json` prints: where the files are and the headline numbers of
    `summary.json`."""
    return {
        "out": str(out),
        "files": len(paths),
        "side_load_end_time_s": data["side_load_end_time_s"],
        "side_load_end_altitude_m": data["side_load_end_altitude_m"],
        "no_side_load": data["no_side_load"],
        "std_wy_rad_s_at_slices": data["ensemble"]["wy_rad_s"]["std"],
        "wall_time_s": data["wall_time_s"],
    }


def paper_report(digest: dict, claims: tuple[int, int]) -> list[str]:
    """The lines `rocket-jax paper` prints without --json: the digest's numbers and how
    many of the paper's claims agree (`claims`: agreeing, all)."""
    end, altitude = digest["side_load_end_time_s"], digest["side_load_end_altitude_m"]
    ended = f"at t = {end:.2f} s" if end is not None else "never in this flight"
    stds = ", ".join(f"{v:.3g}" for v in digest["std_wy_rad_s_at_slices"])
    flight = digest["no_side_load"]
    return [
        f"the side loads end {ended}, at {altitude:.0f} m; without side loads the rocket is "
        f"at {flight['altitude_m_at_11s']:.0f} m at 11 s and "
        f"{flight['altitude_m_at_25s']:.0f} m at 25 s",
        f"std of w_y at the time slices: {stds} rad/s",
        f"{claims[0]} of {claims[1]} of the paper's claims agree (REPORT.md)",
        f"wrote {digest['files']} files to {digest['out']} ({digest['wall_time_s']:.0f} s)",
    ]
