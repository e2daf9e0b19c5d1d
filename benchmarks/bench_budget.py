"""What each gimbal authority-budget source costs of control-on ensemble throughput
(`docs/control.md#static-sources`); the issue's bound is 15 % per source.

Usage:
    python benchmarks/bench_budget.py [--n 2000] [--t-final 5] [--dt 0.001] [--repeat 3]
        [--json out/bench_budget.json]

Configurations, all `examples/gimbal.toml` (the paper's vehicle with thrust vector
control), float64, per-step side loads: `control` (as it is: the base), `misalignment`
(`vehicle.thrust_misalignment_deg = 0.25`, azimuth 30 degrees), `cg_offset`
(`vehicle.cg_offset_y = 0.003`, `cg_offset_z = 0.004`), `static` (both), `sampled`
(`control.rate_hz = 50`, `delay_s = 0.01`) and `sensor_noise` (the sampled controller
with 0.05 deg and 0.5 deg/s of sensor noise and a 10 Hz rate filter).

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
import sys
import tempfile
import time
from pathlib import Path

from bench_aero import _subprocess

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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=2000)
    parser.add_argument("--t-final", type=float, default=5.0)
    parser.add_argument("--dt", type=float, default=1e-3)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()

    folder = Path(tempfile.mkdtemp(prefix="bench_budget_"))
    env = dict(os.environ, ROCKET_JAX_CACHE_DIR=str(folder / "cache"))
    configs = _configs(folder)
    run = [str(args.n), str(args.t_final), str(args.dt)]
    command = ["-m", "rocket_jax", "ensemble", "--n", str(args.n), "--t-final", str(args.t_final)]
    command += ["--dt", str(args.dt), "--no-progress"]
    rows = {name: {"inner": [], "command_s": []} for name in configs}
    inner = [sys.executable, str(HERE / "bench_aero.py"), "--inner"]

    def user_command(name):
        return [
            sys.executable,
            *command,
            "--config",
            str(configs[name]),
            "--out",
            str(folder / name),
        ]

    for name in configs:  # fill the compilation cache
        _subprocess(user_command(name), env)
    for _ in range(args.repeat):
        for name, path in configs.items():
            out = _subprocess([*inner, str(path), *run], env)
            rows[name]["inner"].append(json.loads(out.strip().splitlines()[-1]))
            start = time.perf_counter()
            _subprocess(user_command(name), env)
            rows[name]["command_s"].append(time.perf_counter() - start)
    base = max(r["realization_steps_per_s"] for r in rows["control"]["inner"])
    base_command = min(rows["control"]["command_s"])
    result = {"n": args.n, "t_final": args.t_final, "dt": args.dt, "cpus": os.cpu_count()}
    print(f"N = {args.n}, {args.t_final} s, dt = {args.dt} s, best of {args.repeat}")
    print(f"{'config':>14} {'inner steps/s':>14} {'cost':>7} {'command s':>10} {'ratio':>7}")
    for name, row in rows.items():
        best = max(r["realization_steps_per_s"] for r in row["inner"])
        wall = min(row["command_s"])
        result[name] = {"inner_realization_steps_per_s": best, "command_wall_s": wall}
        cost, ratio = 1 - best / base, wall / base_command
        print(f"{name:>14} {best:14.3e} {cost:7.1%} {wall:10.2f} {ratio:7.2f}")
    print(json.dumps(result))
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
