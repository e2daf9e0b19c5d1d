"""Numerical faults: realizations whose flight broke down, flagged and left out of the
statistics (`docs/output-formats.md`)."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

FAULTS = ("non_finite", "below_pad", "euler_singularity")
"""Kinds of numerical fault a realization is flagged for (`fault_flags`)."""
DEFAULT_EULER_MARGIN = 0.01
"""[rad] A realization with |theta| > pi/2 - margin at a saved time is flagged: there the
Euler-angle rates of Eq. 15 divide by cos(theta) and Eq. 16 takes over."""


class EnsembleFault(RuntimeError):
    """Numerical faults stopped an ensemble (`fail_fast`, or fewer than 2 usable
    realizations)."""


def fault_flags(states, euler_margin):
    """Per realization: which `FAULTS` occur at any saved time and the first saved index
    where any occurs (n_saved if none).

    **Arguments:** `states` (B, n_saved, 12) in `VARIABLES` order; `euler_margin` [rad].
    Below the pad means X < 0 m (the flight starts at X = 0 and must climb).

    **Returns:** `(kinds, first)`: bool (B, 3) and int (B,).
    """
    per_time = jnp.stack(
        [
            ~jnp.all(jnp.isfinite(states), axis=-1),
            states[..., 0] < 0.0,
            jnp.abs(states[..., 7]) > 0.5 * jnp.pi - euler_margin,
        ],
        axis=-1,
    )  # (B, T, 3); comparisons with NaN are false, so a NaN counts once, as non-finite
    kinds = jnp.any(per_time, axis=1)
    any_fault = jnp.any(per_time, axis=-1)  # (B, T)
    first = jnp.where(jnp.any(any_fault, axis=1), jnp.argmax(any_fault, axis=1), states.shape[1])
    return kinds, first


def joined_faults(faults) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(indices, kinds (k, 3), first saved index) of a list of per-block fault triples."""
    if not faults:
        return np.zeros(0, np.int64), np.zeros((0, len(FAULTS)), bool), np.zeros(0, np.int64)
    return tuple(np.concatenate(parts) for parts in zip(*faults, strict=True))


def describe_faults(faults, save_dt: float, action: str) -> str:
    """One line: how many realizations were flagged, for what, and the first of them."""
    indices, kinds, first = joined_faults(faults)
    if not indices.size:
        return f"{action}: no realization was flagged"
    earliest = int(np.argmin(first))
    names = [name for name, on in zip(FAULTS, kinds[earliest], strict=True) if on]
    counts = ", ".join(f"{name} {int(kinds[:, k].sum())}" for k, name in enumerate(FAULTS))
    return (
        f"{indices.size} realization(s) flagged ({counts}); earliest: realization "
        f"{int(indices[earliest])}, {' and '.join(names)} at t = {first[earliest] * save_dt:g} s "
        f"({action})"
    )
