"""Shared fixtures. Importing rocket_jax enables float64; every test runs in float64.

The suite runs in two processes at once (pytest-xdist, `-n logical` in pyproject.toml), each
on one XLA CPU device, set before JAX is first imported: one device per core keeps both
cores busy, and each ensemble program is compiled once per process, not once per device
(JAX compiles a program separately for every device it runs on). The multi-device path
of the engine is checked in a process of its own with two devices
(`tests/test_same_bits.py`). The test processes, the command-line runs they start and the
notebook kernels share one persistent compilation cache for the session, in a temporary
folder (not the user's): a program compiled once is loaded, not compiled again, by a
later test module (after `jax.clear_caches()`), the other test process, a subprocess or a
kernel. The cache only ever saves or costs time; no number depends on it.
"""

import os
import tempfile

os.environ.setdefault("XLA_FLAGS", "--xla_force_host_platform_device_count=1")
os.environ.setdefault("ROCKET_JAX_CACHE_DIR", tempfile.mkdtemp(prefix="rocket_jax_cache_"))

import gc  # noqa: E402
from pathlib import Path  # noqa: E402

import jax  # noqa: E402
import nbclient  # noqa: E402
import nbformat  # noqa: E402
import pytest  # noqa: E402

import rocket_jax as rj  # noqa: E402
from rocket_jax.core._compile_cache import (  # noqa: E402
    CACHE_ENV,
    chosen_cache_dir,
    use_compile_cache,
)

assert jax.config.jax_enable_x64, "rocket_jax must enable float64"

CACHE = use_compile_cache(chosen_cache_dir(os.environ[CACHE_ENV]))
"""The session's compilation cache folder, in use from the first compilation on (`None`
where `ROCKET_JAX_CACHE_DIR` turns it off)."""
KERNEL_CACHE_ENV = {
    "JAX_COMPILATION_CACHE_DIR": str(CACHE),
    "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS": "0",
    "JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES": "0",
}
"""JAX's own settings for the same cache, for notebook kernels (JAX reads them from the
environment at import; the command line sets them with `use_compile_cache`)."""


LONGEST_MODULES_FIRST = (
    "test_design.py",
    "test_paper.py",
    "test_dask.py",
    "test_tuning.py",
    "test_control.py",
    "test_same_bits.py",
    "test_aero_runs.py",
    "test_dispersion.py",
    "test_attribution.py",
    "test_sideload.py",
    "test_checkpoint.py",
    "test_cli.py",
    "test_ensemble.py",
    "test_compile_cache.py",
    "test_aero.py",
    "test_integrate.py",
    "test_authority.py",
    "test_bench_peers.py",
    "test_cli_fuzz.py",
)
"""The modules that took longest in a full run (`--durations=0`, summed per module),
longest first, except that `test_dask.py` (the longest) comes after `test_design.py`
and `test_paper.py`. The two test
processes take whole modules (`--dist loadfile`) in collection order, two each to
begin with, then the next as each finishes one; pyproject.toml's
`--no-loadscope-reorder` keeps xdist from sorting the modules by their number of tests
instead (it did, and this order had no effect). Handing out the long modules first keeps
one process from starting a long module when the other is nearly done, and
`test_dask.py`, which runs programs of `test_design.py` and `test_paper.py` on a
cluster, starts when one of them is done, not beside both: in the measured run its
design-gradient test took 38 s, against 77 to 99 s when both processes compiled that
reverse-mode program at once. It orders the modules only: no result depends on it."""


def pytest_collection_modifyitems(config, items):
    """Collect the `LONGEST_MODULES_FIRST` modules first, in that order, then the rest in
    their usual order (each module's own tests keep theirs)."""
    rank = {name: k for k, name in enumerate(LONGEST_MODULES_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))


@pytest.fixture(autouse=True, scope="module")
def _release_compiled_programs():
    """Drop every compiled program after each test module. XLA's JIT code takes memory
    maps: one dispersion block program held about 600 (measured with /proc/self/maps:
    1072 -> 1666, and 539 after `jax.clear_caches()`). The kernel allows 65 530 per
    process (vm.max_map_count), and whole test sessions segfaulted inside XLA (compile,
    cache read and cache write) late in the run. Later modules load what they share
    from the persistent cache (`CACHE`)."""
    yield
    jax.clear_caches()
    gc.collect()


@pytest.fixture(scope="session")
def paper():
    return rj.presets.paper()


@pytest.fixture(scope="session")
def literal():
    return rj.presets.literal()


@pytest.fixture(scope="session")
def run_notebook():
    """`run_notebook(name, env)`: execute notebooks/<name> in a fresh kernel with the
    environment variables `env` set for its duration (and the session's compilation
    cache, so that the kernel loads the programs the tests compiled)."""
    root = Path(__file__).resolve().parents[1] / "notebooks"

    def run(name: str, env: dict) -> None:
        env = ({} if CACHE is None else KERNEL_CACHE_ENV) | env
        notebook = nbformat.read(root / name, as_version=4)
        old = {key: os.environ.get(key) for key in env}
        os.environ.update(env)
        try:
            nbclient.NotebookClient(notebook, timeout=900, kernel_name="python3").execute()
        finally:
            for key, value in old.items():
                if value is None:
                    os.environ.pop(key, None)
                else:
                    os.environ[key] = value

    return run


def assert_float32_normals_round_float64(single, double):
    """`single` (float32) are the standard normals `double` (float64) from the same random
    bits with the uniform u truncated to float32's 23 bits (at most 2^-22 in u on
    [-1, 1), i.e. below sqrt(2 pi) exp(x^2 / 2) 2^-22 in x = sqrt(2) erfinv(u)) and
    float32 rounding: within that bound everywhere, and mostly the same number."""
    import math

    import numpy as np

    assert single.dtype == np.float32 and double.dtype == np.float64
    bound = math.sqrt(2 * math.pi) * np.exp(double**2 / 2) * 2.0**-22 + 1e-6 * (1 + np.abs(double))
    assert np.all(np.abs(single - double) <= bound)
    assert np.median(np.abs(single - double)) < 1e-6
