"""What each gimbal authority-budget source costs of control-on ensemble throughput
(`docs/control.md#static-sources`); the issue's bound is 15 % per source.

Usage:
    python benchmarks/bench_budget.py [--group gimbal|aero|budget] [--n 2000] [--t-final 5]
        [--dt 0.001] [--repeat 3] [--json out/bench_budget.json]

Configurations, all `examples/gimbal.toml` (the paper's vehicle with thrust vector
control), float64, per-step side loads: `control` (as it is: the base), `misalignment`
(`vehicle.thrust_misalignment_deg = 0.25`, azimuth 30 degrees), `cg_offset`
(`vehicle.cg_offset_y = 0.003`, `cg_offset_z = 0.004`), `static` (both), `sampled`
(`control.rate_hz = 50`, `delay_s = 0.01`) and `sensor_noise` (the sampled controller
with 0.05 deg and 0.5 deg/s of sensor noise and a 10 Hz rate filter).
`--group aero`: `examples/finned_gimbal.toml` (control, Barrowman aerodynamics and a
mean wind: `aero_control`, the base), `turbulence` (the same with moderate Dryden
gusts at their default update rate, 100 Hz: every 10th step) and
`turbulence_every_step` (`update_hz = 2000`: advanced at every step of 1 ms), since the
turbulence acts through the aerodynamics.

`--group budget` times `rocket-jax design budget --config examples/budget.toml` (six
sources: eight runs) against `rocket-jax ensemble` of the same file, N and T, each a
whole process from an empty compilation cache (compile included), `--repeat` times
interleaved, the best kept; the issue's bound is 8 times the ensemble. The ensemble
runs with `--gradient-realizations 0`: without its default variance attribution (a
gradient pass the budget does not make), the stricter comparison.

The figures are `bench_aero.py`'s, measured the same way (each in its own subprocess,
the configurations interleaved `--repeat` times, the best kept):

- **inner loop**: `run_ensemble` (statistics only) called twice in one process, the
  second call timed (compiled program, no compile): realization-steps per second;
- **command**: `rocket-jax ensemble --config FILE --n N --t-final T` as a whole process
  with a warm persistent compilation cache, wall time.

The cost of a source is 1 - throughput(with it) / throughput(control).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

from bench_aero import _subprocess, add_arguments, compare

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
SOURCES = {
    "control": ("", ""),
    "misalignment": (
        "thrust_misalignment_deg = 0.25\nthrust_misalignment_azimuth_deg = 30.0\n",
        "",
    ),
    "cg_offset": ("cg_offset_y = 0.003\ncg_offset_z = 0.004\n", ""),
    "static": (
        "thrust_misalignment_deg = 0.25\nthrust_misalignment_azimuth_deg = 30.0\n"
        "cg_offset_y = 0.003\ncg_offset_z = 0.004\n",
        "",
    ),
    "sampled": ("", "rate_hz = 50.0\ndelay_s = 0.01\n"),
    "sensor_noise": (
        "",
        "rate_hz = 50.0\ndelay_s = 0.01\nattitude_noise_deg = 0.05\nrate_noise_deg_s = 0.5\n"
        "rate_filter_hz = 10.0\n",
    ),
}
"""Per configuration: the `[vehicle]` lines and the lines added to `[control]`."""


def _configs(folder: Path) -> dict[str, Path]:
    gimbal = (ROOT / "examples" / "gimbal.toml").read_text()  # ends in its [control] table
    paths = {}
    for name, (vehicle, control) in SOURCES.items():
        path = folder / f"{name}.toml"
        path.write_text(gimbal + control + (f"\n[vehicle]\n{vehicle}" if vehicle else ""))
        paths[name] = path
    return paths


def _aero_configs(folder: Path) -> dict[str, Path]:
    finned = (ROOT / "examples" / "finned_gimbal.toml").read_text()
    names = ("aero_control", "turbulence", "turbulence_every_step")
    paths = {name: folder / f"{name}.toml" for name in names}
    paths["aero_control"].write_text(finned)
    paths["turbulence"].write_text(finned + '\n[turbulence]\nseverity = "moderate"\n')
    paths["turbulence_every_step"].write_text(
        finned + '\n[turbulence]\nseverity = "moderate"\nupdate_hz = 2000.0\n'
    )
    return paths


def _budget_against_ensemble(args, folder: Path) -> dict:
    """Wall times of `design budget` and `ensemble` (module docstring)."""
    config = str(ROOT / "examples" / "budget.toml")
    common = ["--config", config, "--n", str(args.n), "--t-final", str(args.t_final)]
    common += ["--dt", str(args.dt), "--no-progress"]
    commands = {
        "ensemble": [
            *(sys.executable, "-m", "rocket_jax", "ensemble", *common),
            *("--gradient-realizations", "0"),
        ],
        "budget": [sys.executable, "-m", "rocket_jax", "design", "budget", *common],
    }
    walls = {name: [] for name in commands}
    for _ in range(args.repeat):
        for name, argv in commands.items():
            cache = folder / "cache"
            shutil.rmtree(cache, ignore_errors=True)
            env = dict(os.environ, ROCKET_JAX_CACHE_DIR=str(cache))
            start = time.perf_counter()
            _subprocess([*argv, "--out", str(folder / name)], env)
            walls[name].append(time.perf_counter() - start)
    best = {name: min(w) for name, w in walls.items()}
    result = {"n": args.n, "t_final": args.t_final, "dt": args.dt, "cpus": os.cpu_count()}
    result |= {f"{name}_wall_s": wall for name, wall in best.items()}
    result["budget_over_ensemble"] = best["budget"] / best["ensemble"]
    print(json.dumps(result))
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(result, indent=2))
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_arguments(parser, n=2000, repeat=3)
    parser.add_argument("--group", choices=("gimbal", "aero", "budget"), default="gimbal")
    args = parser.parse_args()
    folder = Path(tempfile.mkdtemp(prefix="bench_budget_"))
    if args.group == "budget":
        _budget_against_ensemble(args, folder)
    elif args.group == "aero":
        compare(_aero_configs(folder), "aero_control", args, folder)
    else:
        compare(_configs(folder), "control", args, folder)


if __name__ == "__main__":
    main()
