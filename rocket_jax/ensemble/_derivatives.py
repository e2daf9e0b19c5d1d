"""Derivatives of a dispersed ensemble's state with respect to its dispersed inputs, by AD.

For realization i (its side-load numbers and its draws p_i) the flight's state at a saved
time is y_i = F_i(p_i); `dispersion_derivatives` gives the Jacobians dF_i/dp at p_i for a
set of realizations, by forward-mode AD through the whole flight (one tangent per
dispersed input), in blocks of `BLOCK` under one compiled program. The variance
attribution (`analysis._attribution`) averages them over realizations.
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
from ._engine import BLOCK, _Runner, _slice_indices, make_runner
from ._realizations import Realizations


def _state_jacobian(runner: _Runner, index, draws, time_index) -> Float[Array, "12 k"]:
    def state_at(values):
        return runner.realization(index, values).state.as_array()[time_index]

    return jax.jacfwd(state_at)(draws)


@eqx.filter_jit
def _block_jacobians(runner: _Runner, indices, draws, time_index):
    return jax.vmap(lambda i, p: _state_jacobian(runner, i, p, time_index))(indices, draws)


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
) -> Float[np.ndarray, "m 12 k"]:
    """The Jacobians d(state at `time`)/d(dispersed inputs) of realizations `indices`.

    **Arguments:**

    - `params`, `dispersion`, `seed`, `grid`, `side_load`: as the ensemble was run.
    - `draws`: the ensemble's draws (n, K) (`EnsembleResult.draws`).
    - `indices`: realizations to differentiate (any m >= 1).
    - `time`: a saved time [s] (default the final one).

    **Returns:** (m, 12, K) float64, variables in `VARIABLES` order.
    """
    indices = np.asarray(indices, dtype=np.int64).reshape(-1)
    n = draws.shape[0]
    if not indices.size or indices.min() < 0 or indices.max() >= n:
        raise ParameterError(f"indices must be one or more realizations in [0, {n})")
    realizations = Realizations.of_seed(side_load, n, seed, BLOCK)
    runner = make_runner(params, realizations, grid, dispersion=dispersion)
    time_index = (
        grid.n_saved - 1
        if time is None
        else int(_slice_indices((time,), grid.save_dt, grid.n_saved)[0])
    )
    out = []
    for first in range(0, indices.size, BLOCK):
        chunk = indices[first : first + BLOCK]
        padded = np.concatenate([chunk, np.full(BLOCK - chunk.size, chunk[-1])])
        jac = _block_jacobians(
            runner, jnp.asarray(padded), jnp.asarray(draws[padded]), jnp.asarray(time_index)
        )
        out.append(np.asarray(jac)[: chunk.size])
    return np.concatenate(out, axis=0)
