"""Ensemble throughput of rocket_jax and of its peers, side by side (paper preset, float64).

Usage:
    python benchmarks/bench_ensemble.py [--n 100 1000 10000 100000] [--t-final 25]
        [--largest-t-final 2.5] [--dt 0.001] [--temporal per_step ou]
        [--peers numpy loop numba rocketpy] [--peer-max-n 100000] [--loop-n 2]
        [--rocketpy-n 5] [--json out/bench_ensemble.json] [--plot out/bench_ensemble.png]
    python benchmarks/bench_ensemble.py --from-json out/bench_ensemble.json --plot out/x.png

Every measurement runs in its own subprocess, so that its peak resident memory
(`ru_maxrss`) is its own. rocket_jax: `run_ensemble` (statistics only: no time slices,
no kept trajectories) is called twice; the second call is timed, the first minus the
second estimates the compile time. Each row also says whether every statistic of the
timed run is finite and how many realizations were flagged (`all_finite`, `n_faulty`):
the no-NaN check at N = 10 000 and 100 000, too large for the test suite. One XLA CPU
device per core, blocks dispatched from one thread per device (`rocket_jax.ensemble`).
The largest N flies `--largest-t-final` seconds instead of `--t-final` (said in the
output); throughput of a fixed-step scheme does not depend on the flight time.

Peers (`benchmarks/peers/`, the same model and parameters, per-step random side load):
`numpy` vectorised over realizations, `numba` (`@njit(parallel=True)`, compile timed
apart), both for N up to `--peer-max-n`; `loop`, one realization at a time in plain
Python (timed on `--loop-n` realizations: its cost is linear in N); `rocketpy`, the
comparable deterministic rocket (timed on `--rocketpy-n` flights). Ratios are
peer time / rocket_jax time at equal N (rocket_jax `per_step`), from throughputs.

Prints a table and one JSON object (also written to `--json`); `--plot` draws wall time
of N realizations of a `--t-final` flight against N.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
PEERS = ("numpy", "loop", "numba", "rocketpy")


# ------------------------------------------------------------------ workers (subprocess)


def _cpu_name() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "CPU"


def _peak_rss_mib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _worker_ours(
    n: int, t_final: float, dt: float, temporal: str, output="stats", precision="float64"
) -> dict:
    import jax
    import numpy as np

    jax.config.update("jax_num_cpu_devices", os.cpu_count())
    import rocket_jax as rj

    model = {"per_step": rj.PerStep, "ou": rj.OrnsteinUhlenbeck}[temporal]()
    if output == "stats":  # statistics only
        kept = rj.EnsembleOutput(slice_times=(), keep=())
    else:  # what `rocket-jax ensemble` keeps by default: the paper's slices, realization 0
        slices = tuple(t for t in (1.0, 2.5, 7.0, 15.0, 25.0) if t <= t_final)
        kept = rj.EnsembleOutput(slice_times=slices, keep=(0,))
    kwargs = dict(
        grid=rj.TimeGrid(dt=dt, t_final=t_final),
        side_load=rj.SideLoadSpec(temporal=model),
        output=kept,
    )
    if precision != "float64":
        kwargs["precision"] = precision
    params = rj.presets.paper()
    start = time.perf_counter()
    rj.run_ensemble(params, n, 0, **kwargs)
    first = time.perf_counter() - start
    start = time.perf_counter()
    result = rj.run_ensemble(params, n, 0, **kwargs)
    run = time.perf_counter() - start
    statistics = (result.mean, result.std, result.min, result.max)
    return {
        "run_s": run,
        "compile_s": max(first - run, 0.0),
        "devices": jax.device_count(),
        "all_finite": all(bool(np.all(np.isfinite(a))) for a in statistics),
        "n_faulty": int(result.n_faulty),
    }


def _worker_opcount(dt: float, precision: str) -> dict:
    """XLA's operation count (`cost_analysis`) of one realization-step of the compiled
    scan body: one RK4 step plus the side-load sample of the next step, vmapped over a
    block of realizations whose side-load models are prepared outside the program; the
    cost of the initial sample alone is subtracted. Works on this checkout and on older
    ones (`--baseline`)."""
    import contextlib

    import jax
    import jax.numpy as jnp

    import rocket_jax as rj
    from rocket_jax.integrate import _flight as flight
    from rocket_jax.model._separation import engine_state

    block = 100
    params, spec = rj.presets.paper(), rj.SideLoadSpec()
    context = contextlib.nullcontext() if precision == "float64" else jax.enable_x64(False)
    with context:
        if precision != "float64":
            from rocket_jax.core._precision import cast_inputs

            params = cast_inputs(params, precision)
        nozzle_exit = jax.jit(engine_state)(params)
        step_dt = jnp.asarray(dt)
        key = jax.random.PRNGKey(0)
        models = jax.jit(jax.vmap(lambda i: spec.realization(key, i).prepare(params, step_dt)))(
            jnp.arange(block)
        )
        one_step = lambda m: flight.step_function(params, m, nozzle_exit, step_dt)  # noqa: E731
        start = lambda m: flight.initial_carry(m, rj.State.at_rest(), params, step_dt)  # noqa: E731

        def cost(fn):
            analysis = jax.jit(jax.vmap(fn)).lower(models).compile().cost_analysis()
            analysis = analysis[0] if isinstance(analysis, list) else analysis
            return analysis.get("flops", 0.0), analysis.get("transcendentals", 0.0)

        both = cost(lambda m: one_step(m)(start(m), 0)[0])
        sample = cost(start)
    return {
        "precision": precision,
        "flops_per_realization_step": (both[0] - sample[0]) / block,
        "transcendentals_per_realization_step": (both[1] - sample[1]) / block,
        "run_s": 1.0,
    }


# the command line as users run it, with the process's compile totals (JAX's monitoring
# events) printed as the last line of stderr; independent of rocket_jax's version
_COMMAND = """
import json, sys, time
import jax
totals = dict(trace_s=0.0, lower_s=0.0, compile_s=0.0, cache_hits=0, cache_misses=0)
names = {"/jax/core/compile/jaxpr_trace_duration": "trace_s",
         "/jax/core/compile/jaxpr_to_mlir_module_duration": "lower_s",
         "/jax/core/compile/backend_compile_duration": "compile_s"}
counts = {"/jax/compilation_cache/cache_hits": "cache_hits",
          "/jax/compilation_cache/cache_misses": "cache_misses"}
def on_duration(event, seconds, **_):
    if event in names:
        totals[names[event]] += seconds
def on_event(event, **_):
    if event in counts:
        totals[counts[event]] += 1
jax.monitoring.register_event_duration_secs_listener(on_duration)
jax.monitoring.register_event_listener(on_event)
from rocket_jax.cli import main
status = main(sys.argv[1:])
print(json.dumps(totals), file=sys.stderr)
sys.exit(status)
"""


def _run_command(argv: list[str], cache: Path | None, package: Path | None = None) -> dict:
    """Run `rocket-jax *argv` as a whole process (cache folder `cache`, or off) and
    return its wall time, the compile totals and, for an ensemble, its summary's run time."""
    env = _worker_env(package)
    env["ROCKET_JAX_CACHE_DIR"] = str(cache) if cache is not None else "off"
    start = time.perf_counter()
    done = subprocess.run(  # from the output's parent: not this checkout's package folder
        [sys.executable, "-c", _COMMAND, *argv],
        capture_output=True,
        text=True,
        env=env,
        cwd=Path(argv[argv.index("--out") + 1]).parent,
    )
    wall = time.perf_counter() - start
    if done.returncode:
        raise RuntimeError(f"rocket-jax {' '.join(argv)} failed:\n{done.stderr[-3000:]}")
    result = {"command": "rocket-jax " + " ".join(argv), "process_wall_s": round(wall, 2)}
    result.update(json.loads(done.stderr.strip().splitlines()[-1]))
    out = Path(argv[argv.index("--out") + 1])
    if (out / "summary.json").exists() and argv[0] == "ensemble":
        summary = json.loads((out / "summary.json").read_text())
        result["run_wall_s"] = summary["wall_time_s"]
        result["run_realization_steps_per_s"] = summary["realization_steps_per_s"]
    print(f"  {result}", file=sys.stderr, flush=True)
    return result


def _gradients(t_final: float, dt: float) -> dict:
    """`bench_grad.py --n 50` (forward, forward mode, reverse mode) in its own process."""
    command = [sys.executable, str(HERE / "bench_grad.py"), "--n", "50"]
    command += ["--t-final", f"{t_final:g}", "--dt", f"{dt:g}"]
    done = subprocess.run(command, capture_output=True, text=True, env=_worker_env())
    if done.returncode:
        raise RuntimeError(f"bench_grad.py failed:\n{done.stderr[-3000:]}")
    result = json.loads(done.stdout)
    print(f"  gradients: {result['runs']}", file=sys.stderr, flush=True)
    return result


def _user_paths(args) -> dict:
    """Issue 13's targets, side by side: the API path (statistics only, and with the
    command line's default slices and kept trajectory), float32, the NumPy peer, the
    compiled operation count, and the commands as whole processes with a cold and a
    warm compilation cache; with `--baseline`, another checkout measured the same way."""
    import tempfile

    n, t_final, dt = args.user_n, args.t_final, args.dt
    work = Path(tempfile.mkdtemp(prefix="bench_user_paths_"))
    versions = {"this": None}
    if args.baseline is not None:
        versions["baseline"] = args.baseline
    report: dict = {"n": n, "t_final_s": t_final, "dt_s": dt, "versions": {}}
    for name, package in versions.items():
        rows = {}
        rows["api_stats_only"] = _measure("ours", n, t_final, dt, package=package, label="api")
        rows["api_cli_defaults"] = _measure(
            "ours", n, t_final, dt, output="cli", package=package, label="api+slices+keep"
        )
        if name == "this":
            rows["api_stats_only_float32"] = _measure(
                "ours", n, t_final, dt, precision="float32", label="api float32"
            )
            rows["opcount_float32"] = _measure("opcount", 1, dt, dt, precision="float32")
        rows["opcount_float64"] = _measure("opcount", 1, dt, dt, package=package)
        cache = work / f"cache_{name}"
        ensemble = ["ensemble", "--n", str(n), "--t-final", f"{t_final:g}", "--no-progress"]
        small = ["ensemble", "--n", "200", "--t-final", "2", "--slice-times", "1"]
        small += ["--no-progress"]
        for run in ("cold", "warm"):
            rows[f"cli_ensemble_{run}"] = _run_command(
                [*ensemble, "--out", str(work / f"ens_{name}_{run}")], cache, package
            )
            rows[f"cli_small_{run}"] = _run_command(
                [*small, "--out", str(work / f"small_{name}_{run}")], cache, package
            )
            if args.paper:
                rows[f"cli_paper_{run}"] = _run_command(
                    ["paper", "--no-progress", "--out", str(work / f"paper_{name}_{run}")],
                    cache,
                    package,
                )
        report["versions"][name] = rows
    if "numpy" in args.peers:
        report["numpy_peer"] = _measure("numpy", n, t_final, dt)
    if args.grad:
        report["gradients"] = _gradients(t_final, dt)
    this = report["versions"]["this"]
    stats = this["api_stats_only"]["realization_steps_per_s"]
    report["ratios"] = {
        "cli_defaults_over_stats_only_api": this["api_cli_defaults"]["realization_steps_per_s"]
        / stats,
        "cli_command_run_over_stats_only_api": this["cli_ensemble_warm"][
            "run_realization_steps_per_s"
        ]
        / stats,
        "float32_over_float64": this["api_stats_only_float32"]["realization_steps_per_s"] / stats,
    }
    if "numpy_peer" in report:
        report["ratios"]["ours_over_numpy"] = (
            stats / report["numpy_peer"]["realization_steps_per_s"]
        )
    return report


def _worker_peer(peer: str, n: int, t_final: float, dt: float) -> dict:
    from peers import model

    import rocket_jax as rj

    constants = model.constants(rj.presets.paper())
    steps = round(t_final / dt)
    compile_s = 0.0
    if peer == "rocketpy":
        from peers import rocketpy_flight

        thrust = rocketpy_flight.sea_level_thrust(rj.presets.paper())
        rocketpy_flight.fly(constants, t_final, thrust)  # imports and caches
        start = time.perf_counter()
        altitudes = [rocketpy_flight.fly(constants, t_final, thrust)[1] for _ in range(n)]
        return {"run_s": time.perf_counter() - start, "compile_s": 0.0, "altitude_m": altitudes[0]}
    if peer == "numba":
        from peers import numba_parallel as runner

        start = time.perf_counter()
        runner.run(constants, 2, dt, 2)
        compile_s = time.perf_counter() - start
    else:
        from peers import numpy_vectorized, python_loop

        runner = numpy_vectorized if peer == "numpy" else python_loop
    start = time.perf_counter()
    runner.run(constants, n, dt, steps)
    return {"run_s": time.perf_counter() - start, "compile_s": compile_s}


def _worker_env(package: Path | None = None) -> dict:
    """The environment of a worker: the peers importable and, with `package`, that
    checkout of rocket_jax first on the path (a baseline measured beside this one)."""
    paths = [str(HERE), os.environ.get("PYTHONPATH", "")]
    if package is not None:
        paths.insert(0, str(package))
    return dict(os.environ, PYTHONPATH=os.pathsep.join(paths))


def _measure(
    kind: str,
    n: int,
    t_final: float,
    dt: float,
    temporal: str = "per_step",
    output: str = "stats",
    precision: str = "float64",
    package: Path | None = None,
    label: str | None = None,
) -> dict:
    command = [sys.executable, __file__, "--worker", kind, str(n), str(t_final), str(dt), temporal]
    command += [output, precision]
    done = subprocess.run(
        command, capture_output=True, text=True, env=_worker_env(package), check=False
    )
    if done.returncode:
        raise RuntimeError(f"{kind} N={n} failed:\n{done.stderr[-3000:]}")
    result = json.loads(done.stdout.strip().splitlines()[-1])
    steps = round(t_final / dt)
    result.update(
        {
            "code": label or (kind if kind != "ours" else f"rocket_jax {temporal}"),
            "n": n,
            "t_final_s": t_final,
            "steps": steps,
            "realization_steps_per_s": n * steps / result["run_s"],
        }
    )
    print(
        f"  {result['code']:<20} N={n:<7} T={t_final:<5g} run {result['run_s']:9.2f} s  "
        f"{result['realization_steps_per_s']:10.3e} r-steps/s  "
        f"peak {result['peak_rss_mib']:7.0f} MiB",
        file=sys.stderr,
        flush=True,
    )
    return result


# -------------------------------------------------------------------------- the report


def _ratios(rows: list[dict], ns: list[int]) -> list[dict]:
    """Peer time / rocket_jax per_step time at equal N, from throughputs."""
    ours = {r["n"]: r for r in rows if r["code"] == "rocket_jax per_step"}
    per_realization = {}
    for r in rows:  # loop and RocketPy: cost linear in N, measured on a few realizations
        if r["code"] in ("loop", "rocketpy"):
            per_realization[r["code"]] = r["realization_steps_per_s"]
    table = []
    for n in ns:
        if n not in ours:
            continue
        row = {"n": n, "rocket_jax_per_step_r_steps_per_s": ours[n]["realization_steps_per_s"]}
        for peer in PEERS:
            match = [r for r in rows if r["code"] == peer and r["n"] == n]
            rate = match[0]["realization_steps_per_s"] if match else per_realization.get(peer)
            row[f"vs_{peer}"] = ours[n]["realization_steps_per_s"] / rate if rate else None
        table.append(row)
    return table


def _print_table(ratios: list[dict]) -> None:
    header = f"{'N':>8} {'rocket_jax r-steps/s':>21}" + "".join(f" {'x ' + p:>11}" for p in PEERS)
    print(header)
    for row in ratios:
        cells = "".join(
            f" {row[f'vs_{p}']:11.2f}" if row[f"vs_{p}"] is not None else f" {'-':>11}"
            for p in PEERS
        )
        print(f"{row['n']:>8} {row['rocket_jax_per_step_r_steps_per_s']:21.3e}{cells}")


def _plot(rows: list[dict], t_final: float, dt: float, path: Path, machine: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    steps = round(t_final / dt)
    fig, ax = plt.subplots(figsize=(7, 4.5))
    codes = sorted({r["code"] for r in rows}, key=lambda c: (not c.startswith("rocket_jax"), c))
    all_n = sorted({r["n"] for r in rows if r["code"].startswith("rocket_jax")})
    for code in codes:
        mine = sorted((r for r in rows if r["code"] == code), key=lambda r: r["n"])
        if code in ("loop", "rocketpy"):  # linear in N: the measured per-realization cost
            rate = mine[0]["realization_steps_per_s"]
            ax.plot(all_n, [n * steps / rate for n in all_n], "--", label=f"{code} (x N)")
            continue
        ax.plot(
            [r["n"] for r in mine],
            [r["n"] * steps / r["realization_steps_per_s"] for r in mine],
            "o-",
            label=code,
        )
    shorter = sorted({r["t_final_s"] for r in rows if r["t_final_s"] != t_final})
    if shorter:
        ax.annotate(
            f"points at t_final = {', '.join(f'{t:g}' for t in shorter)} s scaled to {t_final:g} s",
            (0.99, 0.02),
            xycoords="axes fraction",
            ha="right",
            fontsize=7,
        )
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("realizations N")
    ax.set_ylabel(f"wall time for N flights of {t_final:g} s at dt = {dt:g} s [s]")
    ax.set_title(f"Ensemble cost, paper preset, float64 ({machine})", fontsize=9)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, nargs="+", default=[100, 1000, 10000, 100000])
    parser.add_argument("--t-final", type=float, default=25.0)
    parser.add_argument("--largest-t-final", type=float, default=2.5)
    parser.add_argument("--dt", type=float, default=1e-3)
    parser.add_argument(
        "--temporal", nargs="+", choices=["per_step", "ou"], default=["per_step", "ou"]
    )
    parser.add_argument("--peers", nargs="*", choices=PEERS, default=list(PEERS))
    parser.add_argument("--peer-max-n", type=int, default=100000)
    parser.add_argument("--loop-n", type=int, default=2)
    parser.add_argument("--rocketpy-n", type=int, default=5)
    parser.add_argument("--json", type=Path, default=None)
    parser.add_argument("--from-json", type=Path, default=None, help="re-render a run's JSON")
    parser.add_argument("--plot", type=Path, default=None)
    parser.add_argument(
        "--user-paths",
        action="store_true",
        help="measure what users run instead (issue 13): API with and without slices and "
        "kept trajectories, float32, the commands as whole processes (cold and warm "
        "compilation cache), the compiled operation count, the NumPy peer, at --user-n",
    )
    parser.add_argument("--user-n", type=int, default=10000)
    parser.add_argument("--paper", action="store_true", help="with --user-paths: time paper")
    parser.add_argument(
        "--grad",
        action="store_true",
        help="with --user-paths: also run bench_grad.py --n 50 (reverse mode against forward)",
    )
    parser.add_argument(
        "--baseline",
        type=Path,
        default=None,
        help="with --user-paths: a checkout of an earlier rocket_jax measured the same way",
    )
    args = parser.parse_args()
    if args.user_paths:
        report = _user_paths(args)
        report["machine"] = f"{_cpu_name()}, {os.cpu_count()} cores, {platform.machine()}"
        text = json.dumps(report, indent=2)
        print(text)
        if args.json:
            args.json.parent.mkdir(parents=True, exist_ok=True)
            args.json.write_text(text + "\n")
        return

    if args.from_json:  # re-render the table and plot of an earlier run
        report = json.loads(args.from_json.read_text())
        _print_table(report["ratios_peer_time_over_ours"])
        if args.plot:
            _plot(
                report["results"], report["t_final_s"], report["dt_s"], args.plot, report["machine"]
            )
        return
    ns = sorted(args.n)
    machine = f"{_cpu_name()}, {os.cpu_count()} cores, {platform.machine()}"
    rows = []
    for n in ns:
        t_final = args.largest_t_final if n == ns[-1] and len(ns) > 1 else args.t_final
        for temporal in args.temporal:
            rows.append(_measure("ours", n, t_final, args.dt, temporal))
        for peer in ("numpy", "numba"):
            if peer in args.peers and n <= args.peer_max_n:
                rows.append(_measure(peer, n, t_final, args.dt))
    if "loop" in args.peers:
        rows.append(_measure("loop", args.loop_n, args.t_final, args.dt))
    if "rocketpy" in args.peers:
        rows.append(_measure("rocketpy", args.rocketpy_n, args.t_final, args.dt))

    ratios = _ratios(rows, ns)
    _print_table(ratios)
    report = {
        "benchmark": "ensemble throughput vs peers",
        "machine": machine,
        "python": platform.python_version(),
        "dt_s": args.dt,
        "t_final_s": args.t_final,
        "largest_n_t_final_s": args.largest_t_final if len(ns) > 1 else args.t_final,
        "dtype": "float64",
        "results": rows,
        "ratios_peer_time_over_ours": ratios,
    }
    text = json.dumps(report, indent=2)
    print(text)
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(text + "\n")
    if args.plot:
        args.plot.parent.mkdir(parents=True, exist_ok=True)
        _plot(rows, args.t_final, args.dt, args.plot, machine)


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == "--worker":
        kind, n, t_final, dt, temporal, output, precision = sys.argv[2:9]
        n, t_final, dt = int(n), float(t_final), float(dt)
        if kind == "ours":
            out = _worker_ours(n, t_final, dt, temporal, output, precision)
        elif kind == "opcount":
            out = _worker_opcount(dt, precision)
        else:
            out = _worker_peer(kind, n, t_final, dt)
        out["peak_rss_mib"] = _peak_rss_mib()
        print(json.dumps(out))
    else:
        main()
