"""What dispersions cost, on this machine (float64, paper preset, dt 1 ms, 25 s).

Usage:
    python benchmarks/bench_dispersion.py [--n 2000] [--t-final 25] [--dt 0.001]
        [--gradient-realizations 100] [--no-cli]
        [--json benchmarks/results/bench_dispersion.json]

What is measured:

- **What users run** (`cli`): the process wall time of `rocket-jax ensemble --n N` and of
  the same command with `--disperse vehicle.mass=normal:12 --disperse
  chamber.pressure=normal:70000` (side loads on), compile, the variance attribution (AD
  derivatives of `--gradient-realizations` realizations) and writing the files included
  (persistent compilation cache in a fresh folder, warmed by one run of each before).
- **Engine throughput** (`api`): `run_ensemble` with (a) no dispersion, (b) the mass
  dispersed (the nominal side-load closure and nozzle exit state serve every
  realization), (c) mass and chamber pressure dispersed (each realization rebuilds its
  closure table of 1024 root solves and its exit state inside the block program). Each
  after a warm-up run of 200 (`first_s`, mostly compilation): realization-steps per
  second = N x steps / wall.
- **Attribution** (`attribution`): `variance_attribution` for case (c), compile
  included (first call) and again (second call).

Prints one JSON object (also written to `--json`).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from bench_ensemble import _cpu_name  # this folder is on sys.path when run as a script

HERE = Path(__file__).resolve().parent
DISPERSE = ["--disperse", "vehicle.mass=normal:12", "--disperse", "chamber.pressure=normal:70000"]


def _cli(args, n: int, extra: list[str], cache: str) -> float:
    env = dict(os.environ, ROCKET_JAX_CACHE_DIR=cache)
    command = [sys.executable, "-m", "rocket_jax", "ensemble", "--n", str(n), "--no-progress"]
    command += ["--t-final", str(args.t_final), "--dt", str(args.dt), *extra]
    with tempfile.TemporaryDirectory() as out:
        command += ["--out", out]
        subprocess.run(command, env=env, check=True, capture_output=True)  # warm the cache
        start = time.perf_counter()
        subprocess.run(command, env=env, check=True, capture_output=True)
        return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=2000)
    parser.add_argument("--t-final", type=float, default=25.0)
    parser.add_argument("--dt", type=float, default=1e-3)
    parser.add_argument("--gradient-realizations", type=int, default=100)
    parser.add_argument("--no-cli", action="store_true")
    parser.add_argument("--json", default=str(HERE / "results" / "bench_dispersion.json"))
    args = parser.parse_args()

    import rocket_jax as rj

    rj.use_all_cores()
    params = rj.presets.paper()
    grid = rj.TimeGrid(args.dt, args.t_final, 10)
    steps = grid.n_steps
    mass = rj.Dispersion(("vehicle.mass",), (rj.Normal(12.0),))
    both = rj.Dispersion(("vehicle.mass", "chamber.pressure"), (rj.Normal(12.0), rj.Normal(7e4)))
    slices = tuple(s for s in rj.DEFAULT_SLICE_TIMES if s <= args.t_final)
    output = rj.EnsembleOutput(slice_times=slices, keep=(0,))
    report = {
        "machine": {
            "cpu": _cpu_name(),
            "cores": os.cpu_count(),
            "python": platform.python_version(),
        },
        "n": args.n,
        "dt_s": args.dt,
        "t_final_s": args.t_final,
        "api": {},
    }
    results = {}
    for name, dispersion in [("none", None), ("mass", mass), ("mass_and_pressure", both)]:
        start = time.perf_counter()
        rj.run_ensemble(params, 200, 1, grid=grid, output=output, dispersion=dispersion)
        first = time.perf_counter() - start
        start = time.perf_counter()
        results[name] = rj.run_ensemble(
            params, args.n, 0, grid=grid, output=output, dispersion=dispersion
        )
        wall = time.perf_counter() - start
        report["api"][name] = {
            "first_s": round(first, 2),
            "wall_s": round(wall, 2),
            "realization_steps_per_s": round(args.n * steps / wall),
        }
        print(name, report["api"][name], file=sys.stderr)
    timings = []
    for _ in range(2):
        start = time.perf_counter()
        attribution = rj.variance_attribution(
            params,
            results["mass_and_pressure"],
            both,
            grid=grid,
            gradient_realizations=args.gradient_realizations,
        )
        timings.append(round(time.perf_counter() - start, 2))
    x = attribution.variables.index("X_m")
    report["attribution"] = {
        "gradient_realizations": attribution.m,
        "first_s": timings[0],
        "second_s": timings[1],
        "X_m_std_monte_carlo": float(attribution.monte_carlo_variance[x] ** 0.5),
        "X_m_std_linearized": float(attribution.linearized_variance[x] ** 0.5),
        "X_m_share": dict(zip(attribution.parameters, attribution.share[x].tolist(), strict=True)),
    }
    print("attribution", report["attribution"], file=sys.stderr)
    if not args.no_cli:
        with tempfile.TemporaryDirectory() as cache:
            report["cli"] = {
                "plain_s": round(_cli(args, args.n, [], cache), 2),
                "dispersed_s": round(_cli(args, args.n, DISPERSE, cache), 2),
            }
        print("cli", report["cli"], file=sys.stderr)
    text = json.dumps(report, indent=2)
    print(text)
    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
    Path(args.json).write_text(text + "\n")


if __name__ == "__main__":
    main()
