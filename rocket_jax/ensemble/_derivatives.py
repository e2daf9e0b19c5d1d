"""Derivatives of a dispersed ensemble's state with respect to its dispersed inputs, by AD.

For realization i (its side-load numbers and its draws p_i) the flight's state at a saved
time is y_i = F_i(p_i); `dispersion_derivatives` gives the Jacobians dF_i/dp at p_i for a
set of realizations, by forward-mode AD through the whole flight (one tangent per
dispersed input: K tangents for 12 outputs, the cheaper mode for K <= 12), in blocks of
`DERIVATIVE_BLOCK` under one compiled program, the blocks spread over the local devices
(`LocalDevices`: one per core after `use_all_cores`). The flights save only the state at
the requested time. The variance attribution (`analysis._attribution`) averages the
Jacobians over realizations.

A realization's Jacobian does not depend on how many devices ran the blocks: every
block runs the same program (`tests/test_attribution.py`). It does depend on how it is
batched, by rounding: an unbatched flight differs from a block of 50 by up to 1.6e-10
relative (measured on attitude derivatives near 1e-8).
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, Int

from ..core._errors import ParameterError
from ..integrate._grid import TimeGrid
from ..model._dispersion import Dispersion
from ..model._params import RocketParams
from ..model._sideload import SideLoadSpec
from ._block import BLOCK, _Runner, _slice_indices, make_runner
from ._executor import AbstractExecutor, AbstractReplicatedJob, LocalDevices
from ._realizations import Realizations

DERIVATIVE_BLOCK = 50
"""Realizations per compiled derivative block: the default 100 differentiated
realizations make two blocks, one per core of a 2-core machine."""


def _state_jacobian(runner: _Runner, index, draws, time_index) -> Float[Array, "12 k"]:
    def state_at(values):
        return runner.realization(index, values).state.as_array()[time_index]

    return jax.jacfwd(state_at)(draws)


@eqx.filter_jit
def _block_jacobians(runner: _Runner, indices, draws, time_index):
    return jax.vmap(lambda i, p: _state_jacobian(runner, i, p, time_index))(indices, draws)


class _DerivativeJob(AbstractReplicatedJob):
    """The derivative blocks: block b differentiates `indices[b B : (b + 1) B]`."""

    runner: _Runner
    indices: Array
    draws: Array
    time_index: Array

    def realization_steps_per_block(self) -> int:
        return DERIVATIVE_BLOCK * int(self.runner.n_intervals) * int(self.runner.save_every)

    def block_outputs(self, block_id: int):
        part = slice(block_id * DERIVATIVE_BLOCK, (block_id + 1) * DERIVATIVE_BLOCK)
        return _block_jacobians(self.runner, self.indices[part], self.draws[part], self.time_index)


def _grid_to(grid: TimeGrid, time_index: int) -> tuple[TimeGrid, int]:
    """(a grid that ends at saved time `time_index` of `grid` and saves only there, the
    index of that time in it): the same steps, none of the other states kept."""
    steps = time_index * grid.save_every
    if steps == 0:
        return grid, time_index
    return TimeGrid(dt=grid.dt, t_final=steps * grid.dt, save_every=steps), 1


def dispersion_derivatives(
    params: RocketParams,
    dispersion: Dispersion,
    draws: Float[np.ndarray, "n k"],
    indices: Int[np.ndarray, " m"],
    *,
    seed: int,
    grid: TimeGrid,
    side_load: SideLoadSpec,
    time: float | None = None,
    executor: AbstractExecutor | None = None,
) -> Float[np.ndarray, "m 12 k"]:
    """The Jacobians d(state at `time`)/d(dispersed inputs) of realizations `indices`.

    **Arguments:**

    - `params`, `dispersion`, `seed`, `grid`, `side_load`: as the ensemble was run.
    - `draws`: the ensemble's draws (n, K) (`EnsembleResult.draws`).
    - `indices`: realizations to differentiate (any m >= 1).
    - `time`: a saved time [s] (default the final one).
    - `executor`: where the blocks run (default `LocalDevices()`: every local device).

    **Returns:** (m, 12, K) float64, variables in `VARIABLES` order.
    """
    indices = np.asarray(indices, dtype=np.int64).reshape(-1)
    n = draws.shape[0]
    if not indices.size or indices.min() < 0 or indices.max() >= n:
        raise ParameterError(f"indices must be one or more realizations in [0, {n})")
    realizations = Realizations.of_seed(side_load, n, seed, BLOCK)
    time_index = (
        grid.n_saved - 1
        if time is None
        else int(_slice_indices((time,), grid.save_dt, grid.n_saved)[0])
    )
    flown, flown_index = _grid_to(grid, time_index)
    runner = make_runner(params, realizations, flown, dispersion=dispersion)
    m = indices.size
    padded = np.concatenate([indices, np.full(-m % DERIVATIVE_BLOCK, indices[-1])])
    job = _DerivativeJob(
        runner=runner,
        indices=jnp.asarray(padded),
        draws=jnp.asarray(draws[padded]),
        time_index=jnp.asarray(flown_index),
    )
    executor = LocalDevices() if executor is None else executor
    blocks = range(padded.size // DERIVATIVE_BLOCK)
    return np.concatenate(list(executor.results(job, blocks)), axis=0)[:m]
