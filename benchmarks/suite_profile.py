"""Where the test suite's time goes: XLA compiles, per test and per program.

A pytest plugin and its report. Each test process records JAX's monitoring events
(tracing, lowering to MLIR, XLA compile or cache load, cache hits and misses) against the
test that caused them, and every compile over one second with the jitted function's name
and whether the persistent cache had it; at the end of the session it writes one JSON
file per process. The report sums them per module and lists the programs compiled
(cache misses over 1 s) by function. Subprocesses (the command line started as a
process, notebooks, Dask workers) are not seen.

    PYTHONPATH=benchmarks python -m pytest -p suite_profile   # writes suite_profile/*.json
    python benchmarks/suite_profile.py suite_profile          # the report

`ROCKET_JAX_SUITE_PROFILE` names the folder (default `suite_profile` in the working
directory); start from an empty one, since the report reads every JSON file in it.
The suite's timings themselves come from pytest's `--durations=0`.
"""

from __future__ import annotations

import collections
import json
import os
import sys
from pathlib import Path

FOLDER_ENV = "ROCKET_JAX_SUITE_PROFILE"
BIG_S = 1.0
"""Compiles longer than this [s] are listed one by one."""

_current = {"test": "<collection>", "cache": None}
_names: dict = {}
"""JAX's monitoring events by the names `core._compile_cache.compile_times()` gives them
(filled when the plugin starts: importing the package here would import JAX before the
suite's conftest has set its environment)."""
_totals: dict = collections.defaultdict(lambda: collections.defaultdict(float))
_big: list = []


def _on_duration(event: str, seconds: float, **kwargs) -> None:
    name = _names.get(event)
    if name not in ("trace_s", "lower_s", "compile_s"):
        return
    _totals[_current["test"]][name] += seconds
    if name == "compile_s":
        _totals[_current["test"]]["compiles"] += 1
        if seconds > BIG_S:
            _big.append([_current["test"], kwargs.get("fun_name"), seconds, _current["cache"]])
        _current["cache"] = None


def _on_event(event: str, **_) -> None:
    name = _names.get(event)
    if name in ("cache_hits", "cache_misses"):
        _totals[_current["test"]][name] += 1
        _current["cache"] = name


def pytest_configure(config) -> None:
    import jax

    from rocket_jax.core._compile_cache import _COUNTS, _EVENTS

    _names.update(_EVENTS | _COUNTS)
    jax.monitoring.register_event_duration_secs_listener(_on_duration)
    jax.monitoring.register_event_listener(_on_event)


def pytest_runtest_logstart(nodeid, location) -> None:
    _current["test"] = nodeid


def pytest_sessionfinish(session) -> None:
    folder = Path(os.environ.get(FOLDER_ENV, "suite_profile"))
    folder.mkdir(parents=True, exist_ok=True)
    record = {"tests": {k: dict(v) for k, v in _totals.items()}, "big": _big}
    (folder / f"{os.getpid()}.json").write_text(json.dumps(record))


def report(folder: Path) -> str:
    """The per-module sums and the programs compiled, as text."""
    tests, big = {}, []
    for path in sorted(folder.glob("*.json")):
        record = json.loads(path.read_text())
        tests.update(record["tests"])
        big += record["big"]
    modules = collections.defaultdict(lambda: collections.defaultdict(float))
    for test, sums in tests.items():
        for name, value in sums.items():
            modules[test.split("::")[0]][name] += value
    lines = ["compile_s  trace_s  lower_s  compiles  misses  module"]
    for module, s in sorted(modules.items(), key=lambda kv: -kv[1]["compile_s"]):
        lines.append(
            f"{s['compile_s']:9.1f} {s['trace_s']:8.1f} {s['lower_s']:8.1f} "
            f"{s['compiles']:9.0f} {s['cache_misses']:7.0f}  {module}"
        )
    compiled = [b for b in big if b[3] == "cache_misses"]
    by_function = collections.defaultdict(list)
    for _, function, seconds, _ in compiled:
        by_function[function].append(seconds)
    lines += [
        "",
        f"programs compiled in over {BIG_S:g} s: {len(compiled)}, "
        f"{sum(b[2] for b in compiled):.1f} s",
        "seconds  count  function",
    ]
    for function, times in sorted(by_function.items(), key=lambda kv: -sum(kv[1])):
        lines.append(f"{sum(times):7.1f} {len(times):6d}  {function}")
    return "\n".join(lines)


if __name__ == "__main__":
    print(report(Path(sys.argv[1] if len(sys.argv) > 1 else "suite_profile")))
