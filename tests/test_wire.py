"""ensemble._wire: Modules as plain data for Dask workers."""

import pickle

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import rocket_jax as rj
from rocket_jax.core._precision import cast_inputs
from rocket_jax.ensemble import _block, _engine
from rocket_jax.ensemble._wire import digest, from_plain, to_plain


def _leaves_and_structure(tree):
    leaves, structure = jax.tree_util.tree_flatten(tree)
    return [np.asarray(leaf) for leaf in leaves], structure


@pytest.fixture(scope="module")
def job(paper):
    """The block job of a small ensemble, built as `run_ensemble` builds it: that of
    `tests/test_cli.py`'s `ENSEMBLE_PROGRAM` (Line(16) x OU, 20 saved intervals, slices
    at 1 and 2 s, 2 kept), whose compiled program the session's cache then holds."""
    grid = rj.TimeGrid(0.01, 2.0, 10)
    side_load = rj.SideLoadSpec(rj.Line(16), rj.OrnsteinUhlenbeck())
    realizations = rj.Realizations.of_seed(side_load, 250, 7, _engine.BLOCK)
    runner = _block.make_runner(paper, realizations, grid, (10, 20), 0.01)
    return _engine._EnsembleJob(cast_inputs(runner, "float64"), np.array([0, 120]), "float64")


@pytest.mark.slow
def test_round_trip_rebuilds_the_same_tree_bit_for_bit(job):
    """Same structure (static fields included: segments, n_intervals, thrust model,
    precision), same leaf dtypes and values; the plain form pickles with no Module in
    it, and the rebuilt job runs a block to the same numbers."""
    plain = to_plain(job)
    rebuilt = from_plain(pickle.loads(pickle.dumps(plain)))
    leaves, structure = _leaves_and_structure(job)
    rebuilt_leaves, rebuilt_structure = _leaves_and_structure(rebuilt)
    assert structure == rebuilt_structure
    for a, b in zip(leaves, rebuilt_leaves, strict=True):
        assert a.dtype == b.dtype and np.array_equal(a, b)
    assert "eqx" not in repr(type(plain)) and not _holds_module(plain)
    devices = jax.local_devices()[:1]
    original = job.run_block(job.prepare(devices), 1)
    again = rebuilt.run_block(rebuilt.prepare(devices), 1)
    leaves = [jax.tree_util.tree_leaves(out) for out in (original, again)]
    for a, b in zip(*leaves, strict=True):
        assert np.array_equal(a, b)


def _holds_module(node) -> bool:
    if isinstance(node, eqx.Module):
        return True
    return isinstance(node, tuple) and any(_holds_module(item) for item in node)


def test_digest_tells_jobs_apart(job):
    plain = to_plain(job)
    assert digest(plain) == digest(to_plain(from_plain(plain)))
    other = eqx.tree_at(lambda j: j.runner.dt, job, jnp.asarray(2e-3))
    assert digest(to_plain(other)) != digest(plain)
    float32 = _engine._EnsembleJob(job.runner, job.keep, "float32")
    assert digest(to_plain(float32)) != digest(plain)


def test_only_classes_of_the_package_are_sent_or_rebuilt():
    with pytest.raises(TypeError, match="not a rocket_jax class"):
        to_plain(eqx.nn.Identity())
    with pytest.raises(TypeError, match="cannot send a function"):
        to_plain(lambda: 0)
    with pytest.raises(TypeError, match="refusing to rebuild os.PathLike"):
        from_plain(("module", "os", "PathLike", ()))
    with pytest.raises(TypeError, match="not a Module"):
        from_plain(("module", "rocket_jax.ensemble._engine", "_Plan", ()))
    with pytest.raises(TypeError, match="not a plain tree"):
        from_plain(("pickle", b""))
