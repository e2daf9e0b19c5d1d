"""Resumable ensembles: a run killed with SIGKILL and started again ends with statistics
and kept trajectories bit-identical to an uninterrupted run; foreign and corrupted
checkpoints are handled."""

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

import rocket_jax as rj
from rocket_jax.cli import main
from rocket_jax.core._errors import ParameterError
from rocket_jax.ensemble._engine import run_ensemble
from rocket_jax.model._fields import with_value

# 8 chunks of 100 realizations, about 0.2 s each on this machine
ARGS = ["--n", "800", "--chunk-size", "100", "--dt", "0.005", "--save-every", "20"]
ARGS += ["--keep", "100", "--no-progress"]
T_FINAL, SLICES, KEEP = 25.0, (1.0, 2.5, 7.0, 15.0, 25.0), tuple(range(100))
"""`ARGS`'s grid (the command line's default T = 25 s), slices (the default ones) and kept
realizations (the first block's): the block program of every ensemble of this module,
compiled once, and that of `tests/test_ensemble.py`'s long runs."""


def ensemble_command(out, checkpoint=None):
    command = [sys.executable, "-m", "rocket_jax", "ensemble", *ARGS, "--out", str(out)]
    return command + (["--checkpoint", str(checkpoint)] if checkpoint else [])


def ensemble_in_process(out, checkpoint=None) -> None:
    """`ensemble_command`'s run in this process (`cli.main`: its compiled program stays)."""
    argv = ["ensemble", *ARGS, "--out", str(out)]
    assert main(argv + (["--checkpoint", str(checkpoint)] if checkpoint else [])) == 0


def finished_chunks(folder) -> int:
    try:
        return len(json.loads((folder / "manifest.json").read_text())["chunks"])
    except (OSError, ValueError, KeyError):
        return 0


def arrays(folder):
    out = {}
    for name in ("statistics.npz", "slices.npz", "kept.npz"):
        with np.load(folder / name, allow_pickle=False) as data:
            out.update({f"{name}:{key}": data[key] for key in data.files})
    return out


@pytest.mark.slow
def test_sigkill_and_resume_give_bit_identical_statistics(tmp_path):
    """The uninterrupted reference runs in this process first (it compiles the program
    into the session's cache); the run to be killed is a process of its own (it loads
    the program); the resumed run is this process again, from the checkpoint the killed
    process left."""
    reference = tmp_path / "reference"
    ensemble_in_process(reference)
    checkpoint = tmp_path / "checkpoint"
    quiet = dict(stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    process = subprocess.Popen(ensemble_command(tmp_path / "killed", checkpoint), **quiet)
    try:
        deadline = time.monotonic() + 120
        while finished_chunks(checkpoint) < 2 and time.monotonic() < deadline:
            time.sleep(0.02)
        os.kill(process.pid, signal.SIGKILL)
        process.wait()
    finally:
        process.kill()  # no-op once it has exited
        process.wait()
    done = finished_chunks(checkpoint)
    assert 2 <= done < 8, f"killed after {done} chunks: not mid-run"

    ensemble_in_process(tmp_path / "resumed", checkpoint)
    got, expected = arrays(tmp_path / "resumed"), arrays(reference)
    assert got.keys() == expected.keys()
    for key in expected:
        np.testing.assert_array_equal(got[key], expected[key], err_msg=key)


def run(params, n, seed, checkpoint=None, dt=5e-3, temporal=None):
    """A small ensemble (chunks of one block) on `ARGS`'s grid, slices and kept
    realizations, checkpointed into `checkpoint`."""
    return run_ensemble(
        params,
        n,
        seed,
        grid=rj.TimeGrid(dt=dt, t_final=T_FINAL, save_every=20),
        side_load=rj.SideLoadSpec(temporal=rj.PerStep() if temporal is None else temporal),
        output=rj.EnsembleOutput(slice_times=SLICES, keep=KEEP),
        execution=rj.Execution(chunk_size=100, checkpoint=checkpoint),
    )


@pytest.mark.slow
def test_corrupted_chunk_is_detected_and_recomputed(tmp_path, paper):
    expected = run(paper, 300, 4)
    run(paper, 300, 4, tmp_path)
    chunk = tmp_path / "chunk_000001.npz"
    data = bytearray(chunk.read_bytes())
    data[len(data) // 2] ^= 0xFF
    chunk.write_bytes(bytes(data))
    stamp = chunk.stat().st_mtime_ns
    result = run(paper, 300, 4, tmp_path)
    assert chunk.stat().st_mtime_ns != stamp  # written again
    np.testing.assert_array_equal(result.mean, expected.mean)
    np.testing.assert_array_equal(result.std, expected.std)
    np.testing.assert_array_equal(result.slices.states, expected.slices.states)


@pytest.mark.parametrize(
    "change, named",
    [
        (dict(seed=5), "seed"),
        (dict(params="other"), "params"),
        (dict(dt=2.5e-3), "dt"),
    ],
)
@pytest.mark.slow
def test_checkpoint_of_another_run_is_refused(tmp_path, paper, change, named):
    run(paper, 200, 4, tmp_path)
    params = with_value(paper, "nozzle.exit_radius", 0.3) if "params" in change else paper
    with pytest.raises(ParameterError, match=rf"belongs to another run: .*{named} \(checkpoint"):
        run(params, 200, change.get("seed", 4), tmp_path, dt=change.get("dt", 5e-3))


def test_checkpoint_of_another_package_version_is_refused(tmp_path, paper):
    run(paper, 200, 4, tmp_path)
    manifest = json.loads((tmp_path / "manifest.json").read_text())
    manifest["fingerprint"]["package_version"] = "0.0.1"
    (tmp_path / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(ParameterError, match="package_version"):
        run(paper, 200, 4, tmp_path)


def test_checkpoint_of_another_side_load_model_is_refused(tmp_path, paper):
    run(paper, 200, 4, tmp_path)
    with pytest.raises(ParameterError, match=r"temporal \(checkpoint"):
        run(paper, 200, 4, tmp_path, temporal=rj.OrnsteinUhlenbeck())


CHUNK_KEYS = ["count", "mean", "m2", "m3", "m4", "min", "max", "slices"]
CHUNK_KEYS += ["fault_indices", "fault_kinds", "fault_first"]
CHUNK_KEYS += ["impact_indices", "impact_times", "impact_positions"]


def test_chunk_record_round_trips_the_chunk_file_layout():
    """A `ChunkRecord` writes the chunk file's arrays (names, order and dtypes of the
    module docstring's layout, as checkpoints of version 0.1.0 hold them) and reads them back to
    the same record; blocks without samples, faults or impacts write empty arrays."""
    from rocket_jax.core._moments import Moments
    from rocket_jax.ensemble._checkpoint import ChunkRecord
    from rocket_jax.ensemble._faults import FaultRecord
    from rocket_jax.ensemble._merge import StateStatistics
    from rocket_jax.ensemble._records import ImpactRecord

    rng = np.random.default_rng(0)
    stats = [rng.normal(size=(4, 12)) for _ in range(6)]
    total = StateStatistics(Moments(np.int32(150), *stats[:4]), stats[4], stats[5])
    faults = [FaultRecord(np.array([3, 9]), np.ones((2, 3), bool), np.array([1, 2]))]
    impacts = [ImpactRecord(np.array([7]), np.array([12.5]), np.ones((1, 3)))]
    slices = [rng.normal(size=(2, 2, 12)), rng.normal(size=(3, 2, 12))]
    arrays = ChunkRecord(total, slices, faults, impacts).arrays((2, 12))
    assert list(arrays) == CHUNK_KEYS
    assert arrays["count"].dtype == np.int64 and arrays["slices"].shape == (5, 2, 12)
    again = ChunkRecord.from_arrays(arrays)
    assert again.total.count == 150
    np.testing.assert_array_equal(again.total.moments.m4, stats[3])
    np.testing.assert_array_equal(again.total.high, stats[5])
    np.testing.assert_array_equal(again.faults[0].indices, [3, 9])
    np.testing.assert_array_equal(again.faults[0].first, [1, 2])
    np.testing.assert_array_equal(again.impacts[0].positions, np.ones((1, 3)))
    empty = ChunkRecord(total).arrays((2, 12))
    assert empty["slices"].shape == (0, 2, 12) and empty["impact_positions"].shape == (0, 3)
    assert ChunkRecord.from_arrays(empty).faults == [] == ChunkRecord.from_arrays(empty).impacts


@pytest.mark.slow
def test_a_checkpoint_written_by_version_0_1_0_resumes_bit_identically(tmp_path):
    """Every chunk of a checkpoint written before the typed chunk records (see
    tests/data/checkpoint_0_1_0/README.md) loads, and the statistics and slices come out
    bit-identical to those of the run that wrote it (loaded, not recomputed: no CPU
    dependence)."""
    import shutil
    from pathlib import Path

    data = Path(__file__).parent / "data" / "checkpoint_0_1_0"
    checkpoint = tmp_path / "checkpoint"
    shutil.copytree(data / "checkpoint", checkpoint)
    written = {path.name: path.stat().st_mtime_ns for path in checkpoint.iterdir()}
    args = ["--n", "200", "--t-final", "1", "--slice-times", "0.5", "1", "--chunk-size", "100"]
    args += ["--keep", "1", "--no-progress", "--checkpoint", str(checkpoint)]
    out = tmp_path / "out"
    assert main(["ensemble", *args, "--out", str(out)]) == 0
    assert finished_chunks(checkpoint) == 2
    # both chunks were loaded: a recomputed chunk would have been written again
    assert {path.name: path.stat().st_mtime_ns for path in checkpoint.iterdir()} == written
    for name in ("statistics.npz", "slices.npz"):
        with np.load(data / name) as old, np.load(out / name) as new:
            assert old.files == new.files
            for key in old.files:
                assert np.array_equal(old[key], new[key]), f"{name}:{key}"


def test_an_unfinished_checkpoint_from_before_the_fixed_order_sums_is_refused(tmp_path):
    """The version 0.1.0 checkpoint with its second chunk not yet written: new blocks,
    summed in the fixed order, cannot continue its statistics bit for bit, so the run
    stops before any flight with a message naming the change; the folder is untouched.
    (Finished, it still loads: the test above.)"""
    import shutil
    from pathlib import Path

    from rocket_jax.cli import main

    checkpoint = tmp_path / "checkpoint"
    shutil.copytree(Path(__file__).parent / "data" / "checkpoint_0_1_0" / "checkpoint", checkpoint)
    manifest = json.loads((checkpoint / "manifest.json").read_text())
    manifest["chunks"] = {"0": manifest["chunks"]["0"]}
    (checkpoint / "manifest.json").write_text(json.dumps(manifest))
    written = {path.name: path.read_bytes() for path in checkpoint.iterdir()}
    args = ["--n", "200", "--t-final", "1", "--slice-times", "0.5", "1", "--chunk-size", "100"]
    args += ["--keep", "1", "--no-progress", "--checkpoint", str(checkpoint)]
    with pytest.raises(ParameterError, match="XLA's thread-dependent order.*fixed-order"):
        rj.run_ensemble(
            rj.presets.paper(),
            200,
            0,
            grid=rj.TimeGrid(1e-3, 1.0, 10),
            output=rj.EnsembleOutput(slice_times=(0.5, 1.0), keep=(1,)),
            execution=rj.Execution(100, checkpoint=checkpoint),
        )
    assert main(["ensemble", *args, "--out", str(tmp_path / "out")]) == 2
    assert {path.name: path.read_bytes() for path in checkpoint.iterdir()} == written
