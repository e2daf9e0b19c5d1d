"""Wall time of one deterministic 25 s flight (paper preset, dt = 1 ms, RK4), float64.

Usage: python benchmarks/bench_flight.py [--repeats 20] [--dt 0.001] [--t-final 25]
Prints one JSON object: compile time (first call minus a steady call) and the median,
min and max of `repeats` compiled runs, timed with `block_until_ready`.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time

import jax

import rocket_jax as rj


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=20)
    parser.add_argument("--dt", type=float, default=1e-3)
    parser.add_argument("--t-final", type=float, default=25.0)
    args = parser.parse_args()

    params = rj.presets.paper()

    def flight():
        return jax.block_until_ready(rj.simulate(params, rj.TimeGrid(args.dt, args.t_final, 10)))

    start = time.perf_counter()
    flight()
    first = time.perf_counter() - start
    times = []
    for _ in range(args.repeats):
        start = time.perf_counter()
        flight()
        times.append(time.perf_counter() - start)
    steps = round(args.t_final / args.dt)
    median = statistics.median(times)
    print(
        json.dumps(
            {
                "benchmark": "single deterministic flight",
                "preset": "paper",
                "dt_s": args.dt,
                "t_final_s": args.t_final,
                "steps": steps,
                "first_call_s": round(first, 4),
                "compile_s_estimate": round(first - median, 4),
                "run_s_median": round(median, 5),
                "run_s_min": round(min(times), 5),
                "run_s_max": round(max(times), 5),
                "steps_per_s": round(steps / median),
                "jax": jax.__version__,
                "backend": jax.default_backend(),
                "cpu_count": os.cpu_count(),
                "machine": platform.machine(),
            },
            indent=2,
        )
    )


if __name__ == "__main__":
    main()
