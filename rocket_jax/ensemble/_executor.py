"""Where blocks run: executors take work cut in numbered blocks and yield the blocks'
results in block order, wherever and in whatever order the blocks ran.

An `AbstractBlockJob` is the work (the ensemble's compiled block runner and what its
blocks need; `AbstractReplicatedJob`, a job copied whole to every device, is the form
of the derivative, design and tuning jobs); an `AbstractExecutor` runs it.
`LocalDevices` runs blocks on this process's XLA devices, one host thread per device;
`DaskExecutor` (`ensemble._dask_client`) sends groups of blocks to the workers of a
Dask cluster, each of which runs them with a `LocalRun` of its own devices. Every block
runs the same compiled program on the same inputs, so results never depend on the
executor (`docs/distributed.md`).
"""

from __future__ import annotations

import abc
import collections
import os
from collections.abc import Iterable, Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from typing import Any

import equinox as eqx
import jax

from ..core._errors import ParameterError


class AbstractBlockJob(eqx.Module):
    """Work cut in blocks numbered 0, 1, ...: prepared once where it runs, then run block
    by block (any block, in any order, on any prepared replica)."""

    @abc.abstractmethod
    def prepare(self, devices: list) -> Any:
        """What running blocks on `devices` needs (e.g. a replica of the job per device,
        the block program traced once)."""

    @abc.abstractmethod
    def realization_steps_per_block(self) -> int:
        """The work of one block, in realization-steps (to size tasks)."""

    @abc.abstractmethod
    def run_block(self, prepared: Any, block_id: int) -> Any:
        """The results of block `block_id` as a tree of NumPy arrays (`prepared` from
        `prepare`; safe to call from one thread per device at once)."""


class AbstractReplicatedJob(AbstractBlockJob):
    """A job whose every block runs whole on one device: `prepare` puts a replica of the
    job on each device and block b runs on replica b mod (number of devices), so that a
    block's numbers never depend on how many devices there are."""

    @abc.abstractmethod
    def block_outputs(self, block_id: int) -> Any:
        """The outputs of block `block_id` (JAX arrays), computed by this replica."""

    def prepare(self, devices: list) -> list:
        """A replica of the job on each device."""
        return [jax.device_put(self, device) for device in devices]

    def run_block(self, prepared: list, block_id: int) -> Any:
        """The outputs of block `block_id` as NumPy, from its replica."""
        return jax.device_get(prepared[block_id % len(prepared)].block_outputs(block_id))


class AbstractExecutor(eqx.Module):
    """Runs an `AbstractBlockJob`'s blocks somewhere; never changes a result."""

    @abc.abstractmethod
    def results(
        self, job: AbstractBlockJob, block_ids: Iterable[int], max_in_flight: int | None = None
    ) -> Iterator[Any]:
        """Yield the results of `job`'s blocks `block_ids`, in that order. A generator:
        close it (or run it out) to release what it holds. `max_in_flight`: the most
        blocks this process may hold running or unread at once (the ensemble's memory
        budget: its chunk size); None for no bound."""

    @abc.abstractmethod
    def describe(self) -> str:
        """One line naming where the blocks run (for the command line's stderr)."""


def in_order(futures: Iterable[Future], window: int) -> Iterator[Any]:
    """The results of `futures` in their order, keeping at most `window` of them
    submitted and unread at a time (`futures` is consumed lazily: each item taken from it
    submits one)."""
    pending: collections.deque = collections.deque()
    try:
        for future in futures:
            pending.append(future)
            if len(pending) >= window:
                yield pending.popleft().result()
        while pending:
            yield pending.popleft().result()
    finally:
        for future in pending:
            future.cancel()


class LocalRun:
    """A job prepared on some local devices, with one host thread per device (on CPU,
    launching blocks from a single thread runs the devices one after the other)."""

    def __init__(self, job: AbstractBlockJob, devices: list, max_in_flight: int | None = None):
        if not devices:
            raise ParameterError("no devices to run blocks on: give at least one")
        self.job = job
        self.devices = list(devices)
        self.window = 2 * len(self.devices)
        if max_in_flight is not None:
            self.window = max(1, min(self.window, max_in_flight))
        self.prepared = job.prepare(self.devices)
        self._pool = ThreadPoolExecutor(max_workers=min(len(self.devices), self.window))

    def results(self, block_ids: Iterable[int]) -> Iterator[Any]:
        """The results of blocks `block_ids`, in order: two blocks per device in flight,
        or fewer under `max_in_flight`."""
        futures = (self._pool.submit(self.job.run_block, self.prepared, b) for b in block_ids)
        return in_order(futures, window=self.window)

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)


class LocalDevices(AbstractExecutor):
    """Blocks on this process's devices (default all of `jax.local_devices()`; on CPU,
    `use_all_cores()` makes one device per core), round-robin by block number."""

    devices: tuple | None = eqx.field(
        default=None, converter=lambda d: None if d is None else tuple(d)
    )

    def chosen_devices(self) -> list:
        """The devices blocks run on."""
        return list(jax.local_devices() if self.devices is None else self.devices)

    def results(
        self, job: AbstractBlockJob, block_ids: Iterable[int], max_in_flight: int | None = None
    ) -> Iterator[Any]:
        run = LocalRun(job, self.chosen_devices(), max_in_flight)
        try:
            yield from run.results(block_ids)
        finally:
            run.close()

    def describe(self) -> str:
        devices = self.chosen_devices()
        return f"{len(devices)} local {devices[0].platform} device(s)"


def use_all_cores(devices: int | None = None) -> bool:
    """Ask XLA for one CPU device per core (or for `devices` of them), so that
    `run_ensemble` runs a block on each.

    Effective only before JAX's first computation (the command line calls it first
    thing); a device count set in `XLA_FLAGS` wins. Returns whether the request was made.
    """
    if "xla_force_host_platform_device_count" in os.environ.get("XLA_FLAGS", ""):
        return False
    try:
        jax.config.update("jax_num_cpu_devices", devices or os.cpu_count() or 1)
    except (AttributeError, RuntimeError):  # older JAX, or backend already running
        return False
    return True
