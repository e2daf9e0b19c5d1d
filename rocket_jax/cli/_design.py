"""`rocket-jax design ...`: gradients, sensitivity tables, the area-ratio study and the
tuning of the controller's gains."""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from ..core._atomic import atomic_write
from ..core._errors import check_range
from ..design import _area_ratio as area_ratio
from ..design import _authority as authority
from ..design import _control as tuning
from ..design import _objectives as design
from ..design import _tuning as tuner
from ..io._design import (
    sensitivity_as_dict,
    sensitivity_table,
    write_area_ratio_study,
)
from ..io._files import write_json
from ..io._json import json_float
from ..io._tuning import no_worse, write_authority, write_tuning
from ..model._fields import get_value
from ..model._params import ParameterError
from ._budget import add_budget_command
from ._design_options import (
    add_control_options,
    add_study_options,
    add_tilt_option,
    control_options,
    design_run,
    models,
)
from ._options import (
    dispersion_from_args,
    executor_from_args,
    progress_meter,
)


def _gradient(args: argparse.Namespace) -> int:
    run = design_run(args, out=None)
    value_of_param = get_value(run.params, args.param)  # unknown names fail here, before work
    if value_of_param is None:
        raise ParameterError(f"{args.param} is not set (None): it has no gradient")
    study = run.study()
    with executor_from_args(args) as executor:
        estimate = design.estimate_with_grad(run.params, args.objective, study, executor)
    result = {
        "param": args.param,
        "objective": args.objective,
        "value": estimate.value,
        "gradient": float(np.asarray(get_value(estimate.derivative, args.param))),
        "param_value": float(np.asarray(value_of_param)),
        **run.configuration(),
        "value_stderr": json_float(estimate.value_stderr),
        "gradient_stderr": json_float(get_value(estimate.derivative_stderr, args.param)),
    }
    print(json.dumps(result) if args.json else gradient_report(result))
    return 0


def gradient_report(result: dict) -> str:
    """The line `design gradient` prints without --json."""
    return (
        f"{result['objective']} = {result['value']:.6g} ± {result['value_stderr']:.2g}; "
        f"d/d {result['param']} = {result['gradient']:.6g} ± {result['gradient_stderr']:.2g} "
        f"at {result['param']} = {result['param_value']:.6g} (N = {result['n']}, seed "
        f"{result['seed']}, T = {result['time_s']:g} s)"
    )


def _sensitivity(args: argparse.Namespace) -> int:
    run = design_run(args, out=args.out)
    study = run.study()
    with executor_from_args(args) as executor:
        start = time.perf_counter()
        table = design.sensitivity(
            run.params, study, tuple(args.objectives), progress_meter(args), executor
        )
        wall = time.perf_counter() - start
    out = Path(args.out)
    text = sensitivity_table(table)
    heading = (
        f"# Elasticities (dJ/dp) p / J\n\nN = {run.n}, seed {run.seed}, "
        f"{models(run)}, dt = {run.grid.dt} s, T = {run.grid.t_final} s, gate width "
        f"{run.side_load.gate_width:g}, preset {run.parameters.choice.preset}; {wall:.1f} s.\n\n"
    )
    atomic_write(out / "sensitivity.md", lambda tmp: tmp.write_text(heading + text + "\n"))
    write_json(
        out / "sensitivity.json",
        {
            **run.configuration(),
            "wall_time_s": round(wall, 3),
            **sensitivity_as_dict(table),
        },
    )
    print(text)
    print(f"wrote {out}/sensitivity.md and sensitivity.json", file=sys.stderr)
    return 0


def _area_ratio(args: argparse.Namespace) -> int:
    run = design_run(args, out=args.out)
    params, choice = run.params, run.parameters.choice
    for ratio in args.area_ratios + ([] if args.start is None else [args.start]):
        area_ratio.with_area_ratio(params, ratio)  # bad ratios fail before any work
    for lam in args.lambdas:
        check_range("--lambdas", lam)
    check_range("--learning-rate", args.learning_rate, gt=0.0)
    if args.steps < 1:  # else found only after the sweep
        raise ParameterError(
            f"steps = {args.steps!r} is not allowed: it must be an integer >= 1 (--steps)"
        )
    study = run.study()
    with executor_from_args(args) as executor:
        start = time.perf_counter()
        result = area_ratio.run_area_ratio_study(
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
        **run.configuration(),
        "title": f"preset {choice.preset}, {choice.thrust_model} thrust, N = {run.n}, "
        f"{models(run)}, dt = {run.grid.dt} s, gate {run.side_load.gate_width:g}",
        "objective": "J = mean_altitude - lambda * rms_lateral at T (maximised)",
        "wall_time_s": round(wall, 3),
    }
    paths = write_area_ratio_study(args.out, result, summary, run.grid.t_final)
    print("lambda  optimum eps  sweep best  |dJ/d ln eps| [m]  mean altitude [m]  RMS lateral [m]")
    for opt in result.optimisations:
        print(
            f"{opt.lam:6g}  {opt.optimum:11.3f}  {result.sweep.best(opt.lam):10.2f}  "
            f"{abs(opt.gradient[-1]):17.3g}  {opt.values['mean_altitude']:17.1f}  "
            f"{opt.values['rms_lateral']:15.1f}"
        )
    print(f"wrote {', '.join(str(p) for p in paths)} ({wall:.0f} s)", file=sys.stderr)
    return 0


def register(commands) -> None:
    """Add `design` and its subcommands to the top-level subparsers."""
    parser = commands.add_parser(
        "design",
        help="gradients of ensemble objectives; the nozzle area-ratio study; control gains",
    )
    studies = parser.add_subparsers(dest="study", required=True)
    objectives = ", ".join(design.OBJECTIVES)

    grad = studies.add_parser(
        "gradient", help="value and AD gradient of one objective w.r.t. one parameter"
    )
    add_study_options(grad)
    grad.add_argument("--param", required=True, help="SECTION.FIELD, e.g. nozzle.exit_radius")
    grad.add_argument(
        "--objective", required=True, choices=tuple(design.OBJECTIVES), help=objectives
    )
    grad.add_argument("--json", action="store_true", help="print the result as JSON (for scripts)")
    grad.set_defaults(run=_gradient)

    sens = studies.add_parser("sensitivity", help="elasticities to every physical parameter")
    add_study_options(sens)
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
    _add_control_command(studies)
    _add_authority_command(studies)
    add_budget_command(studies)


def _add_area_ratio_command(studies) -> None:
    """Add `area-ratio` to the `design` subparsers."""
    study = studies.add_parser(
        "area-ratio", help="sweep the exit area ratio, optimise a trade-off with optax"
    )
    add_study_options(study)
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


DEFAULT_CONTROL_N = 100


def _print_iterates(result: tuner.Tuning) -> None:
    fields = "  ".join(f"{name:>22}" for name in result.fields)
    print(f"iterate  {fields}  {'J':>10}  {'SE':>8}  max |g|/SE")
    for k, e in enumerate(result.iterates):
        values = "  ".join(f"{v:22.6g}" for v in e.values)
        ratio = np.max(np.abs(e.gradient) / e.gradient_stderr) if e.gradient is not None else 0
        mark = "  <- result" if k == result.result else ""
        print(
            f"{k:7d}  {values}  {e.objective:10.5g}  {e.objective_stderr:8.2g}  {ratio:10.3g}{mark}"
        )
    for i, t in result.best.unstable or result.iterates[-1].unstable:
        print(f"diverged: realization {i} at {t:.3f} s", file=sys.stderr)
    print(result.stop_reason, file=sys.stderr)


def _control(args: argparse.Namespace) -> int:
    dispersed = args.dispersed or bool(args.disperse)
    run = design_run(args, out=args.out, minimum_n=2, disperses=dispersed)
    params = run.params
    fields = tuning.check_fields(params, args.fields)
    objective, options = control_options(args)
    if args.grid_points:  # bad grid options fail before any work
        tuner.grid_axes(params, fields, args.grid_points, args.grid_span)
    dispersion = dispersion_from_args(args, run.parameters) if dispersed else None
    study = run.control_study(args.instability_tilt_deg, dispersion=dispersion)
    progress = progress_meter(args)
    with executor_from_args(args) as executor:
        start = time.perf_counter()
        result = tuner.tune_control(
            params, study, objective, fields, options, progress=progress, executor=executor
        )
        tuned_wall = time.perf_counter() - start
        grid = None
        if args.grid_points:  # around the result: does a neighbour do better?
            tuned = result.params(params)
            axes = tuner.grid_axes(tuned, fields, args.grid_points, args.grid_span)
            grid = tuner.control_grid_scan(
                tuned, study, objective, fields, axes, progress=progress, executor=executor
            )
        holdout = None
        if not args.no_holdout:
            seed = run.seed + 1 if args.holdout_seed is None else args.holdout_seed
            holdout_study = run.control_study(
                args.instability_tilt_deg, seed=seed, dispersion=dispersion
            )
            holdout = tuner.evaluate_holdout(params, result, holdout_study, seed, executor=executor)
        wall = time.perf_counter() - start
    summary = _tuning_summary(run, args, options, tuned_wall, wall, dispersion)
    paths = write_tuning(args.out, result, params, summary, grid, holdout)
    _print_iterates(result)
    _print_holdout(holdout, result)
    _print_grid(grid, result, fields)
    print(f"wrote {', '.join(str(p) for p in paths)} ({wall:.0f} s)", file=sys.stderr)
    return 0


def _tuning_summary(run, args, options, tuned_wall, wall, dispersion) -> dict:
    """The run's description in `control_tuning.json`: configuration, options, times."""
    choice = run.parameters.choice
    summary = {
        **run.configuration(),
        "title": f"preset {choice.preset}, N = {run.n}, T = {run.grid.t_final:g} s, "
        f"{models(run)}, {options.keys} keys",
        "instability_tilt_deg": args.instability_tilt_deg,
        "options": {
            "steps": options.steps,
            "learning_rate": options.learning_rate,
            "decay": options.decay,
            "clip": options.clip,
            "patience": options.patience,
        },
        "tuning_wall_time_s": round(tuned_wall, 3),
        "wall_time_s": round(wall, 3),
    }
    if dispersion is not None:
        summary["dispersion"] = list(dispersion.fields)
    return summary


def _print_holdout(holdout, result) -> None:
    """The hold-out line (and its first divergences) of `design control`."""
    if holdout is None:
        return
    print(
        f"hold-out (seed {holdout.seed}, N = {holdout.result.n}): J = "
        f"{holdout.result.objective:.5g} ± {holdout.result.objective_stderr:.2g} at the "
        f"result, {holdout.start.objective:.5g} ± {holdout.start.objective_stderr:.2g} at "
        f"the start (on the tuning's keys {result.best.objective:.5g} and "
        f"{result.iterates[0].objective:.5g})"
    )
    for i, t in holdout.result.unstable[:3]:
        print(f"hold-out diverged: realization {i} at {t:.3f} s", file=sys.stderr)


def _print_grid(grid, result, fields) -> None:
    """The grid scan's verdict line of `design control`."""
    if grid is None:
        return
    best_values, best = grid.best()
    shown = ", ".join(f"{n} = {v:.4g}" for n, v in zip(fields, best_values, strict=True))
    verdict = "no worse" if no_worse(result, grid) else "WORSE"
    print(
        f"grid scan ({grid.objective.size} points, same keys): best J = {best:.5g} at "
        f"{shown}; the tuned J = {result.best.objective:.5g} is {verdict}"
    )


def _add_control_command(studies) -> None:
    """Add `control` to the `design` subparsers."""
    study = studies.add_parser(
        "control",
        help="tune the controller's gains by gradient through the ensemble (needs [control])",
    )
    add_study_options(study, n=DEFAULT_CONTROL_N)
    add_tilt_option(study)
    add_control_options(study)
    study.add_argument("--out", default="out/control_tuning", help="output folder")
    study.set_defaults(run=_control)


DEFAULT_AUTHORITY_N = 1500  # the 0.997 quantile's interval has both ends from N = 1228


def _authority(args: argparse.Namespace) -> int:
    run = design_run(args, out=args.out, minimum_n=2)
    params, choice = run.params, run.parameters.choice
    authority.unlimited(params)  # a controller is needed, before any work
    for ratio in args.area_ratios:
        area_ratio.with_area_ratio(params, ratio)
    check_range("--quantile", args.quantile, gt=0.0, lt=1.0)
    study = run.control_study(args.instability_tilt_deg)
    with executor_from_args(args) as executor:
        start = time.perf_counter()
        sweep = authority.control_authority_sweep(
            params, study, args.area_ratios, args.quantile, progress_meter(args), executor
        )
        wall = time.perf_counter() - start
    summary = {
        **run.configuration(),
        "title": f"preset {choice.preset}, N = {run.n}, T = {run.grid.t_final:g} s, "
        f"{models(run)}, gains K_p = {float(params.control.proportional_gain):.4g}"
        f", K_d = {float(params.control.derivative_gain):.4g} s",
        "quantile": args.quantile,
        "unlimited_angle_deg": authority.UNLIMITED_DEG,
        "wall_time_s": round(wall, 3),
    }
    paths = write_authority(args.out, sweep, summary, run.grid.t_final)
    print(
        "eps     mean altitude [m]   d/d eps [m]   gimbal needed [deg] [95 % interval]   "
        "d/d eps [deg] ± SE"
    )
    front = set(sweep.front)
    for k, p in enumerate(sweep.points):
        low, high = (f"{v:.3f}" if v is not None else "-" for v in p.gimbal_needed_interval)
        mark = "  front" if k in front else ""
        print(
            f"{p.area_ratio:6.2f}  {p.mean_altitude:10.1f} ± {p.mean_altitude_stderr:<7.2g}"
            f"{p.mean_altitude_derivative:11.2f}   {p.gimbal_needed:8.3f} [{low}, {high}]"
            f"{'':10}{p.gimbal_needed_derivative:10.4f} ± {p.gimbal_needed_derivative_stderr:.2g}"
            f"{mark}"
        )
        if p.capped:
            print(
                f"  at eps {p.area_ratio:g}, {p.capped} command(s) reached the 30-degree cap: "
                "the angle needed is a lower bound once the quantile is among them",
                file=sys.stderr,
            )
        for i, t in p.unstable[:3]:
            print(
                f"  diverged at eps {p.area_ratio:g}: realization {i} at {t:.3f} s", file=sys.stderr
            )
    print(f"wrote {', '.join(str(p) for p in paths)} ({wall:.0f} s)", file=sys.stderr)
    return 0


def _add_authority_command(studies) -> None:
    """Add `authority` to the `design` subparsers."""
    study = studies.add_parser(
        "authority",
        help="mean altitude and the gimbal angle needed against the area ratio (needs [control])",
    )
    add_study_options(study, n=DEFAULT_AUTHORITY_N)
    add_tilt_option(study)
    study.add_argument(
        "--area-ratios",
        type=float,
        nargs="+",
        default=list(authority.AUTHORITY_AREA_RATIOS),
        help="exit area ratios (default 10 15 17.5 20 25 30)",
    )
    study.add_argument(
        "--quantile",
        type=float,
        default=authority.QUANTILE,
        help="quantile of the peak gimbal angle: the angle needed for P(saturation) <= 1 - "
        "quantile (default 0.997)",
    )
    study.add_argument("--out", default="out/authority", help="output folder")
    study.set_defaults(run=_authority)
