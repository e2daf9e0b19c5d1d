"""What one tuning iteration of `rocket-jax design control` costs, forward against reverse
mode.

Usage:
    python benchmarks/bench_tuning.py [--n 1000] [--t-final 25] [--fields 2]
        [--json out/bench_tuning.json]

`examples/gimbal.toml`, float64, per-step side loads, the default objective. Figures:

- **inner loop** (one process, each program compiled by an untimed first call, then
  timed with its results on the host): one evaluation of J alone (`gradient=None`: the
  ensemble's cost with the objective's integrals), one forward-mode iteration (J and
  dJ/dx, one tangent per field) and one reverse-mode iteration (one backward pass per
  term, `jax.checkpoint` on each step); each also as realization-steps per second and
  as a multiple of the values-only evaluation.
- **command**: `rocket-jax design control --steps 0` (one iteration: the start's J and
  gradient) as a whole process with a cold compilation cache, per mode: what a user
  waits for, compile included.

`--fields 2` tunes K_p and K_d (the default); `--fields 4` adds the actuator time
constant and the rate limit (reverse mode's cost does not grow with the fields, forward
mode's does). `--modes` picks the AD modes measured (default both).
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

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
FIELD_SETS = {
    2: ("proportional_gain", "derivative_gain"),
    4: ("proportional_gain", "derivative_gain", "actuator_time_constant", "max_rate_deg_s"),
}


def inner_loop(n: int, t_final: float, fields, modes) -> dict:
    import rocket_jax as rj

    rj.use_all_cores()  # as the command does: one CPU device per core
    from rocket_jax.design import _control as tuning
    from rocket_jax.integrate._grid import TimeGrid
    from rocket_jax.io import _config as config

    params = config.load_params(ROOT / "examples" / "gimbal.toml")
    study = tuning.make_control_study(n, 0, grid=TimeGrid(dt=1e-3, t_final=t_final))
    objective = tuning.ControlObjective()
    steps = n * study.n_steps
    rows = {}
    for name, gradient in (("values", None), *((m, m) for m in modes)):
        start = time.perf_counter()
        tuning.evaluate_control(params, study, objective, fields, gradient=gradient)
        first = time.perf_counter() - start
        start = time.perf_counter()
        result = tuning.evaluate_control(params, study, objective, fields, gradient=gradient)
        wall = time.perf_counter() - start
        rows[name] = {
            "first_call_s": round(first, 2),
            "wall_s": round(wall, 2),
            "realization_steps_per_s": steps / wall,
            "objective": result.objective,
        }
        print(f"inner {name}: {wall:.2f} s (first call {first:.1f} s)", file=sys.stderr, flush=True)
    for name in rows:
        rows[name]["multiple_of_values"] = round(rows[name]["wall_s"] / rows["values"]["wall_s"], 2)
    return rows


def command(n: int, t_final: float, fields, mode: str) -> float:
    with tempfile.TemporaryDirectory() as folder:
        env = {**os.environ, "ROCKET_JAX_CACHE_DIR": str(Path(folder) / "cache")}
        argv = [sys.executable, "-m", "rocket_jax", "design", "control"]
        argv += ["--config", str(ROOT / "examples" / "gimbal.toml"), "--n", str(n)]
        argv += ["--t-final", str(t_final), "--steps", "0", "--mode", mode, "--no-progress"]
        argv += ["--fields", *fields, "--out", str(Path(folder) / "out")]
        start = time.perf_counter()
        subprocess.run(argv, check=True, env=env, capture_output=True)
        return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=1000)
    parser.add_argument("--t-final", type=float, default=25.0)
    parser.add_argument("--fields", type=int, choices=sorted(FIELD_SETS), default=2)
    parser.add_argument("--modes", nargs="+", choices=("forward", "reverse"), default=None)
    parser.add_argument("--no-command", action="store_true", help="inner loop only")
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()
    fields = FIELD_SETS[args.fields]
    modes = args.modes or ["forward", "reverse"]
    report = {
        "n": args.n,
        "t_final_s": args.t_final,
        "fields": list(fields),
        "cpu_count": os.cpu_count(),
        "inner_loop": inner_loop(args.n, args.t_final, fields, modes),
    }
    if not args.no_command:
        report["command_s"] = {}
        for mode in modes:
            wall = command(args.n, args.t_final, fields, mode)
            report["command_s"][mode] = round(wall, 2)
            print(f"command {mode}: {wall:.1f} s", file=sys.stderr, flush=True)
    text = json.dumps(report, indent=2)
    print(text)
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(text + "\n")


if __name__ == "__main__":
    main()
