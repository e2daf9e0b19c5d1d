"""The worker side of `DaskExecutor`: what runs in the processes of a Dask worker.

The client (`ensemble._dask_client`) sends this module's functions as tasks, by
reference: a worker imports this module (and with it rocket_jax and JAX) when it
unpickles its first task, and `distributed` only inside a task.

- `setup_worker`: once per worker process, before its first computation: its cores
  (`PIN_ENV`), one XLA CPU device per worker thread, the compilation cache.
- `run_task`: a task, a group of consecutive blocks run on the calling thread's device.
  The job travels as plain data (`ensemble._wire`); the process rebuilds it once, keyed
  by its digest, and prepares it once per device (`_JobCache`).
- The versions: `version_probe` runs on every worker before any task (it needs no
  rocket_jax there), and every task checks them again (`version_problem`), for workers
  that join later.

All state of a worker process is the one `_WorkerProcess` of this module.
"""

from __future__ import annotations

import collections
import functools
import importlib.metadata
import os
import tempfile
import threading
from pathlib import Path
from typing import Any

import equinox as eqx
import jax

from .._version import __version__
from ..core._compile_cache import (
    CACHE_ENV,
    chosen_cache_dir,
    compile_times,
    record_compile_times,
    use_compile_cache,
)
from ..core._errors import ParameterError
from ._executor import AbstractBlockJob, use_all_cores
from ._wire import from_plain

VERSIONED = ("rocket_jax", "jax", "jaxlib")
"""Packages whose versions a worker must share with the client (each can change a number)."""
INSTALL_HINT = "pip install 'rocket_jax[distributed]'"
KEPT_JOBS = 4
"""Rebuilt jobs a worker keeps (the paper's dt study alternates between a few)."""
PIN_ENV = "ROCKET_JAX_PIN_CORES"
"""Set to 1 in the workers of `local_cluster`: worker k (Dask names them 0, 1, ...) keeps
to its own `threads` cores of the machine."""


# --------------------------------------------------------------------- versions
@functools.cache
def local_versions() -> dict[str, str | None]:
    """The `VERSIONED` packages' versions in this process (looked up once: every task
    compares them)."""
    return {"rocket_jax": __version__, "jax": jax.__version__, "jaxlib": _version_of("jaxlib")}


def _version_of(name: str) -> str | None:
    try:
        return importlib.metadata.version(name)
    except importlib.metadata.PackageNotFoundError:
        return None


def version_probe():
    """A function reporting a worker's `VERSIONED` versions (None where missing). It is
    defined inside this one so that cloudpickle sends it by value: it runs on a worker
    that lacks rocket_jax, or has another version of it."""

    def probe() -> dict:
        from importlib import import_module
        from importlib.metadata import PackageNotFoundError, version

        found = {}
        for name in ("jax", "jaxlib"):
            try:
                found[name] = version(name)
            except PackageNotFoundError:
                found[name] = None
        try:  # the package as this worker imports it (its __version__ is its metadata's)
            found["rocket_jax"] = import_module("rocket_jax").__version__
        except ImportError:
            found["rocket_jax"] = None
        return found

    return probe


class WorkerVersions(eqx.Module):
    """What a worker reported about its `VERSIONED` packages: their versions, or the
    error that kept it from reporting them (one of the two).

    **Fields:**

    - `versions`: package name -> version (None for a package the worker lacks).
    - `error`: the exception the worker's probe ended with.
    """

    versions: dict[str, str | None] | None = None
    error: BaseException | None = None

    def __check_init__(self):
        if (self.versions is None) == (self.error is None):
            raise ParameterError("WorkerVersions holds versions or an error (one of them)")

    @classmethod
    def from_reply(cls, reply: dict | BaseException) -> WorkerVersions:
        """One worker's reply to `client.run(version_probe(), on_error="return")`: the
        probe's versions, or the exception in their place."""
        if isinstance(reply, BaseException):
            return cls(error=reply)
        return cls(versions=dict(reply))


def version_problem(worker: str, found: WorkerVersions, expected: dict) -> str | None:
    """Why `worker` (with what it reported, `found`) cannot run tasks of a client with
    the `expected` versions; None when it can."""
    if found.error is not None:
        error = found.error
        return f"worker {worker} did not report its versions ({type(error).__name__}: {error})"
    versions = found.versions
    if versions.get("rocket_jax") is None:
        return (
            f"worker {worker} lacks rocket_jax (this client runs rocket_jax "
            f"{expected['rocket_jax']}); install the same version on every worker ({INSTALL_HINT})"
        )
    differing = [name for name in VERSIONED if versions.get(name) != expected.get(name)]
    if not differing:
        return None
    shown = ", ".join(f"{name} {versions.get(name)}" for name in differing)
    wanted = ", ".join(f"{name} {expected.get(name)}" for name in differing)
    return (
        f"worker {worker} runs {shown}, this client {wanted}: every worker needs the "
        "client's versions (they decide the numbers)"
    )


# --------------------------------------------------------------------- process state
class _JobCache:
    """The jobs a process rebuilt from plain data (the last `kept` of them, by digest),
    each prepared once per device it runs on."""

    def __init__(self, kept: int):
        self._kept = kept
        self._jobs: collections.OrderedDict[str, AbstractBlockJob] = collections.OrderedDict()
        self._prepared: dict[tuple[str, int], Any] = {}  # (digest, device index) -> prepared
        self.preparations = collections.Counter()  # digest -> devices the job was prepared on

    def get(self, token: str, plain, device: int) -> tuple[AbstractBlockJob, Any]:
        """The job of digest `token` (rebuilt from `plain` if new) and its preparation
        for device `device` of this process (the caller holds the process's lock)."""
        job = self._rebuilt(token, plain)
        key = (token, device)
        if key not in self._prepared:
            self._prepared[key] = job.prepare([jax.local_devices()[device]])
            self.preparations[token] += 1
        return job, self._prepared[key]

    def _rebuilt(self, token: str, plain) -> AbstractBlockJob:
        job = self._jobs.get(token)
        if job is None:
            job = self._jobs[token] = from_plain(plain)
            while len(self._jobs) > self._kept:
                old, _ = self._jobs.popitem(last=False)
                for key in [key for key in self._prepared if key[0] == old]:
                    del self._prepared[key]
        self._jobs.move_to_end(token)
        return job


class _WorkerProcess:
    """What a worker process holds across tasks, under one lock: whether it is set up
    (and its cores and cache folder), the device of each of its threads, its jobs."""

    def __init__(self):
        self.lock = threading.Lock()
        self.set_up = False
        self.cores: list[int] | None = None
        self.cache: str | None = None
        self.thread_devices: dict[int, int] = {}
        self.jobs = _JobCache(KEPT_JOBS)


_PROCESS = _WorkerProcess()


def _worker_cache_dir() -> Path | None:
    """`$ROCKET_JAX_CACHE_DIR` if set, else a node-local temporary folder: home folders
    of clusters are often on NFS, where JAX's cache locking is not safe."""
    if os.environ.get(CACHE_ENV) is not None:
        return chosen_cache_dir(os.environ[CACHE_ENV])
    return Path(tempfile.gettempdir()) / f"rocket_jax-{os.getuid()}" / "jax"


def _pin_cores(name, threads: int) -> list[int] | None:
    """Under `PIN_ENV`, restrict every thread of this process to the cores of worker
    `name`; the cores, or None where not pinned. (Measured on 2 cores: two unpinned
    single-device processes ran at 1.13e6 realization-steps/s each, pinned at 1.9e6:
    XLA sizes its thread pool from the cores a process may use.)"""
    if os.environ.get(PIN_ENV) != "1" or not isinstance(name, int):
        return None
    try:
        cores = sorted(os.sched_getaffinity(0))[name * threads : (name + 1) * threads]
        if len(cores) != threads:
            return None
        for task in os.listdir("/proc/self/task"):  # every thread, not only this one
            os.sched_setaffinity(int(task), cores)
    except (AttributeError, OSError):  # not Linux
        return None
    return cores


def setup_worker(threads: int, name=None) -> dict:
    """Once per worker process, before its first computation: its cores (`_pin_cores`),
    one XLA CPU device per worker thread (unless `XLA_FLAGS` or `JAX_NUM_CPU_DEVICES`
    set the count) and the compilation cache (`_worker_cache_dir`). Returns what the
    worker has."""
    with _PROCESS.lock:
        if not _PROCESS.set_up:
            _PROCESS.set_up = True
            _PROCESS.cores = _pin_cores(name, threads)
            if not os.environ.get("JAX_NUM_CPU_DEVICES"):  # XLA_FLAGS: use_all_cores
                use_all_cores(max(1, threads))
            record_compile_times()
            cache = use_compile_cache(_worker_cache_dir())  # a note in the worker's log if off
            _PROCESS.cache = None if cache is None else str(cache)
    devices = jax.local_devices()
    return {
        "devices": len(devices),
        "platform": devices[0].platform,
        "threads": threads,
        "pid": os.getpid(),
        "cache": _PROCESS.cache,
        "cores": _PROCESS.cores,
    }


def setup_on_worker(dask_worker=None) -> dict:
    """`setup_worker` with the worker's thread count (`client.run` passes `dask_worker`)."""
    return setup_worker(dask_worker.state.nthreads, dask_worker.name)


def _thread_device() -> int:
    """The device index of the calling worker thread (each thread gets its own, in the
    order threads first ask; more threads than devices share them round-robin)."""
    with _PROCESS.lock:
        ident = threading.get_ident()
        devices = _PROCESS.thread_devices
        if ident not in devices:
            devices[ident] = len(devices) % len(jax.local_devices())
        return devices[ident]


def run_task(expected: dict, token: str, plain, block_ids: tuple[int, ...]) -> list:
    """A Dask task: blocks `block_ids` of the job `plain` (digest `token`) on this worker
    thread's device, after checking this worker's versions against the client's
    (`expected`)."""
    from distributed import get_worker

    worker = get_worker()
    problem = version_problem(worker.address, WorkerVersions(local_versions()), expected)
    if problem is not None:
        raise RuntimeError(problem)
    setup_worker(worker.state.nthreads, worker.name)
    device = _thread_device()
    with _PROCESS.lock:
        job, prepared = _PROCESS.jobs.get(token, plain, device)
    return [job.run_block(prepared, block_id) for block_id in block_ids]


def worker_activity() -> dict:
    """What this worker process did (for tests and benchmarks): `prepared`, per job
    digest, how many of its devices prepared it; and the `compile_times()` of the
    process (traces, compiles, cache hits and misses, seconds)."""
    return {"prepared": dict(_PROCESS.jobs.preparations), **compile_times()}
