"""Resumable ensembles: per-chunk partial statistics on disk, written atomically.

Layout of a checkpoint folder:

- `manifest.json`: the run's *fingerprint* (everything that determines its numbers:
  parameters, seed, side-load models, time grid, slices, chunk size, package version)
  and, per finished chunk, the file name and its SHA-256. It is rewritten (write, then
  rename) after each chunk's file, so a chunk counts as finished only once both are on
  disk.
- `chunk_NNNNNN.npz` (`allow_pickle=False`): the *running* statistics after that chunk
  (count, mean, M2, M3, M4, min, max over every realization so far, merged in block order), the
  chunk's time-slice samples and its fault flags.

Resuming loads the longest run of intact chunks from the first one (a file whose
checksum does not match is recomputed, and so is everything after it) and continues the
same sequential merge from the last running statistics; hence the final statistics are
bit-identical to an uninterrupted run. A folder written for another fingerprint is
refused with a message naming what differs.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import jax
import numpy as np

from ..core._atomic import atomic_write
from ..model._params import ParameterError

MANIFEST = "manifest.json"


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
            "structure": str(structure),
            "leaves": [np.asarray(leaf).tolist() for leaf in leaves],
        }

    return {name: describe(value) for name, value in fields.items()}


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


class Checkpoint:
    """A checkpoint folder for one run (see the module docstring)."""

    def __init__(self, folder, run_fingerprint: dict):
        self.folder = Path(folder)
        self.fingerprint = json.loads(json.dumps(run_fingerprint))  # as stored
        self.chunks: dict[int, str] = {}
        manifest = self.folder / MANIFEST
        if manifest.exists():
            try:
                stored = json.loads(manifest.read_text())
            except (OSError, json.JSONDecodeError) as error:
                raise ParameterError(
                    f"checkpoint folder {self.folder}: unreadable {MANIFEST} ({error}); "
                    "remove the folder to start afresh"
                ) from None
            self._check_same_run(stored.get("fingerprint", {}))
            self.chunks = {int(k): v for k, v in stored.get("chunks", {}).items()}
        else:
            self.folder.mkdir(parents=True, exist_ok=True)
            self._write_manifest()

    def _check_same_run(self, stored: dict) -> None:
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
                "folder or remove it"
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

    def load(self, chunk: int) -> dict[str, np.ndarray]:
        with np.load(self._path(chunk), allow_pickle=False) as data:
            return {name: data[name] for name in data.files}

    def save(self, chunk: int, arrays: dict[str, np.ndarray]) -> None:
        def write(tmp: Path):
            with open(tmp, "wb") as handle:
                np.savez(handle, **arrays)

        path = atomic_write(self._path(chunk), write)
        self.chunks[chunk] = _sha256(path)
        self._write_manifest()


def _short(value) -> str:
    text = json.dumps(value)
    return text if len(text) <= 60 else text[:57] + "..."
