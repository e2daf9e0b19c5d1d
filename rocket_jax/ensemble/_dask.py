"""Ensembles on a Dask cluster: `DaskExecutor` (optional extra `distributed`).

The client (this process) keeps everything that decides a number: the plan, the block
order of the merge, the checkpoint. Workers only run blocks:

- The job (the ensemble's runner: parameters, side-load models, seed, grid) travels as
  plain data (`ensemble._wire`) and each worker process rebuilds it once, keyed by its
  digest, and traces the block program once per configuration. Results come back as
  NumPy.
- A task is a group of consecutive blocks; each worker thread owns one XLA device of its
  process (the worker asks for as many CPU devices as it has threads, before JAX starts)
  and runs its tasks' blocks there, one after the other.
- The client keeps a bounded number of tasks in flight (two per worker thread) and
  yields block results in block order as tasks finish in any order. A task whose worker
  dies is rerun by the scheduler elsewhere (tasks are pure); nothing is lost.
- Before any task runs, every worker reports its rocket_jax, jax and jaxlib versions;
  a worker that lacks rocket_jax or runs other versions is refused, naming both (every
  task checks again, for workers that join later).

`distributed` is imported only here, and only when a cluster is used.
"""

from __future__ import annotations

import collections
import contextlib
import functools
import importlib.metadata
import logging
import math
import os
import tempfile
import threading
import uuid
from collections.abc import Iterable, Iterator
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
from ._engine import use_all_cores
from ._executor import AbstractBlockJob, AbstractExecutor
from ._wire import digest, from_plain, to_plain

VERSIONED = ("rocket_jax", "jax", "jaxlib")
"""Packages whose versions a worker must share with the client (each can change a number)."""
TASK_REALIZATION_STEPS = 2_500_000
"""Realization-steps a task aims at (about one second on one CPU core), so that a task's
overhead (milliseconds) stays far below its work; at 25 s and dt = 1 ms one block is
already that much."""
INSTALL_HINT = "pip install 'rocket_jax[distributed]'"


class ClusterError(ParameterError):
    """The Dask cluster cannot run the ensemble: unreachable, no workers, or workers
    with other package versions (the command line exits with status 2)."""


def _missing_distributed() -> ClusterError:
    return ClusterError(f"Dask is not installed: the cluster executor needs it ({INSTALL_HINT})")


def import_distributed():
    """The `distributed` package, or `ClusterError` with the install command."""
    try:
        import distributed
    except ImportError:
        raise _missing_distributed() from None
    return distributed


@functools.cache
def client_versions() -> dict[str, str | None]:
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


def version_problem(worker: str, found: dict, expected: dict) -> str | None:
    """Why `worker` (its `found` versions) cannot run tasks of a client with `expected`
    versions; None when it can."""
    if isinstance(found, BaseException):
        return f"worker {worker} did not report its versions ({type(found).__name__}: {found})"
    if found.get("rocket_jax") is None:
        return (
            f"worker {worker} lacks rocket_jax (this client runs rocket_jax "
            f"{expected['rocket_jax']}); install the same version on every worker ({INSTALL_HINT})"
        )
    differing = [name for name in VERSIONED if found.get(name) != expected.get(name)]
    if not differing:
        return None
    shown = ", ".join(f"{name} {found.get(name)}" for name in differing)
    wanted = ", ".join(f"{name} {expected.get(name)}" for name in differing)
    return (
        f"worker {worker} runs {shown}, this client {wanted}: every worker needs the "
        "client's versions (they decide the numbers)"
    )


# --------------------------------------------------------------------- worker side
_lock = threading.Lock()
_devices_set = False
_thread_devices: dict[int, int] = {}
_jobs: collections.OrderedDict = collections.OrderedDict()  # digest -> rebuilt job
_prepared: dict[tuple[str, int], Any] = {}  # (digest, device index) -> prepared job
_preparations = collections.Counter()  # digest -> devices the job was prepared on
_worker_info: dict = {}
KEPT_JOBS = 4
"""Rebuilt jobs a worker keeps (the paper's dt study alternates between a few)."""


def _worker_cache_dir() -> Path | None:
    """`$ROCKET_JAX_CACHE_DIR` if set, else a node-local temporary folder: home folders
    of clusters are often on NFS, where JAX's cache locking is not safe."""
    if os.environ.get(CACHE_ENV) is not None:
        return chosen_cache_dir(os.environ[CACHE_ENV])
    return Path(tempfile.gettempdir()) / f"rocket_jax-{os.getuid()}" / "jax"


PIN_ENV = "ROCKET_JAX_PIN_CORES"
"""Set to 1 in the workers of `local_cluster`: worker k (Dask names them 0, 1, ...) keeps
to its own `threads` cores of the machine."""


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
    global _devices_set
    with _lock:
        if not _devices_set:
            _devices_set = True
            _worker_info["cores"] = _pin_cores(name, threads)
            if not os.environ.get("JAX_NUM_CPU_DEVICES"):  # XLA_FLAGS: use_all_cores
                use_all_cores(max(1, threads))
            record_compile_times()
            cache = use_compile_cache(_worker_cache_dir())  # a note in the worker's log if off
            _worker_info["cache"] = None if cache is None else str(cache)
    devices = jax.local_devices()
    return {
        "devices": len(devices),
        "platform": devices[0].platform,
        "threads": threads,
        "pid": os.getpid(),
        "cache": _worker_info.get("cache"),
        "cores": _worker_info.get("cores"),
    }


def _setup_on_worker(dask_worker=None) -> dict:
    """`setup_worker` with the worker's thread count (`client.run` passes `dask_worker`)."""
    return setup_worker(dask_worker.state.nthreads, dask_worker.name)


def _thread_device() -> int:
    """The device index of the calling worker thread (each thread gets its own, in the
    order threads first ask; more threads than devices share them round-robin)."""
    with _lock:
        ident = threading.get_ident()
        if ident not in _thread_devices:
            _thread_devices[ident] = len(_thread_devices) % len(jax.local_devices())
        return _thread_devices[ident]


def _prepared_job(token: str, plain, device: int):
    """The job of digest `token`, rebuilt once per process, and prepared once per device."""
    with _lock:
        job = _jobs.get(token)
        if job is None:
            job = from_plain(plain)
            _jobs[token] = job
            while len(_jobs) > KEPT_JOBS:
                old, _ = _jobs.popitem(last=False)
                for key in [key for key in _prepared if key[0] == old]:
                    del _prepared[key]
        _jobs.move_to_end(token)
        prepared = _prepared.get((token, device))
        if prepared is None:
            prepared = job.prepare([jax.local_devices()[device]])
            _prepared[(token, device)] = prepared
            _preparations[token] += 1
    return job, prepared


def run_task(expected: dict, token: str, plain, block_ids: tuple[int, ...]) -> list:
    """A Dask task: blocks `block_ids` of the job `plain` (digest `token`) on this worker
    thread's device, after checking this worker's versions against the client's."""
    from distributed import get_worker

    worker = get_worker()
    problem = version_problem(worker.address, client_versions(), expected)
    if problem is not None:
        raise RuntimeError(problem)
    setup_worker(worker.state.nthreads, worker.name)
    job, prepared = _prepared_job(token, plain, _thread_device())
    return [job.run_block(prepared, block_id) for block_id in block_ids]


def worker_activity() -> dict:
    """What this worker process did (for tests and benchmarks): `prepared`, per job
    digest, how many of its devices prepared it; and the `compile_times()` of the
    process (traces, compiles, cache hits and misses, seconds)."""
    return {"prepared": dict(_preparations), **compile_times()}


# --------------------------------------------------------------------- client side
class DaskExecutor(AbstractExecutor):
    """Blocks on the workers of a Dask cluster (`docs/distributed.md`).

    **Fields:**

    - `client`: a `distributed.Client` to use (its lifetime is the caller's), or
    - `address`: a scheduler address (`tcp://10.0.0.5:8786`) or the path of a scheduler
      file; connected for each run and closed after it.
    - `blocks_per_task`: blocks per task (default: enough for `TASK_REALIZATION_STEPS`
      realization-steps, at most an even share of the blocks among the worker threads).
    - `connect_timeout` [s]: how long to try to reach the scheduler (default 10).
    - `worker_timeout` [s]: how long to wait for a first worker (default 60).

    Results are bit-identical to the local run for any number of workers, threads and
    task size, on workers with the same CPU kind and versions.
    """

    client: Any = None
    address: str | None = None
    blocks_per_task: int | None = None
    connect_timeout: float = eqx.field(default=10.0, converter=float)
    worker_timeout: float = eqx.field(default=60.0, converter=float)

    def __check_init__(self):
        if (self.client is None) == (self.address is None):
            raise ParameterError("DaskExecutor needs a client or an address (one of them)")
        if self.blocks_per_task is not None and not (
            isinstance(self.blocks_per_task, int) and self.blocks_per_task >= 1
        ):
            raise ParameterError(
                f"blocks_per_task = {self.blocks_per_task!r} is not allowed: it must be an "
                "integer >= 1"
            )
        for name in ("connect_timeout", "worker_timeout"):
            if not (getattr(self, name) > 0 and math.isfinite(getattr(self, name))):
                raise ParameterError(
                    f"{name} = {getattr(self, name)} is not allowed: it must be > 0"
                )

    def describe(self) -> str:
        with self.connected() as client:
            info = client.scheduler_info()
            workers = info.get("workers", {})
            threads = sum(w.get("nthreads", 0) for w in workers.values())
            return (
                f"Dask cluster {info.get('address')}: {len(workers)} worker(s), {threads} thread(s)"
            )

    @contextlib.contextmanager
    def connected(self):
        """The client: the one given, or a new one to `address`, closed afterwards."""
        if self.client is not None:
            yield self.client
            return
        client = connect(self.address, self.connect_timeout)
        try:
            yield client
        finally:
            client.close()

    def results(
        self, job: AbstractBlockJob, block_ids: Iterable[int], max_in_flight: int | None = None
    ) -> Iterator[Any]:
        """The blocks' results in order (`max_in_flight` bounds this process's memory;
        the blocks run in the workers' memory, so it is not needed here)."""
        block_ids = list(block_ids)
        with self.connected() as client:
            threads = check_workers(client, self.worker_timeout)
            size = self.blocks_per_task or default_blocks_per_task(job, len(block_ids), threads)
            yield from _cluster_results(client, job, block_ids, size, self.worker_timeout)


def connect(address: str, timeout: float):
    """A `distributed.Client` of the scheduler at `address` (or of the scheduler file of
    that path); `ClusterError` if it cannot be reached within `timeout` seconds."""
    distributed = import_distributed()
    if "://" not in address and Path(address).is_file():
        target = {"scheduler_file": address}
    elif "://" not in address and (Path(address).suffix == ".json" or os.sep in address):
        raise ClusterError(f"scheduler file {address} does not exist")
    else:
        target = {"address": address}
    try:
        return distributed.Client(**target, timeout=timeout, set_as_default=False)
    except (OSError, TimeoutError, ValueError) as error:
        reason = " ".join(str(error).split()) or type(error).__name__
        raise ClusterError(
            f"cannot reach the Dask scheduler at {address} within {timeout:g} s ({reason})"
        ) from None


def check_workers(client, worker_timeout: float) -> int:
    """Wait for a first worker, refuse workers whose versions differ from the client's,
    set the workers up (`setup_worker`); returns the total number of worker threads."""
    try:
        client.wait_for_workers(1, timeout=worker_timeout)
    except TimeoutError:
        raise ClusterError(
            f"no Dask worker joined the scheduler {client.scheduler.address} within "
            f"{worker_timeout:g} s"
        ) from None
    expected = client_versions()
    found = client.run(version_probe(), on_error="return")
    problems = [version_problem(w, v, expected) for w, v in sorted(found.items())]
    problems = [p for p in problems if p is not None]
    if problems:
        more = f" (and {len(problems) - 1} other worker(s))" if len(problems) > 1 else ""
        raise ClusterError(problems[0] + more)
    try:
        client.run(_setup_on_worker)
    except Exception as error:  # a worker that cannot set itself up
        raise ClusterError(_task_failure(error, "setting up a worker")) from None
    return sum(client.nthreads().values())


def default_blocks_per_task(job, n_blocks: int, threads: int) -> int:
    """Blocks per task: enough for `TASK_REALIZATION_STEPS`, at most an even share of
    `n_blocks` among `threads` worker threads (so that all of them get work)."""
    steps = job.realization_steps_per_block()
    wanted = max(1, math.ceil(TASK_REALIZATION_STEPS / max(steps, 1)))
    return max(1, min(wanted, n_blocks // max(threads, 1)))


def _cluster_results(client, job, block_ids: list[int], size: int, worker_timeout: float):
    """Submit the tasks (groups of `size` blocks) with at most two per worker thread in
    flight, and yield the blocks' results in order. Task keys name the job, this run
    and the group, so that no other run's tasks are ever taken for these."""
    plain = to_plain(job)
    token = digest(plain)
    run = uuid.uuid4().hex[:12]
    expected = client_versions()
    groups = [tuple(block_ids[i : i + size]) for i in range(0, len(block_ids), size)]
    pending: collections.deque = collections.deque()
    next_group = 0
    try:
        while next_group < len(groups) or pending:
            window = 2 * max(1, sum(client.nthreads().values()))
            while next_group < len(groups) and len(pending) < window:
                group = groups[next_group]
                key = f"rocket_jax-{token[:12]}-{run}-blocks-{group[0]}-{group[-1]}"
                pending.append(
                    (group, client.submit(run_task, expected, token, plain, group, key=key))
                )
                next_group += 1
            group, future = pending.popleft()
            results = _result_of(client, future, worker_timeout)
            if len(results) != len(group):
                raise ClusterError(
                    f"task {future.key} returned {len(results)} of {len(group)} blocks"
                )
            yield from results
    finally:
        if pending:
            client.cancel([future for _, future in pending])


def _result_of(client, future, worker_timeout: float):
    """The future's result; `ClusterError` if its task failed, or if the cluster had no
    worker for `worker_timeout` seconds while waiting (nothing would ever run it; the
    client looks every third of that, at most every 10 s)."""
    poll = max(0.5, min(10.0, worker_timeout / 3))
    without_workers = 0.0
    try:
        while True:
            try:
                return future.result(timeout=poll)
            except TimeoutError:
                without_workers = 0.0 if client.nthreads() else without_workers + poll
                if without_workers >= worker_timeout:
                    raise ClusterError(
                        f"the Dask cluster has had no worker for {worker_timeout:g} s; "
                        "its tasks cannot run"
                    ) from None
    except ClusterError:
        raise
    except Exception as error:  # a task that failed on its worker, or a lost scheduler
        raise ClusterError(_task_failure(error, "running a task")) from None
    finally:
        future.release()


def _task_failure(error: Exception, doing: str) -> str:
    from distributed import KilledWorker

    text = " ".join(str(error).split())
    if isinstance(error, KilledWorker):
        return f"a task's workers died repeatedly ({text}); see the workers' logs"
    return f"the Dask cluster failed {doing}: {type(error).__name__}: {text}"


@contextlib.contextmanager
def dask_executor(
    scheduler: str | None = None,
    local_workers: int | None = None,
    *,
    cache_dir: str | os.PathLike | None = None,
    connect_timeout: float = 10.0,
) -> Iterator[DaskExecutor]:
    """A `DaskExecutor` for the duration of a `with`: connected to `scheduler` (address or
    scheduler file), or on a `LocalCluster` of `local_workers` worker processes on this
    machine (spawned, bound to 127.0.0.1, cores shared evenly as threads, compilation
    cache `cache_dir`, or off when None), closed afterwards."""
    if (scheduler is None) == (local_workers is None):
        raise ParameterError("dask_executor needs a scheduler or a number of local workers")
    if scheduler is not None:
        client = connect(scheduler, connect_timeout)
        try:
            yield DaskExecutor(client=client)
        finally:
            client.close()
        return
    with local_cluster(local_workers, cache_dir) as client:
        yield DaskExecutor(client=client)


def _usable_cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


@contextlib.contextmanager
def local_cluster(
    workers: int,
    cache_dir=None,
    threads_per_worker: int | None = None,
    worker_env: dict[str, str] | None = None,
):
    """A client of a new `LocalCluster` of `workers` spawned worker processes on 127.0.0.1
    (threads per worker default: the cores shared evenly; each worker keeps to its own
    cores where they divide evenly, `_pin_cores`; `worker_env`: more environment
    variables for the workers), closed afterwards. Dask's spilling to disk is off."""
    if not (isinstance(workers, int) and not isinstance(workers, bool) and workers >= 1):
        raise ParameterError(
            f"local workers = {workers!r} is not allowed: it must be an integer >= 1"
        )
    distributed = import_distributed()
    import dask

    threads = threads_per_worker or max(1, _usable_cores() // workers)
    env = {CACHE_ENV: str(cache_dir) if cache_dir is not None else "off", PIN_ENV: "1"}
    config = {
        "distributed.worker.multiprocessing-method": "spawn",
        "distributed.worker.memory.spill": False,  # results are never pickled to disk
    }
    try:
        with dask.config.set(config):
            cluster = distributed.LocalCluster(
                n_workers=workers,
                threads_per_worker=threads,
                processes=True,
                host="127.0.0.1",
                dashboard_address="127.0.0.1:0",  # its HTTP server: loopback, any free port
                silence_logs=logging.ERROR,
                env={**env, **(worker_env or {})},
            )
    except (OSError, RuntimeError, TimeoutError) as error:
        raise ClusterError(f"cannot start a LocalCluster of {workers} worker(s): {error}") from None
    try:
        client = distributed.Client(cluster, set_as_default=False)
        try:
            yield client
        finally:
            client.close()
    finally:
        cluster.close()
