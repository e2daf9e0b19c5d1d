"""Monte Carlo ensembles: thousands to millions of realizations with `vmap`, in chunks.

Design, chosen so that results never depend on chunk size or on the number of devices:

- Realization i draws its side loads from `fold_in(root_key, i)` (`Realizations`).
- The compiled unit is a *block* of `BLOCK` = 100 realizations: one jitted program on one
  shape, the same for every block. A chunk is a whole number of blocks, spread
  round-robin over the local devices (each device holds a copy of the parameters) and
  launched from one host thread per device, so that the devices work concurrently (on
  CPU, launching from a single thread ran the devices one after the other: measured).
  Since every block runs the same executable, no result depends on how blocks are
  grouped or placed (a `shard_map` over a varying number of blocks compiles to
  different code and differs in the last bit). On CPU, `use_all_cores()` (called by the
  command line) makes one XLA device per core.
- Each block returns its count, mean, sums of squared, cubed and fourth-power deviations
  (M2, M3, M4: the standard error of the std needs M4), min and max per saved time and
  state variable, and the states at the requested time slices. The host merges
  blocks in block order with Chan's pairwise formulas, so the merged statistics are
  bit-identical for any chunking and device count.
- A chunk holds its realizations' saved states at most once, so its size follows from a
  memory budget; memory stays bounded for any N (statistics only, plus the slices).
"""

from __future__ import annotations

import dataclasses
import os

import equinox as eqx
import jax
import jax.numpy as jnp
import jax.tree_util as jtu
import numpy as np
from jaxtyping import Array

from .._version import __version__
from ..core._errors import ParameterError
from ..core._moments import Moments
from ..core._precision import cast_inputs, check_precision, traced_in
from ..core._progress import AbstractProgressMeter, NoProgressMeter
from ..core._summation import REDUCTION_ORDER
from ..integrate._flight import Trajectory, observed_flight
from ..integrate._grid import TimeGrid
from ..model._closure import SideLoadClosure
from ..model._dispersion import Dispersion, check_fields
from ..model._dynamics import VARIABLES, launch_state, output_columns, output_variables
from ..model._gasdynamics import ExitState
from ..model._params import RocketParams
from ..model._separation import engine_state
from ..model._sideload import SideLoadSpec
from ..model._spatial import Off
from ._checkpoint import Checkpoint, ChunkRecord, fingerprint, joined_impacts, joined_peaks
from ._executor import AbstractBlockJob, AbstractExecutor
from ._faults import EnsembleFault, describe_faults, fault_flags, joined_faults
from ._merge import StateStatistics
from ._options import EnsembleOutput, Execution, FaultPolicy, UntilStderr
from ._peaks import peak_names, peak_observers, realization_peaks
from ._realizations import Realizations, check_count
from ._result import EnsembleResult

BLOCK = 100
"""Realizations per compiled block; chunk sizes are multiples of it."""
FLOAT32_MAX_REALIZATIONS = 2**31 - BLOCK
"""Most realizations of a float32 ensemble (its programs count in int32)."""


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

    def faults(self, first: int) -> list:
        """`[(indices, kinds, first faulty saved time)]` of the flagged realizations
        (`first`: the block's first realization), `[]` without any."""
        faulty = self.faulty()
        if not faulty.any():
            return []
        return [
            (first + np.flatnonzero(faulty), self.fault_kinds[faulty], self.first_fault[faulty])
        ]

    def impacts(self, first: int) -> list:
        """`[(indices, times, positions)]` of the valid realizations that landed, `[]`
        without any."""
        landed = self.valid & np.isfinite(self.impact_time)
        if not landed.any():
            return []
        return [
            (first + np.flatnonzero(landed), self.impact_time[landed], self.impact_position[landed])
        ]

    def usable_peaks(self, first: int) -> list:
        """`[(indices, peaks)]` of the usable realizations (valid, not faulty), `[]`
        without any peaks or usable realizations."""
        usable = self.valid & ~self.faulty()
        if not usable.any() or self.peaks.shape[1] == 0:
            return []
        return [(first + np.flatnonzero(usable), self.peaks[usable])]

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


def use_all_cores(devices: int | None = None) -> bool:
    """Ask XLA for one CPU device per core (or for `devices` of them), so that
    `run_ensemble` runs a block on each.

    Effective only before JAX's first computation (the command line calls it first
    thing); a device count set in `XLA_FLAGS` wins. Returns whether the request was made.
    """
    if "xla_force_host_platform_device_count" in os.environ.get("XLA_FLAGS", ""):
        return False
    try:
        jax.config.update("jax_num_cpu_devices", devices or os.cpu_count() or 1)
    except (AttributeError, RuntimeError):  # older JAX, or backend already running
        return False
    return True


def default_chunk_size(
    n_saved: int, n_slices: int, memory_budget: int, kept_slots: int = 0, n_variables: int = 12
) -> int:
    """Realizations per chunk such that a chunk's saved outputs (`n_variables` per saved
    time; three copies: the trajectories, their masked deviations and the reductions)
    and the kept trajectories every block returns (`kept_slots` of them, 16 values per
    saved time) fit `memory_budget` bytes."""
    per_realization = 8 * n_variables * (3 * n_saved + n_slices)
    per_block = per_realization * BLOCK + 8 * 16 * n_saved * kept_slots
    return max(1, memory_budget // per_block) * BLOCK


def _most_kept_per_block(keep: np.ndarray) -> int:
    return int(np.bincount(np.unique(keep) // BLOCK).max()) if keep.size else 0


def _kept_in_block(keep: np.ndarray, block_id: int) -> np.ndarray:
    keep = np.unique(keep)
    return keep[keep // BLOCK == block_id]


def _kept_positions(keep: np.ndarray, block_id: int) -> np.ndarray:
    """Positions in block `block_id` of its kept realizations, padded with 0 to the most
    kept realizations in one block (the program's shape)."""
    positions = np.zeros(_most_kept_per_block(keep), dtype=np.int32)
    mine = _kept_in_block(keep, block_id) - block_id * BLOCK
    positions[: mine.size] = mine
    return positions


@dataclasses.dataclass(frozen=True)
class _Plan:
    """How an ensemble is cut: the time slices [s] and their saved-time indices, kept
    realizations, blocks and chunks; the saved-time interval [s] and the precision."""

    slice_times: tuple[float, ...]
    slice_indices: tuple[int, ...]
    keep: np.ndarray
    n_blocks: int
    blocks_per_chunk: int
    save_dt: float
    precision: str = "float64"
    variables: tuple[str, ...] = VARIABLES

    @property
    def kept_slots(self) -> int:
        """Kept trajectories a block returns: the most kept realizations in one block."""
        return _most_kept_per_block(self.keep)

    def kept_in_block(self, block_id: int) -> np.ndarray:
        """The kept realizations of block `block_id` (sorted, unique)."""
        return _kept_in_block(self.keep, block_id)

    def chunks(self):
        """The block ids of each chunk, in order."""
        for first in range(0, self.n_blocks, self.blocks_per_chunk):
            yield range(first, min(first + self.blocks_per_chunk, self.n_blocks))


def _plan(
    n: int,
    grid: TimeGrid,
    output: EnsembleOutput,
    execution: Execution,
    precision: str,
    variables: tuple[str, ...] = VARIABLES,
) -> _Plan:
    """Check the run's sizes against each other and cut it into blocks and chunks
    (`variables`: the names of the output columns, `output_variables`)."""
    check_count(n, minimum=2)
    check_precision(precision)
    slice_times = output.slice_times_until((grid.n_saved - 1) * grid.save_dt)
    slice_idx = _slice_indices(slice_times, grid.save_dt, grid.n_saved)
    keep = np.asarray(output.keep, dtype=np.int64).reshape(-1)
    if keep.size and (keep.min() < 0 or keep.max() >= n):
        raise ParameterError(f"keep = {keep.tolist()} must hold indices in [0, {n})")
    if precision == "float32" and n > FLOAT32_MAX_REALIZATIONS:
        raise ParameterError(
            f"n = {n} is not allowed in float32: at most 2**31 - {BLOCK} realizations "
            "(float32 programs index realizations with 32-bit signed integers)",
            field="n",
        )
    chunk_size = execution.chunk_size
    if chunk_size is None:
        chunk_size = default_chunk_size(
            grid.n_saved,
            len(slice_idx),
            execution.memory_budget,
            _most_kept_per_block(keep),
            len(variables),
        )
    if not isinstance(chunk_size, int) or chunk_size % BLOCK or chunk_size <= 0:
        raise ParameterError(
            f"chunk_size = {chunk_size} must be a positive multiple of {BLOCK}", field="chunk_size"
        )
    n_blocks = -(-n // BLOCK)
    return _Plan(
        slice_times=slice_times,
        slice_indices=tuple(int(i) for i in slice_idx),
        keep=keep,
        n_blocks=n_blocks,
        blocks_per_chunk=min(chunk_size // BLOCK, n_blocks),
        save_dt=grid.save_dt,
        precision=precision,
        variables=variables,
    )


@dataclasses.dataclass(frozen=True)
class _Run:
    """What determines an ensemble's numbers: its inputs and its `_Plan`."""

    params: RocketParams
    seed: int
    realizations: Realizations
    grid: TimeGrid
    faults: FaultPolicy
    plan: _Plan
    dispersion: Dispersion | None

    def fingerprint(self) -> dict:
        """The checkpoint fingerprint: it names every input that changes a number, so
        that a resumed run can only continue the same computation."""
        side_load = self.realizations.side_load
        grid, plan = self.grid, self.plan
        return fingerprint(
            package_version=__version__,
            params=self.params,
            thrust_model=self.params.thrust_model,
            spatial=side_load.spatial,
            temporal=side_load.temporal,
            seed=self.seed,
            n=self.realizations.n,
            dt=grid.dt,
            t_final=grid.t_final,
            save_every=grid.save_every,
            slice_times=list(plan.slice_times),
            gate_width=float(side_load.gate_width),
            euler_margin=self.faults.euler_margin,
            block=BLOCK,
            blocks_per_chunk=plan.blocks_per_chunk,
            moments=4,  # chunk files hold M3 and M4
            reduction=REDUCTION_ORDER,  # absent from checkpoints summed in XLA's order
            # gimbal peaks seen at every step (`ensemble._peaks`), not at the saved times
            **({} if self.params.control is None else {"peaks": "per_step"}),
            # named only when not the default, so that float64 checkpoints stay valid
            **({} if plan.precision == "float64" else {"precision": plan.precision}),
            **({} if self.dispersion is None else {"dispersion": self.dispersion.as_table()}),
        )


class _EnsembleJob(AbstractBlockJob):
    """An ensemble's blocks, for an executor: the runner, the kept realizations (sorted,
    unique) and the precision the block program is traced in."""

    runner: _Runner
    keep: np.ndarray
    precision: str = eqx.field(static=True)
    draws: np.ndarray | None = None

    def prepare(self, devices: list):
        """A replica of the runner on each device; the block program traced (and lowered)
        once, before the device threads start (else each thread traces it at once)."""
        replicas = [jax.device_put(self.runner, device) for device in devices]
        with traced_in(self.precision):
            _run_block.lower(replicas[0], *self._inputs(0, devices[0]))
        return replicas, list(devices)

    def realization_steps_per_block(self) -> int:
        return BLOCK * self.runner.n_intervals * int(self.runner.save_every)

    def run_block(self, prepared, block_id: int):
        """Block `block_id` on device `block_id % len(devices)`; NumPy results, floats as
        float64 whatever the program's precision."""
        replicas, devices = prepared
        device = block_id % len(devices)
        with traced_in(self.precision):
            inputs = self._inputs(block_id, devices[device])
            out = jax.device_get(_run_block(replicas[device], *inputs))
        return jtu.tree_map(_as_float64, out)

    def _inputs(self, block_id: int, device):
        """`(first, kept_slots[, draws])` of block `block_id`, in the job's precision, on
        `device`; the draws of the padding repeat realization n - 1."""
        inputs = (np.int64(block_id * BLOCK), _kept_positions(self.keep, block_id))
        if self.draws is not None:
            rows = np.minimum(block_id * BLOCK + np.arange(BLOCK), len(self.draws) - 1)
            inputs = (*inputs, self.draws[rows])
        return jax.device_put(cast_inputs(inputs, self.precision), device)


def _as_float64(leaf):
    return leaf.astype(np.float64) if leaf.dtype == np.float32 else leaf


def _merge_chunk(results, block_ids, total, plan, kept) -> ChunkRecord:
    """Merge a chunk's `BlockResult`s, in block order, into the running `total` and put
    its kept trajectories into the dict `kept` (index -> `Trajectory`): the chunk's
    `ChunkRecord`."""
    slices, faults, impacts, peaks = [], [], [], []
    for block_id, block in zip(block_ids, results, strict=True):
        _collect_kept(kept, plan.kept_in_block(block_id), block.kept)
        faults += block.faults(block_id * BLOCK)
        impacts += block.impacts(block_id * BLOCK)
        peaks += block.usable_peaks(block_id * BLOCK)
        total = block.statistics if total is None else total.merge(block.statistics)
        slices.append(block.usable_slices())
    return ChunkRecord(total, slices, faults, impacts, peaks)


def _collect_kept(kept: dict, indices: np.ndarray, block_kept: Trajectory) -> None:
    for slot, index in enumerate(indices):
        kept[int(index)] = jtu.tree_map(lambda leaf, k=slot: leaf[k], block_kept)


def _kept_blocks_of(chunks, plan: _Plan) -> list[int]:
    """The blocks of `chunks` that hold kept realizations."""
    blocks = {block_id for chunk in chunks for block_id in chunk}
    return sorted({int(i) // BLOCK for i in plan.keep} & blocks)


@dataclasses.dataclass(frozen=True)
class _Merged:
    """What the chunk loop leaves (of the realizations flown).

    **Fields:** `total` (`StateStatistics`); the lists of per-block `slices`, `faults`,
    `impacts` and `peaks` (`ChunkRecord`); `kept` (a dict index -> `Trajectory`); `flown`, the
    number of realizations flown; `reached`, the largest relative standard error of the
    stopping rule at the end (None without a rule).
    """

    total: StateStatistics
    slices: list
    faults: list
    impacts: list
    peaks: list
    kept: dict
    flown: int
    reached: float | None


def _run_chunks(job, plan, store, policy, bar, executor: AbstractExecutor, until=None) -> _Merged:
    """The chunk loop: run (or, on resume, load) each chunk, merge it, checkpoint it.

    The executor runs the blocks of every chunk not loaded from the checkpoint, then once
    more, with the same block program, the blocks of kept realizations whose chunks were
    loaded (the checkpoint stores statistics only).

    With a stopping rule `until` (`UntilStderr`), the loop ends after the first chunk
    at which it holds; the blocks still in flight are dropped.
    """
    n = job.runner.realizations.n
    chunks = list(plan.chunks())
    resumed = store.intact_prefix() if store is not None else 0
    if store is not None and resumed < len(chunks):
        store.check_resumable()
    kept_again = _kept_blocks_of(chunks[:resumed], plan)
    to_run = [block_id for chunk in chunks[resumed:] for block_id in chunk] + kept_again
    # a generator either way, so that `close` releases what the executor holds
    stream = (
        executor.results(job, to_run, max_in_flight=plan.blocks_per_chunk)
        if to_run
        else (result for result in ())
    )
    total, slices, faults, impacts, peaks, kept, flown, reached = None, [], [], [], [], {}, 0, None
    try:
        for chunk, block_ids in enumerate(chunks):
            if chunk < resumed:  # finished before: its running statistics and samples
                record = store.load(chunk)
            else:
                results = [next(stream) for _ in block_ids]
                record = _merge_chunk(results, block_ids, total, plan, kept)
            total = record.total
            slices, faults, impacts, peaks = (
                slices + record.slices,
                faults + record.faults,
                impacts + record.impacts,
                peaks + record.peaks,
            )
            if policy.fail_fast and faults:
                raise EnsembleFault(describe_faults(faults, plan.save_dt, "fail_fast"))
            if store is not None and chunk >= resumed:
                store.save(chunk, record, (len(plan.slice_indices), len(plan.variables)))
            done = sum(int(min(BLOCK, n - b * BLOCK)) for b in block_ids)
            flown += done
            bar.update(done)
            if until is not None:
                reached = _largest_relative_stderr(slices, until, plan)
                if reached <= until.relative:
                    stream = _kept_stream(stream, job, plan, kept_again, chunk, executor)
                    kept_again = _kept_blocks_of(chunks[: min(chunk + 1, resumed)], plan)
                    break
        for block_id in kept_again:
            _collect_kept(kept, plan.kept_in_block(block_id), next(stream).kept)
    finally:
        stream.close()
    return _Merged(total, slices, faults, impacts, peaks, kept, flown, reached)


def _kept_stream(stream, job, plan, kept_again, chunk, executor):
    """After an early stop at `chunk`: the results of the kept blocks of the resumed
    chunks up to it, in a fresh stream (the old one, closed, held later chunks' blocks)."""
    stream.close()
    wanted = [b for b in kept_again if b < (chunk + 1) * plan.blocks_per_chunk]
    if not wanted:
        return (result for result in ())
    return executor.results(job, wanted, max_in_flight=plan.blocks_per_chunk)


def _largest_relative_stderr(slices, until, plan) -> float:
    """The largest se(s) / s over the rule's variables at every slice (0 where s = 0)."""
    samples = np.concatenate(slices, axis=0)  # (n_usable, n_slices, V)
    columns = [plan.variables.index(name) for name in until.variables]
    chosen = samples[:, :, columns]
    if chosen.shape[0] < 4:
        return np.inf
    moments = Moments.of_samples(chosen, axis=0)
    std = moments.std
    positive = std > 0
    relative = np.where(positive, moments.std_stderr / np.where(positive, std, 1.0), 0.0)
    return float(relative.max()) if relative.size else 0.0


def _assemble(run: _Run, merged: _Merged, draws) -> EnsembleResult:
    """The `EnsembleResult` from the merged statistics, samples and faults (of the
    realizations flown: all, unless a stopping rule ended the run early)."""
    plan, grid, n = run.plan, run.grid, merged.flown
    keep = plan.keep[plan.keep < n]
    moments = merged.total.moments
    if moments.count < 2:
        raise EnsembleFault(
            f"only {moments.count} of {n} realizations are usable: "
            + describe_faults(merged.faults, grid.save_dt, "no statistics")
        )
    fault_indices, fault_kinds, fault_first = joined_faults(merged.faults)
    impact_indices, impact_times, impact_positions = joined_impacts(merged.impacts)
    names = peak_names(run.params)
    peak_indices, peaks = joined_peaks(merged.peaks, len(names))
    return EnsembleResult(
        n=n,
        seed=run.seed,
        t=np.arange(grid.n_saved) * grid.save_dt,
        mean=moments.mean,
        std=moments.std,
        mean_stderr=moments.mean_stderr,
        std_stderr=moments.std_stderr,
        min=merged.total.low,
        max=merged.total.high,
        slice_times=np.asarray(plan.slice_times, dtype=float),
        slices=np.concatenate(merged.slices, axis=0).transpose(1, 0, 2),
        kept_indices=keep,
        kept=_stack([merged.kept[int(i)] for i in keep]) if keep.size else None,
        fault_indices=fault_indices,
        fault_times=fault_first * grid.save_dt,
        fault_kinds=fault_kinds,
        dispersed=() if run.dispersion is None else run.dispersion.fields,
        draws=np.zeros((n, 0)) if draws is None else draws[:n],
        reached_stderr=merged.reached,
        impact_indices=impact_indices,
        impact_times=impact_times,
        impact_positions=impact_positions,
        variables=plan.variables,
        peak_names=names,
        peak_indices=peak_indices,
        peaks=peaks,
    )


def run_ensemble(
    params: RocketParams,
    n: int,
    seed: int = 0,
    *,
    grid: TimeGrid | None = None,
    side_load: SideLoadSpec | None = None,
    output: EnsembleOutput | None = None,
    faults: FaultPolicy | None = None,
    execution: Execution | None = None,
    progress: AbstractProgressMeter | None = None,
    precision: str = "float64",
    dispersion: Dispersion | None = None,
    until: UntilStderr | None = None,
) -> EnsembleResult:
    """Fly `n` realizations of the random side load and reduce them to statistics.

    **Arguments:**

    - `params`: `RocketParams`.
    - `n`: number of realizations (>= 2).
    - `seed`: root seed, an integer in [0, 2**63 - 1]; realization i uses
      `fold_in(PRNGKey(seed), i)`.
    - `grid`: the `TimeGrid` (default `TimeGrid()`).
    - `side_load`: the `SideLoadSpec` (default `Direct()` x `PerStep()`, hard switch).
    - `output`: `EnsembleOutput`: time slices and kept trajectories (default the paper's
      slices up to the last saved time, and realization 0).
    - `faults`: `FaultPolicy` (default: flag, leave out and report). Fewer than 2 usable
      realizations raise `EnsembleFault`.
    - `execution`: `Execution`: chunk size, devices, checkpoint folder.
    - `progress`: an `AbstractProgressMeter` over realizations (default none).
    - `precision`: `"float64"` (default, the reference) or `"float32"`: the flights and
      the per-block statistics in float32 (same random draws, to float32 rounding; the
      closure table and exit state are computed in float64 and rounded, except when a
      dispersed parameter changes them: then each realization's are built in float32
      inside the block, to about 3e-4 relative (measured); blocks merge in
      float64). Agreement with float64 is measured in `docs/benchmarks.md`.
    - `dispersion`: a `Dispersion` of uncertain parameters (default none): realization i
      flies `params` with its own draws (`model._dispersion`; the side-load numbers are
      the same as without). All draws are checked before any flight; a draw that breaks
      a parameter's range raises `ParameterError` naming the realization. An empty
      `Dispersion` is the same as none.

    - `until`: a stopping rule, `UntilStderr(relative)`: stop after the first chunk at
      which the relative standard error of every reported slice std is at most
      `relative`; `n` is then the most realizations flown. Needs time slices.

    **Returns:** an `EnsembleResult` (its `draws` hold every realization's draws; its
    `n` the realizations flown, fewer than `n` when `until` stopped the run).
    """
    grid = TimeGrid() if grid is None else grid
    side_load = SideLoadSpec() if side_load is None else side_load
    output = EnsembleOutput() if output is None else output
    faults = FaultPolicy() if faults is None else faults
    execution = Execution() if execution is None else execution
    progress = NoProgressMeter() if progress is None else progress

    plan = _plan(n, grid, output, execution, precision, output_variables(params))
    _check_until(until, plan)
    realizations = Realizations.of_seed(side_load, n, seed, BLOCK)
    dispersion, draws = _draws(dispersion, params, seed, n)
    runner = make_runner(
        params, realizations, grid, plan.slice_indices, faults.euler_margin, dispersion
    )
    job = _EnsembleJob(cast_inputs(runner, precision), np.unique(plan.keep), precision, draws)
    run = _Run(params, seed, realizations, grid, faults, plan, dispersion)
    store = None
    if execution.checkpoint is not None:
        store = Checkpoint(execution.checkpoint, run.fingerprint())
    bar = progress.open(total=n, label="ensemble", unit="realization")
    try:
        merged = _run_chunks(job, plan, store, faults, bar, execution.chosen_executor(), until)
    finally:
        bar.close()
    return _assemble(run, merged, draws)


def _check_until(until: UntilStderr | None, plan: _Plan) -> None:
    """`ParameterError` unless `until` is None or an `UntilStderr` with slices to check."""
    if until is None:
        return
    if not isinstance(until, UntilStderr):
        raise ParameterError(f"until = {until!r} is not allowed: it must be an UntilStderr")
    if not plan.slice_indices:
        raise ParameterError(
            "until_stderr needs time slices: its stds are the slices'", field="until_stderr"
        )


def _draws(dispersion: Dispersion | None, params, seed: int, n: int):
    """`(dispersion, draws (n, K))`, both `None` without a dispersed field; the draws are
    checked against the parameter ranges before any flight."""
    if dispersion is None:
        return None, None
    if not isinstance(dispersion, Dispersion):
        raise ParameterError(f"dispersion = {dispersion!r} is not a Dispersion")
    if not dispersion.size:
        return None, None
    check_fields(dispersion, params)
    draws = dispersion.sample(params, seed, n)
    dispersion.check(params, draws)
    return dispersion, draws


def _stack(trajectories: list[Trajectory]) -> Trajectory:
    return jtu.tree_map(lambda *leaves: np.stack(leaves), *trajectories)
