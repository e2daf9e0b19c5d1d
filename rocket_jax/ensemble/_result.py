"""The result of an ensemble: statistics, time slices, kept trajectories and faults."""

from __future__ import annotations

import dataclasses

import numpy as np

from ..core._errors import ParameterError
from ..integrate._flight import Trajectory
from ..model._state import VARIABLES
from ._faults import FAULTS
from ._records import ImpactRecord


@dataclasses.dataclass(frozen=True)
class TimeStatistics:
    """Statistics at every saved time over the usable realizations (columns: the
    result's `variables`).

    **Fields:** `t` [s] (n_saved,); `mean`, `std` (sample, ddof = 1), `min`, `max`
    (n_saved, V); `mean_stderr`, `std_stderr` (n_saved, V): std / sqrt(count), and
    se(s^2) / (2 s) from the fourth central moment (`core._moments.Moments.std_stderr`),
    `None` where not computed."""

    t: np.ndarray
    mean: np.ndarray
    std: np.ndarray
    min: np.ndarray
    max: np.ndarray
    mean_stderr: np.ndarray | None = None
    std_stderr: np.ndarray | None = None


@dataclasses.dataclass(frozen=True)
class SliceStates:
    """The state of every usable realization at chosen times.

    **Fields:** `times` [s] (n_slices,); `states` (n_slices, n_usable, V), realizations in
    index order (`EnsembleResult.usable`)."""

    times: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0))
    states: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((0, 0, 0)))


@dataclasses.dataclass(frozen=True)
class FaultedRealizations:
    """Realizations flagged for a numerical fault (`fault_flags`) and left out of the
    statistics and slices.

    **Fields:** `indices` (k,); `times` [s] (k,), the first saved time of a fault;
    `kinds` (k, 3) bool in `FAULTS` order."""

    indices: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0, np.int64))
    times: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0))
    kinds: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((0, len(FAULTS)), bool))


@dataclasses.dataclass(frozen=True)
class RealizationPeaks:
    """Per-realization summaries of the usable realizations: with the control on,
    `model._control.PEAKS` (peak gimbal angle and rate over both axes, time at a limit,
    peak cone angle achieved and commanded, peak resultant rate achieved and asked for),
    taken at every step; none without.

    **Fields:** `names` (P,); `indices` (k,); `values` (k, P)."""

    names: tuple[str, ...] = ()
    indices: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0, np.int64))
    values: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((0, 0)))


@dataclasses.dataclass(frozen=True)
class EnsembleResult:
    """The result of an ensemble (NumPy arrays), grouped.

    **Fields:**

    - `n`, `seed`: number of realizations and root seed.
    - `moments`: `TimeStatistics` (`t`, `mean`, `std`, `min`, `max` and their standard
      errors) at every saved time.
    - `slices`: `SliceStates` (`times`, `states`), every usable realization at chosen times.
    - `faults`: `FaultedRealizations` (`indices`, `times`, `kinds`), the realizations left out of
      `moments` and `slices`, which then hold n - n_faulty realizations.
    - `impacts`: `ImpactRecord` (`indices`, `times`, `positions` [m] (k, 3)), the
      realizations that came back to the ground (`integrate._flight.Landing`); they stay
      in the statistics, at their state at impact from then on.
    - `peaks`: `RealizationPeaks` (`names`, `indices`, `values`), per-realization gimbal peaks.
    - `kept_indices`, `kept`: the `Trajectory` (stacked) of the realizations asked for
      (the 12 states).
    - `variables`: the names of the columns of `moments` and `slices`: `VARIABLES` (12),
      and with the aerodynamics on also the angle of attack and dynamic pressure
      (`model._state.output_variables`).
    - `dispersed`: names of the dispersed parameters (K,), `()` without dispersion;
      `draws`: every realization's draws, shape (n, K) (`model._dispersion`).
    - `reached_stderr`: with a stopping rule (`UntilStderr`), the largest relative
      standard error of its slice stds at the end; else `None`.

    The flat names of version 0.1 (`t`, `mean`, `std`, `min`, `max`, `mean_stderr`,
    `std_stderr`, `slice_times`, `fault_indices`, `fault_times`, `fault_kinds`,
    `impact_indices`, `impact_times`, `impact_positions`, `peak_names`, `peak_indices`)
    are kept as read-only properties; `slices` and `peaks` are now the groups (the
    arrays are `slices.states` and `peaks.values`).
    """

    n: int
    seed: int
    moments: TimeStatistics
    slices: SliceStates = SliceStates()
    kept_indices: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0, np.int64))
    kept: Trajectory | None = None
    faults: FaultedRealizations = FaultedRealizations()
    impacts: ImpactRecord = ImpactRecord.none()
    peaks: RealizationPeaks = RealizationPeaks()
    variables: tuple[str, ...] = VARIABLES
    dispersed: tuple[str, ...] = ()
    draws: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((0, 0)))
    reached_stderr: float | None = None

    @property
    def n_impacted(self) -> int:
        """Realizations that came back to the ground (kept in the statistics)."""
        return int(self.impacts.indices.size)

    @property
    def usable(self) -> np.ndarray:
        """Bool (n,): the realizations in the statistics and `slices` (not faulty), whose
        order `slices` keeps."""
        usable = np.ones(self.n, bool)
        usable[self.faults.indices] = False
        return usable

    @property
    def n_faulty(self) -> int:
        """Realizations flagged for a numerical fault and left out of the statistics."""
        return int(self.faults.indices.size)

    def variable(self, name: str) -> int:
        """Column index of a variable name such as `"wy_rad_s"` in the statistics and
        slices (`variables`)."""
        if name not in self.variables:
            choices = ", ".join(self.variables)
            raise ParameterError(f"unknown variable {name!r}; choose from {choices}")
        return self.variables.index(name)

    # The flat names of version 0.1, read-only.
    t = property(lambda self: self.moments.t, doc="`moments.t`")
    mean = property(lambda self: self.moments.mean, doc="`moments.mean`")
    std = property(lambda self: self.moments.std, doc="`moments.std`")
    min = property(lambda self: self.moments.min, doc="`moments.min`")
    max = property(lambda self: self.moments.max, doc="`moments.max`")
    mean_stderr = property(lambda self: self.moments.mean_stderr, doc="`moments.mean_stderr`")
    std_stderr = property(lambda self: self.moments.std_stderr, doc="`moments.std_stderr`")
    slice_times = property(lambda self: self.slices.times, doc="`slices.times`")
    fault_indices = property(lambda self: self.faults.indices, doc="`faults.indices`")
    fault_times = property(lambda self: self.faults.times, doc="`faults.times`")
    fault_kinds = property(lambda self: self.faults.kinds, doc="`faults.kinds`")
    impact_indices = property(lambda self: self.impacts.indices, doc="`impacts.indices`")
    impact_times = property(lambda self: self.impacts.times, doc="`impacts.times`")
    impact_positions = property(lambda self: self.impacts.positions, doc="`impacts.positions`")
    peak_names = property(lambda self: self.peaks.names, doc="`peaks.names`")
    peak_indices = property(lambda self: self.peaks.indices, doc="`peaks.indices`")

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
    steps = round(float(result.moments.t[-1]) / dt)
    return result.n * steps / seconds
