"""The same bits on every machine configuration: a dispersed ensemble, its variance
attribution and a forward-mode design study (`tests/same_bits_probe.py`) give identical
numbers in this process (one XLA device, every core) and in a process pinned to one
core; the ensemble also in one with two XLA devices. Before the fixed-order block
reductions (`core._summation`) the pinned process differed by up to 5.5e-10 relative in
the stds and in the sign of a zero minimum. The Dask tests check workers pinned to one
core each against this process (`tests/test_dask.py`).
"""

import importlib.util
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import CACHE, KERNEL_CACHE_ENV

PROBE = Path(__file__).with_name("same_bits_probe.py")
CORES = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else []


@pytest.fixture(scope="module")
def here() -> dict:
    """The probe's numbers computed in this process (its programs then in the cache)."""
    spec = importlib.util.spec_from_file_location("same_bits_probe", PROBE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.numbers()


def probe(out: Path, *, cores=None, devices: int = 1) -> dict:
    """The probe's numbers from a fresh process on `cores` (default: this process's)
    with `devices` XLA CPU devices, using the session's compilation cache."""
    env = os.environ | ({} if CACHE is None else KERNEL_CACHE_ENV)
    env["XLA_FLAGS"] = f"--xla_force_host_platform_device_count={devices}"
    command = [sys.executable, str(PROBE), str(out)]
    if cores is not None:
        command = ["taskset", "-c", ",".join(map(str, cores)), *command]
    subprocess.run(command, check=True, env=env, capture_output=True, timeout=600)
    with np.load(out) as data:
        return {name: data[name] for name in data.files}


def assert_same_bits(run: dict, reference: dict) -> None:
    """Every number of `run` has the bits of `reference`'s; a run with one device has
    them all, one with more the ensemble's."""
    assert len(reference) == 1 + 7 + 7 + 5  # devices, ensemble, attribution, 5 objectives
    others = {key for key in reference if key.startswith(("design.", "attribution."))}
    expected = reference.keys() - (others if int(run["devices"]) > 1 else set())
    assert run.keys() == expected
    differing = [
        key
        for key in expected
        if key != "devices" and reference[key].tobytes() != run[key].tobytes()
    ]
    assert not differing


@pytest.mark.slow
@pytest.mark.skipif(len(CORES) < 2, reason="needs two usable cores")
def test_a_process_pinned_to_one_core_gives_the_same_bits(here, tmp_path):
    pinned = probe(tmp_path / "pinned.npz", cores=CORES[:1])
    assert int(pinned["devices"]) == int(here["devices"]) == 1
    assert_same_bits(pinned, here)


@pytest.mark.slow
def test_a_process_with_two_devices_gives_the_same_bits(here, tmp_path):
    """Two XLA devices: the ensemble's blocks are spread over both, and it also gives
    the same bits for chunks of one block or of all, on the first device alone and on
    both in reverse order (the probe asserts it). The attribution's derivative blocks on
    two replicas are `tests/test_attribution.py`'s; the one-block design study would run
    on the first device only: both are left out."""
    two = probe(tmp_path / "two.npz", devices=2)
    assert int(two["devices"]) == 2
    assert_same_bits(two, here)
