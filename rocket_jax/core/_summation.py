"""Sums (and minima and maxima) over the realizations of a block in one fixed order,
whatever runs them.

XLA's CPU reductions (`jnp.sum`, `jnp.min`) split a long axis among the threads of the
pool, so the last bits of a block's sum follow how many cores, XLA threads and devices the
process has (measured before this module: ensemble stds differed by up to 6.0e-10
relative between a process pinned to one core and one on two), and so does the sign of a
minimum over +0 and -0.
`pairwise_reduce` spells the order out as a tree of elementwise operations, which XLA
computes element by element whatever its thread count, so every process that runs the
same compiled program gets the same bits
(`docs/distributed.md#same-numbers-and-when-they-are-not`).

The order: rows `x[0], ..., x[n-1]` are halved level by level; at each level with m
rows, row i (i < m // 2) becomes `combine(x[i], x[i + m // 2])`, and for odd m the last
row passes on unchanged as the last row of the next level. A sum so taken has the
rounding error of pairwise summation, at most ceil(log2 n) units of 2^-53 times the sum
of the magnitudes, below that of a running sum.
"""

from __future__ import annotations

from collections.abc import Callable

import jax.numpy as jnp
from jaxtyping import Array

REDUCTION_ORDER = "pairwise"
"""The name of this order, in checkpoint fingerprints (`ensemble._checkpoint`): chunks
summed in another order cannot be continued bit for bit."""


def pairwise_reduce(x: Array, combine: Callable[[Array, Array], Array]) -> Array:
    """`x` reduced over axis 0 by `combine` in the fixed tree order of the module
    docstring.

    **Arguments:** `x`: a JAX array with at least one row; `combine`: an elementwise
    binary operation (`jnp.add`, `jnp.minimum`, `jnp.maximum`).

    **Returns:** an array shaped like `x[0]`.
    """
    if x.shape[0] == 0:
        raise ValueError("pairwise_reduce needs at least one row")
    while x.shape[0] > 1:
        half = x.shape[0] // 2
        paired = combine(x[:half], x[half : 2 * half])
        x = jnp.concatenate([paired, x[2 * half :]]) if x.shape[0] % 2 else paired
    return x[0]


def pairwise_sum(x: Array) -> Array:
    """The sum of `x` over axis 0 in the fixed order (`pairwise_reduce`)."""
    return pairwise_reduce(x, jnp.add)
