"""JAX's persistent compilation cache: compile once per machine, not once per process.

The command line turns it on by default (`docs/compile-cache.md`):
compiled executables go to a per-user folder and a later process with the same program,
JAX version and device configuration loads them instead of compiling again. The cache
only ever costs or saves time: JAX recompiles when an entry is missing or unreadable, and
a folder that cannot be created or written turns the cache off with a one-line note.
"""

from __future__ import annotations

import os
import sys
import tempfile
from pathlib import Path

import jax

CACHE_ENV = "ROCKET_JAX_CACHE_DIR"
"""Environment variable naming the cache folder; `off` (or empty) turns the cache off."""
OFF = "off"


def chosen_cache_dir(choice: str | None) -> Path | None:
    """The folder `choice` names (`--compile-cache`): `None` (off) for `off` or empty,
    `default_cache_dir()` when no choice was made (`choice` is `None`)."""
    if choice is None:
        return default_cache_dir()
    return None if choice.strip().lower() in ("", OFF) else Path(choice).expanduser()


def default_cache_dir() -> Path | None:
    """The cache folder the command line uses unless told otherwise: `$ROCKET_JAX_CACHE_DIR`
    if set (`None` when it is `off` or empty), else `$XDG_CACHE_HOME/rocket_jax/jax`,
    else `~/.cache/rocket_jax/jax`."""
    value = os.environ.get(CACHE_ENV)
    if value is not None:
        return chosen_cache_dir(value)
    base = os.environ.get("XDG_CACHE_HOME")
    if not base:
        try:
            base = Path.home() / ".cache"
        except RuntimeError:  # no home folder (e.g. a container user without one): off
            return None
    return Path(base) / "rocket_jax" / "jax"


def _writable(folder: Path) -> str | None:
    """`None` if `folder` exists (or was created) and takes a file, else why not."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=folder, prefix=".probe-"):
            pass
    except OSError as error:
        return error.strerror or str(error)
    return None


def use_compile_cache(folder: str | os.PathLike | None) -> Path | None:
    """Compile into, and load executables from, `folder`; `None` leaves the cache off.

    Call it before JAX compiles anything: JAX opens its cache once per process, so a
    later call cannot move or close a cache already in use. Every program is cached,
    however fast it compiled (the block programs of an ensemble take seconds, the small
    helpers tens of milliseconds, and together they are what a second process would
    otherwise pay).

    **Returns:** the folder in use, or `None` (off, or the folder cannot be written: then
    a one-line note goes to stderr and the run goes on without the cache).
    """
    if folder is None:
        return None
    folder = Path(folder).expanduser()
    problem = _writable(folder)
    if problem is not None:
        print(
            f"rocket-jax: note: compilation cache off ({folder}: {problem}); "
            "programs compile as usual",
            file=sys.stderr,
        )
        return None
    jax.config.update("jax_compilation_cache_dir", str(folder))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    return folder


_EVENTS = {
    "/jax/core/compile/jaxpr_trace_duration": "trace_s",
    "/jax/core/compile/jaxpr_to_mlir_module_duration": "lower_s",
    "/jax/core/compile/backend_compile_duration": "compile_s",
}
_COUNTS = {
    "/jax/compilation_cache/cache_hits": "cache_hits",
    "/jax/compilation_cache/cache_misses": "cache_misses",
}
_totals: dict[str, float] = {}


_EVENT_COUNTS = {
    "/jax/core/compile/jaxpr_trace_duration": "traces",
    "/jax/core/compile/backend_compile_duration": "compiles",
}


def _on_duration(event: str, seconds: float, **_) -> None:
    if event in _EVENTS:
        _totals[_EVENTS[event]] = _totals.get(_EVENTS[event], 0.0) + seconds
    if event in _EVENT_COUNTS:
        _totals[_EVENT_COUNTS[event]] = _totals.get(_EVENT_COUNTS[event], 0) + 1


def _on_event(event: str, **_) -> None:
    if event in _COUNTS:
        _totals[_COUNTS[event]] = _totals.get(_COUNTS[event], 0) + 1


def record_compile_times() -> None:
    """Start adding up, for this process, the seconds JAX spends tracing (`trace_s`),
    lowering (`lower_s`) and compiling or loading from the cache (`compile_s`), how many
    programs were traced (`traces`, nested ones included) and compiled or loaded
    (`compiles`), and the persistent-cache hits and misses; read them with
    `compile_times()`. Idempotent."""
    if not _totals:
        _totals.update(
            trace_s=0.0,
            lower_s=0.0,
            compile_s=0.0,
            traces=0,
            compiles=0,
            cache_hits=0,
            cache_misses=0,
        )
        jax.monitoring.register_event_duration_secs_listener(_on_duration)
        jax.monitoring.register_event_listener(_on_event)


def compile_times() -> dict[str, float]:
    """The totals since `record_compile_times()` (empty before it)."""
    return dict(_totals)
