"""The compiled unit of an ensemble: one block of `BLOCK` realizations.

`_Runner.block` flies the block's realizations (`vmap`), each with its own side-load key
(`Realizations`) and, with a dispersion, its own draws, and reduces them in the block to a
`BlockResult`: the moments and extremes per saved time and variable (`_merge`), the states
at the time slices, the kept trajectories, faults, impacts and gimbal peaks. Only shapes
are static, so that one compiled program serves every block, dt and slice time of a
configuration (`make_runner`). `_engine` cuts an ensemble into chunks of blocks and
merges their results.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import jax.tree_util as jtu
import numpy as np
from jaxtyping import Array

from ..core._errors import ParameterError
from ..integrate._flight import Trajectory, observed_flight
from ..model._closure import SideLoadClosure
from ..model._dispersion import Dispersion
from ..model._gasdynamics import ExitState
from ..model._params import RocketParams
from ..model._separation import engine_state
from ..model._spatial import Off
from ..model._state import launch_state, output_columns
from ._faults import FaultRecord, fault_flags
from ._merge import StateStatistics
from ._peaks import peak_observers, realization_peaks
from ._realizations import Realizations
from ._records import ImpactRecord, PeakRecord

BLOCK = 100
"""Realizations per compiled block; chunk sizes are multiples of it."""


def _slice_indices(slice_times, save_dt: float, n_saved: int) -> np.ndarray:
    indices = []
    for time in slice_times:
        index = round(time / save_dt)
        if not (0 <= index < n_saved) or abs(index * save_dt - time) > 1e-9 * max(1.0, time):
            raise ParameterError(
                f"time slice {time} s is not a saved time: saved times are multiples of "
                f"{save_dt:g} s up to {(n_saved - 1) * save_dt:g} s",
                field="slice_times",
            )
        indices.append(index)
    return np.asarray(indices, dtype=np.int64)


class _Runner(eqx.Module):
    """The compiled per-block computation for one ensemble configuration.

    Only shapes are static (the saved times, the number of slices and of kept slots);
    the step, the save interval, the slice times, n and the seed are traced, so that one
    compiled program serves e.g. every dt of the dt study. The side-load closure table and
    the nozzle exit state are computed once per run, outside the block, so that tracing
    the block (paid by every process, even when the persistent compilation cache has the
    executable) stays short.
    """

    params: RocketParams
    realizations: Realizations
    closure: SideLoadClosure
    nozzle_exit: ExitState
    dt: jax.Array
    save_every: jax.Array
    slice_indices: jax.Array
    euler_margin: jax.Array
    n_intervals: int = eqx.field(static=True)
    dispersion: Dispersion | None = None
    rebuild_closure: bool = eqx.field(static=True, default=False)

    def realization_params(self, draws=None) -> tuple[RocketParams, SideLoadClosure, ExitState]:
        """The parameters, closure and exit state of a realization with dispersed values
        `draws` (K,) (`None`: the nominal ones, built once per run). The closure and exit
        state are rebuilt inside the block only when a draw changes them."""
        if draws is None:
            return self.params, self.closure, self.nozzle_exit
        params = self.dispersion.apply(self.params, draws)
        if not self.rebuild_closure:
            return params, self.closure, self.nozzle_exit
        closure = self.closure
        if not isinstance(self.realizations.side_load.spatial, Off):
            closure = SideLoadClosure.build(params)
        return params, closure, engine_state(params)

    def realization(self, index, draws=None) -> Trajectory:
        """The trajectory of realization `index` (`draws`: its dispersed values)."""
        return self.realization_outputs(index, draws)[0]

    def realization_outputs(self, index, draws=None) -> tuple[Trajectory, Array, Array]:
        """The trajectory of realization `index`, its `output_columns` (n_saved, V) and
        its per-realization `peaks` (`ensemble._peaks`, seen at every step)."""
        params, closure, nozzle_exit = self.realization_params(draws)
        model = self.realizations.side_force(index, closure)
        observers = peak_observers(params, self.dt)
        trajectory, accumulators = observed_flight(
            params,
            model,
            launch_state(params),
            self.dt,
            self.n_intervals,
            self.save_every,
            nozzle_exit,
            observers,
        )
        columns = output_columns(trajectory.state, params)
        return trajectory, columns, realization_peaks(observers, accumulators, columns.dtype)

    def block(self, first, kept_slots, draws=None) -> BlockResult:
        """The `BlockResult` of the block starting at realization `first`, with the whole
        trajectories of its realizations at the positions `kept_slots`; `draws`
        (block, K): the dispersed values of its realizations (`None`: none dispersed)."""
        indices, valid = self.realizations.block_indices(first)
        if draws is None:
            trajectories, states, peaks = jax.vmap(self.realization_outputs)(indices)
        else:
            trajectories, states, peaks = jax.vmap(self.realization_outputs)(indices, draws)
        # states (B, T, V): the 12 state variables, then any `output_variables` beyond
        kinds, first_fault = fault_flags(states, self.euler_margin)
        usable = valid & ~jnp.any(kinds, axis=1)  # faulty realizations stay out of the stats
        return BlockResult(
            valid=valid,
            statistics=StateStatistics.of_block(states, usable),
            slices=states[:, self.slice_indices, :],
            fault_kinds=kinds,
            first_fault=first_fault,
            impact_time=trajectories.impact_time,
            impact_position=trajectories.impact_position,
            kept=jtu.tree_map(lambda leaf: leaf[kept_slots], trajectories),
            peaks=peaks,
        )


class BlockResult(eqx.Module):
    """What one block of `BLOCK` realizations returns (JAX in the program, NumPy on the
    host); a new per-realization output is one more field.

    **Fields:** `valid` (B,): the realizations < n (the last block is padded);
    `statistics`: `StateStatistics` of the usable ones (valid, not faulty); `slices`
    (B, slices, V): every realization's states at the time slices; `fault_kinds` (B, 3)
    and `first_fault` (B,): `fault_flags`; `impact_time` (B,) and `impact_position`
    (B, 3): the ground impacts (`inf` where none); `kept`: the `Trajectory` (stacked) of
    the kept slots; `peaks` (B, P): every realization's `peak_names` values.
    """

    valid: Array
    statistics: StateStatistics
    slices: Array
    fault_kinds: Array
    first_fault: Array
    impact_time: Array
    impact_position: Array
    kept: Trajectory
    peaks: Array

    def faulty(self) -> np.ndarray:
        """Bool (B,): the valid realizations flagged for a fault."""
        return self.valid & self.fault_kinds.any(axis=1)

    def faults(self, first: int) -> list[FaultRecord]:
        """`[FaultRecord]` of the flagged realizations (`first`: the block's first
        realization), `[]` without any."""
        faulty = self.faulty()
        if not faulty.any():
            return []
        indices = first + np.flatnonzero(faulty)
        return [FaultRecord(indices, self.fault_kinds[faulty], self.first_fault[faulty])]

    def impacts(self, first: int) -> list[ImpactRecord]:
        """`[ImpactRecord]` of the valid realizations that landed, `[]` without any."""
        landed = self.valid & np.isfinite(self.impact_time)
        if not landed.any():
            return []
        indices = first + np.flatnonzero(landed)
        return [ImpactRecord(indices, self.impact_time[landed], self.impact_position[landed])]

    def usable_peaks(self, first: int) -> list[PeakRecord]:
        """`[PeakRecord]` of the usable realizations (valid, not faulty), `[]` without
        any peaks or usable realizations."""
        usable = self.valid & ~self.faulty()
        if not usable.any() or self.peaks.shape[1] == 0:
            return []
        return [PeakRecord(first + np.flatnonzero(usable), self.peaks[usable])]

    def usable_slices(self) -> np.ndarray:
        """The slices of the usable realizations, (k, slices, V)."""
        return self.slices[self.valid & ~self.faulty()]


_run_block = eqx.filter_jit(_Runner.block)
# built once per run, outside the block program: no root finding in it (`_Runner`)
_build_closure = eqx.filter_jit(SideLoadClosure.build)
_engine_state = eqx.filter_jit(engine_state)


def make_runner(
    params, realizations, grid, slice_indices=(), euler_margin=0.0, dispersion=None
) -> _Runner:
    """The `_Runner` of one ensemble configuration: the nominal closure and exit state
    built once, the grid's step and save interval as arrays (traced, not static)."""
    return _Runner(
        params=params,
        realizations=realizations,
        closure=_build_closure(params),
        nozzle_exit=_engine_state(params),
        dt=jnp.asarray(grid.dt, float),
        save_every=jnp.asarray(grid.save_every, dtype=jnp.int64),
        slice_indices=jnp.asarray(slice_indices, dtype=jnp.int32),
        # quaternion kinematics fly through theta = +-pi/2: no singularity to flag
        euler_margin=jnp.asarray(-1.0 if params.attitude == "quaternion" else euler_margin, float),
        n_intervals=grid.n_saved - 1,
        dispersion=dispersion,
        rebuild_closure=dispersion is not None and dispersion.changes_closure(),
    )
