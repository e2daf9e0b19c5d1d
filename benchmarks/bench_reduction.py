"""What the fixed-order block reductions cost (`core._summation`, CHANGELOG: the same bits
on every machine).

Usage:
    python benchmarks/bench_reduction.py [--json PATH] [--repeat 20]
                                         [--baseline DIR] [--pairs 3]

- `inner`: **the block statistics alone**, compiled: `StateStatistics.of_block` (count,
  mean, M2, M3, M4, min, max over a block's realizations, in the fixed tree order) on the
  block of the default command (100 realizations x 2501 saved times x 12 variables, 25 s
  saved every 10 ms), against the same statistics with XLA's own reductions (`jnp.sum`,
  `jnp.min`, `jnp.max`: the formulas as they were before), median of `--repeat` calls
  after the first; and the same reductions in a process pinned to one core, where XLA's
  pool has one thread.
- `block`: one ensemble block's flight and statistics (`run_ensemble`, N = 100, 25 s, a
  second call: compiled), so that the difference above reads as a share of the work.
- `command` (with `--baseline DIR`, another checkout put first on `PYTHONPATH`): **what
  users run**, `rocket-jax ensemble --n 10000 --t-final 5 --slice-times 1 2.5` as whole
  processes (start, compile or cache load, files), this checkout and the baseline
  alternately `--pairs` times, warm compilation cache; each run's wall time and the rate
  its `summary.json` reports.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SHAPE = (100, 2501, 12)
COMMAND = ["ensemble", "--n", "10000", "--t-final", "5", "--slice-times", "1", "2.5"]


def inner(repeat: int) -> dict:
    """Seconds per call of the block statistics, fixed order against XLA's."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    from rocket_jax.ensemble._merge import StateStatistics

    def xla_order(states, usable):
        w = usable[:, None, None]
        count = jnp.maximum(jnp.sum(usable), 1)
        mean = jnp.sum(jnp.where(w, states, 0.0), axis=0) / count
        d = jnp.where(w, states - mean, 0.0)
        sums = [jnp.sum(d**k, axis=0) for k in (2, 3, 4)]
        low = jnp.min(jnp.where(w, states, jnp.inf), axis=0)
        return mean, *sums, low, jnp.max(jnp.where(w, states, -jnp.inf), axis=0)

    rng = np.random.default_rng(0)
    states = jnp.asarray(rng.standard_normal(SHAPE))
    usable = jnp.asarray(rng.random(SHAPE[0]) > 0.05)
    programs = {"fixed_order": jax.jit(StateStatistics.of_block), "xla_order": jax.jit(xla_order)}
    seconds = {}
    for name, program in programs.items():
        jax.block_until_ready(program(states, usable))
        times = []
        for _ in range(repeat):
            start = time.perf_counter()
            jax.block_until_ready(program(states, usable))
            times.append(time.perf_counter() - start)
        seconds[name] = float(np.median(times))
    return {"seconds": seconds, "cores": len(os.sched_getaffinity(0))}


def block_seconds() -> float:
    """Seconds of one compiled 25 s block of 100 realizations (statistics only)."""
    import rocket_jax as rj

    params, grid = rj.presets.paper(), rj.TimeGrid(1e-3, 25.0, 10)
    output = rj.EnsembleOutput(slice_times=(), keep=())
    rj.run_ensemble(params, 100, 0, grid=grid, output=output)
    start = time.perf_counter()
    rj.run_ensemble(params, 100, 1, grid=grid, output=output)
    return time.perf_counter() - start


def in_subprocess(function: str, *args, cores=None) -> object:
    code = f"import json, bench_reduction as b; print(json.dumps(b.{function}(*{args!r})))"
    command = [sys.executable, "-c", code]
    if cores is not None:
        command = ["taskset", "-c", ",".join(map(str, cores)), *command]
    env = {**os.environ, "XLA_FLAGS": "--xla_force_host_platform_device_count=1"}
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT / "benchmarks"), env.get("PYTHONPATH", "")])
    done = subprocess.run(command, env=env, capture_output=True, text=True, check=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


def command_run(tree: Path, out: Path) -> dict:
    """One whole `rocket-jax ensemble` process of the checkout `tree`."""
    env = {**os.environ, "PYTHONPATH": str(tree)}
    start = time.perf_counter()
    subprocess.run(
        [sys.executable, "-m", "rocket_jax", *COMMAND, "--no-progress", "--out", str(out)],
        env=env,
        check=True,
        capture_output=True,
    )
    wall = time.perf_counter() - start
    summary = json.loads((out / "summary.json").read_text())
    return {"wall_s": round(wall, 2), "summary_rate": summary["realization_steps_per_s"]}


def commands(baseline: Path, pairs: int) -> dict:
    runs = {"this": [], "baseline": []}
    with tempfile.TemporaryDirectory() as folder:
        for tree, name in ((ROOT, "this"), (baseline, "baseline")):  # warm both caches
            command_run(tree, Path(folder) / f"warm_{name}")
        for k in range(pairs):
            for tree, name in ((ROOT, "this"), (baseline, "baseline")):
                runs[name].append(command_run(tree, Path(folder) / f"{name}_{k}"))
    return runs


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", type=Path)
    parser.add_argument("--repeat", type=int, default=20)
    parser.add_argument("--baseline", type=Path, help="another checkout, for the command")
    parser.add_argument("--pairs", type=int, default=3)
    args = parser.parse_args()
    cores = sorted(os.sched_getaffinity(0))
    report = {
        "inner_all_cores": in_subprocess("inner", args.repeat),
        "inner_one_core": in_subprocess("inner", args.repeat, cores=cores[:1]),
        "block_s": in_subprocess("block_seconds"),
        "shape": SHAPE,
    }
    seconds = report["inner_all_cores"]["seconds"]
    extra = seconds["fixed_order"] - seconds["xla_order"]
    report["extra_share_of_block"] = extra / report["block_s"]
    if args.baseline is not None:
        report["command"] = {"args": COMMAND, **commands(args.baseline.resolve(), args.pairs)}
    text = json.dumps(report, indent=2)
    print(text)
    if args.json is not None:
        args.json.write_text(text + "\n")


if __name__ == "__main__":
    main()
