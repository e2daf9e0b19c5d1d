"""Per-block statistics of the saved states and their host-side merge, in block order
(`core._moments.Moments`), so that merged statistics are bit-identical for any chunking
or device count; within a block every sum, minimum and maximum is taken in the fixed order
of `core._summation`, so that they are also for any number of cores or XLA threads."""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array

from ..core._moments import Moments
from ..core._summation import pairwise_reduce


class StateStatistics(eqx.Module):
    """Statistics of the saved states of a set of realizations, per saved time and state
    variable: `moments` (count, mean, M2, M3, M4), `low` and `high` (min and max; +inf and
    -inf over an empty set)."""

    moments: Moments
    low: Array
    high: Array

    @classmethod
    def of_block(cls, states, usable) -> StateStatistics:
        """The statistics of `states` (B, T, V) over the realizations where `usable`
        (B,), in JAX."""
        moments = Moments.of_block(states, usable, higher=True)
        mask = usable[:, None, None]
        low = pairwise_reduce(jnp.where(mask, states, jnp.inf), jnp.minimum)
        high = pairwise_reduce(jnp.where(mask, states, -jnp.inf), jnp.maximum)
        return cls(moments, low, high)

    @property
    def count(self) -> int:
        """Realizations in the statistics."""
        return int(self.moments.count)

    def merge(self, other: StateStatistics) -> StateStatistics:
        """The statistics of both sets (NumPy, on the host); an empty set drops out (its
        moments in `Moments.merge`, its +-inf bounds in the min and max)."""
        return StateStatistics(
            self.moments.merge(other.moments),
            np.minimum(self.low, other.low),
            np.maximum(self.high, other.high),
        )
