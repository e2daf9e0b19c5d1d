"""Ensemble throughput in realisation-steps per second (paper preset, float64).

Usage: python benchmarks/bench_ensemble.py [--n 2000] [--t-final 25] [--dt 0.001]
                                           [--temporal per_step ou] [--spatial direct]

For each temporal model it runs the ensemble twice with the same configuration: the first
call includes compilation, the second is the timed run (`run_ensemble` blocks on its
results). Prints one JSON object. Run it on an idle machine; it uses every local XLA
device (set XLA_FLAGS=--xla_force_host_platform_device_count=2 to use both cores).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

import jax

import rocket_jax as rj
from rocket_jax import sideload
from rocket_jax.ensemble import run_ensemble

TEMPORAL = {"per_step": sideload.PerStep, "held": sideload.Held, "ou": sideload.OrnsteinUhlenbeck}
SPATIAL = {"direct": sideload.Direct, "line": sideload.Line}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=2000)
    parser.add_argument("--t-final", type=float, default=25.0)
    parser.add_argument("--dt", type=float, default=1e-3)
    parser.add_argument("--save-every", type=int, default=10)
    parser.add_argument("--spatial", choices=sorted(SPATIAL), default="direct")
    parser.add_argument(
        "--temporal", nargs="+", choices=sorted(TEMPORAL), default=["per_step", "ou"]
    )
    args = parser.parse_args()

    params = rj.presets.paper()
    steps = round(args.t_final / args.dt)
    rows = []
    for name in args.temporal:
        kwargs = dict(
            spatial=SPATIAL[args.spatial](),
            temporal=TEMPORAL[name](),
            dt=args.dt,
            t_final=args.t_final,
            save_every=args.save_every,
            progress=False,
        )
        start = time.perf_counter()
        run_ensemble(params, args.n, 0, **kwargs)
        first = time.perf_counter() - start
        start = time.perf_counter()
        run_ensemble(params, args.n, 0, **kwargs)
        timed = time.perf_counter() - start
        rows.append(
            {
                "temporal": name,
                "spatial": args.spatial,
                "n": args.n,
                "steps": steps,
                "first_call_s": round(first, 2),
                "compile_s_estimate": round(first - timed, 2),
                "run_s": round(timed, 2),
                "realization_steps_per_s": round(args.n * steps / timed),
            }
        )
    print(
        json.dumps(
            {
                "benchmark": "ensemble throughput",
                "dt_s": args.dt,
                "t_final_s": args.t_final,
                "devices": len(jax.local_devices()),
                "cpu_count": os.cpu_count(),
                "machine": platform.machine(),
                "jax": jax.__version__,
                "results": rows,
            },
            indent=2,
        )
    )


if __name__ == "__main__":
    main()
