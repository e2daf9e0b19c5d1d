"""Option groups shared by the commands, and what the commands build from them.

Every command module imports this one (never `_main` or each other): parameter options
(--preset, --thrust, --config, --set), flight and grid options (--dt, --t-final,
--save-every), side-load options (--n, --seed, the models, --no-progress) and the gate
option (--gate-width). Each command reads its arguments once, into value objects:
`read_parameters` (a `Parameters`: the model parameters and where they came from),
`dispersion_from_args`, `side_load_options` (a `SideLoadOptions`, which builds the
`SideLoadSpec`), `time_grid`, `check_seed`, `check_count` and `progress_meter`.

Library errors name fields (`t_final`, `chunk_size`), not flags: a `ParameterError`
carries its `field`, and `naming_flags` adds the flag that set it to the message of an
error raised by a call made with command-line values.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import os
import sys
from collections.abc import Iterator
from pathlib import Path

from ..analysis._attribution import DEFAULT_GRADIENT_REALIZATIONS
from ..analysis._control import loop_warnings, pitch_plane, trim_warnings
from ..core._compile_cache import chosen_cache_dir
from ..core._progress import AbstractProgressMeter, NoProgressMeter, TqdmProgressMeter
from ..ensemble._dask_client import DaskExecutor, connect, local_cluster
from ..ensemble._executor import AbstractExecutor
from ..ensemble._realizations import check_count as _library_check_count
from ..ensemble._realizations import check_seed as _library_check_seed
from ..integrate._grid import TimeGrid
from ..io import _config as config
from ..io._dispersion import distribution_from_text
from ..io._run_options import ParameterChoice, SideLoadOptions
from ..model import _presets as presets
from ..model._dispersion import Dispersion, check_fields
from ..model._dispersion import merged as merged_dispersion
from ..model._fields import with_value
from ..model._params import ATTITUDES, THRUST_MODELS, ParameterError, RocketParams
from ..model._sideload import SideLoadSpec
from ..model._spatial import SPATIAL_MODELS
from ..model._temporal import DEFAULT_CORRELATION_TIME, TEMPORAL_MODELS

GRID_FLAGS = {
    "t_final / dt": "--t-final / --dt",
    "t_final": "--t-final",
    "dt": "--dt",
    "save_every": "--save-every",
}
"""The fields of a `TimeGrid` (`ParameterError.field`; "t_final / dt" for the two
together) and the flags that set them."""

FIELD_FLAGS = {
    **GRID_FLAGS,
    "slice_times": "--slice-times",
    "n": "--n",
    "seed": "--seed",
    "chunk_size": "--chunk-size",
    "euler_margin": "--euler-margin",
    "gate_width": "--gate-width",
    "checkpoint": "--checkpoint",
    "until_stderr": "--until-stderr",
}
"""Library fields (`ParameterError.field`) and the flags that set them."""


@contextlib.contextmanager
def naming_flags(*fields: str, flags: dict[str, str] | None = None) -> Iterator[None]:
    """Re-raise a `ParameterError` about one of `fields` (its `field`; keys of `flags`,
    default `FIELD_FLAGS`, all of them when none is given) with the flag appended, e.g.
    "t_final = ... (--t-final)". Use it only around calls whose fields of those names
    come from those flags."""
    flags = FIELD_FLAGS if flags is None else flags
    try:
        yield
    except ParameterError as error:
        if error.field in (fields or flags) and error.field in flags:
            raise ParameterError(f"{error} ({flags[error.field]})", error.field) from error
        raise


def add_parameter_options(parser: argparse.ArgumentParser) -> None:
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
        "--attitude",
        choices=ATTITUDES,
        default=None,
        help="attitude kinematics: euler (Eq. 15, the paper's; default) or quaternion (flies "
        "through +-90 degrees of pitch; Euler angles still reported); overrides the config file",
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


def add_flight_options(parser: argparse.ArgumentParser, grid: bool = True) -> None:
    """The parameter options, --dt and, with `grid`, --t-final and --save-every."""
    add_parameter_options(parser)
    parser.add_argument("--dt", type=float, default=1.0e-3, help="RK4 step [s] (default 0.001)")
    if grid:
        parser.add_argument("--t-final", type=float, default=25.0, help="end time [s] (default 25)")
        parser.add_argument(
            "--save-every", type=int, default=10, help="save every k-th step (default 10)"
        )


def add_side_load_options(
    parser: argparse.ArgumentParser, n: int = 1000, max_seed: str = "2**63 - 1"
) -> None:
    """--n (default `n`), --seed (in [0, `max_seed`]), the side-load models and
    --no-progress."""
    parser.add_argument("--n", type=int, default=n, help=f"realizations (default {n})")
    parser.add_argument(
        "--seed",
        type=int,
        default=0,
        help=f"root seed, an integer in [0, {max_seed}] (default 0)",
    )
    parser.add_argument(
        "--side-load",
        choices=("on", "off"),
        default="on",
        help="off flies no side load (a pure parameter-dispersion run; default on)",
    )
    parser.add_argument(
        "--spatial",
        choices=tuple(name for name in SPATIAL_MODELS if name != "off"),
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


def add_dispersion_options(parser: argparse.ArgumentParser, attribution: bool = True) -> None:
    """--disperse: uncertain parameters, added to (or replacing those of) the parameter
    file's [dispersion] table; with `attribution`, --gradient-realizations."""
    parser.add_argument(
        "--disperse",
        action="append",
        default=[],
        metavar="FIELD=DIST:ARGS",
        help="disperse a parameter over the realizations (repeatable): normal:STD[:MEAN], "
        "truncnormal:STD:LOW:HIGH[:MEAN], uniform:LOW:HIGH or lognormal:SIGMA[:MEDIAN]; "
        "mean and median default to the nominal value, e.g. vehicle.mass=normal:12 "
        "(docs/dispersion.md)",
    )
    if not attribution:
        return
    parser.add_argument(
        "--gradient-realizations",
        type=int,
        default=DEFAULT_GRADIENT_REALIZATIONS,
        metavar="M",
        help="realizations whose AD derivatives the variance attribution averages "
        f"(default {DEFAULT_GRADIENT_REALIZATIONS}; 0 skips the attribution)",
    )


def dispersion_from_args(args: argparse.Namespace, parameters: Parameters) -> Dispersion | None:
    """The `Dispersion` of the --config file's [dispersion] table (in `parameters`) with
    --disperse on top (None when nothing is dispersed; raises `ParameterError`)."""
    params = parameters.params
    from_file = None
    if parameters.dispersion_table is not None:
        from_file = config.dispersion_from_table(
            {config.DISPERSION_KEY: parameters.dispersion_table}, params, parameters.source
        )
    fields, distributions = [], []
    for item in args.disperse:
        name, sep, text = item.partition("=")
        source = f"--disperse {item!r}"
        if not sep:
            raise ParameterError(f"{source}: expected FIELD=DIST:ARGS, e.g. vehicle.mass=normal:12")
        name = name.strip()
        if name in fields:
            raise ParameterError(f"{source}: {name} is dispersed twice")
        distribution = distribution_from_text(text.strip(), source)
        try:
            check_fields(Dispersion((name,), (distribution,)), params)
        except ParameterError as error:
            raise ParameterError(f"{source}: {error}") from None
        fields.append(name)
        distributions.append(distribution)
    from_flags = Dispersion(tuple(fields), tuple(distributions)) if fields else None
    dispersion = merged_dispersion(from_file, from_flags)
    return dispersion if dispersion is not None and dispersion.size else None


def check_gradient_realizations(args: argparse.Namespace) -> int:
    """--gradient-realizations if it is >= 0, else `ParameterError`."""
    if args.gradient_realizations < 0:
        raise ParameterError(
            f"--gradient-realizations {args.gradient_realizations} is not allowed: it must be >= 0"
        )
    return args.gradient_realizations


def add_gate_option(parser: argparse.ArgumentParser, default: float) -> None:
    """--gate-width with default `default`."""
    parser.add_argument(
        "--gate-width",
        type=float,
        default=default,
        help="relative width w of the smooth side-load end in ambient pressure; 0 is the "
        f"paper's hard switch (default {default:g})",
    )


def build_params(
    preset: str,
    overrides: list[str],
    thrust_model: str = "isentropic",
    config_table=None,
    source: str = "config",
    attitude: str = "euler",
) -> RocketParams:
    """The preset, then the sections of the parsed config file `config_table` (see
    `io._config`; `source` names it in messages), then the `section.field=value`
    overrides, with the thrust model applied (raises `ParameterError`)."""
    params = dataclasses.replace(
        presets.by_name(preset), thrust_model=thrust_model, attitude=attitude
    )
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


@dataclasses.dataclass(frozen=True)
class Parameters:
    """The parameters a command runs with, read once from its arguments.

    **Fields:** `params` (the `RocketParams`), `choice` (the `ParameterChoice` that made
    them), `source` (`"--config FILE"`, how messages name the file) and
    `dispersion_table` (the file's [dispersion] table; None without one).
    """

    params: RocketParams
    choice: ParameterChoice
    source: str
    dispersion_table: dict | None = None


def read_parameters(args: argparse.Namespace, disperses: bool = False) -> Parameters:
    """The `Parameters` of --preset, --config, --set, --thrust and --attitude, in the
    precedence command line > config file > preset (raises `ParameterError`). A command
    that does not `disperse` notes that it leaves the file's [dispersion] table aside."""
    table, source = {}, f"--config {args.config}"
    if args.config:
        table = config.read(args.config, source)
        config.check_top_level(table, source)  # preset and thrust model are read here
    choice = ParameterChoice(
        preset=args.preset or table.get("preset", "paper"),
        thrust_model=args.thrust or table.get("thrust_model", "isentropic"),
        attitude=args.attitude or table.get("attitude", "euler"),
        overrides=tuple(args.overrides),
    )
    dispersion_table = table.pop(config.DISPERSION_KEY, None)
    params = build_params(
        choice.preset,
        list(choice.overrides),
        choice.thrust_model,
        table,
        source,
        attitude=choice.attitude,
    )
    if params.control is not None:  # lift-off: the rest of the flight is `params`'s
        for line in [*loop_warnings(pitch_plane(params), "at lift-off"), *trim_warnings(params)]:
            print(f"rocket-jax: warning: {line}", file=sys.stderr)
    if dispersion_table is not None and not disperses:
        print(
            f"rocket-jax: note: {source}: this command flies the nominal "
            "parameters; its [dispersion] table is used by ensemble and paper",
            file=sys.stderr,
        )
    return Parameters(params, choice, source, dispersion_table)


def time_grid(args: argparse.Namespace, save_every: int | None = None) -> TimeGrid:
    """The `TimeGrid` of --dt, --t-final and --save-every (or `save_every`); a bad grid
    raises `ParameterError` naming the flag."""
    with naming_flags(flags=GRID_FLAGS):
        return TimeGrid(
            args.dt, args.t_final, args.save_every if save_every is None else save_every
        )


def check_seed(args: argparse.Namespace) -> int:
    """--seed if it is an integer in [0, 2**63 - 1], else `ParameterError`: checked
    before any work (the library checks it too, but some commands fly first)."""
    with naming_flags("seed"):
        return _library_check_seed(args.seed)


def check_count(args: argparse.Namespace, minimum: int = 2) -> int:
    """--n if it is in [`minimum`, 2**32], else `ParameterError`: checked before any work
    (some commands fly before the library reaches its own check)."""
    with naming_flags("n"):
        return _library_check_count(args.n, minimum)


def side_load_spec(options: SideLoadOptions) -> SideLoadSpec:
    """`options.spec()`, a bad gate width named by its flag."""
    with naming_flags("gate_width"):
        return options.spec()


def side_load_options(args: argparse.Namespace, gate_width: float) -> SideLoadOptions:
    """The `SideLoadOptions` of the side-load options and the gate width `gate_width`
    (--gate-width, for the commands that have it)."""
    return SideLoadOptions(
        side_load=args.side_load,
        spatial=args.spatial,
        segments=args.segments,
        temporal=args.temporal,
        hold_time=args.hold_time,
        correlation_time=args.correlation_time,
        gate_width=gate_width,
    )


def check_folder(flag: str, folder) -> None:
    """`ParameterError` unless `folder` (the value of `flag`) is a folder or can be made
    one: checked before any work, so that a long run does not fail at its end. (Writing
    can still fail later, e.g. for permissions; `main` reports that `OSError` too.)"""
    if folder is None:
        return
    path = Path(folder).absolute()
    existing = next(p for p in (path, *path.parents) if p.exists())
    if not existing.is_dir():
        raise ParameterError(f"{flag} {folder}: {existing} is a file, not a folder")
    if not os.access(existing, os.W_OK | os.X_OK):
        raise ParameterError(f"{flag} {folder}: {existing} is not writable")


def progress_meter(args: argparse.Namespace) -> AbstractProgressMeter:
    """No bar with `--no-progress`, else a tqdm bar on stderr."""
    return NoProgressMeter() if args.no_progress else TqdmProgressMeter()


def add_cluster_options(parser: argparse.ArgumentParser) -> None:
    """--scheduler and --local-workers: run the blocks on a Dask cluster."""
    group = parser.add_mutually_exclusive_group()
    group.add_argument(
        "--scheduler",
        metavar="ADDRESS|FILE",
        default=None,
        help="run the blocks on an existing Dask cluster: its scheduler's address (e.g. "
        "tcp://10.0.0.5:8786) or scheduler file; same results as a local run (needs the "
        "distributed extra; docs/distributed.md)",
    )
    group.add_argument(
        "--local-workers",
        type=int,
        metavar="K",
        default=None,
        help="run the blocks on a Dask LocalCluster of K worker processes on this machine "
        "(the cores shared among them); same results as a local run",
    )


def check_cluster_options(args: argparse.Namespace) -> None:
    """--local-workers must be >= 1: checked before any work."""
    if args.local_workers is not None and args.local_workers < 1:
        raise ParameterError(
            f"--local-workers {args.local_workers} is not allowed: it must be an integer >= 1"
        )


@contextlib.contextmanager
def executor_from_args(args: argparse.Namespace) -> Iterator[AbstractExecutor | None]:
    """The Dask executor of --scheduler or --local-workers for the duration of a `with`
    (None without them: the local devices). Local workers share this process's
    compilation cache folder (--compile-cache)."""
    if args.scheduler is None and args.local_workers is None:
        yield None
        return
    cache_dir = chosen_cache_dir(args.compile_cache)
    if args.scheduler is not None:  # one connection for the command, closed by the `with`
        cluster = connect(args.scheduler)
    else:
        cluster = local_cluster(args.local_workers, cache_dir=cache_dir)
    with cluster as client:
        executor = DaskExecutor(client=client)
        print(f"rocket-jax: {executor.describe()}", file=sys.stderr)
        yield executor
