"""float32 as a measured option (`core._precision`): the same random draws, the
deterministic flight within 1e-5 and ensemble standard deviations within 1e-3 of float64."""

import jax
import numpy as np
import pytest
from conftest import assert_float32_normals_round_float64

import rocket_jax as rj
from rocket_jax.core._errors import ParameterError
from rocket_jax.core._precision import traced_in
from rocket_jax.model import _kernels as kernels

GRID = rj.TimeGrid(dt=1e-3, t_final=25.0, save_every=10)


def relative_to_range(got, reference):
    """max |got - reference| over time per variable, over max |reference| (0 where the
    reference is identically 0 and got is too)."""
    scale = np.abs(reference).max(axis=-2)
    error = np.abs(np.asarray(got, dtype=np.float64) - reference).max(axis=-2)
    return np.divide(error, scale, out=np.zeros_like(error), where=scale > 0)


@pytest.mark.slow
@pytest.mark.parametrize("side_force", [None, (2.0, -1.0)])
def test_deterministic_flight_in_float32_within_1e_5(paper, side_force):
    """25 s, dt = 1 ms (measured: 2.5e-7 at most, with compensated state updates)."""
    reference = rj.simulate(paper, GRID, side_force)
    single = rj.simulate(paper, GRID, side_force, precision="float32")
    assert single.state.position.dtype == np.float32
    error = relative_to_range(single.state.as_array(), np.asarray(reference.state.as_array()))
    assert error.max() < 1e-5, error
    assert np.abs(np.asarray(single.mass) - reference.mass).max() < 1e-5 * reference.mass[0]


def test_float32_draws_are_the_float64_draws_rounded():
    """The float32 normal comes from the top 23 of the same 64 random bits: it differs
    from the float64 draw only by that truncation of the uniform u (at most 2^-22 in
    u, i.e. sqrt(2 pi) exp(x^2 / 2) 2^-22 in x = sqrt(2) erfinv(u)) and float32
    rounding."""
    keys = jax.vmap(lambda i: kernels.fold_in(jax.random.PRNGKey(7), i))(np.arange(20_000))
    draw = jax.jit(jax.vmap(lambda key: kernels.normal(key, 2)))
    double = np.asarray(draw(keys))
    with traced_in("float32"):
        single = np.asarray(draw(keys))
    assert_float32_normals_round_float64(single, double)


OUTPUT = rj.EnsembleOutput(keep=(0,))  # the command line's slices: 1, 2.5 and 7 s up to 7 s
ENSEMBLE_GRID = rj.TimeGrid(dt=1e-3, t_final=7.0, save_every=10)
"""The ensembles fly the first 7 s of `GRID`'s flight (the same steps: a slice's states do
not depend on t_final); the largest differences are at 1 s (below)."""
N = 200
"""Realizations per precision (two blocks). Both precisions fly the same draws, so the
comparison is paired: no sampling error to overcome, only float32 rounding against the
spread. Measured largest relative std differences (the first N of one 25 s run of 250):
4.0e-4 at N = 100, 6.7e-5 at 150, 6.2e-5 at 200, 1.2e-4 at 250 (earlier: 8.4e-5 at 500,
2.9e-5 at 1000), always the altitude or v_X at 1 s, where the spread is smallest against
the value; at 2.5 s at most 3.8e-5, at 7, 15 and 25 s at most 1.1e-5. N = 200 keeps a
factor 16 below the 1e-3 bound."""


@pytest.fixture(scope="module")
def ensembles(paper):
    """N realizations, 7 s, the default slices (1, 2.5, 7 s), seed 1, in both precisions."""
    output, grid = OUTPUT, ENSEMBLE_GRID
    return {
        precision: rj.run_ensemble(paper, N, 1, grid=grid, output=output, precision=precision)
        for precision in ("float64", "float32")
    }


@pytest.mark.slow
def test_ensemble_std_at_slices_in_float32_within_1e_3(ensembles):
    """Every variable with a spread (the roll rate stays exactly 0) at every slice
    (measured at N = 200: 6.2e-5 at 1 s, 2.2e-5 at 2.5 s, 3.1e-6 at 7 s)."""
    double, single = ensembles["float64"], ensembles["float32"]
    assert single.n_faulty == double.n_faulty == 0
    std64 = double.slices.states.std(axis=1, ddof=1)
    std32 = single.slices.states.std(axis=1, ddof=1)
    spread = std64 > 0
    assert spread.sum() == 3 * 11  # all but w_x
    assert np.all(std32[~spread] == 0)
    relative = np.abs(std32[spread] - std64[spread]) / std64[spread]
    assert relative.max() < 1e-3, relative.max()
    # the streamed statistics too (merged in float64 from float32 blocks)
    rows = [100, 250, 700]  # saved every 10 ms
    np.testing.assert_allclose(single.std[rows][spread], double.std[rows][spread], rtol=1e-3)


@pytest.mark.slow
def test_float32_is_its_own_program_and_float64_is_unchanged(ensembles, paper):
    """float32 results are not float64 results (another program ran), and float64 after a
    float32 run is bit-identical to float64 before it (its first block: realization i
    flies the same draws whatever n, so 100 realizations are the first 100 of N)."""
    double, single = ensembles["float64"], ensembles["float32"]
    assert not np.array_equal(single.slices.states, double.slices.states)
    again = rj.run_ensemble(paper, 100, 1, grid=ENSEMBLE_GRID, output=OUTPUT)
    np.testing.assert_array_equal(again.slices.states, double.slices.states[:, :100])
    np.testing.assert_array_equal(again.kept_states(), double.kept_states())


def test_unknown_precision_is_an_error(paper):
    with pytest.raises(ParameterError, match="precision = 'float16' is not allowed"):
        rj.run_ensemble(paper, 100, 0, precision="float16")
    with pytest.raises(ParameterError, match="precision"):
        rj.simulate(paper, precision="bfloat16")


def test_float32_ensemble_size_limit(paper):
    """float32 programs count realizations in int32: beyond 2**31 - 100 is an error, not
    a silent wrap-around."""
    with pytest.raises(ParameterError, match="at most 2\\*\\*31 - 100 realizations"):
        rj.run_ensemble(paper, 2**31, 0, precision="float32")
