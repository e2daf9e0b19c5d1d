"""The package version, read from the installed distribution's metadata."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("rocket_jax")
except PackageNotFoundError:  # running from a source tree that was never installed
    __version__ = "0+unknown"
