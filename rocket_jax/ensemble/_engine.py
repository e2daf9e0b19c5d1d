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

The block program is `_block` (`_Runner`, `BlockResult`), the cutting into blocks and
chunks `_plan`; this module runs the chunks on an executor, merges them (with
checkpoints, `until`, faults and kept trajectories) and assembles the `EnsembleResult`.
"""

from __future__ import annotations

import dataclasses

import equinox as eqx
import jax
import jax.tree_util as jtu
import numpy as np

from .._version import __version__
from ..core._errors import ParameterError
from ..core._moments import Moments
from ..core._precision import cast_inputs, traced_in
from ..core._progress import AbstractProgressMeter, NoProgressMeter
from ..core._summation import REDUCTION_ORDER
from ..integrate._flight import Trajectory
from ..integrate._grid import TimeGrid
from ..model._control import PEAKS
from ..model._dispersion import Dispersion, check_fields
from ..model._params import RocketParams
from ..model._sideload import SideLoadSpec
from ..model._state import output_variables
from ._block import (
    BLOCK,
    _run_block,
    _Runner,
    make_runner,
)
from ._checkpoint import Checkpoint, ChunkRecord, fingerprint
from ._executor import AbstractBlockJob, AbstractExecutor
from ._faults import EnsembleFault, FaultRecord, describe_faults
from ._merge import StateStatistics
from ._options import EnsembleOutput, Execution, FaultPolicy, UntilStderr
from ._peaks import peak_names
from ._plan import _check_until, _kept_positions, _Plan, _plan
from ._realizations import Realizations
from ._records import ImpactRecord, PeakRecord, joined
from ._result import (
    EnsembleResult,
    FaultedRealizations,
    RealizationPeaks,
    SliceStates,
    TimeStatistics,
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
            # the gimbal peaks (`model._control.PEAKS`, at every step): chunks of other
            # peaks (sampled at the saved times, or fewer of them) cannot be continued
            **({} if self.params.control is None else {"peaks": list(PEAKS)}),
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
    faults = joined(merged.faults, FaultRecord.none())
    names = peak_names(run.params)
    peaks = joined(merged.peaks, PeakRecord.none(len(names)))
    return EnsembleResult(
        n=n,
        seed=run.seed,
        moments=TimeStatistics(
            t=np.arange(grid.n_saved) * grid.save_dt,
            mean=moments.mean,
            std=moments.std,
            min=merged.total.low,
            max=merged.total.high,
            mean_stderr=moments.mean_stderr,
            std_stderr=moments.std_stderr,
        ),
        slices=SliceStates(
            times=np.asarray(plan.slice_times, dtype=float),
            states=np.concatenate(merged.slices, axis=0).transpose(1, 0, 2),
        ),
        kept_indices=keep,
        kept=_stack([merged.kept[int(i)] for i in keep]) if keep.size else None,
        faults=FaultedRealizations(
            indices=faults.indices, times=faults.first * grid.save_dt, kinds=faults.kinds
        ),
        impacts=joined(merged.impacts, ImpactRecord.none()),
        peaks=RealizationPeaks(names=names, indices=peaks.indices, values=peaks.values),
        variables=plan.variables,
        dispersed=() if run.dispersion is None else run.dispersion.fields,
        draws=np.zeros((n, 0)) if draws is None else draws[:n],
        reached_stderr=merged.reached,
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
