"""Command-line interface: `rocket-jax simulate ...`.

One module per command (`_simulate`, `_ensemble`, `_paper`, `_design`, `_params` for
`params` and `config`), each with `register(commands)`; the option groups they share are
in `_options`. Bad input (unknown or out-of-range parameters, a bad time grid, a folder
that cannot be written) prints one line `rocket-jax: error: ...` naming the problem and
exits with status 2, without a traceback; a numerical fault under --fail-fast exits 3.

Every command takes `--compile-cache DIR|off`: JAX's persistent compilation cache
(`core._compile_cache`), on by default in a per-user folder.
"""

from __future__ import annotations

import argparse
import sys

from .._version import __version__
from ..core._compile_cache import CACHE_ENV, chosen_cache_dir, use_compile_cache
from ..ensemble._executor import use_all_cores
from ..ensemble._faults import EnsembleFault
from ..model._params import ParameterError
from . import _design, _ensemble, _paper, _params, _simulate


def make_parser() -> argparse.ArgumentParser:
    """The `rocket-jax` parser: one subcommand per command module, in this order."""
    parser = argparse.ArgumentParser(
        prog="rocket-jax",
        description="Nozzle random side loads on a 6-DOF sounding rocket (JAX).",
    )
    parser.add_argument("--version", action="version", version=f"rocket_jax {__version__}")
    parser.set_defaults(compile_cache=None)  # None: the default cache folder
    commands = parser.add_subparsers(dest="command", required=True)
    for module in (_simulate, _ensemble, _paper, _design, _params):
        module.register(commands)
    for command in commands.choices.values():
        add_cache_option(command)
    return parser


def add_cache_option(parser: argparse.ArgumentParser) -> None:
    """`--compile-cache` on `parser` and on its nested commands (`design gradient`, ...);
    left out of the namespace unless given, so that a nested parser's default never
    overrides a value given before its command."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for nested in action.choices.values():
                add_cache_option(nested)
    parser.add_argument(
        "--compile-cache",
        metavar="DIR|off",
        default=argparse.SUPPRESS,
        help="folder of the persistent compilation cache, so that a second run does not "
        f"compile again; 'off' turns it off (default ${CACHE_ENV}, else "
        "$XDG_CACHE_HOME/rocket_jax/jax or ~/.cache/rocket_jax/jax)",
    )


def main(argv: list[str] | None = None) -> int:
    """Run `rocket-jax` with `argv` (default `sys.argv[1:]`); returns the exit status
    (argparse's own usage errors exit through `SystemExit(2)`)."""
    use_all_cores()
    parser = make_parser()
    args = parser.parse_args(argv)
    use_compile_cache(chosen_cache_dir(args.compile_cache))
    try:
        return args.run(args)
    except ParameterError as error:
        print(f"rocket-jax: error: {error}", file=sys.stderr)
        return 2
    except EnsembleFault as error:
        print(f"rocket-jax: numerical fault: {error}", file=sys.stderr)
        return 3
    except OSError as error:  # an output folder or file that cannot be written
        print(f"rocket-jax: error: {error}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
