"""ensemble._dask_client and _dask_worker: ensembles on a Dask cluster, bit-identical to
the local run.

Every scheduler and worker binds 127.0.0.1, and every process a test starts is stopped
by its own id (or process group) when the test ends, passed or failed. Clusters use the
session's compilation cache folder (conftest), so workers load what the test process
compiled where their device configuration matches: every program a cluster runs is
compiled here first (the local reference runs first), once. Compiling costs far more
than flying these ensembles, so the runs share programs: the reference ensemble's
(`local`: `GRID`, `OUTPUT`, Direct x PerStep) serves the two-worker runs, the killed
worker, the hand-started cluster left without workers and the two-thread worker; the
dispersed ensemble's (`DT_STUDY`: the paper's dt study's grid) serves the dt study's
PerStep ensemble. One cluster of two single-threaded workers (`two_workers`) serves every
test that needs nothing else of its workers; the test that kills one of them comes last.
"""

import contextlib
import dataclasses
import json
import os
import pickle
import signal
import socket
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import jax
import numpy as np
import pytest

import rocket_jax as rj
from rocket_jax.cli import main
from rocket_jax.core._compile_cache import CACHE_ENV
from rocket_jax.core._progress import AbstractProgressMeter
from rocket_jax.ensemble import _dask_worker
from rocket_jax.ensemble._dask_client import ClusterError, DaskExecutor, local_cluster
from rocket_jax.ensemble._dask_worker import (
    WorkerVersions,
    local_versions,
    version_problem,
    worker_activity,
)

distributed = pytest.importorskip("distributed")
psutil = pytest.importorskip("psutil")  # a dependency of distributed

GRID = rj.TimeGrid(1e-3, 2.0, 10)
OUTPUT = rj.EnsembleOutput(slice_times=(1.0, 2.0), keep=(0, 150, 420))
N, SEED = 450, 3
CLI_RUN = ["--n", str(N), "--seed", str(SEED), "--t-final", "2", "--slice-times", "1", "2"]
CLI_RUN += ["--keep", "1", "--no-progress"]
"""The reference ensemble's grid, slices and models, one realization kept: its program.
(The Line and OU models' plain-data round trip is tests/test_wire.py's; OU on a cluster,
the dt study's here.)"""
DASK = Path(sys.executable).with_name("dask")
STARTUP = 60.0  # [s] most a scheduler or worker may take to come up
LOCAL = "127.0.0.1:0"  # any free port on the loopback interface


def assert_identical(a: rj.EnsembleResult, b: rj.EnsembleResult) -> None:
    """Statistics (and their standard errors), slices, faults, impacts and kept
    trajectories equal bit for bit."""
    assert a.n == b.n
    groups = ("moments", "slices", "faults", "impacts")
    for group in groups:
        for x, y in zip(
            jax.tree_util.tree_leaves(dataclasses.astuple(getattr(a, group))),
            jax.tree_util.tree_leaves(dataclasses.astuple(getattr(b, group))),
            strict=True,
        ):
            assert np.array_equal(x, y), group
    leaves = [jax.tree_util.tree_leaves(r.kept) for r in (a, b)]
    for x, y in zip(*leaves, strict=True):
        assert np.array_equal(x, y)


@contextlib.contextmanager
def cluster(workers: int, threads: int, worker_env: dict | None = None):
    """A client of a LocalCluster; afterwards every worker process it ever had (also
    those started again after a kill) that is still a child of this process is killed.

    The workers are as `local_cluster` makes them, each pinned to its own core, unlike
    this process (one XLA device on every core): a block's numbers do not depend on the
    cores or threads of the process that runs it (`core._summation`). They inherit this
    process's `XLA_FLAGS` (part of the compilation cache's key) unless `worker_env`
    says otherwise, and so load the programs this process compiled."""
    pids = set()
    cache = os.environ[CACHE_ENV]
    with local_cluster(
        workers, cache_dir=cache, threads_per_worker=threads, worker_env=worker_env
    ) as client:
        try:
            pids |= set(client.run(os.getpid).values())
            yield client
        finally:
            with contextlib.suppress(Exception):
                pids |= set(client.run(os.getpid).values())
    for child in psutil.Process().children(recursive=True):
        if child.pid in pids:
            with contextlib.suppress(psutil.NoSuchProcess):
                child.kill()


@contextlib.contextmanager
def started(command: list, log: Path, env: dict | None = None):
    """A process of its own group (`command`, output to `log`), killed with its children
    by process group when the `with` ends."""
    with open(log, "w") as out:
        process = subprocess.Popen(
            command,
            stdout=out,
            stderr=subprocess.STDOUT,
            start_new_session=True,
            env={**os.environ, **(env or {})},
        )
    try:
        yield process
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(process.pid, signal.SIGKILL)
        process.wait(timeout=30)


def wait_for(condition, what: str, timeout: float = STARTUP) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            raise TimeoutError(f"{what} within {timeout:g} s")
        time.sleep(0.2)


@contextlib.contextmanager
def scheduler(tmp_path: Path):
    """`dask scheduler` on 127.0.0.1 (a free port), started by hand; yields its file."""
    scheduler_file = tmp_path / "scheduler.json"
    command = [str(DASK), "scheduler", "--host", "127.0.0.1", "--port", "0"]
    command += [
        "--no-dashboard",
        "--dashboard-address",
        LOCAL,
        "--scheduler-file",
        str(scheduler_file),
    ]
    with started(command, tmp_path / "scheduler.log"):
        wait_for(scheduler_file.exists, "the scheduler wrote no scheduler file")
        yield scheduler_file


def worker_command(scheduler_file: Path) -> list:
    return [
        str(DASK),
        "worker",
        "--scheduler-file",
        str(scheduler_file),
        "--host",
        "127.0.0.1",
        "--no-dashboard",
        "--dashboard-address",  # its HTTP server, which runs without a dashboard too
        LOCAL,
    ]


@pytest.fixture(scope="module")
def local(paper):
    """The reference: the same ensemble on this process's devices."""
    return rj.run_ensemble(paper, N, SEED, grid=GRID, output=OUTPUT)


@pytest.fixture(scope="module")
def two_workers():
    with cluster(workers=2, threads=1) as client:
        yield client


@pytest.mark.slow
def test_two_workers_any_task_size_and_chunking_give_the_local_numbers(paper, local, two_workers):
    """2 single-threaded workers: default task size, then 3 blocks per task with chunks
    of 2 blocks; then another n and seed. The first run compiles the block program once
    in each worker; the later runs trace and compile nothing more there."""
    first = rj.run_ensemble(
        paper,
        N,
        SEED,
        grid=GRID,
        output=OUTPUT,
        execution=rj.Execution(executor=DaskExecutor(client=two_workers)),
    )
    assert_identical(first, local)
    after_first = two_workers.run(worker_activity)
    executor = DaskExecutor(client=two_workers, blocks_per_task=3)
    second = rj.run_ensemble(
        paper, N, SEED, grid=GRID, output=OUTPUT, execution=rj.Execution(200, executor=executor)
    )
    assert_identical(second, local)
    other = rj.run_ensemble(
        paper, 550, 9, grid=GRID, output=OUTPUT, execution=rj.Execution(executor=executor)
    )
    assert_identical(other, rj.run_ensemble(paper, 550, 9, grid=GRID, output=OUTPUT))
    usable = sorted(os.sched_getaffinity(0))
    if len(usable) >= 2:  # each single-threaded worker keeps to a core of its own
        cores = two_workers.run(lambda: sorted(os.sched_getaffinity(0)))
        assert sorted(cores.values()) == [[usable[0]], [usable[1]]]
    for address, activity in two_workers.run(worker_activity).items():
        assert after_first[address]["traces"] >= 1
        assert activity["traces"] == after_first[address]["traces"], address
        assert activity["compiles"] == after_first[address]["compiles"], address


DISPERSION = rj.Dispersion(("vehicle.mass", "chamber.pressure"), (rj.Normal(12.0), rj.Normal(7e4)))
DT_STUDY = dict(n=200, seed=SEED, dt=4e-3)
"""The dispersed ensemble's configuration: that of the paper's dt study (`_dt_study`, one
step dt = 4 ms to `DT_STUDY_TIME`, its one slice at the end, nothing kept) with
`DISPERSION`, so that the dispersion test and the dt study's PerStep ensemble are one
program (compiled once, here)."""


def dt_study_ensemble(paper, execution=None) -> rj.EnsembleResult:
    """The dt study's PerStep ensemble with `DISPERSION`, as `_dt_study` runs it."""
    from rocket_jax.analysis import _paper

    n, seed, dt = DT_STUDY["n"], DT_STUDY["seed"], DT_STUDY["dt"]
    t_final = _paper.DT_STUDY_TIME
    return rj.run_ensemble(
        paper,
        n,
        seed,
        grid=rj.TimeGrid(dt, t_final, round(t_final / dt)),
        side_load=rj.SideLoadSpec(rj.Direct(), rj.PerStep()),
        output=rj.EnsembleOutput(slice_times=(t_final,), keep=()),
        dispersion=DISPERSION,
        execution=execution,
    )


@pytest.mark.slow
def test_a_dispersion_ensemble_on_the_cluster_gives_the_local_numbers(paper, two_workers):
    """Dispersed mass and chamber pressure with side loads on (200 realizations, 2
    blocks): the draws travel with the job, and the workers rebuild the closure per
    realization, to the local numbers. (The dt study's PerStep program, `DT_STUDY`.)"""
    local = dt_study_ensemble(paper)
    remote = dt_study_ensemble(paper, rj.Execution(executor=DaskExecutor(client=two_workers)))
    assert_identical(remote, local)
    assert np.array_equal(remote.draws, local.draws) and remote.dispersed == local.dispersed
    assert local.draws.shape == (200, 2) and np.all(np.isfinite(local.std))


@pytest.mark.slow
def test_one_worker_with_two_threads_gives_the_local_numbers(paper, local, tmp_path):
    """1 worker process, 2 threads (each with its own XLA device), 2 blocks per task, a
    checkpointed run in chunks of one block. The client wrote the checkpoint as a local
    run does: cut back to its first 2 chunks, it resumes on the local devices to the
    same numbers."""
    folder = tmp_path / "checkpoint"
    with cluster(workers=1, threads=2, worker_env={"XLA_FLAGS": ""}) as client:
        executor = DaskExecutor(client=client, blocks_per_task=2)
        execution = rj.Execution(100, checkpoint=folder, executor=executor)
        result = rj.run_ensemble(paper, N, SEED, grid=GRID, output=OUTPUT, execution=execution)
        assert_identical(result, local)
        [activity] = client.run(worker_activity).values()
        assert sorted(activity["prepared"].values()) == [2]  # once per device (thread)
        [devices] = client.run(lambda: len(jax.local_devices())).values()
        assert devices == 2  # one per thread: no XLA_FLAGS set the count
    manifest = json.loads((folder / "manifest.json").read_text())
    assert sorted(manifest["chunks"]) == ["0", "1", "2", "3", "4"]
    manifest["chunks"] = {k: v for k, v in manifest["chunks"].items() if int(k) < 2}
    (folder / "manifest.json").write_text(json.dumps(manifest))
    resumed = rj.run_ensemble(
        paper, N, SEED, grid=GRID, output=OUTPUT, execution=rj.Execution(100, checkpoint=folder)
    )
    assert_identical(resumed, local)


@pytest.mark.slow
def test_float32_runs_on_the_cluster_too(paper, two_workers):
    output = rj.EnsembleOutput(slice_times=(1.0,), keep=(5,))
    runs = [
        rj.run_ensemble(
            paper, 200, 1, grid=GRID, output=output, execution=execution, precision="float32"
        )
        for execution in (None, rj.Execution(executor=DaskExecutor(client=two_workers)))
    ]
    assert_identical(*runs)


@pytest.mark.slow
def test_paper_dt_study_on_the_cluster_equals_the_local_one(paper, two_workers):
    """The paper's dt study (ensembles of both time models, with `DISPERSION`, as
    `compute_paper` runs it when given one) through the executor: the same rows. Its
    PerStep ensemble is the dispersion test's program; the OU one compiles here."""
    from rocket_jax.analysis import _paper

    n, seed, dt = DT_STUDY["n"], DT_STUDY["seed"], DT_STUDY["dt"]

    def study(execution):
        meter = rj.NoProgressMeter()
        return _paper._dt_study(
            paper, rj.Direct(), n, seed, (dt,), meter, execution, dispersion=DISPERSION
        )

    cluster_execution = rj.Execution(executor=DaskExecutor(client=two_workers))
    local = study(rj.Execution())  # first: it compiles into the cache the workers load
    assert study(cluster_execution) == local


def test_paper_compute_hands_its_executor_to_every_ensemble(paper, monkeypatch):
    """`compute(executor=...)`: the main ensemble and the dt study get it (and the
    dispersion, given or not). Nothing flies: the deterministic flight, the ensemble and
    the dt study are stubs."""
    from rocket_jax.analysis import _paper

    seen = []

    def dt_study(*args, dispersion):
        seen.append(args[-1].executor)
        assert dispersion is None
        raise StopIteration  # enough: nothing else of the reproduction is needed

    monkeypatch.setattr(
        _paper, "run_ensemble", lambda *a, execution, **k: seen.append(execution.executor)
    )
    monkeypatch.setattr(_paper, "_dt_study", dt_study)
    monkeypatch.setattr(_paper, "simulate", lambda params, grid: None)
    executor = DaskExecutor(address="tcp://127.0.0.1:1")
    with pytest.raises(StopIteration):
        _paper.compute_paper(paper, n=200, dt=4e-3, executor=executor)
    assert seen == [executor, executor]


class _KillAWorker(AbstractProgressMeter):
    """A progress meter that SIGKILLs the process of a worker holding tasks, at the
    ensemble's first progress update (its first chunk merged: the run is under way)."""

    client: object
    killed: list

    def open(self, iterable=None, *, total=None, label="", unit="it"):
        return _KillingBar(self)

    def labelled(self, description):
        return self


class _KillingBar:
    def __init__(self, meter):
        self.meter = meter

    def update(self, count):
        if self.meter.killed:
            return
        busy = [w for w, keys in self.meter.client.processing().items() if keys]
        pids = self.meter.client.run(os.getpid, workers=busy[:1])
        for pid in pids.values():
            os.kill(pid, signal.SIGKILL)
            self.meter.killed.append(pid)

    def close(self):
        pass


@pytest.mark.slow
def test_hand_started_scheduler_and_workers_write_the_local_files(tmp_path):
    """`dask scheduler`, `dask worker` (2 processes, 1 thread each), then
    `rocket-jax ensemble --scheduler FILE` in a process of its own: the files are those
    of the local run (summary.json apart from the wall time and the rate). The local run
    comes first, so that the workers load its program rather than both compile it."""
    cluster_out, local_out = tmp_path / "cluster", tmp_path / "local"
    assert main(["ensemble", *CLI_RUN, "--out", str(local_out)]) == 0
    with scheduler(tmp_path) as scheduler_file:
        command = worker_command(scheduler_file) + ["--nworkers", "2", "--nthreads", "1"]
        with started(command, tmp_path / "workers.log"):
            cli = [str(Path(sys.executable).with_name("rocket-jax")), "ensemble", *CLI_RUN]
            cli += ["--scheduler", str(scheduler_file), "--out", str(cluster_out)]
            done = subprocess.run(cli, capture_output=True, text=True, timeout=300)
            assert done.returncode == 0, done.stderr
            assert "Dask cluster tcp://127.0.0.1:" in done.stderr
    for name in ("statistics.npz", "slices.npz", "kept.npz"):
        with np.load(cluster_out / name) as a, np.load(local_out / name) as b:
            assert a.files == b.files
            for key in a.files:
                assert np.array_equal(a[key], b[key]), (name, key)
    summaries = [json.loads((out / "summary.json").read_text()) for out in (cluster_out, local_out)]
    for summary in summaries:
        del summary["wall_time_s"], summary["realization_steps_per_s"]
    assert summaries[0] == summaries[1]


FAKE_WORKER = textwrap.dedent(
    """
    import sys, types
    version = sys.argv.pop(1)
    if version == "missing":
        sys.modules["rocket_jax"] = None  # import rocket_jax fails, as where it is not installed
    else:
        fake = types.ModuleType("rocket_jax")
        fake.__version__ = version
        sys.modules["rocket_jax"] = fake
    from distributed.cli.dask_worker import main
    sys.argv[0] = "dask-worker"
    main()
    """
)


@pytest.mark.slow
def test_workers_without_rocket_jax_or_with_another_version_are_refused(tmp_path):
    """A scheduler with no worker: refused after the worker timeout. Then two real Dask
    workers (in-process, no nanny) that import no rocket_jax / a rocket_jax 9.9.9: the
    run is refused before any task, naming both versions."""
    with scheduler(tmp_path) as scheduler_file:
        lonely = DaskExecutor(address=str(scheduler_file), worker_timeout=1.0)
        with pytest.raises(ClusterError, match="no Dask worker joined the scheduler"):
            list(lonely.results(None, [0]))
        script = tmp_path / "fake_worker.py"
        script.write_text(FAKE_WORKER)
        options = worker_command(scheduler_file)[2:] + ["--nthreads", "1", "--no-nanny"]
        with (
            started([sys.executable, str(script), "missing", *options], tmp_path / "w1.log"),
            started([sys.executable, str(script), "9.9.9", *options], tmp_path / "w2.log"),
        ):
            with DaskExecutor(address=str(scheduler_file)).connected() as client:
                wait_for(lambda: len(client.nthreads()) == 2, "two workers did not join")
            with pytest.raises(ClusterError) as refusal:
                list(DaskExecutor(address=str(scheduler_file)).results(None, [0]))
    message = str(refusal.value)
    mine = rj.__version__
    assert (
        "lacks rocket_jax (this client runs rocket_jax " + mine in message
        or f"runs rocket_jax 9.9.9, this client rocket_jax {mine}" in message
    )
    assert message.endswith("(and 1 other worker(s))")


class _KillProcessGroup(AbstractProgressMeter):
    """Kills the process group `pgid` at the ensemble's first progress update."""

    pgid: int

    def open(self, iterable=None, *, total=None, label="", unit="it"):
        return self

    def labelled(self, description):
        return self

    def update(self, count):
        with contextlib.suppress(ProcessLookupError):
            os.killpg(self.pgid, signal.SIGKILL)

    def close(self):
        pass


@pytest.mark.slow
def test_a_cluster_left_without_workers_stops_the_run_instead_of_hanging(paper, local, tmp_path):
    """The only worker (no nanny to restart it) is killed after the first chunk: the
    run stops with one line once the cluster has had no worker for `worker_timeout`.
    (The reference ensemble's program, which the worker loads: 2000 realizations, 20
    chunks, most never run.)"""
    with scheduler(tmp_path) as scheduler_file:
        command = worker_command(scheduler_file) + ["--nthreads", "1", "--no-nanny"]
        with started(command, tmp_path / "worker.log") as worker:
            # joined first: the 3 s are the wait for a worker too (a slow start, under
            # load, is then "no Dask worker joined", not the case tested)
            with DaskExecutor(address=str(scheduler_file)).connected() as client:
                wait_for(lambda: len(client.nthreads()) == 1, "the worker did not join")
            executor = DaskExecutor(
                address=str(scheduler_file), blocks_per_task=1, worker_timeout=3.0
            )
            start = time.monotonic()
            with pytest.raises(ClusterError, match="has had no worker for 3 s"):
                rj.run_ensemble(
                    paper,
                    2000,
                    0,
                    grid=GRID,
                    output=OUTPUT,
                    execution=rj.Execution(100, executor=executor),
                    progress=_KillProcessGroup(worker.pid),
                )
            assert time.monotonic() - start < 120


def test_version_problems_name_both_versions():
    expected = local_versions()
    assert version_problem("tcp://w", WorkerVersions(dict(expected)), expected) is None
    other = WorkerVersions.from_reply({**expected, "jaxlib": "0.0.1"})
    assert version_problem("tcp://w", other, expected) == (
        f"worker tcp://w runs jaxlib 0.0.1, this client jaxlib {expected['jaxlib']}: every "
        "worker needs the client's versions (they decide the numbers)"
    )
    missing = WorkerVersions({**expected, "rocket_jax": None})
    missing = version_problem("tcp://w", missing, expected)
    assert missing.startswith("worker tcp://w lacks rocket_jax (this client runs rocket_jax")
    assert "pip install 'rocket_jax[distributed]'" in missing


def test_a_worker_that_could_not_report_is_named_with_its_error():
    """`client.run(..., on_error="return")` hands back the exception in place of the
    versions: it becomes the report's error, never a set of versions."""
    found = WorkerVersions.from_reply(OSError("connection reset"))
    assert found.versions is None and isinstance(found.error, OSError)
    assert version_problem("tcp://w", found, local_versions()) == (
        "worker tcp://w did not report its versions (OSError: connection reset)"
    )
    with pytest.raises(rj.ParameterError, match="versions or an error"):
        WorkerVersions()
    with pytest.raises(rj.ParameterError, match="versions or an error"):
        WorkerVersions(dict(local_versions()), OSError())


def test_tasks_travel_by_reference():
    """What the client sends to run on a worker is a module-level function, pickled by
    its name (a worker imports rocket_jax to run it), not by value."""
    for function in (
        _dask_worker.run_task,
        _dask_worker.setup_on_worker,
        _dask_worker.worker_activity,
    ):
        assert pickle.loads(pickle.dumps(function)) is function


@pytest.mark.slow
def test_unreachable_scheduler_is_one_line_and_status_2_within_bounded_time(capsys):
    with socket.socket() as probe:  # a port nobody listens on
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    start = time.monotonic()
    status = main(["ensemble", "--n", "200", "--scheduler", f"tcp://127.0.0.1:{port}"])
    elapsed = time.monotonic() - start
    err = capsys.readouterr().err.strip().splitlines()
    assert status == 2 and elapsed < 30
    assert err == [
        f"rocket-jax: error: cannot reach the Dask scheduler at tcp://127.0.0.1:{port} "
        f"within 10 s (Timed out trying to connect to tcp://127.0.0.1:{port} after 10 s)"
    ]


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--scheduler", "missing/scheduler.json"], "scheduler file missing/scheduler.json does"),
        (["--local-workers", "0"], "--local-workers 0 is not allowed: it must be an integer >= 1"),
    ],
)
@pytest.mark.parametrize("command", ["ensemble", "paper"])
def test_bad_cluster_options_are_one_line_and_status_2(command, argv, message, capsys, tmp_path):
    status = main([command, *argv, "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err.strip().splitlines()
    assert status == 2 and len(err) == 1 and message in err[0]


def test_cluster_options_exclude_each_other(capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["ensemble", "--scheduler", "x.json", "--local-workers", "2"])
    assert exit_.value.code == 2
    assert "not allowed with argument" in capsys.readouterr().err


@pytest.mark.slow
def test_the_package_does_not_import_dask():
    """The default install has no Dask: importing the package and its command line must
    not need it."""
    code = "import sys, rocket_jax, rocket_jax.cli\n"
    code += "assert not {'dask', 'distributed'} & set(sys.modules), 'imported'"
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)


def test_without_dask_the_executor_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "distributed", None)
    with pytest.raises(ClusterError, match=r"pip install 'rocket_jax\[distributed\]'"):
        list(DaskExecutor(address="tcp://127.0.0.1:1").results(None, [0]))


def test_executor_options_are_checked():
    with pytest.raises(rj.ParameterError, match="needs a client or an address"):
        DaskExecutor()
    with pytest.raises(rj.ParameterError, match="blocks_per_task = 0 is not allowed"):
        DaskExecutor(address="tcp://x:1", blocks_per_task=0)
    with pytest.raises(rj.ParameterError, match="local workers = 0 is not allowed"):
        with local_cluster(0):
            pass
    with pytest.raises(rj.ParameterError, match="devices and executor are both given"):
        rj.Execution(devices=jax.local_devices(), executor=rj.LocalDevices())
    with pytest.raises(rj.ParameterError, match="it must be an AbstractExecutor"):
        rj.Execution(executor="tcp://127.0.0.1:8786")
    with pytest.raises(rj.ParameterError, match="no devices to run blocks on"):
        list(rj.LocalDevices(devices=()).results(None, [0]))


def _design_values(paper, study, executor):
    return rj.evaluate_objectives(paper, study, executor)


def _design_gradient(paper, study, executor):
    run = rj.estimate_with_grad(paper, "rms_lateral", study, executor)
    return run.value, jax.tree_util.tree_leaves(run.derivative)


def _design_forward(paper, study, executor):
    direction = rj.parameter_direction(paper, "nozzle.exit_radius")
    return rj.estimates_along(paper, direction, study, executor)


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["values", "gradient", "forward"])
def test_design_studies_on_the_cluster_equal_the_local_ones(paper, two_workers, kind):
    """Block sums of values, reverse-mode gradients and forward-mode derivatives come
    back from the workers and are added in block order: bit-identical (3 blocks of 2,
    the last padded). Blocks of 2 to T = 2 s: the programs of tests/test_design.py's
    command-line and standard-error tests, compiled once for the session (the workers
    load them from the cache). One program kind per case: each compiles its own (the
    gradient's alone takes about 40 s here on a cold cache)."""
    study = rj.make_study(5, 5, grid=rj.TimeGrid(1e-3, 2.0, 1), block=2)
    run = {"values": _design_values, "gradient": _design_gradient, "forward": _design_forward}
    local = run[kind](paper, study, None)  # first: the workers load its programs
    remote = run[kind](paper, study, DaskExecutor(client=two_workers))
    if kind == "gradient":
        assert remote[0] == local[0]
        for a, b in zip(remote[1], local[1], strict=True):
            assert np.array_equal(a, b)
    else:
        assert remote == local


def test_design_commands_take_the_cluster_options(capsys):
    status = main(
        ["design", "gradient", "--param", "nozzle.exit_radius", "--objective", "rms_lateral"]
        + ["--local-workers", "0"]
    )
    assert status == 2
    assert "--local-workers 0 is not allowed" in capsys.readouterr().err


@pytest.mark.slow
def test_a_worker_killed_mid_run_loses_no_result(paper, local, two_workers):
    """SIGKILL one of the two workers after the first chunk (of 5, one block per task):
    its tasks are rerun on the other (or on its restarted self) and the statistics are
    those of the local run. The module's cluster, whose nanny restarts the worker: the
    last test to use it."""
    meter = _KillAWorker(two_workers, [])
    executor = DaskExecutor(client=two_workers, blocks_per_task=1)
    result = rj.run_ensemble(
        paper,
        N,
        SEED,
        grid=GRID,
        output=OUTPUT,
        execution=rj.Execution(100, executor=executor),
        progress=meter,
    )
    assert len(meter.killed) == 1
    assert meter.killed[0] not in two_workers.run(os.getpid).values()
    assert_identical(result, local)
