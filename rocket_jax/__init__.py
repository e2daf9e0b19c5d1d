"""rocket_jax: nozzle random side loads on a variable-mass 6-DOF sounding rocket, in JAX.

The package is layered; each layer imports only the ones below it (an import-linter
contract in `pyproject.toml` enforces it):

| layer | what it holds |
| --- | --- |
| `cli` | the `rocket-jax` command, one module per command |
| `io` | parameter files, result files, plots and figures, the paper report |
| `analysis` | statistical tests, the paper computation |
| `design` | design objectives with AD gradients, the area-ratio study |
| `ensemble` | the compiled block runner, block-statistics merge, results, checkpoints |
| `integrate` | the time grid, RK4, flights |
| `model` | parameters, atmosphere, aerodynamics, gas dynamics, separation, dynamics, side loads |
| `core` | errors and range checks, progress meters, atomic writes |

Every public name is re-exported here; the modules themselves are private.
Importing the package enables float64 (`jax_enable_x64`): the reference results and the
tests are float64.
"""

import jax

jax.config.update("jax_enable_x64", True)

from ._version import __version__ as __version__  # noqa: E402
from .analysis._attribution import Attribution as Attribution  # noqa: E402
from .analysis._attribution import attribute_variance as attribute_variance  # noqa: E402
from .analysis._attribution import variance_attribution as variance_attribution  # noqa: E402
from .analysis._paper import DtStudy as DtStudy  # noqa: E402
from .analysis._paper import Reproduction as Reproduction  # noqa: E402
from .analysis._paper import compute as compute_paper  # noqa: E402
from .analysis._stats import LoadCheck as LoadCheck  # noqa: E402
from .analysis._stats import anderson_darling as anderson_darling  # noqa: E402
from .analysis._stats import check_loads as check_loads  # noqa: E402
from .core._compile_cache import default_cache_dir as default_cache_dir  # noqa: E402
from .core._compile_cache import use_compile_cache as use_compile_cache  # noqa: E402
from .core._errors import ParameterError as ParameterError  # noqa: E402
from .core._precision import PRECISIONS as PRECISIONS  # noqa: E402
from .core._progress import AbstractProgressMeter as AbstractProgressMeter  # noqa: E402
from .core._progress import NoProgressMeter as NoProgressMeter  # noqa: E402
from .core._progress import TqdmProgressMeter as TqdmProgressMeter  # noqa: E402
from .design._area_ratio import DEFAULT_AREA_RATIOS as DEFAULT_AREA_RATIOS  # noqa: E402
from .design._area_ratio import AreaRatioStudy as AreaRatioStudy  # noqa: E402
from .design._area_ratio import evaluate as evaluate_area_ratio  # noqa: E402
from .design._area_ratio import run as run_area_ratio_study  # noqa: E402
from .design._area_ratio import sweep as area_ratio_sweep  # noqa: E402
from .design._area_ratio import with_area_ratio as with_area_ratio  # noqa: E402
from .design._objectives import OBJECTIVES as OBJECTIVES  # noqa: E402
from .design._objectives import Estimate as Estimate  # noqa: E402
from .design._objectives import Sensitivity as Sensitivity  # noqa: E402
from .design._objectives import Study as Study  # noqa: E402
from .design._objectives import estimate_with_grad as estimate_with_grad  # noqa: E402
from .design._objectives import estimates_along as estimates_along  # noqa: E402
from .design._objectives import evaluate as evaluate_objectives  # noqa: E402
from .design._objectives import make_study as make_study  # noqa: E402
from .design._objectives import parameter_direction as parameter_direction  # noqa: E402
from .design._objectives import physical_parameters as physical_parameters  # noqa: E402
from .design._objectives import sensitivity as sensitivity  # noqa: E402
from .design._objectives import value_and_derivative as objectives_and_derivative  # noqa: E402
from .design._objectives import value_and_grad as objective_value_and_grad  # noqa: E402
from .ensemble._dask import ClusterError as ClusterError  # noqa: E402
from .ensemble._dask import DaskExecutor as DaskExecutor  # noqa: E402
from .ensemble._dask import dask_executor as dask_executor  # noqa: E402
from .ensemble._derivatives import dispersion_derivatives as dispersion_derivatives  # noqa: E402
from .ensemble._engine import run_ensemble as run_ensemble  # noqa: E402
from .ensemble._engine import use_all_cores as use_all_cores  # noqa: E402
from .ensemble._executor import AbstractBlockJob as AbstractBlockJob  # noqa: E402
from .ensemble._executor import AbstractExecutor as AbstractExecutor  # noqa: E402
from .ensemble._executor import LocalDevices as LocalDevices  # noqa: E402
from .ensemble._faults import FAULTS as FAULTS  # noqa: E402
from .ensemble._faults import EnsembleFault as EnsembleFault  # noqa: E402
from .ensemble._options import DEFAULT_SLICE_TIMES as DEFAULT_SLICE_TIMES  # noqa: E402
from .ensemble._options import EnsembleOutput as EnsembleOutput  # noqa: E402
from .ensemble._options import Execution as Execution  # noqa: E402
from .ensemble._options import FaultPolicy as FaultPolicy  # noqa: E402
from .ensemble._options import UntilStderr as UntilStderr  # noqa: E402
from .ensemble._realizations import Realizations as Realizations  # noqa: E402
from .ensemble._result import EnsembleResult as EnsembleResult  # noqa: E402
from .ensemble._result import throughput as throughput  # noqa: E402
from .integrate._flight import Trajectory as Trajectory  # noqa: E402
from .integrate._flight import fly as fly  # noqa: E402
from .integrate._flight import simulate as simulate  # noqa: E402
from .integrate._grid import TimeGrid as TimeGrid  # noqa: E402
from .io._config import load as load_params  # noqa: E402
from .io._config import load_dispersion as load_dispersion  # noqa: E402
from .io._design import write_area_ratio_study as write_area_ratio_study  # noqa: E402
from .io._paper import write_paper as write_paper  # noqa: E402
from .model import _presets as presets  # noqa: E402
from .model._aero import DragTable as DragTable  # noqa: E402
from .model._atmosphere import AtmosphereState as AtmosphereState  # noqa: E402
from .model._atmosphere import NasaGlennAtmosphere as NasaGlennAtmosphere  # noqa: E402
from .model._dispersion import DISTRIBUTIONS as DISTRIBUTIONS  # noqa: E402
from .model._dispersion import AbstractDistribution as AbstractDistribution  # noqa: E402
from .model._dispersion import Dispersion as Dispersion  # noqa: E402
from .model._dispersion import LogNormal as LogNormal  # noqa: E402
from .model._dispersion import Normal as Normal  # noqa: E402
from .model._dispersion import TruncatedNormal as TruncatedNormal  # noqa: E402
from .model._dispersion import Uniform as Uniform  # noqa: E402
from .model._dynamics import VARIABLES as VARIABLES  # noqa: E402
from .model._dynamics import State as State  # noqa: E402
from .model._dynamics import state_derivative as state_derivative  # noqa: E402
from .model._gasdynamics import ExitState as ExitState  # noqa: E402
from .model._gasdynamics import exit_state as exit_state  # noqa: E402
from .model._gasdynamics import thrust as thrust  # noqa: E402
from .model._params import Chamber as Chamber  # noqa: E402
from .model._params import Flight as Flight  # noqa: E402
from .model._params import Launch as Launch  # noqa: E402
from .model._params import Nozzle as Nozzle  # noqa: E402
from .model._params import RocketParams as RocketParams  # noqa: E402
from .model._params import Separation as Separation  # noqa: E402
from .model._params import Vehicle as Vehicle  # noqa: E402
from .model._params import field_names as field_names  # noqa: E402
from .model._params import get_value as get_value  # noqa: E402
from .model._params import with_value as with_value  # noqa: E402
from .model._separation import SeparationState as SeparationState  # noqa: E402
from .model._separation import exit_altitude as exit_altitude  # noqa: E402
from .model._separation import exit_ambient_pressure as exit_ambient_pressure  # noqa: E402
from .model._separation import separation_state as separation_state  # noqa: E402
from .model._side_force import AbstractPreparedSideForce as AbstractPreparedSideForce  # noqa: E402
from .model._side_force import AbstractSideForce as AbstractSideForce  # noqa: E402
from .model._side_force import ConstantSideForce as ConstantSideForce  # noqa: E402
from .model._sideload import DEFAULT_CORRELATION_TIME as DEFAULT_CORRELATION_TIME  # noqa: E402
from .model._sideload import SPATIAL_MODELS as SPATIAL_MODELS  # noqa: E402
from .model._sideload import TEMPORAL_MODELS as TEMPORAL_MODELS  # noqa: E402
from .model._sideload import AbstractSpatialModel as AbstractSpatialModel  # noqa: E402
from .model._sideload import AbstractTemporalModel as AbstractTemporalModel  # noqa: E402
from .model._sideload import Direct as Direct  # noqa: E402
from .model._sideload import Held as Held  # noqa: E402
from .model._sideload import Line as Line  # noqa: E402
from .model._sideload import Off as Off  # noqa: E402
from .model._sideload import OrnsteinUhlenbeck as OrnsteinUhlenbeck  # noqa: E402
from .model._sideload import PerStep as PerStep  # noqa: E402
from .model._sideload import RandomSideLoad as RandomSideLoad  # noqa: E402
from .model._sideload import SideLoadClosure as SideLoadClosure  # noqa: E402
from .model._sideload import SideLoadSpec as SideLoadSpec  # noqa: E402
from .model._sideload import draw_loads as draw_loads  # noqa: E402
from .model._sideload import sigma_exact as side_load_sigma  # noqa: E402

__all__ = [
    "UntilStderr",
    "Estimate",
    "estimate_with_grad",
    "estimates_along",
    "load_params",
    "load_dispersion",
    "Attribution",
    "attribute_variance",
    "variance_attribution",
    "dispersion_derivatives",
    "DISTRIBUTIONS",
    "AbstractDistribution",
    "Dispersion",
    "LogNormal",
    "Normal",
    "TruncatedNormal",
    "Uniform",
    "Launch",
    "Off",
    "AbstractBlockJob",
    "AbstractExecutor",
    "AbstractPreparedSideForce",
    "AbstractProgressMeter",
    "AbstractSideForce",
    "AbstractSpatialModel",
    "AbstractTemporalModel",
    "anderson_darling",
    "area_ratio_sweep",
    "AreaRatioStudy",
    "AtmosphereState",
    "Chamber",
    "ClusterError",
    "check_loads",
    "compute_paper",
    "ConstantSideForce",
    "DaskExecutor",
    "dask_executor",
    "DEFAULT_AREA_RATIOS",
    "DEFAULT_CORRELATION_TIME",
    "DEFAULT_SLICE_TIMES",
    "default_cache_dir",
    "Direct",
    "DragTable",
    "draw_loads",
    "DtStudy",
    "EnsembleFault",
    "EnsembleOutput",
    "EnsembleResult",
    "evaluate_area_ratio",
    "evaluate_objectives",
    "Execution",
    "exit_altitude",
    "exit_ambient_pressure",
    "exit_state",
    "ExitState",
    "FaultPolicy",
    "FAULTS",
    "field_names",
    "Flight",
    "fly",
    "get_value",
    "Held",
    "Line",
    "LoadCheck",
    "LocalDevices",
    "make_study",
    "NasaGlennAtmosphere",
    "NoProgressMeter",
    "Nozzle",
    "objective_value_and_grad",
    "OBJECTIVES",
    "objectives_and_derivative",
    "OrnsteinUhlenbeck",
    "parameter_direction",
    "ParameterError",
    "PerStep",
    "physical_parameters",
    "presets",
    "RandomSideLoad",
    "Realizations",
    "Reproduction",
    "PRECISIONS",
    "RocketParams",
    "run_area_ratio_study",
    "run_ensemble",
    "Sensitivity",
    "sensitivity",
    "Separation",
    "separation_state",
    "SeparationState",
    "side_load_sigma",
    "SideLoadClosure",
    "SideLoadSpec",
    "simulate",
    "SPATIAL_MODELS",
    "State",
    "state_derivative",
    "Study",
    "TEMPORAL_MODELS",
    "throughput",
    "thrust",
    "TimeGrid",
    "TqdmProgressMeter",
    "Trajectory",
    "use_all_cores",
    "use_compile_cache",
    "VARIABLES",
    "Vehicle",
    "with_area_ratio",
    "with_value",
    "write_area_ratio_study",
    "write_paper",
]
