"""The persistent compilation cache of the command line (`core._compile_cache`): a second
process loads every program instead of compiling it, and a corrupt or unwritable cache
changes no number and no exit status.

Each case is a process of its own with a cache folder of its own. The three that compile
everything again (corrupt, unwritable, off) run at the same time: each compiles on one
core for most of its run, so side by side they take about the time of one.
"""

import json
import subprocess
import sys

import numpy as np
import pytest

from rocket_jax.core._compile_cache import CACHE_ENV, default_cache_dir, use_compile_cache

ARGS = ["--n", "200", "--dt", "0.005", "--t-final", "1", "--save-every", "20"]
ARGS += ["--slice-times", "0.5", "1", "--no-progress"]

# the command line, with this process's compile totals printed as JSON on stderr's last line
RUN = """
import json, sys
from rocket_jax.core._compile_cache import compile_times, record_compile_times
record_compile_times()
from rocket_jax.cli import main
status = main(sys.argv[1:])
print(json.dumps(compile_times()), file=sys.stderr)
sys.exit(status)
"""


def start(out, cache):
    """The command line's ensemble into `out` with the cache `cache`, started."""
    command = [sys.executable, "-c", RUN, "ensemble", *ARGS, "--out", str(out)]
    command += ["--compile-cache", str(cache)]
    return subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def finish(process):
    """(compile totals, stderr) of a run that `start` started, once it exited with 0."""
    try:
        _, stderr = process.communicate(timeout=600)
    finally:
        process.kill()  # no-op once it has exited
        process.wait()
    assert process.returncode == 0, stderr
    return json.loads(stderr.strip().splitlines()[-1]), stderr


def ensemble(out, cache):
    return finish(start(out, cache))


def outputs(folder):
    out = {}
    for name in ("statistics.npz", "slices.npz", "kept.npz"):
        with np.load(folder / name, allow_pickle=False) as data:
            out.update({f"{name}:{key}": data[key] for key in data.files})
    return out


def assert_same_outputs(a, b):
    got, expected = outputs(a), outputs(b)
    assert got.keys() == expected.keys()
    for key in expected:
        np.testing.assert_array_equal(got[key], expected[key], err_msg=key)


@pytest.fixture(scope="module")
def cold_run(tmp_path_factory):
    """One run into an empty cache folder: (root, compile totals); the cache is root/cache,
    the output root/cold."""
    root = tmp_path_factory.mktemp("cache")
    times, _ = ensemble(root / "cold", root / "cache")
    return root, times


@pytest.mark.slow
def test_second_process_loads_every_program_from_the_cache(cold_run):
    root, cold = cold_run
    assert cold["cache_misses"] > 0 and any((root / "cache").iterdir())
    warm, _ = ensemble(root / "warm", root / "cache")
    assert warm["cache_misses"] == 0 and warm["cache_hits"] == cold["cache_misses"]
    # loading is much cheaper than compiling (measured: 0.5 s against 9 s of compile time)
    assert warm["compile_s"] < 0.5 * cold["compile_s"]
    assert_same_outputs(root / "warm", root / "cold")


@pytest.fixture(scope="module")
def uncached_runs(cold_run):
    """{case: (compile totals, stderr, output folder)} of three runs that find no usable
    cache, side by side: `corrupt` (every entry of the cold run's cache overwritten with
    garbage), `unwritable` (a cache folder under a plain file) and `off`."""
    root, _ = cold_run
    corrupt = root / "corrupt_cache"
    corrupt.mkdir()
    for entry in (root / "cache").iterdir():
        if entry.is_file():
            (corrupt / entry.name).write_bytes(b"not an executable" * 7)
    blocker = root / "a_file"
    blocker.write_text("")
    caches = {"corrupt": corrupt, "unwritable": blocker / "cache", "off": "off"}
    processes = {}
    try:
        for case, cache in caches.items():
            processes[case] = start(root / case, cache)
        return {case: (*finish(process), root / case) for case, process in processes.items()}
    finally:
        for process in processes.values():
            process.kill()
            process.wait()


@pytest.mark.slow
def test_corrupt_cache_entries_are_compiled_again_with_the_same_results(cold_run, uncached_runs):
    root, _ = cold_run
    times, _, out = uncached_runs["corrupt"]
    assert times["cache_hits"] == 0  # nothing usable was loaded
    assert_same_outputs(out, root / "cold")


@pytest.mark.slow
def test_unwritable_cache_folder_is_a_note_not_an_error(cold_run, uncached_runs):
    root, _ = cold_run
    times, stderr, out = uncached_runs["unwritable"]
    assert "compilation cache off" in stderr and times["cache_hits"] == 0
    assert_same_outputs(out, root / "cold")


@pytest.mark.slow
def test_cache_off_uses_no_cache(cold_run, uncached_runs):
    root, _ = cold_run
    times, _, out = uncached_runs["off"]
    assert times["cache_hits"] == 0 and times["cache_misses"] == 0
    assert_same_outputs(out, root / "cold")


@pytest.mark.parametrize(
    "env, expected",
    [
        ({CACHE_ENV: "/some/where"}, "/some/where"),
        ({CACHE_ENV: "off"}, None),
        ({CACHE_ENV: ""}, None),
        ({"XDG_CACHE_HOME": "/xdg"}, "/xdg/rocket_jax/jax"),
        ({"HOME": "/home/user"}, "/home/user/.cache/rocket_jax/jax"),
    ],
)
def test_default_cache_folder(monkeypatch, env, expected):
    for name in (CACHE_ENV, "XDG_CACHE_HOME"):
        monkeypatch.delenv(name, raising=False)
    for name, value in env.items():
        monkeypatch.setenv(name, value)
    folder = default_cache_dir()
    assert (None if folder is None else str(folder)) == expected


def test_use_compile_cache_of_none_is_off():
    assert use_compile_cache(None) is None


def test_no_home_folder_turns_the_default_cache_off(monkeypatch):
    from pathlib import Path

    def no_home():
        raise RuntimeError("Could not determine home directory.")

    for name in (CACHE_ENV, "XDG_CACHE_HOME"):
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setattr(Path, "home", staticmethod(no_home))
    assert default_cache_dir() is None


@pytest.mark.parametrize(
    "argv, expected",
    [
        (["design", "sensitivity", "--compile-cache", "off"], "off"),
        (["design", "--compile-cache", "/x", "area-ratio"], "/x"),
        (["paper", "--compile-cache", "/y"], "/y"),
        (["ensemble"], None),
    ],
)
def test_compile_cache_flag_on_every_command(argv, expected):
    from rocket_jax.cli._main import make_parser

    args = make_parser().parse_args(argv)
    assert getattr(args, "compile_cache", None) == expected
