"""`rocket-jax design ...`: gradients, sensitivity tables and the area-ratio study."""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from .._version import __version__
from ..core._atomic import atomic_write
from ..core._errors import check_range
from ..design import _area_ratio as area_ratio
from ..design import _objectives as design
from ..io._design import sensitivity_as_dict, sensitivity_table, write_area_ratio_study
from ..io._files import write_json
from ..io._json import json_float
from ..model._params import ParameterError, get_value
from ._options import (
    ParameterChoice,
    add_cluster_options,
    add_flight_options,
    add_gate_option,
    add_side_load_options,
    check_cluster_options,
    check_count,
    check_folder,
    check_seed,
    executor_from_args,
    naming_flags,
    progress_meter,
    read_parameters,
    side_load_options,
    time_grid,
)

DEFAULT_N = 50


def _study(args: argparse.Namespace) -> design.Study:
    check_cluster_options(args)
    check_seed(args)
    check_count(args, minimum=1)
    grid = time_grid(args, save_every=1)
    side_load = side_load_options(args, gate_width=args.gate_width).spec()
    with naming_flags("n", "seed"):
        return design.make_study(args.n, args.seed, grid=grid, side_load=side_load)


def _configuration(args: argparse.Namespace, choice: ParameterChoice) -> dict:
    return {
        "package_version": __version__,
        "preset": choice.preset,
        "thrust_model": choice.thrust_model,
        "overrides": list(choice.overrides),
        "n": args.n,
        "seed": args.seed,
        "spatial": args.spatial,
        "temporal": args.temporal,
        "dt_s": args.dt,
        "time_s": args.t_final,
        "gate_width": args.gate_width,
    }


def _gradient(args: argparse.Namespace) -> int:
    parameters = read_parameters(args)
    params = parameters.params
    value_of_param = get_value(params, args.param)  # unknown names fail here, before work
    if value_of_param is None:
        raise ParameterError(f"{args.param} is not set (None): it has no gradient")
    study = _study(args)
    with executor_from_args(args) as executor:
        estimate = design.estimate_with_grad(params, args.objective, study, executor)
    result = {
        "param": args.param,
        "objective": args.objective,
        "value": estimate.value,
        "gradient": float(np.asarray(get_value(estimate.derivative, args.param))),
        "param_value": float(np.asarray(value_of_param)),
        **_configuration(args, parameters.choice),
        "value_stderr": json_float(estimate.value_stderr),
        "gradient_stderr": json_float(get_value(estimate.derivative_stderr, args.param)),
    }
    print(json.dumps(result))
    return 0


def _sensitivity(args: argparse.Namespace) -> int:
    parameters = read_parameters(args)
    params = parameters.params
    check_folder("--out", args.out)
    study = _study(args)
    with executor_from_args(args) as executor:
        start = time.perf_counter()
        table = design.sensitivity(
            params, study, tuple(args.objectives), progress_meter(args), executor
        )
        wall = time.perf_counter() - start
    out = Path(args.out)
    text = sensitivity_table(table)
    heading = (
        f"# Elasticities (dJ/dp) p / J\n\nN = {args.n}, seed {args.seed}, "
        f"{args.spatial}/{args.temporal}, dt = {args.dt} s, T = {args.t_final} s, gate width "
        f"{args.gate_width:g}, preset {parameters.choice.preset}; {wall:.1f} s.\n\n"
    )
    atomic_write(out / "sensitivity.md", lambda tmp: tmp.write_text(heading + text + "\n"))
    write_json(
        out / "sensitivity.json",
        {
            **_configuration(args, parameters.choice),
            "wall_time_s": round(wall, 3),
            **sensitivity_as_dict(table),
        },
    )
    print(text)
    print(f"wrote {out}/sensitivity.md and sensitivity.json", file=sys.stderr)
    return 0


def _area_ratio(args: argparse.Namespace) -> int:
    parameters = read_parameters(args)
    params, choice = parameters.params, parameters.choice
    check_folder("--out", args.out)
    for ratio in args.area_ratios + ([] if args.start is None else [args.start]):
        area_ratio.with_area_ratio(params, ratio)  # bad ratios fail before any work
    for lam in args.lambdas:
        check_range("--lambdas", lam)
    check_range("--learning-rate", args.learning_rate, gt=0.0)
    if args.steps < 1:  # else found only after the sweep
        raise ParameterError(
            f"steps = {args.steps!r} is not allowed: it must be an integer >= 1 (--steps)"
        )
    study = _study(args)
    with executor_from_args(args) as executor:
        start = time.perf_counter()
        result = area_ratio.run(
            params,
            study,
            area_ratios=args.area_ratios,
            lambdas=args.lambdas,
            start=args.start,
            steps=args.steps,
            learning_rate=args.learning_rate,
            progress=progress_meter(args),
            executor=executor,
        )
        wall = time.perf_counter() - start
    summary = {
        **_configuration(args, choice),
        "title": f"preset {choice.preset}, {choice.thrust_model} thrust, N = {args.n}, "
        f"{args.spatial}/{args.temporal}, "
        f"dt = {args.dt} s, gate {args.gate_width:g}",
        "objective": "J = mean_altitude - lambda * rms_lateral at T (maximised)",
        "wall_time_s": round(wall, 3),
    }
    paths = write_area_ratio_study(args.out, result, summary, args.t_final)
    print("lambda  optimum eps  sweep best  |dJ/d ln eps| [m]  mean altitude [m]  RMS lateral [m]")
    for opt in result.optimisations:
        print(
            f"{opt.lam:6g}  {opt.optimum:11.3f}  {result.sweep.best(opt.lam):10.2f}  "
            f"{abs(opt.gradient[-1]):17.3g}  {opt.values['mean_altitude']:17.1f}  "
            f"{opt.values['rms_lateral']:15.1f}"
        )
    print(f"wrote {', '.join(str(p) for p in paths)} ({wall:.0f} s)", file=sys.stderr)
    return 0


def _add_study_options(parser: argparse.ArgumentParser) -> None:
    add_flight_options(parser, grid=False)
    parser.add_argument(
        "--t-final",
        type=float,
        default=25.0,
        help="time T [s] at which the objectives are taken (default 25)",
    )
    add_side_load_options(parser, n=DEFAULT_N)
    add_gate_option(parser, design.DEFAULT_GATE_WIDTH)
    add_cluster_options(parser)


def register(commands) -> None:
    """Add `design` and its subcommands to the top-level subparsers."""
    parser = commands.add_parser(
        "design", help="gradients of ensemble objectives; the nozzle area-ratio study"
    )
    studies = parser.add_subparsers(dest="study", required=True)
    objectives = ", ".join(design.OBJECTIVES)

    grad = studies.add_parser(
        "gradient", help="value and AD gradient of one objective w.r.t. one parameter (JSON)"
    )
    _add_study_options(grad)
    grad.add_argument("--param", required=True, help="SECTION.FIELD, e.g. nozzle.exit_radius")
    grad.add_argument(
        "--objective", required=True, choices=tuple(design.OBJECTIVES), help=objectives
    )
    grad.set_defaults(run=_gradient)

    sens = studies.add_parser("sensitivity", help="elasticities to every physical parameter")
    _add_study_options(sens)
    sens.add_argument(
        "--objectives",
        nargs="+",
        choices=tuple(design.OBJECTIVES),
        default=list(design.OBJECTIVES),
        metavar="NAME",
        help=f"objectives (default all: {objectives})",
    )
    sens.add_argument("--out", default="out/sensitivity", help="output folder")
    sens.set_defaults(run=_sensitivity)
    _add_area_ratio_command(studies)


def _add_area_ratio_command(studies) -> None:
    """Add `area-ratio` to the `design` subparsers."""
    study = studies.add_parser(
        "area-ratio", help="sweep the exit area ratio, optimise a trade-off with optax"
    )
    _add_study_options(study)
    study.add_argument(
        "--area-ratios",
        type=float,
        nargs="+",
        default=list(area_ratio.DEFAULT_AREA_RATIOS),
        help="swept area ratios (default 5 to 40 in steps of 2.5)",
    )
    study.add_argument(
        "--lambdas",
        type=float,
        nargs="+",
        default=list(area_ratio.DEFAULT_LAMBDAS),
        help="trade-off weights: maximise mean altitude - lambda * RMS lateral (default 0 0.1 1)",
    )
    study.add_argument(
        "--start", type=float, default=None, help="first iterate (default: the sweep's best)"
    )
    study.add_argument(
        "--steps",
        type=int,
        default=area_ratio.DEFAULT_STEPS,
        help=f"Adam steps (default {area_ratio.DEFAULT_STEPS})",
    )
    study.add_argument(
        "--learning-rate", type=float, default=0.05, help="Adam learning rate on ln eps"
    )
    study.add_argument("--out", default="out/area_ratio", help="output folder")
    study.set_defaults(run=_area_ratio)
