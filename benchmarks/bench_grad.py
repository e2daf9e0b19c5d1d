"""Cost of ensemble-objective gradients relative to the forward run (paper preset, float64).

Usage: python benchmarks/bench_grad.py [--n 50] [--t-final 25] [--dt 0.001]
                                       [--temporal per_step] [--repeats 3]

Times, after one compiling call each, the median of `--repeats` calls of
`rj.evaluate_objectives` (forward: every objective's value), `rj.estimates_along`
(forward mode: values and their derivatives along the exit radius) and
`rj.estimate_with_grad` (reverse mode: `rms_lateral` and its gradient with respect to
every float parameter). Prints one JSON object with the times, the ratios to the forward
run and the process's peak resident memory.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import statistics
import time

import jax

import rocket_jax as rj

TEMPORAL = {"per_step": rj.PerStep, "ou": rj.OrnsteinUhlenbeck}


def timed(fn, repeats: int) -> tuple[float, float]:
    """(first call incl. compile, median of `repeats` further calls) [s]."""
    start = time.perf_counter()
    jax.block_until_ready(fn())
    first = time.perf_counter() - start
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        jax.block_until_ready(fn())
        times.append(time.perf_counter() - start)
    return first, statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=50)
    parser.add_argument("--t-final", type=float, default=25.0)
    parser.add_argument("--dt", type=float, default=1e-3)
    parser.add_argument("--temporal", choices=sorted(TEMPORAL), default="per_step")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()

    params = rj.presets.paper()
    study = rj.make_study(
        args.n,
        0,
        grid=rj.TimeGrid(args.dt, args.t_final, 1),
        side_load=rj.SideLoadSpec(temporal=TEMPORAL[args.temporal](), gate_width=0.02),
    )
    direction = rj.parameter_direction(params, "nozzle.exit_radius")
    runs = {
        "forward": lambda: rj.evaluate_objectives(params, study),
        "forward_mode": lambda: rj.estimates_along(params, direction, study),
        "reverse_mode": lambda: rj.estimate_with_grad(params, "rms_lateral", study),
    }
    rows = {}
    for name, fn in runs.items():
        first, median = timed(fn, args.repeats)
        rows[name] = {"first_call_s": round(first, 3), "median_s": round(median, 3)}
    forward = rows["forward"]["median_s"]
    for row in rows.values():
        row["ratio_to_forward"] = round(row["median_s"] / forward, 2)
    steps = study.n_steps
    print(
        json.dumps(
            {
                "benchmark": "ensemble objective gradients",
                "n": args.n,
                "steps": steps,
                "temporal": args.temporal,
                "forward_realization_steps_per_s": round(args.n * steps / forward),
                "runs": rows,
                "peak_rss_MiB": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024),
                "devices": len(jax.local_devices()),
                "cpu_count": os.cpu_count(),
                "machine": platform.machine(),
                "jax": jax.__version__,
            },
            indent=2,
        )
    )


if __name__ == "__main__":
    main()
