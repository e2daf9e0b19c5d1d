"""N realizations of the random side load, in fixed blocks: shared by ensembles and studies."""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Bool, Int, PRNGKeyArray

from ..core._errors import ParameterError
from ..model._sideload import RandomSideLoad, SideLoadSpec

MAX_SEED = 2**63 - 1
"""Largest root seed (seeds are non-negative 64-bit integers)."""
MAX_REALIZATIONS = 2**32
"""Most realizations of one ensemble or study: realization keys fold in a 32-bit index, so
realization 2**32 would repeat realization 0."""


def check_seed(seed) -> int:
    """`seed` if it is an integer in [0, `MAX_SEED`], else `ParameterError`."""
    if not (isinstance(seed, int) and not isinstance(seed, bool) and 0 <= seed <= MAX_SEED):
        raise ParameterError(
            f"seed = {seed!r} is not allowed: it must be an integer in [0, 2**63 - 1]",
            field="seed",
        )
    return seed


def check_count(n, minimum: int = 1) -> int:
    """`n` if it is an integer in [`minimum`, `MAX_REALIZATIONS`], else `ParameterError`."""
    if not (isinstance(n, int) and not isinstance(n, bool) and n >= minimum):
        raise ParameterError(
            f"n = {n!r} is not allowed: it must be an integer >= {minimum}", field="n"
        )
    if n > MAX_REALIZATIONS:
        raise ParameterError(
            f"n = {n} is not allowed: at most 2**32 = {MAX_REALIZATIONS} realizations "
            "(realization keys fold in a 32-bit index)",
            field="n",
        )
    return n


class Realizations(eqx.Module):
    """Realizations 0, ..., n - 1 of a side load, flown in blocks of `block`.

    Realization i flies `side_load.realization(root_key, i)`: its random numbers depend on
    i alone, never on the block, the chunk or the device that flies it (common random
    numbers). A block starting at `first` holds i = first, ..., first + block - 1; past
    n - 1 it repeats realization n - 1, which `block_indices` marks invalid so that the
    padding never reaches a statistic.

    **Fields:** `side_load` (`SideLoadSpec`), `root_key` (`jax.random.PRNGKey(seed)`),
    `size` (n, an integer array: traced, so that another n reuses the compiled block) and,
    static, `block` (the block's shape). Build it with `Realizations.of_seed`.
    """

    side_load: SideLoadSpec
    root_key: PRNGKeyArray
    size: Int[Array, ""]
    block: int = eqx.field(static=True)

    @classmethod
    def of_seed(cls, side_load: SideLoadSpec, n: int, seed: int, block: int) -> Realizations:
        """`n` realizations of `side_load` from root seed `seed` (checked, see `check_seed`)."""
        check_count(n)
        if not (isinstance(block, int) and not isinstance(block, bool) and block >= 1):
            raise ParameterError(f"block = {block!r} is not allowed: it must be an integer >= 1")
        key = jax.random.PRNGKey(check_seed(seed))
        return cls(side_load, key, jnp.asarray(n, dtype=jnp.int64), block)

    @property
    def n(self) -> int:
        """Number of realizations (a Python int: host side only, not under `jit`)."""
        return int(self.size)

    def side_force(self, index: Int[ArrayLike, ""], closure=None) -> RandomSideLoad:
        """The side-force model of realization `index` (`closure`: see `RandomSideLoad`)."""
        return self.side_load.realization(self.root_key, index, closure)

    def block_indices(
        self, first: Int[ArrayLike, ""]
    ) -> tuple[Int[Array, " b"], Bool[Array, " b"]]:
        """`(indices, valid)` of the block that starts at realization `first`: the padding
        repeats realization n - 1 and is invalid."""
        indices = first + jnp.arange(self.block)
        return jnp.minimum(indices, self.size - 1), indices < self.size
