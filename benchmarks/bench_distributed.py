"""Ensembles on a Dask cluster against the local engine, on this machine (float64).

Usage:
    python benchmarks/bench_distributed.py [--n 10000] [--t-final 25] [--dt 0.001]
        [--one-worker-n 2000] [--overhead-tasks 200] [--no-cli]
        [--json benchmarks/results/bench_distributed.json]

What is measured (paper preset, default side load, the command line's default outputs:
the five time slices up to --t-final and realization 0 kept):

- **What users run** (`cli`): the process wall time of `rocket-jax ensemble --n N`
  and of `rocket-jax ensemble --n N --local-workers 2`, compile, start-up of the
  LocalCluster and writing the files included (persistent compilation cache in a
  fresh folder, warmed by the runs before: the second use of a command).
- **Engine throughput** (`api`): `run_ensemble` on the local devices (one XLA device
  per core, one thread each), then on LocalClusters of 1 and 2 single-threaded worker
  processes (`DaskExecutor`). Each runs a warm-up ensemble of 200 first (its time,
  `first_s`, is mostly the block program's compilation, in the workers for a cluster),
  then the timed one: realization-steps per second = N x steps / wall. The 1-worker
  cluster flies `--one-worker-n` realizations (its throughput does not depend on N).
  Also per cluster: its start-up time, the peak resident memory of each worker process
  and the CPU seconds per block of the client's process (which, in a LocalCluster, also
  runs the scheduler and the nannies).
- **Client cost** (`client`): the client's own CPU seconds per block, against a
  `dask scheduler` and a `dask worker` in processes of their own.
- **Per-task overhead** (`overhead`): tasks of one block of 10 steps on the 1-worker
  cluster (`--overhead-tasks` of them) against the same blocks on one local device:
  (cluster wall - local wall) / tasks.
- **Projection** (`projection`): the wall time of 1e8 realizations of the same flight on
  P machines like this one, from the measured 2-worker throughput, the per-task
  overhead and the client's cost per block (which bounds the rate at which one client
  can merge blocks, whatever P).

Prints a table and one JSON object (also written to `--json`).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from bench_ensemble import _cpu_name  # this folder is on sys.path when run as a script

HERE = Path(__file__).resolve().parent
PROJECTED_N = 10**8
MACHINES = (1, 10, 100, 1000)


def _peak_rss_mib() -> float:
    # defined here, in __main__, so that cloudpickle sends it to the workers by value
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _ensemble(rj, n, grid, execution=None):
    output = rj.EnsembleOutput(
        slice_times=tuple(s for s in rj.DEFAULT_SLICE_TIMES if s <= grid.t_final), keep=(0,)
    )
    return rj.run_ensemble(rj.presets.paper(), n, 0, grid=grid, output=output, execution=execution)


def _timed(function):
    start, cpu = time.perf_counter(), time.process_time()
    function()
    return time.perf_counter() - start, time.process_time() - cpu


def _rate(n, grid, wall):
    return n * round(grid.t_final / grid.dt) / wall


def measure_local(rj, n, grid) -> dict:
    first, _ = _timed(lambda: _ensemble(rj, 200, grid))
    wall, _ = _timed(lambda: _ensemble(rj, n, grid))
    return {"n": n, "first_s": first, "wall_s": wall, "rate": _rate(n, grid, wall)}


def measure_cluster(rj, workers, n, grid, cache) -> dict:
    start = time.perf_counter()
    with rj.local_cluster(workers, cache_dir=cache, threads_per_worker=1) as client:
        startup = time.perf_counter() - start
        execution = rj.Execution(executor=rj.DaskExecutor(client=client))
        first, _ = _timed(lambda: _ensemble(rj, 200, grid, execution))
        wall, client_cpu = _timed(lambda: _ensemble(rj, n, grid, execution))
        rss = sorted(client.run(_peak_rss_mib).values())
    blocks = -(-n // 100)
    return {
        "workers": workers,
        "n": n,
        "startup_s": startup,
        "first_s": first,
        "wall_s": wall,
        "rate": _rate(n, grid, wall),
        "worker_peak_rss_mib": rss,
        "client_cpu_s_per_block": client_cpu / blocks,
    }


def measure_overhead(rj, tasks, cache) -> dict:
    grid = rj.TimeGrid(1e-3, 0.01, 1)
    n = 100 * tasks
    import jax

    one_device = rj.Execution(devices=jax.local_devices()[:1])
    _ensemble(rj, n, grid, one_device)
    local, _ = _timed(lambda: _ensemble(rj, n, grid, one_device))
    with rj.local_cluster(1, cache_dir=cache, threads_per_worker=1) as client:
        execution = rj.Execution(executor=rj.DaskExecutor(client=client, blocks_per_task=1))
        _ensemble(rj, n, grid, execution)
        cluster, _ = _timed(lambda: _ensemble(rj, n, grid, execution))
    return {
        "tasks": tasks,
        "steps_per_block": 10,
        "local_s": local,
        "cluster_s": cluster,
        "per_task_s": (cluster - local) / tasks,
    }


def measure_client_cost(rj, n, grid, cache) -> dict:
    """The client's own CPU seconds per block, with the scheduler and one worker in
    processes of their own (`dask scheduler`, `dask worker`, on 127.0.0.1): in a
    LocalCluster the scheduler and the nannies share the client's process."""
    dask = str(Path(sys.executable).with_name("dask"))
    env = {**os.environ, "ROCKET_JAX_CACHE_DIR": str(cache)}
    with tempfile.TemporaryDirectory() as folder:
        scheduler_file = Path(folder) / "scheduler.json"
        processes = [
            subprocess.Popen(
                [dask, "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard"]
                + ["--dashboard-address", "127.0.0.1:0", "--scheduler-file", str(scheduler_file)],
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
                start_new_session=True,
            )
        ]
        try:
            deadline = time.monotonic() + 60
            while not scheduler_file.exists():
                if time.monotonic() > deadline:
                    raise TimeoutError("dask scheduler wrote no scheduler file within 60 s")
                time.sleep(0.2)
            processes.append(
                subprocess.Popen(
                    [dask, "worker", "--scheduler-file", str(scheduler_file), "--host"]
                    + ["127.0.0.1", "--nthreads", "1", "--no-dashboard"]
                    + ["--dashboard-address", "127.0.0.1:0"],
                    stdout=subprocess.DEVNULL,
                    stderr=subprocess.DEVNULL,
                    start_new_session=True,
                    env=env,
                )
            )
            execution = rj.Execution(executor=rj.DaskExecutor(address=str(scheduler_file)))
            _ensemble(rj, 200, grid, execution)
            wall, client_cpu = _timed(lambda: _ensemble(rj, n, grid, execution))
        finally:
            for process in processes:
                try:
                    os.killpg(process.pid, 9)
                except ProcessLookupError:
                    pass
                process.wait(timeout=30)
    blocks = -(-n // 100)
    return {"n": n, "wall_s": wall, "client_cpu_s_per_block": client_cpu / blocks}


def measure_cli(n, t_final, cache, local_workers=None) -> dict:
    command = [str(Path(sys.executable).with_name("rocket-jax")), "ensemble", "--n", str(n)]
    command += ["--t-final", str(t_final), "--no-progress", "--compile-cache", str(cache)]
    if local_workers:
        command += ["--local-workers", str(local_workers)]
    with tempfile.TemporaryDirectory() as out:
        start = time.perf_counter()
        subprocess.run([*command, "--out", out], check=True, capture_output=True, timeout=1800)
        wall = time.perf_counter() - start
    return {"command": " ".join(command[1:]), "wall_s": wall}


def projection(
    cluster: dict, overhead: dict, client: dict, grid, threads_per_machine: int
) -> list[dict]:
    """Wall time of `PROJECTED_N` realizations on P machines of this kind: the work at
    the measured per-machine rate, plus each thread's share of the task overheads,
    but no less than the client's time on the blocks (one client receives and merges
    every block; its CPU per block measured with the scheduler apart)."""
    steps = round(grid.t_final / grid.dt)
    blocks = PROJECTED_N // 100
    rows = []
    for machines in MACHINES:
        work = PROJECTED_N * steps / (machines * cluster["rate"])
        tasks = blocks * overhead["per_task_s"] / (machines * threads_per_machine)
        client_s = blocks * client["client_cpu_s_per_block"]
        rows.append(
            {
                "machines": machines,
                "workers_s": work + tasks,
                "client_bound_s": client_s,
                "wall_s": max(work + tasks, client_s),
            }
        )
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--n", type=int, default=10_000)
    parser.add_argument("--t-final", type=float, default=25.0)
    parser.add_argument("--dt", type=float, default=1e-3)
    parser.add_argument("--one-worker-n", type=int, default=2000)
    parser.add_argument("--overhead-tasks", type=int, default=200)
    parser.add_argument("--no-cli", action="store_true", help="skip the command-line runs")
    parser.add_argument("--json", default=str(HERE / "results" / "bench_distributed.json"))
    args = parser.parse_args()

    import rocket_jax as rj

    rj.use_all_cores()
    cache = Path(tempfile.mkdtemp(prefix="bench_distributed_cache_"))  # removed at the end
    rj.use_compile_cache(cache)
    grid = rj.TimeGrid(args.dt, args.t_final, 10)
    cores = os.cpu_count()
    report = {
        "machine": f"{_cpu_name()}, {cores} cores, {platform.machine()}",
        "python": platform.python_version(),
        "grid": {"dt_s": args.dt, "t_final_s": args.t_final, "save_every": 10},
        "api": {"local": measure_local(rj, args.n, grid)},
    }
    print(f"local: {report['api']['local']}", file=sys.stderr)
    for workers, n in ((2, args.n), (1, args.one_worker_n)):
        report["api"][f"dask_{workers}_workers"] = measure_cluster(rj, workers, n, grid, cache)
        print(f"{workers} worker(s): {report['api'][f'dask_{workers}_workers']}", file=sys.stderr)
    report["overhead"] = measure_overhead(rj, args.overhead_tasks, cache)
    report["client"] = measure_client_cost(rj, args.one_worker_n, grid, cache)
    print(f"client: {report['client']}", file=sys.stderr)
    two = report["api"]["dask_2_workers"]
    report["ratio_2_workers_to_local"] = two["rate"] / report["api"]["local"]["rate"]
    report["projection"] = projection(two, report["overhead"], report["client"], grid, cores)
    if not args.no_cli:
        report["cli"] = {
            "local": measure_cli(args.n, args.t_final, cache),
            "local_workers_2": measure_cli(args.n, args.t_final, cache, local_workers=2),
        }
    shutil.rmtree(cache, ignore_errors=True)
    _print(report)
    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
    Path(args.json).write_text(json.dumps(report, indent=2) + "\n")
    print(json.dumps(report))


def _print(report: dict) -> None:
    api = report["api"]
    print(f"machine: {report['machine']}; grid {report['grid']}")
    print(f"{'run':<16}{'N':>8}{'first [s]':>11}{'wall [s]':>10}{'r-steps/s':>12}")
    for name, row in api.items():
        print(
            f"{name:<16}{row['n']:>8}{row['first_s']:>11.1f}{row['wall_s']:>10.1f}{row['rate']:>12.3g}"
        )
    print(f"2 workers / local: {report['ratio_2_workers_to_local']:.3f} (target >= 0.90)")
    print(f"per-task overhead: {report['overhead']['per_task_s'] * 1e3:.2f} ms")
    for row in report["projection"]:
        print(
            f"1e8 realizations on {row['machines']:>5} machine(s): {row['wall_s'] / 3600:10.2f} h"
        )
    for name, row in report.get("cli", {}).items():
        print(f"command {name}: {row['wall_s']:.1f} s")


if __name__ == "__main__":
    main()
