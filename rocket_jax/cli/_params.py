"""`rocket-jax params` (every parameter of a preset) and `rocket-jax config --dump` (them
as a TOML config file)."""

from __future__ import annotations

import argparse
import math
import sys

import numpy as np

from ..analysis._control import (
    burnout,
    cone_angle,
    loop_warnings,
    pitch_plane,
    reference_flight,
    side_load_end,
    static_trim,
)
from ..integrate._flight import final_state, simulate
from ..integrate._grid import TimeGrid
from ..io import _config as config
from ..model._air_load import air_data, static_margin
from ..model._attitude import rotation_matrix
from ..model._fields import field_names, get_value
from ..model._params import ParameterError
from ._options import add_parameter_options, read_parameters


def register(commands) -> None:
    """Add `params` and `config` to the top-level subparsers."""
    show = commands.add_parser("params", help="print every parameter of a preset")
    add_parameter_options(show)
    show.set_defaults(run=run_params)

    dump = commands.add_parser("config", help="print the parameters as a TOML config file")
    dump.add_argument(
        "--dump", action="store_true", help="print every parameter as TOML (the only action)"
    )
    add_parameter_options(dump)
    dump.set_defaults(run=run_config)


def run_params(args: argparse.Namespace) -> int:
    """Print `name = value` for every parameter, then the thrust model."""
    params = read_parameters(args).params
    for name in field_names(params):
        value = get_value(params, name)
        shown = "None" if value is None else f"{float(np.asarray(value)):.10g}"
        print(f"{name} = {shown}")
    print(f"thrust_model = {params.thrust_model}")
    if params.aero is not None:
        _print_static_margin(params)
    if params.control is not None:
        _print_pitch_plane(params)
    return 0


def _print_pitch_plane(params) -> None:
    """The linear pitch plane of the control (`analysis._control`) at lift-off, where
    the side loads end and at burn-out (the deterministic flight without side loads,
    dt = 10 ms), each later instant's broken bounds warned of."""
    instants = [("liftoff", 0.0, None)]
    if float(params.flight.burn_time) > 0.0:
        flight = reference_flight(params)
        end = side_load_end(params, trajectory=flight)
        if end is not None:
            instants.append(("side_load_end", *end))
        instants.append(("burnout", *burnout(params, trajectory=flight)))
    planes = []
    for name, t, state in instants:
        plane = pitch_plane(params, t, state)
        print(f"control_{name}_time_s = {t:.4g}")
        print(f"control_{name}_mu_c_per_s2 = {plane.control_authority:.6g}")
        print(f"control_{name}_mu_alpha_per_s2 = {plane.aero_stiffness:.6g}")
        print(f"control_{name}_natural_frequency_rad_s = {plane.natural_frequency:.6g}")
        print(f"control_{name}_damping_ratio = {plane.damping_ratio:.6g}")
        print(f"control_{name}_phase_margin_deg = {plane.phase_margin_deg():.6g}")
        low, high = plane.gain_margins()
        print(f"control_{name}_gain_margin_low_db = {_decibels(low):.6g}")
        print(f"control_{name}_gain_margin_high_db = {_decibels(high):.6g}")
        print(f"control_{name}_delay_margin_s = {plane.delay_margin_s():.6g}")
        if plane.sample_period > 0.0:
            print(f"control_{name}_discrete_spectral_radius = {plane.spectral_radius():.6g}")
        print(f"control_{name}_stable = {str(plane.stable).lower()}")
        planes.append((name, t, plane))
    trim = static_trim(params)
    if trim is not None:
        cone = math.degrees(cone_angle(trim))
        print(f"control_static_trim_1_deg = {np.degrees(trim[0]):.6g}")
        print(f"control_static_trim_2_deg = {np.degrees(trim[1]):.6g}")
        print(f"control_static_trim_cone_deg = {cone:.6g}")
    for name, t, plane in planes[1:]:  # lift-off is warned of where params are read
        at = {"side_load_end": "where the side loads end", "burnout": "at burn-out"}[name]
        for line in loop_warnings(plane, f"{at} (t = {t:.4g} s)"):
            print(f"rocket-jax: warning: {line}", file=sys.stderr)
    print(
        "(linear pitch plane, small angles: mu_c = T l_g / I, mu_alpha = q S C_N_alpha "
        "(b - x_cp) / I; natural frequency and damping without the actuator lag, the phase "
        "margin with it)"
    )
    print(
        "(gain margins: the factors on the loop gain at which it loses stability, low for a "
        "statically unstable airframe, high from the lag and the delay; the delay margin: "
        "the further delay it tolerates"
        + (
            "; with the sampled controller the margins count the hold as half a sample of "
            "delay, and the loop is stable when its exact discrete poles lie inside the "
            "unit circle)"
            if params.control.sampled
            else ")"
        )
    )
    if trim is not None:
        print(
            "(static trim: the steady gimbal angles that hold the thrust line through the "
            "centre of mass against the misalignment and the offset, drag neglected)"
        )


def _decibels(factor: float) -> float:
    """20 log10 of a gain factor (-inf for 0, inf for inf)."""
    if factor == 0.0:
        return -math.inf
    return 20.0 * math.log10(factor)


def _print_static_margin(params) -> None:
    """The static margin at lift-off (M = 0) and at burn-out (the Mach number of the
    deterministic flight without side loads, flown here with dt = 10 ms)."""
    print(f"aero = {type(params.aero).__name__}")
    print(f"static_margin_liftoff_cal = {float(static_margin(params, 0.0)):.4g}")
    burn_time = float(params.flight.burn_time)
    if burn_time > 0.0:
        dt = 0.01
        steps = max(1, round(burn_time / dt))
        grid = TimeGrid(dt=burn_time / steps, t_final=burn_time, save_every=steps)
        state = final_state(simulate(params, grid))
        mach = float(air_data(state, rotation_matrix(state.euler), params).mach)
        print(f"burnout_mach = {mach:.4g}")
        print(f"static_margin_burnout_cal = {float(static_margin(params, mach)):.4g}")
    print("(margins: (x_cp - b) / (2 R_i); the centre of mass b stays fixed, as in the paper)")


def run_config(args: argparse.Namespace) -> int:
    """With --dump, print the parameters as TOML."""
    if not args.dump:
        raise ParameterError("rocket-jax config: nothing to do; use --dump")
    print(config.dump(read_parameters(args).params), end="")
    return 0
