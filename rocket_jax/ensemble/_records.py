"""Per-realization records an ensemble collects block by block: the realizations flagged
for a numerical fault (`_faults.FaultRecord`), those that came back to the ground
(`ImpactRecord`) and the per-realization gimbal peaks (`PeakRecord`). A block gives one
record of each (or none), a chunk a list of them, and `joined` concatenates a list in
block order, as the checkpoint files and the `EnsembleResult` hold them."""

from __future__ import annotations

import dataclasses
from typing import TypeVar

import numpy as np

Record = TypeVar("Record")


@dataclasses.dataclass(frozen=True)
class ImpactRecord:
    """Realizations that came back to the ground (`integrate._flight.Landing`).

    **Fields:** `indices` (k,), `times` [s] (k,) and `positions` [m] (k, 3)."""

    indices: np.ndarray
    times: np.ndarray
    positions: np.ndarray

    @classmethod
    def none(cls) -> ImpactRecord:
        return cls(np.zeros(0, np.int64), np.zeros(0), np.zeros((0, 3)))


@dataclasses.dataclass(frozen=True)
class PeakRecord:
    """Per-realization peaks of the usable realizations (`ensemble._peaks`).

    **Fields:** `indices` (k,) and `values` (k, P), P the peaks' count."""

    indices: np.ndarray
    values: np.ndarray

    @classmethod
    def none(cls, count: int = 0) -> PeakRecord:
        return cls(np.zeros(0, dtype=np.int64), np.zeros((0, count)))


def joined(records: list[Record], empty: Record) -> Record:
    """The records of `records` concatenated field by field, in order (`empty` if none)."""
    if not records:
        return empty
    return type(empty)(
        *(
            np.concatenate([getattr(record, field.name) for record in records])
            for field in dataclasses.fields(empty)
        )
    )
