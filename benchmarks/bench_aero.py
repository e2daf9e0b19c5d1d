"""What the aerodynamics and control options cost: ensemble throughput with them off and
on, same run.

Usage:
    python benchmarks/bench_aero.py [--n 2000] [--t-final 5] [--dt 0.001] [--repeat 3]
        [--json out/bench_aero.json]

Four configurations of the paper preset, float64, per-step side loads: `off` (the
paper's axial-only model), `table` (an `[aero]` Mach table), `barrowman` (the geometry
of `examples/finned.toml`, coefficients evaluated from it at every RK stage) and
`barrowman+wind` (`examples/finned.toml` as it is: with its constant wind) and `control`
(`examples/gimbal.toml`: thrust vector control, aero off).

Two figures per configuration, each measured in its own subprocess, the configurations
interleaved `--repeat` times (the best of the repeats is reported):

- **inner loop**: `run_ensemble` (statistics only) called twice in one process, the
  second call timed (compiled program, no compile): realization-steps per second;
- **command**: `rocket-jax ensemble --config FILE --n N --t-final T` as a whole process
  with a warm persistent compilation cache (one untimed run fills it first), wall time.

The cost of aero is 1 - throughput(on) / throughput(off).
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
TABLE = """
preset = "paper"
[aero]
mach = [0.0, 0.8, 1.1, 2.0, 5.0, 9.0]
cn_alpha = [10.0, 10.5, 10.8, 9.4, 7.0, 5.0]
x_cp = [8.0, 8.05, 8.1, 7.8, 7.2, 6.6]
"""


def _configs(folder: Path) -> dict[str, Path]:
    finned = (ROOT / "examples" / "finned.toml").read_text()
    texts = {
        "off": 'preset = "paper"\n',
        "table": TABLE,
        "barrowman": finned.split("[wind]")[0],
        "barrowman+wind": finned,
        "control": (ROOT / "examples" / "gimbal.toml").read_text(),
    }
    paths = {}
    for name, text in texts.items():
        path = folder / f"{name.replace('+', '_')}.toml"
        path.write_text(text)
        paths[name] = path
    return paths


def _inner(config: str, n: int, t_final: float, dt: float) -> dict:
    import jax

    jax.config.update("jax_num_cpu_devices", os.cpu_count())
    import rocket_jax as rj

    params = rj.load_params(config)
    kwargs = dict(
        grid=rj.TimeGrid(dt=dt, t_final=t_final),
        output=rj.EnsembleOutput(slice_times=(), keep=()),
    )
    rj.run_ensemble(params, n, 0, **kwargs)
    start = time.perf_counter()
    rj.run_ensemble(params, n, 0, **kwargs)
    run = time.perf_counter() - start
    return {"run_s": run, "realization_steps_per_s": n * round(t_final / dt) / run}


def _subprocess(argv: list[str], env: dict) -> str:
    done = subprocess.run(argv, capture_output=True, text=True, env=env, cwd=ROOT)
    if done.returncode:
        raise RuntimeError(f"{' '.join(argv)} failed:\n{done.stderr[-3000:]}")
    return done.stdout


def add_arguments(parser: argparse.ArgumentParser, n: int, repeat: int) -> None:
    """The options every cost comparison takes (`compare`)."""
    parser.add_argument("--n", type=int, default=n)
    parser.add_argument("--t-final", type=float, default=5.0)
    parser.add_argument("--dt", type=float, default=1e-3)
    parser.add_argument("--repeat", type=int, default=repeat)
    parser.add_argument("--json", type=Path, default=None)


def compare(configs: dict[str, Path], base: str, args, folder: Path) -> dict:
    """Both figures (module docstring) of every configuration file in `configs`,
    interleaved `args.repeat` times, the best kept; prints the table with each cost
    against `base` and the JSON (also to `args.json`), and returns it."""
    env = dict(os.environ, ROCKET_JAX_CACHE_DIR=str(folder / "cache"))
    run = [str(args.n), str(args.t_final), str(args.dt)]
    command = ["-m", "rocket_jax", "ensemble", "--n", str(args.n), "--t-final", str(args.t_final)]
    command += ["--dt", str(args.dt), "--no-progress"]
    rows = {name: {"inner": [], "command_s": []} for name in configs}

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
            out = _subprocess([sys.executable, __file__, "--inner", str(path), *run], env)
            rows[name]["inner"].append(json.loads(out.strip().splitlines()[-1]))
            start = time.perf_counter()
            _subprocess(user_command(name), env)
            rows[name]["command_s"].append(time.perf_counter() - start)
    base_rate = max(r["realization_steps_per_s"] for r in rows[base]["inner"])
    base_command = min(rows[base]["command_s"])
    result = {"n": args.n, "t_final": args.t_final, "dt": args.dt, "cpus": os.cpu_count()}
    print(f"N = {args.n}, {args.t_final} s, dt = {args.dt} s, best of {args.repeat}")
    print(f"{'config':>22} {'inner steps/s':>14} {'cost':>7} {'command s':>10} {'ratio':>7}")
    for name, row in rows.items():
        best = max(r["realization_steps_per_s"] for r in row["inner"])
        wall = min(row["command_s"])
        result[name] = {"inner_realization_steps_per_s": best, "command_wall_s": wall}
        cost, ratio = 1 - best / base_rate, wall / base_command
        print(f"{name:>22} {best:14.3e} {cost:7.1%} {wall:10.2f} {ratio:7.2f}")
    print(json.dumps(result))
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(result, indent=2))
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_arguments(parser, n=2000, repeat=3)
    parser.add_argument("--inner", nargs=4, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.inner:
        config, n, t_final, dt = args.inner
        print(json.dumps(_inner(config, int(n), float(t_final), float(dt))))
        return
    folder = Path(tempfile.mkdtemp(prefix="bench_aero_"))
    compare(_configs(folder), "off", args, folder)


if __name__ == "__main__":
    main()
