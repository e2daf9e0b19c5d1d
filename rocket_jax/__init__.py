"""rocket_jax: nozzle random side loads on a variable-mass 6-DOF sounding rocket, in JAX.

Importing the package enables float64 (`jax_enable_x64`): the reference results and the
tests are float64.
"""

import jax

jax.config.update("jax_enable_x64", True)

__version__ = "0.1.0"  # before the submodules: ensemble and cli read it

from . import (  # noqa: E402
    aero,
    area_ratio,
    atmosphere,
    design,
    dynamics,
    ensemble,
    gasdynamics,
    integrate,
    kernels,
    params,
    presets,
    separation,
    sideload,
    stats,
)
from .aero import DragTable  # noqa: E402
from .atmosphere import AtmosphereState, NasaGlennAtmosphere  # noqa: E402
from .dynamics import State, state_derivative  # noqa: E402
from .ensemble import EnsembleResult, run_ensemble  # noqa: E402
from .gasdynamics import ExitState, exit_state, thrust  # noqa: E402
from .integrate import ConstantSideForce, Trajectory, fly, simulate  # noqa: E402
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
from .sideload import (  # noqa: E402
    Direct,
    Held,
    Line,
    OrnsteinUhlenbeck,
    PerStep,
    RandomSideLoad,
    SideLoadClosure,
)

__all__ = [
    "AtmosphereState",
    "ConstantSideForce",
    "Direct",
    "EnsembleResult",
    "Held",
    "Line",
    "OrnsteinUhlenbeck",
    "PerStep",
    "RandomSideLoad",
    "SideLoadClosure",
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
    "State",
    "Trajectory",
    "Vehicle",
    "aero",
    "area_ratio",
    "atmosphere",
    "design",
    "exit_altitude",
    "dynamics",
    "ensemble",
    "exit_state",
    "fly",
    "integrate",
    "kernels",
    "gasdynamics",
    "params",
    "presets",
    "separation",
    "run_ensemble",
    "separation_state",
    "sideload",
    "simulate",
    "stats",
    "state_derivative",
    "thrust",
]
