"""The result of an ensemble: statistics, time slices, kept trajectories and faults."""

from __future__ import annotations

import dataclasses

import numpy as np

from ..core._errors import ParameterError
from ..integrate._flight import Trajectory
from ..model._dynamics import VARIABLES
from ._faults import FAULTS


@dataclasses.dataclass(frozen=True)
class EnsembleResult:
    """Statistics of an ensemble (NumPy arrays; variable order `VARIABLES`).

    **Fields:**

    - `n`, `seed`: number of realizations and root seed.
    - `t`: saved times [s], shape (n_saved,).
    - `mean`, `std` (sample, ddof = 1), `min`, `max`: shape (n_saved, 12).
    - `slice_times`: [s], shape (n_slices,); `slices`: states of every realization at
      those times, shape (n_slices, n, 12).
    - `kept_indices`, `kept`: the `Trajectory` (stacked) of the realizations asked for.
    - `fault_indices`, `fault_times` [s], `fault_kinds` (k, 3) bool in `FAULTS` order:
      the realizations flagged for a numerical fault (`fault_flags`), the first saved time
      of a fault and its kinds. They are left out of `mean` ... `max` and `slices`, which
      then hold n - n_faulty realizations.
    - `mean_stderr`, `std_stderr`: standard errors of `mean` and `std`, shape
      (n_saved, 12): std / sqrt(count), and se(s^2) / (2 s) from the fourth central
      moment (`core._moments.Moments.std_stderr`); `None` where not computed.
    - `reached_stderr`: with a stopping rule (`UntilStderr`), the largest relative
      standard error of its slice stds at the end; else `None`.
    - `impact_indices`, `impact_times` [s], `impact_positions` [m] (k, 3): the
      realizations that came back to the ground (`integrate._flight.Landing`), when and
      where. They stay in the statistics, at their state at impact from then on.
    - `dispersed`: names of the dispersed parameters (K,), `()` without dispersion;
      `draws`: every realization's draws, shape (n, K) (`model._dispersion`).
    - `variables`: the names of the statistics' and slices' columns: `VARIABLES` (12),
      and with the aerodynamics on also the angle of attack and dynamic pressure
      (`model._dynamics.output_variables`); the kept trajectories hold the 12 states.
    - `peak_names`, `peak_indices`, `peaks` (k, P): per-realization summaries of the
      usable realizations: with the control on, `model._control.PEAKS` (peak gimbal
      angle and rate, time at a limit); none without.
    """

    n: int
    seed: int
    t: np.ndarray
    mean: np.ndarray
    std: np.ndarray
    min: np.ndarray
    max: np.ndarray
    slice_times: np.ndarray
    slices: np.ndarray
    kept_indices: np.ndarray
    kept: Trajectory | None
    fault_indices: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0, np.int64))
    fault_times: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0))
    fault_kinds: np.ndarray = dataclasses.field(
        default_factory=lambda: np.zeros((0, len(FAULTS)), bool)
    )
    mean_stderr: np.ndarray | None = None
    std_stderr: np.ndarray | None = None
    reached_stderr: float | None = None
    impact_indices: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0, np.int64))
    impact_times: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0))
    impact_positions: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((0, 3)))
    dispersed: tuple[str, ...] = ()
    draws: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((0, 0)))
    variables: tuple[str, ...] = VARIABLES
    peak_names: tuple[str, ...] = ()
    peak_indices: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0, np.int64))
    peaks: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((0, 0)))

    @property
    def n_impacted(self) -> int:
        """Realizations that came back to the ground (kept in the statistics)."""
        return int(self.impact_indices.size)

    @property
    def usable(self) -> np.ndarray:
        """Bool (n,): the realizations in the statistics and `slices` (not faulty), whose
        order `slices` keeps."""
        usable = np.ones(self.n, bool)
        usable[self.fault_indices] = False
        return usable

    @property
    def n_faulty(self) -> int:
        """Realizations flagged for a numerical fault and left out of the statistics."""
        return int(self.fault_indices.size)

    def variable(self, name: str) -> int:
        """Column index of a variable name such as `"wy_rad_s"` in the statistics and
        slices (`variables`)."""
        if name not in self.variables:
            choices = ", ".join(self.variables)
            raise ParameterError(f"unknown variable {name!r}; choose from {choices}")
        return self.variables.index(name)

    def to_xarray(self, attrs: dict | None = None):
        """The result as an `xarray.Dataset`: dimensions `time`, `variable`,
        `slice_time`, `sample` (the usable realizations, by index), `realization`,
        `parameter`, `kept`, `faulty`; units and long names as attributes; `attrs` (e.g.
        the run configuration) added to the dataset's. Needs xarray
        (`pip install 'rocket_jax[netcdf]'`)."""
        from ._labelled import to_dataset

        return to_dataset(self, attrs)

    def kept_states(self, names=None) -> np.ndarray:
        """Kept trajectories as an array (K, n_saved, len(names)); all 12 variables by
        default, else the variables `names` in that order."""
        if self.kept is None:
            raise ParameterError("no trajectories were kept (keep=())")
        states = np.asarray(self.kept.state.as_array())
        names = VARIABLES if names is None else tuple(names)
        unknown = [name for name in names if name not in VARIABLES]
        if unknown:
            choices = ", ".join(VARIABLES)
            raise ParameterError(f"unknown state variable {unknown[0]!r}; choose from {choices}")
        return states[..., [VARIABLES.index(name) for name in names]]


def throughput(result: EnsembleResult, seconds: float, dt: float) -> float:
    """Realization-steps per second of an ensemble that took `seconds`."""
    steps = round(float(result.t[-1]) / dt)
    return result.n * steps / seconds
