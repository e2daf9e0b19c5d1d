"""Numerical faults: realizations whose flight broke down, flagged and left out of the
statistics (`docs/output-formats.md`)."""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import numpy as np

from ..model._state import VARIABLES
from ._records import joined

_ALTITUDE, _PITCH = VARIABLES.index("X_m"), VARIABLES.index("theta_rad")

FAULTS = ("non_finite", "below_pad", "euler_singularity")
"""Kinds of numerical fault a realization is flagged for (`fault_flags`)."""
DEFAULT_EULER_MARGIN = 0.01
"""[rad] A realization with |theta| > pi/2 - margin at a saved time is flagged: there the
Euler-angle rates of Eq. 15 divide by cos(theta) and Eq. 16 takes over."""


@dataclasses.dataclass(frozen=True)
class FaultRecord:
    """Realizations flagged for a numerical fault (`fault_flags`).

    **Fields:** `indices` (k,), `kinds` (k, 3) bool in `FAULTS` order and `first` (k,),
    the first saved index at which any fault occurs."""

    indices: np.ndarray
    kinds: np.ndarray
    first: np.ndarray

    @classmethod
    def none(cls) -> FaultRecord:
        return cls(np.zeros(0, np.int64), np.zeros((0, len(FAULTS)), bool), np.zeros(0, np.int64))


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
    altitude, pitch = states[..., _ALTITUDE], states[..., _PITCH]
    per_time = jnp.stack(
        [
            ~jnp.all(jnp.isfinite(states), axis=-1),
            altitude < 0.0,
            jnp.abs(pitch) > 0.5 * jnp.pi - euler_margin,
        ],
        axis=-1,
    )  # (B, T, 3); comparisons with NaN are false, so a NaN counts once, as non-finite
    kinds = jnp.any(per_time, axis=1)
    any_fault = jnp.any(per_time, axis=-1)  # (B, T)
    first = jnp.where(jnp.any(any_fault, axis=1), jnp.argmax(any_fault, axis=1), states.shape[1])
    return kinds, first


def describe_faults(faults, save_dt: float, action: str) -> str:
    """One line: how many realizations were flagged, for what, and the first of them
    (`faults`: a list of `FaultRecord`s)."""
    record = joined(faults, FaultRecord.none())
    indices, kinds, first = record.indices, record.kinds, record.first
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
