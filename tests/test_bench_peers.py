"""The benchmark peers (`benchmarks/peers/`) fly rocket_jax's model: NumPy vectorised,
the plain Python loop and numba reproduce rocket_jax's deterministic flight to 1e-8
relative (measured: 1e-15), so that `bench_ensemble.py` compares like with like."""

import sys
from pathlib import Path

import jax
import numpy as np
import pytest

import rocket_jax as rj
from rocket_jax.integrate._flight import final_state, simulate
from rocket_jax.model._closure import SideLoadClosure

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from peers import model, numpy_vectorized, python_loop  # noqa: E402

numba_parallel = pytest.importorskip("peers.numba_parallel")

DT, T_FINAL = 1e-2, 25.0  # 2500 steps: the whole ascent, every atmosphere band it reaches
RUNNERS = {"numpy": numpy_vectorized, "loop": python_loop, "numba": numba_parallel}


@pytest.fixture(scope="module")
def constants(paper):
    return model.constants(paper)


@pytest.mark.slow
@pytest.mark.parametrize("force", [(0.0, 0.0), (2.0, -1.0)])
@pytest.mark.parametrize("peer", sorted(RUNNERS))
def test_peer_reproduces_the_deterministic_flight(paper, constants, peer, force):
    steps = round(T_FINAL / DT)
    ours = simulate(paper, rj.TimeGrid(dt=DT, t_final=T_FINAL, save_every=steps), side_force=force)
    expected = np.asarray(final_state(ours).as_array())
    got = RUNNERS[peer].run(constants, 2, DT, steps, force=force)
    for column in got.T:  # both realizations
        zero = expected == 0.0
        np.testing.assert_array_equal(column[zero], 0.0)
        np.testing.assert_array_less(
            np.abs(column - expected)[~zero], 1e-8 * np.abs(expected[~zero])
        )


@pytest.mark.slow
def test_peer_side_load_scale_is_rocket_jax_sigma(paper, constants):
    closure = SideLoadClosure.build(paper)
    altitudes = np.linspace(0.0, 5000.0, 101)
    pressures = np.asarray(paper.atmosphere.pressure(altitudes))
    ours = np.asarray(jax.vmap(closure.sigma)(pressures))
    peer = np.abs(model.side_load_scale(altitudes, constants))
    np.testing.assert_allclose(peer, ours, rtol=1e-12, atol=1e-9)
    assert np.all(ours[:10] > 500.0) and np.all(ours[-10:] == 0.0)  # inside, then outside


@pytest.mark.slow
def test_peers_random_runs_are_finite_and_spread(constants):
    for runner in RUNNERS.values():
        final = runner.run(constants, 3, 1e-2, 300, seed=1)
        assert np.all(np.isfinite(final))
        assert np.std(final[1]) > 0.0  # the side load moved the realizations apart
