"""Floating-point precision of a compiled program: float64 (the reference) or float32.

A float32 program is traced with JAX's 64-bit types off (`jax.enable_x64(False)`), so that
every `float` and every literal in the model becomes float32 without a dtype argument on
each function; its inputs are cast with `cast_inputs`. The context is thread-local: enter
it in the thread that calls the program.
"""

from __future__ import annotations

import contextlib

import jax
import jax.numpy as jnp
import numpy as np

from ._errors import ParameterError

PRECISIONS = ("float64", "float32")
"""The precisions a program can run in; float64 is the default and the reference."""


def check_precision(precision) -> str:
    """`precision` if it is one of `PRECISIONS`, else `ParameterError`."""
    if precision not in PRECISIONS:
        raise ParameterError(
            f"precision = {precision!r} is not allowed: choose from {', '.join(PRECISIONS)}"
        )
    return precision


def traced_in(precision: str):
    """Context in which programs are traced and run in `precision`."""
    if precision == "float64":
        return contextlib.nullcontext()
    return jax.enable_x64(False)


def _cast_leaf(leaf, precision: str):
    if precision == "float64" or not isinstance(leaf, jax.Array | np.ndarray | np.generic):
        return leaf
    if jnp.issubdtype(leaf.dtype, jnp.floating):
        return np.asarray(leaf, dtype=np.float32)
    if leaf.dtype == np.int64:
        return np.asarray(leaf, dtype=np.int32)
    return leaf


def cast_inputs(tree, precision: str):
    """`tree` with its float leaves in `precision` (and int64 leaves as int32 for
    float32): the inputs of a program run in `traced_in(precision)`."""
    return jax.tree_util.tree_map(lambda leaf: _cast_leaf(leaf, precision), tree)
