"""Where the ensemble step stands against the machine: operations per realization-step as
written and as compiled, the rate achieved, and the machine's measured peak.

Usage:
    python benchmarks/bench_step.py [--json PATH] [--n 2000] [--t-final 2]
                                    [--configs paper examples/finned_gimbal.toml]
                                    [--precisions float64 float32] [--repeat 3]
                                    [--baseline DIR] [--command]

For each configuration (`paper`: the built-in preset; a parameter file, by default the
finned vehicle with aerodynamics, wind and thrust vector control) and precision, in a
subprocess of its own (float32 needs 64-bit types off from the start):

- `jaxpr_*`: operations per realization-step **in the model as written**: the jaxpr of
  one realization's step (one RK4 step plus the side-load sample of the next step, the
  scan body of `integrate.step_function`), sub-jaxprs expanded, every equation counted
  by its output's element count (a `dot_general` by its multiply-adds x 2, a reduction
  by its input's size). Split into floating-point arithmetic (comparisons and selects
  included), transcendentals (exp, log, sqrt, erf_inv, ...) and integer and bit
  operations (the Threefry hash). Data movement (broadcasts, slices, gathers,
  conversions) counts 0.
- `xla_*`: XLA's `cost_analysis()` of the **compiled** step, vmapped over a block of
  100 realizations and divided by 100: what the program executes after fusion, where
  a cheap producer fused into several consumers is counted once per consumer. The
  ratio to the jaxpr's count is the work fusion duplicates.
- `rate`: realization-steps per second of `run_ensemble` (statistics only, the compiled
  program's best of `--repeat` calls after the first, so an **inner loop**: no compile,
  no process start) on every core, N realizations for `--t-final` seconds;
  `achieved_ops_per_s` = XLA's count x rate.
- `peak`: a fused multiply-add chain (64 dependent multiply-adds per element on 2048
  elements per core, in cache) run on every core at once (one host thread per XLA CPU
  device), in the same precision: the machine's attainable arithmetic rate, counted as
  XLA counts it (a multiply and an add are 2 operations).

`--baseline DIR` measures another checkout (put first on `PYTHONPATH`) the same way, each
configuration's two workers one after the other, so that "before" and "after" share the
machine's state.

`--command` adds the command users run, as whole processes (process start, tracing,
compile or cache load and output files included), warm compilation cache:
`rocket-jax ensemble --n 10000 --t-final 5 --slice-times 1 2.5` in float64 and float32,
and the NumPy peer (`peers/numpy_vectorized.py`, same N and flight) as a whole process.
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
BLOCK = 100

TRANSCENDENTAL = {
    "exp", "exp2", "log", "log1p", "expm1", "sin", "cos", "tan", "tanh", "atan2", "asin",
    "acos", "atan", "sinh", "cosh", "asinh", "acosh", "atanh", "sqrt", "rsqrt", "cbrt",
    "pow", "erf_inv", "erf", "erfc", "logistic", "lgamma", "digamma",
}  # fmt: skip
ARITHMETIC = {
    "add", "sub", "mul", "div", "neg", "max", "min", "abs", "sign", "floor", "ceil",
    "round", "select_n", "integer_pow", "square", "rem", "nextafter", "clamp", "lt", "gt",
    "le", "ge", "eq", "ne", "is_finite", "not", "and", "or", "xor", "shift_left",
    "shift_right_logical", "shift_right_arithmetic", "population_count", "add_any",
}  # fmt: skip
REDUCTIONS = {"reduce_sum", "reduce_max", "reduce_min", "reduce_prod", "argmax", "argmin"}


# ------------------------------------------------------------------ jaxpr operation count


def _size(aval) -> int:
    size = 1
    for d in getattr(aval, "shape", ()):
        size *= int(d)
    return size


def _is_float(aval) -> bool:
    import numpy as np

    return np.issubdtype(getattr(aval, "dtype", np.int32), np.floating)


def _subjaxprs(eqn):
    """(jaxpr, multiplicity) of the sub-computations of `eqn`: a scan's body times its
    length, the largest branch of a cond, a while loop's body once."""
    import jax

    params = eqn.params
    name = eqn.primitive.name
    if name == "cond":
        return [(max(params["branches"], key=lambda b: len(b.jaxpr.eqns)), 1)]
    if name == "scan":
        return [(params["jaxpr"], int(params["length"]))]
    found = []
    for value in params.values():
        items = value if isinstance(value, tuple | list) else (value,)
        for item in items:
            if isinstance(item, jax.extend.core.ClosedJaxpr | jax.extend.core.Jaxpr):
                found.append((item, 1))
    return found


def count_jaxpr(jaxpr, counts: dict, multiplicity: int = 1) -> dict:
    """Add the operations of `jaxpr` (module docstring) to `counts`."""
    jaxpr = getattr(jaxpr, "jaxpr", jaxpr)
    for eqn in jaxpr.eqns:
        name = eqn.primitive.name
        subs = _subjaxprs(eqn)
        if subs:
            for sub, times in subs:
                count_jaxpr(sub, counts, multiplicity * times)
            continue
        out = eqn.outvars[0].aval if eqn.outvars else None
        if name in TRANSCENDENTAL:
            counts["transcendental"] += multiplicity * _size(out)
        elif name in ARITHMETIC:
            operand = eqn.invars[0].aval
            kind = "float" if _is_float(operand) else "integer"
            counts[kind] += multiplicity * _size(out)
        elif name in REDUCTIONS:
            counts["float"] += multiplicity * _size(eqn.invars[0].aval)
        elif name == "dot_general":
            (contract, _), _ = eqn.params["dimension_numbers"]
            depth = 1
            for axis in contract:
                depth *= int(eqn.invars[0].aval.shape[axis])
            counts["float"] += multiplicity * 2 * depth * _size(out)
    return counts


# ------------------------------------------------------------------ worker (subprocess)


def _block_step(params, precision: str, dt: float):
    """(one realization's step, the block of prepared side-force models, their carries)."""
    import jax
    import jax.numpy as jnp

    import rocket_jax as rj
    from rocket_jax.core._precision import cast_inputs
    from rocket_jax.integrate import _flight as flight
    from rocket_jax.model._closure import SideLoadClosure
    from rocket_jax.model._separation import engine_state
    from rocket_jax.model._state import launch_state

    if precision != "float64":
        params = cast_inputs(params, precision)
    spec = rj.SideLoadSpec()
    nozzle_exit = jax.jit(engine_state)(params)
    closure = jax.jit(SideLoadClosure.build)(params)
    step_dt = jnp.asarray(dt, dtype=float)
    key = jax.random.PRNGKey(0)

    def prepared(index):
        return spec.realization(key, index, closure).prepare(params, step_dt)

    models = jax.jit(jax.vmap(prepared))(jnp.arange(BLOCK))
    start = launch_state(params)
    carries = jax.jit(jax.vmap(lambda m: flight.initial_carry(m, start, params, step_dt)))(models)

    def one(model, carry):
        step = flight.step_function(params, model, nozzle_exit, step_dt)
        return step(carry, jnp.asarray(1))[0]

    return one, models, carries


def _xla_cost(fn, *args) -> dict:
    import jax

    analysis = jax.jit(fn).lower(*args).compile().cost_analysis()
    analysis = analysis[0] if isinstance(analysis, list) else analysis
    return {k: float(analysis.get(k, 0.0)) for k in ("flops", "transcendentals")}


def _peak(precision: str) -> dict:
    """Operations per second of a fused multiply-add chain on every device at once."""
    import threading

    import jax
    import jax.numpy as jnp

    dtype = jnp.float64 if precision == "float64" else jnp.float32
    chain, size, iterations = 64, 2048, 4000

    def kernel(x):
        def body(_, y):
            for _ in range(chain):
                y = y * 0.999999 + 1e-7
            return y

        return jax.lax.fori_loop(0, iterations, body, x)

    devices = jax.devices()
    programs = [jax.jit(kernel, device=d) for d in devices]
    inputs = [jax.device_put(jnp.ones(size, dtype), d) for d in devices]
    for program, x in zip(programs, inputs, strict=True):
        program(x).block_until_ready()
    times = []
    for _ in range(3):
        threads = [
            threading.Thread(target=lambda p=p, x=x: p(x).block_until_ready())
            for p, x in zip(programs, inputs, strict=True)
        ]
        start = time.perf_counter()
        for thread in threads:
            thread.start()
        for thread in threads:
            thread.join()
        times.append(time.perf_counter() - start)
    operations = 2 * chain * size * iterations * len(devices)
    return {"peak_ops_per_s": operations / min(times), "devices": len(devices)}


def _worker(config: str, precision: str, n: int, t_final: float, repeat: int = 3) -> dict:
    import collections

    import jax

    import rocket_jax as rj
    from rocket_jax.core._precision import traced_in

    rj.use_all_cores()
    params = rj.presets.paper() if config == "paper" else rj.load_params(str(ROOT / config))
    dt = 1e-3
    with traced_in(precision):
        one, models, carries = _block_step(params, precision, dt)
        single = jax.tree_util.tree_map(lambda a: a[0], (models, carries))
        counts = count_jaxpr(jax.make_jaxpr(one)(*single), collections.Counter())
        xla = _xla_cost(jax.vmap(one), models, carries)
        peak = _peak(precision)
    grid = rj.TimeGrid(dt=dt, t_final=t_final)
    output = rj.EnsembleOutput(slice_times=(), keep=())
    run = lambda: rj.run_ensemble(params, n, 0, grid=grid, output=output, precision=precision)  # noqa: E731
    start = time.perf_counter()
    run()
    first = time.perf_counter() - start
    seconds = []
    for _ in range(repeat):
        start = time.perf_counter()
        run()
        seconds.append(time.perf_counter() - start)
    second = min(seconds)
    rate = n * grid.n_steps / second
    xla_ops = xla["flops"] / BLOCK
    return {
        "config": config,
        "precision": precision,
        "jaxpr_float_ops": counts["float"],
        "jaxpr_integer_ops": counts["integer"],
        "jaxpr_transcendentals": counts["transcendental"],
        "jaxpr_ops": counts["float"] + counts["integer"],
        "xla_ops": xla_ops,
        "xla_transcendentals": xla["transcendentals"] / BLOCK,
        "fusion_duplication": xla_ops / max(1.0, counts["float"] + counts["integer"]),
        "n": n,
        "t_final_s": t_final,
        "inner_loop_s": second,
        "inner_loop_repeats_s": seconds,
        "first_call_s": first,
        "rate_realization_steps_per_s": rate,
        "achieved_ops_per_s": xla_ops * rate,
        **peak,
        "fraction_of_peak": xla_ops * rate / peak["peak_ops_per_s"],
    }


# --------------------------------------------------------------- commands (whole process)


def _env(package: Path | None, *paths) -> dict:
    env = dict(os.environ)
    extra = ([str(package)] if package is not None else []) + [str(p) for p in paths]
    if extra:
        env["PYTHONPATH"] = os.pathsep.join([*extra, env.get("PYTHONPATH", "")])
    return env


def _timed(argv: list[str], cwd: str, env=None) -> float:
    start = time.perf_counter()
    subprocess.run(argv, cwd=cwd, env=env, check=True, capture_output=True)
    return time.perf_counter() - start


def _commands(package: Path | None = None) -> dict:
    """The command users run, warm cache (a first run fills it), and the NumPy peer."""
    base = [sys.executable, "-m", "rocket_jax", "ensemble", "--n", "10000", "--t-final", "5"]
    base += ["--slice-times", "1", "2.5", "--no-progress"]
    report = {}
    steps = 10000 * 5000
    with tempfile.TemporaryDirectory() as out:
        for precision in ("float64", "float32"):
            argv = base + ["--precision", precision, "--out", f"{out}/{precision}"]
            cold = _timed(argv, out, _env(package))
            warm = min(_timed(argv, out, _env(package)) for _ in range(2))
            report[f"command_{precision}"] = {
                "first_run_s": cold,
                "warm_s": warm,
                "realization_steps_per_s": steps / warm,
            }
        peer = [sys.executable, "-c", _NUMPY_PEER]
        seconds = _timed(peer, out, _env(package, HERE, ROOT))
        report["numpy_peer"] = {
            "whole_process_s": seconds,
            "realization_steps_per_s": steps / seconds,
        }
    f64, f32 = report["command_float64"], report["command_float32"]
    report["ratios"] = {
        "command_over_numpy": report["numpy_peer"]["whole_process_s"] / f64["warm_s"],
        "float32_over_float64": f64["warm_s"] / f32["warm_s"],
    }
    return report


_NUMPY_PEER = """
import rocket_jax as rj
from peers import model, numpy_vectorized
numpy_vectorized.run(model.constants(rj.presets.paper()), 10000, 1e-3, 5000)
"""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", type=Path)
    parser.add_argument("--n", type=int, default=2000)
    parser.add_argument("--t-final", type=float, default=2.0)
    parser.add_argument("--configs", nargs="+", default=["paper", "examples/finned_gimbal.toml"])
    parser.add_argument("--precisions", nargs="+", default=["float64", "float32"])
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--baseline", type=Path)
    parser.add_argument("--command", action="store_true")
    parser.add_argument("--worker", nargs=5, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker:
        config, precision, n, t_final, repeat = args.worker
        print(json.dumps(_worker(config, precision, int(n), float(t_final), int(repeat))))
        return
    rows = []
    codes = [("this", None)] + ([("baseline", args.baseline)] if args.baseline else [])
    for config in args.configs:
        for precision in args.precisions:
            for code, package in codes:
                row = _run_worker(config, precision, args, package)
                row["code"] = code
                rows.append(row)
                print(
                    f"{code:8s} {config:28s} {precision}  jaxpr {row['jaxpr_ops']:6.0f} ops "
                    f"+ {row['jaxpr_transcendentals']:3.0f} transc.  XLA {row['xla_ops']:6.0f} "
                    f"+ {row['xla_transcendentals']:3.0f} ({row['fusion_duplication']:.2f}x)  "
                    f"{row['rate_realization_steps_per_s']:.3g} r-steps/s  "
                    f"{row['achieved_ops_per_s']:.3g} ops/s of peak {row['peak_ops_per_s']:.3g} "
                    f"({100 * row['fraction_of_peak']:.1f} %)",
                    flush=True,
                )
    report = {"machine": _machine(), "rows": rows}
    if args.command:
        report["commands"] = _commands()
        print(json.dumps(report["commands"], indent=1), flush=True)
        if args.baseline:
            report["baseline_commands"] = _commands(args.baseline)
            print(json.dumps(report["baseline_commands"], indent=1), flush=True)
    if args.json:
        args.json.write_text(json.dumps(report, indent=1) + "\n")


def _run_worker(config: str, precision: str, args, package: Path | None) -> dict:
    argv = [sys.executable, __file__, "--worker", config, precision]
    argv += [str(args.n), str(args.t_final), str(args.repeat)]
    env = dict(os.environ)
    if package is not None:
        env["PYTHONPATH"] = os.pathsep.join([str(package), env.get("PYTHONPATH", "")])
    done = subprocess.run(argv, capture_output=True, text=True, check=True, env=env)
    return json.loads(done.stdout.strip().splitlines()[-1])


def _machine() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return f"{line.split(':', 1)[1].strip()}, {os.cpu_count()} cores"
    except OSError:
        pass
    return f"{os.cpu_count()} cores"


if __name__ == "__main__":
    main()
