"""`rocket-jax params` (every parameter of a preset) and `rocket-jax config --dump` (them
as a TOML config file)."""

from __future__ import annotations

import argparse

import numpy as np

from ..io import _config as config
from ..model._params import ParameterError, field_names, get_value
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
    return 0


def run_config(args: argparse.Namespace) -> int:
    """With --dump, print the parameters as TOML."""
    if not args.dump:
        raise ParameterError("rocket-jax config: nothing to do; use --dump")
    print(config.dump(read_parameters(args).params), end="")
    return 0
