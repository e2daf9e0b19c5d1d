"""rocket_jax: nozzle random side loads on a variable-mass 6-DOF sounding rocket, in JAX.

Importing the package enables float64 (`jax_enable_x64`): the reference results and the
tests are float64.
"""

import jax

jax.config.update("jax_enable_x64", True)

from . import aero, atmosphere, gasdynamics, params, presets, separation  # noqa: E402
from .aero import DragTable  # noqa: E402
from .atmosphere import AtmosphereState, NasaGlennAtmosphere  # noqa: E402
from .gasdynamics import ExitState, exit_state, thrust  # noqa: E402
from .params import (  # noqa: E402
    Chamber,
    Flight,
    Nozzle,
    ParameterError,
    RocketParams,
    Separation,
    Vehicle,
)
from .separation import SeparationState, exit_altitude, separation_state  # noqa: E402

__version__ = "0.1.0"

__all__ = [
    "AtmosphereState",
    "Chamber",
    "DragTable",
    "ExitState",
    "Flight",
    "NasaGlennAtmosphere",
    "Nozzle",
    "ParameterError",
    "RocketParams",
    "Separation",
    "SeparationState",
    "Vehicle",
    "aero",
    "atmosphere",
    "exit_altitude",
    "exit_state",
    "gasdynamics",
    "params",
    "presets",
    "separation",
    "separation_state",
    "thrust",
]
