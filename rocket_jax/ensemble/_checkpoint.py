"""Resumable ensembles: per-chunk partial statistics on disk, written atomically.

Layout of a checkpoint folder:

- `manifest.json`: the run's *fingerprint* (everything that determines its numbers:
  parameters, seed, side-load models, time grid, slices, chunk size, package version)
  and, per finished chunk, the file name and its SHA-256. It is rewritten (write, then
  rename) after each chunk's file, so a chunk counts as finished only once both are on
  disk.
- `chunk_NNNNNN.npz` (`allow_pickle=False`, a `ChunkRecord`): the *running* statistics
  after that chunk (count, mean, M2, M3, M4, min, max over every realization so far,
  merged in block order), the chunk's time-slice samples, its fault flags and its ground
  impacts.

Resuming loads the longest run of intact chunks from the first one (a file whose
checksum does not match is recomputed, and so is everything after it) and continues the
same sequential merge from the last running statistics; hence the final statistics are
bit-identical to an uninterrupted run. A folder written for another fingerprint is
refused with a message naming what differs. A folder written before the fixed-order block
reductions (version 0.1 up to CHANGELOG's "same bits on every machine"; its fingerprint
has no `reduction`) still loads when every chunk is finished, since nothing new is merged
into its statistics; with chunks left it is refused (`Checkpoint.check_resumable`).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from pathlib import Path

import jax
import numpy as np

from ..core._atomic import atomic_write
from ..core._errors import ParameterError
from ..core._moments import Moments
from ..model._control import SAMPLED_OPTIONS
from ..model._fields import STATIC_SOURCES
from ..model._params import RocketParams
from ._faults import FaultRecord
from ._merge import StateStatistics
from ._records import ImpactRecord, PeakRecord, joined

MANIFEST = "manifest.json"
REDUCTION_KEY = "reduction"
"""The fingerprint key that checkpoints written before the fixed-order reductions lack."""


def fingerprint(**fields) -> dict:
    """A JSON-able description of a run; arrays and PyTrees (parameters, models) are
    reduced to their leaves' values, so equal fingerprints mean equal inputs."""

    def describe(value):
        if isinstance(value, str | int | float | bool) or value is None:
            return value
        if isinstance(value, list | tuple):
            return [describe(v) for v in value]
        leaves, structure = jax.tree_util.tree_flatten(value)
        return {
            "structure": _structure_text(value, structure),
            "leaves": [np.asarray(leaf).tolist() for leaf in leaves],
        }

    return {name: describe(value) for name, value in fields.items()}


def _structure_text(value, structure) -> str:
    """The tree structure as text; parameters without the optional sections are
    described as the version before each section existed described them, so that its
    checkpoints resume: without `turbulence` as before it, without `control` as before
    it (version 0.1.0 + aero), without
    `aero` and `wind` too as version 0.1.0 (all `None`: the paper's model); the
    vehicle's static budget sources and the sampled controller's fields likewise while
    unset."""
    text = str(structure)
    if not isinstance(value, RocketParams):
        return text
    text = _without_unset_static_sources(text, value.vehicle)
    text = _without_unset_children(text, "GimbalControl[", value.control, SAMPLED_OPTIONS)
    for added in (("turbulence",), ("control",), ("wind", "aero")):  # the last first
        if any(getattr(value, name) is not None for name in added):
            break
        suffix = ", None" * len(added) + "]))"
        assert text.endswith(suffix), text  # the optional sections are the last children
        text = text[: -len(suffix)] + "]))"
    return text


def _without_unset_static_sources(text: str, vehicle) -> str:
    """The structure `text` with the vehicle's static budget sources left out while all
    are unset (`model._fields.STATIC_SOURCES`: their `None` children, the last of the
    vehicle's), as the structure read before they existed."""
    return _without_unset_children(text, "Vehicle[", vehicle, STATIC_SOURCES)


def _without_unset_children(text: str, head: str, module, names) -> str:
    """`text` with the `None` children `names` (the last of the node `head`'s) left out
    when every one of them is unset in `module`."""
    if module is None or any(getattr(module, name) is not None for name in names):
        return text
    start = text.index("], [", text.index(f"CustomNode({head}")) + len("], [")
    stop = text.index("]", start)
    suffix = ", None" * len(names)
    assert text[start:stop].endswith(suffix), text
    return text[: stop - len(suffix)] + text[stop:]


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


class Checkpoint:
    """A checkpoint folder for one run (see the module docstring)."""

    def __init__(self, folder, run_fingerprint: dict):
        self.folder = Path(folder)
        self.fingerprint = json.loads(json.dumps(run_fingerprint))  # as stored
        self.chunks: dict[int, str] = {}
        self.before_fixed_order = False
        manifest = self.folder / MANIFEST
        if manifest.exists():
            try:
                stored = json.loads(manifest.read_text())
            except (OSError, json.JSONDecodeError) as error:
                raise ParameterError(
                    f"checkpoint folder {self.folder}: unreadable {MANIFEST} ({error}); "
                    "remove the folder to start afresh",
                    field="checkpoint",
                ) from None
            self._check_same_run(stored.get("fingerprint", {}))
            self.chunks = {int(k): v for k, v in stored.get("chunks", {}).items()}
        else:
            self.folder.mkdir(parents=True, exist_ok=True)
            self._write_manifest()

    def _check_same_run(self, stored: dict) -> None:
        if REDUCTION_KEY not in stored and REDUCTION_KEY in self.fingerprint:
            self.before_fixed_order = True
            stored = {**stored, REDUCTION_KEY: self.fingerprint[REDUCTION_KEY]}
        differing = sorted(
            key
            for key in set(stored) | set(self.fingerprint)
            if stored.get(key) != self.fingerprint.get(key)
        )
        if differing:
            shown = ", ".join(
                f"{key} (checkpoint {_short(stored.get(key))}, "
                f"now {_short(self.fingerprint.get(key))})"
                for key in differing
            )
            raise ParameterError(
                f"checkpoint folder {self.folder} belongs to another run: {shown}; use another "
                "folder or remove it",
                field="checkpoint",
            )

    def check_resumable(self) -> None:
        """`ParameterError` if chunks are to be added to a checkpoint written before the
        fixed-order block reductions: its statistics would not continue bit for bit."""
        if self.before_fixed_order:
            raise ParameterError(
                f"checkpoint folder {self.folder} was written by a rocket_jax that summed "
                "each block in XLA's thread-dependent order; since the fixed-order block "
                "sums (CHANGELOG: the same bits on every machine) its unfinished run cannot "
                "resume bit-identically: use another folder or remove it",
                field="checkpoint",
            )

    def _write_manifest(self) -> None:
        data = {
            "fingerprint": self.fingerprint,
            "chunks": {str(k): v for k, v in self.chunks.items()},
        }
        atomic_write(self.folder / MANIFEST, lambda tmp: tmp.write_text(json.dumps(data) + "\n"))

    def _path(self, chunk: int) -> Path:
        return self.folder / f"chunk_{chunk:06d}.npz"

    def intact_prefix(self) -> int:
        """How many chunks from the first are finished and pass their checksum."""
        count = 0
        while count in self.chunks:
            path = self._path(count)
            if not path.exists() or _sha256(path) != self.chunks[count]:
                break
            count += 1
        return count

    def load(self, chunk: int) -> ChunkRecord:
        """The record of finished chunk `chunk`."""
        with np.load(self._path(chunk), allow_pickle=False) as data:
            return ChunkRecord.from_arrays({name: data[name] for name in data.files})

    def save(self, chunk: int, record: ChunkRecord, slice_shape: tuple[int, int]) -> None:
        """Write chunk `chunk`'s record (`slice_shape`: (slices, variables) of a sample,
        for a chunk without usable samples), then the manifest naming it."""
        arrays = record.arrays(slice_shape)

        def write(tmp: Path):
            with open(tmp, "wb") as handle:
                np.savez(handle, **arrays)

        path = atomic_write(self._path(chunk), write)
        self.chunks[chunk] = _sha256(path)
        self._write_manifest()


def _short(value) -> str:
    text = json.dumps(value)
    return text if len(text) <= 60 else text[:57] + "..."


@dataclasses.dataclass(frozen=True)
class ChunkRecord:
    """What a finished chunk leaves: the running statistics after it and its per-block
    parts (module docstring).

    **Fields:** `total` (`StateStatistics` over every realization so far); per block of
    the chunk with any: `slices` (its usable realizations' states at the time slices,
    (k, slices, variables)), `faults` (`FaultRecord`s of its flagged realizations),
    `impacts` (`ImpactRecord`s of its landed realizations) and `peaks` (`PeakRecord`s of
    its usable realizations, with the control on).
    """

    total: StateStatistics
    slices: list = dataclasses.field(default_factory=list)
    faults: list = dataclasses.field(default_factory=list)
    impacts: list = dataclasses.field(default_factory=list)
    peaks: list = dataclasses.field(default_factory=list)

    def arrays(self, slice_shape: tuple[int, int]) -> dict[str, np.ndarray]:
        """The arrays of a chunk file, by name."""
        moments = self.total.moments
        faults = joined(self.faults, FaultRecord.none())
        samples = np.concatenate(self.slices) if self.slices else np.zeros((0, *slice_shape))
        impacts = joined(self.impacts, ImpactRecord.none())
        arrays = {
            "count": np.asarray(int(moments.count)),
            "mean": moments.mean,
            "m2": moments.m2,
            "m3": moments.m3,
            "m4": moments.m4,
            "min": self.total.low,
            "max": self.total.high,
            "slices": samples,
            "fault_indices": faults.indices,
            "fault_kinds": faults.kinds,
            "fault_first": faults.first,
            "impact_indices": impacts.indices,
            "impact_times": impacts.times,
            "impact_positions": impacts.positions,
        }
        if self.peaks:  # with the control on; without, the files are as before
            peaks = joined(self.peaks, PeakRecord.none())
            arrays["peak_indices"], arrays["peaks"] = peaks.indices, peaks.values
        return arrays

    @classmethod
    def from_arrays(cls, saved: dict[str, np.ndarray]) -> ChunkRecord:
        """The record of a chunk file's arrays (inverse of `arrays`)."""
        moments = Moments(int(saved["count"]), *(saved[k] for k in ("mean", "m2", "m3", "m4")))
        faults = FaultRecord(saved["fault_indices"], saved["fault_kinds"], saved["fault_first"])
        impacts = ImpactRecord(
            saved["impact_indices"], saved["impact_times"], saved["impact_positions"]
        )
        # chunk files without the control, or written before the peaks existed, have none
        peaks = PeakRecord(
            saved.get("peak_indices", np.zeros(0)), saved.get("peaks", np.zeros((0, 0)))
        )
        return cls(
            total=StateStatistics(moments, saved["min"], saved["max"]),
            slices=[saved["slices"]],
            faults=[faults] if faults.indices.size else [],
            impacts=[impacts] if impacts.indices.size else [],
            peaks=[peaks] if peaks.indices.size else [],
        )
