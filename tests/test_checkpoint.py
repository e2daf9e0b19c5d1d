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
from rocket_jax.core._errors import ParameterError
from rocket_jax.ensemble._engine import run_ensemble
from rocket_jax.model._params import with_value

# 8 chunks of 100 realizations, about 0.2 s each on this machine
ARGS = ["--n", "800", "--chunk-size", "100", "--dt", "0.005", "--save-every", "20"]
ARGS += ["--slice-times", "5", "25", "--keep", "2", "--no-progress"]


def ensemble_command(out, checkpoint=None):
    command = [sys.executable, "-m", "rocket_jax", "ensemble", *ARGS, "--out", str(out)]
    return command + (["--checkpoint", str(checkpoint)] if checkpoint else [])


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


def test_sigkill_and_resume_give_bit_identical_statistics(tmp_path):
    reference = tmp_path / "reference"
    subprocess.run(ensemble_command(reference), check=True, capture_output=True)

    checkpoint = tmp_path / "checkpoint"
    process = subprocess.Popen(
        ensemble_command(tmp_path / "killed", checkpoint),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    deadline = time.monotonic() + 120
    while finished_chunks(checkpoint) < 2 and time.monotonic() < deadline:
        time.sleep(0.02)
    os.kill(process.pid, signal.SIGKILL)
    process.wait()
    done = finished_chunks(checkpoint)
    assert 2 <= done < 8, f"killed after {done} chunks: not mid-run"

    subprocess.run(
        ensemble_command(tmp_path / "resumed", checkpoint), check=True, capture_output=True
    )
    got, expected = arrays(tmp_path / "resumed"), arrays(reference)
    assert got.keys() == expected.keys()
    for key in expected:
        np.testing.assert_array_equal(got[key], expected[key], err_msg=key)


def run(params, n, seed, checkpoint=None, dt=5e-3, temporal=None):
    """A small ensemble (5 s, chunks of one block), checkpointed into `checkpoint`."""
    return run_ensemble(
        params,
        n,
        seed,
        grid=rj.TimeGrid(dt=dt, t_final=5.0, save_every=20),
        side_load=rj.SideLoadSpec(temporal=rj.PerStep() if temporal is None else temporal),
        output=rj.EnsembleOutput(slice_times=(5.0,), keep=()),
        execution=rj.Execution(chunk_size=100, checkpoint=checkpoint),
    )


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
    np.testing.assert_array_equal(result.slices, expected.slices)


@pytest.mark.parametrize(
    "change, named",
    [
        (dict(seed=5), "seed"),
        (dict(params="other"), "params"),
        (dict(dt=2.5e-3), "dt"),
    ],
)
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
