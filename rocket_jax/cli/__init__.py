"""The `rocket-jax` command line."""

from ._main import main as main
