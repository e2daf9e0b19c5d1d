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
| `model` | parameters, atmosphere, drag, gas dynamics, separation, dynamics, side loads |
| `core` | errors and range checks, progress meters, atomic writes |

Every public name is re-exported here; the modules themselves are private.
Importing the package enables float64 (`jax_enable_x64`, in `_x64`, imported first): the
reference results and the tests are float64.
"""

from . import _x64 as _x64
from ._version import __version__ as __version__
from .analysis._attribution import Attribution, attribute_variance, variance_attribution
from .analysis._control import PitchPlane, pitch_plane
from .analysis._paper import DtStudy, Reproduction
from .analysis._paper import compute_paper as compute_paper
from .analysis._stats import LoadCheck, anderson_darling, check_loads
from .core._compile_cache import default_cache_dir, use_compile_cache
from .core._errors import ParameterError
from .core._precision import PRECISIONS
from .core._progress import AbstractProgressMeter, NoProgressMeter, TqdmProgressMeter
from .design._area_ratio import DEFAULT_AREA_RATIOS, AreaRatioStudy, with_area_ratio
from .design._area_ratio import area_ratio_sweep as area_ratio_sweep
from .design._area_ratio import evaluate_area_ratio as evaluate_area_ratio
from .design._area_ratio import run_area_ratio_study as run_area_ratio_study
from .design._authority import AuthorityPoint, AuthoritySweep
from .design._authority import control_authority_at as control_authority_at
from .design._authority import control_authority_sweep as control_authority_sweep
from .design._budget import AuthorityBudget, BudgetRun, Need, authority_budget
from .design._control import ControlObjective, ControlStudy, make_control_study
from .design._control import evaluate_control as evaluate_control
from .design._evaluation import Evaluation
from .design._objectives import (
    OBJECTIVES,
    Estimate,
    Sensitivity,
    Study,
    estimate_with_grad,
    estimates_along,
    make_study,
    parameter_direction,
    physical_parameters,
    sensitivity,
)
from .design._objectives import evaluate_objectives as evaluate_objectives
from .design._study import DEFAULT_GATE_WIDTH, AbstractStudy
from .design._tuning import GridScan, HoldOut, Tuning, TuningOptions
from .design._tuning import control_grid_scan as control_grid_scan
from .design._tuning import evaluate_holdout as evaluate_holdout
from .design._tuning import tune_control as tune_control
from .ensemble._dask_client import ClusterError, DaskExecutor, local_cluster
from .ensemble._derivatives import dispersion_derivatives
from .ensemble._engine import run_ensemble
from .ensemble._executor import (
    AbstractBlockJob,
    AbstractExecutor,
    AbstractReplicatedJob,
    LocalDevices,
    use_all_cores,
)
from .ensemble._faults import FAULTS, EnsembleFault
from .ensemble._options import (
    DEFAULT_SLICE_TIMES,
    EnsembleOutput,
    Execution,
    FaultPolicy,
    UntilStderr,
)
from .ensemble._realizations import Realizations
from .ensemble._records import ImpactRecord
from .ensemble._result import (
    EnsembleResult,
    FaultedRealizations,
    RealizationPeaks,
    SliceStates,
    TimeStatistics,
    throughput,
)
from .integrate._flight import Trajectory, fly, simulate, simulate_observed
from .integrate._grid import TimeGrid
from .io._config import load_dispersion
from .io._config import load_params as load_params
from .io._design import write_area_ratio_study
from .io._paper import write_paper
from .model import _presets as presets
from .model._air_load import (
    AbstractAerodynamics,
    AeroTable,
    AirData,
    AirLoad,
    Barrowman,
    air_data,
    static_margin,
)
from .model._atmosphere import AtmosphereState, NasaGlennAtmosphere
from .model._closure import SideLoadClosure
from .model._closure import side_load_sigma as side_load_sigma
from .model._control import GimbalControl, GimbalLoad, design_gains
from .model._dispersion import (
    DISTRIBUTIONS,
    AbstractDistribution,
    Dispersion,
    LogNormal,
    Normal,
    TruncatedNormal,
    Uniform,
)
from .model._drag import DragTable
from .model._dynamics import state_derivative
from .model._fields import field_names, get_value, with_value
from .model._gasdynamics import ExitState, exit_state, thrust
from .model._params import Chamber, Flight, Launch, Nozzle, RocketParams, Separation, Vehicle
from .model._separation import (
    SeparationState,
    exit_altitude,
    exit_ambient_pressure,
    separation_state,
)
from .model._side_force import AbstractPreparedSideForce, AbstractSideForce, ConstantSideForce
from .model._sideload import RandomSideLoad, SideLoadSpec
from .model._spatial import SPATIAL_MODELS, AbstractSpatialModel, Direct, Line, Off, draw_loads
from .model._state import VARIABLES, State
from .model._temporal import (
    DEFAULT_CORRELATION_TIME,
    TEMPORAL_MODELS,
    AbstractTemporalModel,
    Held,
    OrnsteinUhlenbeck,
    PerStep,
)
from .model._turbulence import DrydenTurbulence, Gust
from .model._wind import AbstractWind, ConstantWind, WindProfile

__all__ = [
    "attribute_variance",
    "Attribution",
    "variance_attribution",
    "DtStudy",
    "Reproduction",
    "compute_paper",
    "anderson_darling",
    "check_loads",
    "LoadCheck",
    "default_cache_dir",
    "use_compile_cache",
    "ParameterError",
    "PRECISIONS",
    "AbstractProgressMeter",
    "NoProgressMeter",
    "TqdmProgressMeter",
    "AreaRatioStudy",
    "DEFAULT_AREA_RATIOS",
    "with_area_ratio",
    "evaluate_area_ratio",
    "run_area_ratio_study",
    "area_ratio_sweep",
    "Estimate",
    "estimate_with_grad",
    "estimates_along",
    "make_study",
    "OBJECTIVES",
    "parameter_direction",
    "physical_parameters",
    "Sensitivity",
    "sensitivity",
    "Study",
    "evaluate_objectives",
    "ClusterError",
    "DaskExecutor",
    "local_cluster",
    "dispersion_derivatives",
    "run_ensemble",
    "use_all_cores",
    "AbstractBlockJob",
    "AbstractReplicatedJob",
    "AbstractExecutor",
    "LocalDevices",
    "EnsembleFault",
    "FAULTS",
    "DEFAULT_SLICE_TIMES",
    "EnsembleOutput",
    "Execution",
    "FaultPolicy",
    "UntilStderr",
    "Realizations",
    "EnsembleResult",
    "TimeStatistics",
    "SliceStates",
    "FaultedRealizations",
    "ImpactRecord",
    "RealizationPeaks",
    "throughput",
    "fly",
    "simulate",
    "simulate_observed",
    "AbstractAerodynamics",
    "AbstractWind",
    "AeroTable",
    "AirData",
    "AirLoad",
    "Barrowman",
    "ConstantWind",
    "WindProfile",
    "DrydenTurbulence",
    "Gust",
    "air_data",
    "static_margin",
    "GimbalControl",
    "GimbalLoad",
    "design_gains",
    "ControlObjective",
    "ControlStudy",
    "DEFAULT_GATE_WIDTH",
    "AbstractStudy",
    "Evaluation",
    "GridScan",
    "HoldOut",
    "Tuning",
    "TuningOptions",
    "make_control_study",
    "evaluate_control",
    "control_grid_scan",
    "evaluate_holdout",
    "tune_control",
    "AuthorityPoint",
    "AuthoritySweep",
    "control_authority_at",
    "control_authority_sweep",
    "authority_budget",
    "AuthorityBudget",
    "BudgetRun",
    "Need",
    "PitchPlane",
    "pitch_plane",
    "Trajectory",
    "TimeGrid",
    "load_dispersion",
    "load_params",
    "write_area_ratio_study",
    "write_paper",
    "presets",
    "AtmosphereState",
    "NasaGlennAtmosphere",
    "SideLoadClosure",
    "side_load_sigma",
    "AbstractDistribution",
    "Dispersion",
    "DISTRIBUTIONS",
    "LogNormal",
    "Normal",
    "TruncatedNormal",
    "Uniform",
    "DragTable",
    "State",
    "state_derivative",
    "VARIABLES",
    "exit_state",
    "ExitState",
    "thrust",
    "Chamber",
    "field_names",
    "Flight",
    "get_value",
    "Launch",
    "Nozzle",
    "RocketParams",
    "Separation",
    "Vehicle",
    "with_value",
    "exit_altitude",
    "exit_ambient_pressure",
    "separation_state",
    "SeparationState",
    "AbstractPreparedSideForce",
    "AbstractSideForce",
    "ConstantSideForce",
    "RandomSideLoad",
    "SideLoadSpec",
    "AbstractSpatialModel",
    "Direct",
    "draw_loads",
    "Line",
    "Off",
    "SPATIAL_MODELS",
    "AbstractTemporalModel",
    "DEFAULT_CORRELATION_TIME",
    "Held",
    "OrnsteinUhlenbeck",
    "PerStep",
    "TEMPORAL_MODELS",
]
