"""Options of an ensemble run, as objects: what it keeps, how it treats faults, where it runs."""

from __future__ import annotations

import math
import os

import equinox as eqx

from ..core._errors import ParameterError, check_range
from ._executor import AbstractExecutor, LocalDevices
from ._faults import DEFAULT_EULER_MARGIN

DEFAULT_SLICE_TIMES = (1.0, 2.5, 7.0, 15.0, 25.0)
"""The paper's time slices [s] (Figs. 14 and 16)."""
DEFAULT_MEMORY_BUDGET = 1 << 30
"""Bytes a chunk's saved states may take (1 GiB)."""


def _floats(values) -> tuple[float, ...]:
    return tuple(float(v) for v in values)


def _slice_times(values) -> tuple[float, ...] | None:
    return None if values is None else _floats(values)


def _ints(values) -> tuple[int, ...]:
    return tuple(int(v) for v in values)


def _devices(devices) -> tuple | None:
    return None if devices is None else tuple(devices)


class EnsembleOutput(eqx.Module):
    """What an ensemble keeps beside its statistics.

    **Fields:**

    - `slice_times`: times [s] at which every realization's state is kept (saved
      times; one past the last saved time is an error); `()` keeps none, so that memory
      does not grow with n (statistics only). Default (`None`) the paper's 1, 2.5, 7, 15
      and 25 s (`DEFAULT_SLICE_TIMES`), those of them up to the last saved time.
    - `keep`: indices of realizations whose whole trajectory is returned (default the
      first).
    """

    slice_times: tuple[float, ...] | None = eqx.field(default=None, converter=_slice_times)
    keep: tuple[int, ...] = eqx.field(default=(0,), converter=_ints)

    def __check_init__(self):
        for time in self.slice_times or ():
            if not math.isfinite(time):
                raise ParameterError(
                    f"time slice {time} s is not allowed: it must be finite", field="slice_times"
                )

    def slice_times_until(self, end: float) -> tuple[float, ...]:
        """The time slices [s] of a run whose last saved time is `end` [s]: those asked
        for, or by default the `DEFAULT_SLICE_TIMES` up to `end`."""
        if self.slice_times is not None:
            return self.slice_times
        return tuple(time for time in DEFAULT_SLICE_TIMES if time <= end + 1e-9 * max(1.0, end))


class FaultPolicy(eqx.Module):
    """How an ensemble treats realizations with a numerical fault (`FAULTS`).

    **Fields:** `euler_margin` [rad]: flag a realization once |theta| > pi/2 - margin at
    a saved time (non-finite states and X < 0 are flagged too; default 0.01);
    `fail_fast`: raise `EnsembleFault` at the first flagged realization instead of
    leaving it out of the statistics (default false).
    """

    euler_margin: float = eqx.field(default=DEFAULT_EULER_MARGIN, converter=float)
    fail_fast: bool = eqx.field(default=False, converter=bool)

    def __check_init__(self):
        check_range("euler_margin", self.euler_margin, ge=0.0, lt=0.5 * math.pi)


class Execution(eqx.Module):
    """Where and in what pieces an ensemble runs (never changes a result).

    **Fields:**

    - `chunk_size`: realizations per chunk, a multiple of `BLOCK`; default from
      `memory_budget` [bytes] (1 GiB).
    - `devices`: the local devices to spread blocks over (default all local devices).
    - `executor`: where the blocks run, an `AbstractExecutor`: `LocalDevices` (the
      default, on `devices`) or `DaskExecutor` (a Dask cluster; `docs/distributed.md`).
      Results are bit-identical either way.
    - `checkpoint`: a folder for resumable runs (`ensemble._checkpoint`): each finished
      chunk's partial statistics are written there atomically, and a rerun of the same
      call resumes after the last intact chunk with bit-identical final statistics.
    """

    chunk_size: int | None = None
    memory_budget: int = DEFAULT_MEMORY_BUDGET
    devices: tuple | None = eqx.field(
        default=None, converter=lambda d: None if d is None else tuple(d)
    )
    checkpoint: str | os.PathLike | None = None
    executor: AbstractExecutor | None = None

    def __check_init__(self):
        if self.executor is not None and not isinstance(self.executor, AbstractExecutor):
            raise ParameterError(
                f"executor = {self.executor!r} is not allowed: it must be an AbstractExecutor "
                "(LocalDevices or DaskExecutor)"
            )
        if self.executor is not None and self.devices is not None:
            raise ParameterError(
                "devices and executor are both given: name the devices in the executor "
                "(LocalDevices(devices)), or leave them out"
            )

    def chosen_executor(self) -> AbstractExecutor:
        """`executor`, else `LocalDevices(devices)`."""
        return LocalDevices(self.devices) if self.executor is None else self.executor


STDERR_VARIABLES = ("Y_m", "Z_m", "vY_m_s", "wy_rad_s", "wz_rad_s")
"""The variables `rocket-jax ensemble` reports at the slices (its summary's
`std_at_slices`): the default of `UntilStderr`."""


class UntilStderr(eqx.Module):
    """A stopping rule: stop after the first chunk at which the relative standard error
    of every reported slice std is at most `relative`, else at n.

    **Fields:** `relative` (> 0, e.g. 0.02 for 2 %), `variables` (names whose std at
    every time slice counts; default `STDERR_VARIABLES`). A std of exactly 0 (a
    variable that does not vary) has standard error 0 and counts as reached. The check
    runs after every chunk, so `Execution.chunk_size` sets how finely the run stops; a
    stopped run is bit-identical to a run of the realizations it flew.
    """

    relative: float = eqx.field(converter=float)
    variables: tuple[str, ...] = eqx.field(default=STDERR_VARIABLES, converter=tuple)

    def __check_init__(self):
        check_range("until_stderr", self.relative, gt=0.0)
        from ..model._state import VARIABLES

        unknown = [name for name in self.variables if name not in VARIABLES]
        if unknown or not self.variables:
            raise ParameterError(
                f"until_stderr variables {list(self.variables)} must be one or more of "
                f"{', '.join(VARIABLES)}"
            )
