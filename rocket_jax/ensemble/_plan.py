"""How an ensemble is cut: its time slices, kept realizations, blocks and chunks
(`_Plan`), checked against each other before anything flies (`_plan`, `_check_until`).
A chunk's size follows from a memory budget (`default_chunk_size`)."""

from __future__ import annotations

import dataclasses

import numpy as np

from ..core._errors import ParameterError
from ..core._precision import check_precision
from ..integrate._grid import TimeGrid
from ..model._state import VARIABLES
from ._block import BLOCK, _slice_indices
from ._options import EnsembleOutput, Execution, UntilStderr
from ._realizations import check_count

FLOAT32_MAX_REALIZATIONS = 2**31 - BLOCK
"""Most realizations of a float32 ensemble (its programs count in int32)."""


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
