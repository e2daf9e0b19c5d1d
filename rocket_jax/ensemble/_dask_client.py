"""Ensembles on a Dask cluster: `DaskExecutor` (optional extra `distributed`), the
client side.

The client (this process) keeps everything that decides a number: the plan, the block
order of the merge, the checkpoint. Workers only run blocks (`ensemble._dask_worker`):

- The job (the ensemble's runner: parameters, side-load models, seed, grid) travels as
  plain data (`ensemble._wire`) with every task; results come back as NumPy.
- A task is a group of consecutive blocks. The client keeps a bounded number of tasks
  in flight (two per worker thread) and yields block results in block order as tasks
  finish in any order. A task whose worker dies is rerun by the scheduler elsewhere
  (tasks are pure); nothing is lost.
- Before any task runs, every worker reports its rocket_jax, jax and jaxlib versions;
  a worker that lacks rocket_jax or runs other versions is refused, naming both.

`distributed` is imported only here and in the worker's tasks, and only when a cluster
is used.
"""

from __future__ import annotations

import collections
import contextlib
import logging
import math
import os
import uuid
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

import equinox as eqx

from ..core._compile_cache import CACHE_ENV
from ..core._errors import ParameterError
from ._dask_worker import (
    INSTALL_HINT,
    PIN_ENV,
    WorkerVersions,
    local_versions,
    run_task,
    setup_on_worker,
    version_probe,
    version_problem,
)
from ._executor import AbstractBlockJob, AbstractExecutor
from ._wire import digest, to_plain

TASK_REALIZATION_STEPS = 2_500_000
"""Realization-steps a task aims at (about one second on one CPU core), so that a task's
overhead (milliseconds) stays far below its work; at 25 s and dt = 1 ms one block is
already that much."""
CONNECT_TIMEOUT = 10.0
"""[s] How long to try to reach a scheduler, by default."""


class ClusterError(ParameterError):
    """The Dask cluster cannot run the ensemble: unreachable, no workers, or workers
    with other package versions (the command line exits with status 2)."""


def import_distributed():
    """The `distributed` package, or `ClusterError` with the install command."""
    try:
        import distributed
    except ImportError:
        raise ClusterError(
            f"Dask is not installed: the cluster executor needs it ({INSTALL_HINT})"
        ) from None
    return distributed


class DaskExecutor(AbstractExecutor):
    """Blocks on the workers of a Dask cluster (`docs/distributed.md`).

    The one way to run blocks on a cluster: give the executor a client or an address.
    For a cluster on this machine, `local_cluster` gives the client.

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
    connect_timeout: float = eqx.field(default=CONNECT_TIMEOUT, converter=float)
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


def connect(address: str, timeout: float = CONNECT_TIMEOUT):
    """A `distributed.Client` of the scheduler at `address` (or of the scheduler file of
    that path), for the caller to close (a `with` does); `ClusterError` if it cannot be
    reached within `timeout` seconds."""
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
    set the workers up (`setup_on_worker`); returns the total number of worker threads."""
    try:
        client.wait_for_workers(1, timeout=worker_timeout)
    except TimeoutError:
        raise ClusterError(
            f"no Dask worker joined the scheduler {client.scheduler.address} within "
            f"{worker_timeout:g} s"
        ) from None
    expected = local_versions()
    replies = client.run(version_probe(), on_error="return")
    problems = [
        version_problem(worker, WorkerVersions.from_reply(reply), expected)
        for worker, reply in sorted(replies.items())
    ]
    problems = [p for p in problems if p is not None]
    if problems:
        more = f" (and {len(problems) - 1} other worker(s))" if len(problems) > 1 else ""
        raise ClusterError(problems[0] + more)
    try:
        client.run(setup_on_worker)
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
    expected = local_versions()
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


def _usable_cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


@contextlib.contextmanager
def local_cluster(
    workers: int,
    *,
    cache_dir: str | os.PathLike | None = None,
    threads_per_worker: int | None = None,
    worker_env: dict[str, str] | None = None,
):
    """A `distributed.Client` of a new `LocalCluster` on this machine, for a `DaskExecutor`
    for the duration of a `with`; the cluster is closed afterwards.

    **Arguments:**

    - `workers`: worker processes (spawned, bound to 127.0.0.1).
    - `cache_dir`: the workers' compilation cache folder (off when None).
    - `threads_per_worker`: default the cores shared evenly; each worker keeps to its own
      cores where they divide evenly (`PIN_ENV`).
    - `worker_env`: more environment variables for the workers.

    Dask's spilling to disk is off in these workers.
    """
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
