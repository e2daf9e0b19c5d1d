"""Monte Carlo ensembles: physics of the spread, reproducibility, bounded memory.

Compiled programs: a block program's shape is its number of saved intervals, of time
slices and of kept slots (with its side-load models); n, the seed, dt, the save interval,
the slice times and the parameter values are traced (`ensemble._engine`). Compiling one
takes 10-15 s on the 2-core machine, flying it far less here, so the module's runs share
five programs, each compiled once:

- long runs: 250 saved intervals, the paper's 5 slices and 100 kept slots
  (`LONG_OUTPUT`): the 1000-realization run, the Table I run at 1 ms, every fault test;
- short runs: 20 saved intervals, 2 slices, 1 kept slot per block (`short_grid`,
  `short_output`): standard errors, default slices, the stopping rule, kept
  trajectories, the trace count and the per_step dt study;
- the OU programs (substeps 1 and 2): 10 saved intervals, no slices, nothing kept (the
  OU dt study and the statistics-only run);
- `simulate` to 60 s (the ballistic impact).

The fault tests come first: the cheapest runs of the long program, whose compilation
they pay.

Sizes: the 1000-realization run (direct, per_step, dt = 5 ms, 25 s) is the no-NaN check
and serves the symmetry tests (at N = 1000 the F-test of equal variances detects a ratio
of 1.45 with power 0.99 at its 0.001 level, 1.3 with 0.80). Neither depends on dt; at
5 ms the run flies a fifth of the steps of the paper's 1 ms, and per_step's larger spread
there (sqrt(5) times, `docs/model.md#time-correlation`) tips a few realizations past the
Euler-angle margin late in flight (3 of 1000, measured), left out of the statistics of Y
and Z alike. The Table I run (dt = 1 ms, 100 realizations) checks what does depend on dt:
nothing is flagged (also on the 200 of tests/test_paper.py), and the side load ends near
11.3 s in every realization. The no-fault check at N = 1000 (a minute of flying at 1 ms),
10 000 and 100 000 is a benchmark's (`benchmarks/bench_ensemble.py`: `all_finite`,
`n_faulty`). The dt studies use 200-1000 realizations, enough for their
margins (stated at each test).
"""

import json

import equinox as eqx
import numpy as np
import pytest
from scipy import stats

import rocket_jax as rj
from rocket_jax.core._moments import Moments
from rocket_jax.ensemble import _engine
from rocket_jax.ensemble._engine import BLOCK, run_ensemble
from rocket_jax.ensemble._faults import FAULTS, EnsembleFault, fault_flags
from rocket_jax.model import _temporal as sl
from rocket_jax.model._state import VARIABLES

SLICES = (1.0, 2.5, 7.0, 15.0, 25.0)
BIG_N = 1000
LONG_GRID = rj.TimeGrid(dt=5e-3, t_final=25.0, save_every=20)  # saved every 0.1 s
LONG_OUTPUT = rj.EnsembleOutput(slice_times=SLICES, keep=tuple(range(BLOCK)))
"""The paper's slices and the first block's realizations kept: with any grid of 250
saved intervals, the one program of the long runs."""
SHORT = 20
"""Saved intervals of the short runs."""


def short_grid(dt: float, t_final: float) -> rj.TimeGrid:
    return rj.TimeGrid(dt, t_final, round(t_final / dt / SHORT))


def short_output(t_final: float, keep=(0,)) -> rj.EnsembleOutput:
    """Slices at t_final / 2 and t_final; `keep`: at most one realization per block."""
    return rj.EnsembleOutput(slice_times=(t_final / 2, t_final), keep=keep)


@pytest.fixture(scope="module")
def table_one(paper):
    """Table I at the paper's step, dt = 1 ms, to 25 s: 100 realizations."""
    return run_ensemble(paper, BLOCK, seed=1, grid=rj.TimeGrid(1e-3, 25.0, 100), output=LONG_OUTPUT)


@pytest.fixture(scope="module")
def big(paper):
    return run_ensemble(paper, BIG_N, seed=1, grid=LONG_GRID, output=LONG_OUTPUT)


def column(name):
    return VARIABLES.index(name)


# ---------------------------------------------------------------- numerical faults


def test_fault_flags_find_each_kind_and_its_first_time():
    states = np.zeros((4, 10, 12))
    states[:, 1:, 0] = 100.0  # climbing
    states[1, 5:, 3] = np.nan  # non-finite from index 5
    states[2, 3:, 0] = -1.0  # below the pad from index 3
    states[3, 7:, 7] = 0.5 * np.pi - 0.005  # within 0.01 rad of the singularity from 7
    states[3, 8:, 0] = -2.0  # ... and below the pad later
    kinds, first = (np.asarray(a) for a in fault_flags(states, 0.01))
    expected = np.zeros((4, len(FAULTS)), bool)
    expected[1, 0] = expected[2, 1] = expected[3, 1] = expected[3, 2] = True
    np.testing.assert_array_equal(kinds, expected)
    np.testing.assert_array_equal(first, [10, 5, 3, 7])


@pytest.fixture(scope="module")
def tumbling(paper):
    """L_s ten times Table I's: side loads large enough that some realizations tip over
    and come back to the ground (45 of 100 at dt = 5 ms, seed 3) or pitch past
    pi/2 - 0.01 (1 of them; 42 of 100 with margin 0.1: measured). Every run of it keeps
    all 100 realizations (`LONG_OUTPUT`): the long runs' program."""
    return rj.with_value(paper, "separation.interaction_length", 0.3)


@pytest.mark.slow
def test_faulty_realizations_are_flagged_and_kept_out_of_the_statistics(tumbling):
    n = BLOCK  # LONG_OUTPUT keeps them all
    policy = rj.FaultPolicy(euler_margin=0.1)
    result = run_ensemble(tumbling, n, 3, grid=LONG_GRID, output=LONG_OUTPUT, faults=policy)
    assert 0 < result.n_faulty < n
    states = result.kept_states()  # (n, T, 12), every realization
    # independent flags, in NumPy
    bad = (
        ~np.isfinite(states).all(axis=-1)
        | (states[..., 0] < 0.0)
        | (np.abs(states[..., 7]) > 0.5 * np.pi - 0.1)
    )
    flagged = np.flatnonzero(bad.any(axis=1))
    np.testing.assert_array_equal(result.fault_indices, flagged)
    np.testing.assert_allclose(result.fault_times, result.t[bad[flagged].argmax(axis=1)])
    usable = np.setdiff1d(np.arange(n), flagged)
    np.testing.assert_allclose(result.mean, states[usable].mean(axis=0), rtol=1e-10, atol=1e-9)
    np.testing.assert_allclose(result.std, states[usable].std(axis=0, ddof=1), rtol=1e-8, atol=1e-9)
    assert result.slices.states.shape == (len(SLICES), usable.size, 12)


@pytest.mark.slow
def test_fail_fast_stops_at_the_first_flagged_realization(tumbling):
    with pytest.raises(EnsembleFault, match=r"realization \d+, .* at t = .* \(fail_fast\)"):
        run_ensemble(
            tumbling,
            100,
            3,
            grid=LONG_GRID,
            output=LONG_OUTPUT,
            faults=rj.FaultPolicy(euler_margin=0.1, fail_fast=True),
        )


@pytest.mark.slow
def test_no_usable_realizations_is_an_error_not_nan_statistics(tumbling):
    everyone = rj.FaultPolicy(euler_margin=1.5)  # flags |theta| > 0.07 rad: all pitch more
    with pytest.raises(EnsembleFault, match="only 0 of 100 realizations are usable"):
        run_ensemble(
            tumbling,
            100,
            3,
            grid=LONG_GRID,
            output=LONG_OUTPUT,
            faults=everyone,
        )


@pytest.mark.slow
def test_realizations_that_come_down_are_kept_at_their_impact_state(tumbling):
    """Impacts are outcomes, not faults: every realization whose saved altitude reaches
    0 after lift-off is reported with its impact time and position, stays at its state
    at impact from then on (X = 0, nothing moves), and is in the statistics."""
    n = BLOCK  # LONG_OUTPUT keeps them all
    result = run_ensemble(tumbling, n, 3, grid=LONG_GRID, output=LONG_OUTPUT)
    states = result.kept_states()
    assert 10 < result.n_impacted < n
    assert (states[..., 0] >= 0.0).all() and not result.fault_kinds[:, 1].any()
    down = np.flatnonzero((states[:, 1:, 0] == 0.0).any(axis=1))
    np.testing.assert_array_equal(result.impact_indices, down)
    for k, index in enumerate(result.impact_indices):
        after = result.t > result.impact_times[k]
        assert after.any() and not after[0]
        frozen = states[index, after]
        np.testing.assert_array_equal(frozen, np.broadcast_to(frozen[0], frozen.shape))
        np.testing.assert_array_equal(frozen[0, :3], result.impact_positions[k])
        before = result.t < result.impact_times[k]
        assert (states[index, before][1:, 0] > 0.0).all()
    usable = np.setdiff1d(np.arange(n), result.fault_indices)
    np.testing.assert_allclose(result.mean, states[usable].mean(axis=0), rtol=1e-10, atol=1e-9)


@pytest.mark.slow
def test_ballistic_impact_time_is_the_closed_form(paper):
    """No drag, no side load, 2 s of burn: after burn-out the flight is ballistic, and
    the impact time is t_b + (v + sqrt(v^2 + 2 g h)) / g from the burn-out state (RK4
    is exact for it; the crossing is interpolated within its step, error ~ g dt^2 / (8 v))."""
    params = rj.with_value(rj.with_value(paper, "flight.burn_time", 2.0), "drag.scale", 0.0)
    grid = rj.TimeGrid(0.01, 60.0, 1)
    trajectory = rj.simulate(params, grid)
    burnout = round(2.0 / 0.01)
    h = float(trajectory.state.position[burnout, 0])
    v = float(trajectory.state.velocity[burnout, 0])
    g = float(params.flight.gravity)
    expected = 2.0 + (v + np.sqrt(v * v + 2 * g * h)) / g
    assert float(trajectory.impact_time) == pytest.approx(expected, abs=1e-4)
    assert expected < 60.0
    np.testing.assert_array_equal(trajectory.impact_position, [0.0, 0.0, 0.0])
    assert float(trajectory.state.position[-1, 0]) == 0.0
    too_heavy = rj.with_value(paper, "vehicle.mass", 20_000.0)  # thrust < weight
    stays = run_ensemble(too_heavy, 100, 0, grid=LONG_GRID, output=LONG_OUTPUT)
    assert stays.n_impacted == 100 and (stays.impact_times == 0.0).all()
    assert stays.n_faulty == 0 and (stays.mean == 0.0).all()


# ---------------------------------------------------------------- dt studies


def wy_std(paper, temporal, grid, output, n):
    """The std of w_y at the grid's last saved time, over `n` realizations from seed 5."""
    result = run_ensemble(
        paper, n, seed=5, grid=grid, side_load=rj.SideLoadSpec(temporal=temporal), output=output
    )
    return float(result.std[-1, column("wy_rad_s")])


NO_OUTPUT = rj.EnsembleOutput(slice_times=(), keep=())


def ou_grid(dt: float, t_final: float) -> rj.TimeGrid:
    """10 saved intervals: the OU runs' grid (and the statistics-only run's)."""
    return rj.TimeGrid(dt, t_final, round(t_final / dt / 10))


@pytest.mark.slow
def test_statistics_only_run_keeps_no_per_realization_data(paper):
    """For million-realization runs: no slices, no kept trajectories, a small chunk size;
    what is returned does not grow with n. (With the OU model: the program of the OU
    test below, compiled once for both.)"""
    result = run_ensemble(
        paper,
        300,
        seed=0,
        grid=rj.TimeGrid(t_final=1.0, save_every=100),
        side_load=rj.SideLoadSpec(temporal=sl.OrnsteinUhlenbeck()),
        output=NO_OUTPUT,
        execution=rj.Execution(chunk_size=100),
    )
    assert result.slices.states.shape == (0, 300, 12) and result.kept is None
    assert result.mean.shape == (11, 12) and np.all(np.isfinite(result.std))


@pytest.mark.slow
def test_ou_spread_does_not_depend_on_dt(paper):
    """OU, dt 1 ms -> 0.5 ms: std of w_y at 1 s moves by < 3 %. The statistical noise is
    controlled by coupling: both runs sample the same OU paths on a 0.5 ms noise clock
    (substeps 2 and 1), so their difference is the discretisation effect alone. The OU
    law and its discretisation do not depend on t, so 1 s (the loads are largest near
    the pad) shows what 11 s did: measured +0.5 to +1.3 % at N = 200 over 4 seeds (+1.0 %
    at 11 s), a spread of 0.35 %, so the 3 % bound sits 6 sigma above the effect, while a
    dt-dependent OU law (a path advanced over dt, not dt / substeps) moves it by tens of
    percent."""
    coarse = wy_std(paper, sl.OrnsteinUhlenbeck(substeps=2), ou_grid(1e-3, 1.0), NO_OUTPUT, 200)
    fine = wy_std(paper, sl.OrnsteinUhlenbeck(substeps=1), ou_grid(5e-4, 1.0), NO_OUTPUT, 200)
    assert abs(coarse / fine - 1) < 0.03, (coarse, fine)


@pytest.mark.slow
def test_per_step_spread_grows_like_sqrt_dt(paper):
    """per_step draws white noise of intensity ~ dt (`docs/model.md#time-correlation`):
    std(w_y) doubles from dt = 1 ms to 4 ms, at any time long after a step (here 1.2 s;
    measured 1.95-2.02 at 1 s over 3 seeds, 2.01 at 2 s). With 1000 realizations each, the
    ratio's standard error is about 3 %, so +-10 % is a 3-sigma band. The level against
    the independent re-derivation's std of w_y at 11 s (`docs/model.md#time-correlation`):
    0.104 rad/s at its dt = 10 ms (a tenth of the flying of its 1 ms value, 0.032;
    measured 0.105), +-10 % at N = 1000, where the std's standard error is 2.2 %."""
    n = BLOCK * 10
    std_1ms = wy_std(paper, sl.PerStep(), short_grid(1e-3, 1.2), short_output(1.2), n)
    std_4ms = wy_std(paper, sl.PerStep(), short_grid(4e-3, 1.2), short_output(1.2), n)
    assert std_4ms / std_1ms == pytest.approx(2.0, rel=0.10)
    std_10ms = wy_std(paper, sl.PerStep(), short_grid(1e-2, 11.0), short_output(11.0), n)
    assert std_10ms == pytest.approx(0.104, rel=0.10)


def test_bad_ensemble_requests_are_refused(paper):
    grid = rj.TimeGrid(t_final=1.0, save_every=100)
    one = rj.EnsembleOutput(slice_times=(1.0,))
    bad = [
        (dict(execution=rj.Execution(chunk_size=150), output=one), "chunk_size = 150"),
        (dict(output=rj.EnsembleOutput(slice_times=(0.35,))), "time slice 0.35"),
        (dict(output=rj.EnsembleOutput(slice_times=(2.0,))), "time slice 2.0"),
        (dict(output=rj.EnsembleOutput(slice_times=(1.0,), keep=(200,))), "keep = \\[200\\]"),
        (dict(output=one, seed=-1), "seed = -1"),
        (dict(output=one, seed=2**63), "seed = 9223372036854775808"),
        (dict(output=one, n=1), "n = 1"),
    ]
    for kwargs, message in bad:
        kwargs = {"n": 200, **kwargs}
        with pytest.raises(rj.ParameterError, match=message):
            run_ensemble(paper, grid=grid, **kwargs)
    for make, message in [
        (lambda: rj.FaultPolicy(euler_margin=2.0), "euler_margin = 2.0"),
        (lambda: rj.SideLoadSpec(gate_width=1.5), "gate_width = 1.5"),
        (lambda: rj.EnsembleOutput(slice_times=(float("nan"),)), "time slice nan"),
    ]:
        with pytest.raises(rj.ParameterError, match=message):
            make()


# ---------------------------------------------------------------- the spread at Table I


@pytest.mark.slow
def test_nothing_is_flagged_at_table_one(table_one):
    """At the paper's dt = 1 ms every realization flies to 25 s unflagged (at N = 100;
    N = 1000 and more: the benchmark, see the module docstring)."""
    assert table_one.n_faulty == 0 and table_one.slices.states.shape == (5, BLOCK, 12)
    for array in (table_one.mean, table_one.std, table_one.min, table_one.max):
        assert np.all(np.isfinite(array))
    assert np.all(np.isfinite(table_one.slices.states)) and np.all(
        np.isfinite(table_one.kept_states())
    )


@pytest.mark.slow
def test_no_nan_or_inf_in_a_thousand_realizations(big):
    """No realization's state is ever non-finite or below the pad (the flags look at
    every saved time of every realization); those left out, at the Euler-angle margin
    (the larger spread of dt = 5 ms, module docstring), are a few."""
    usable = BIG_N - big.n_faulty
    assert big.n == BIG_N and big.slices.states.shape == (5, usable, 12)
    assert not big.fault_kinds[:, [FAULTS.index("non_finite"), FAULTS.index("below_pad")]].any()
    assert big.n_faulty <= 10  # so that the F-tests below keep N >= 990
    for array in (big.mean, big.std, big.min, big.max, big.slices.states, big.kept_states()):
        assert np.all(np.isfinite(array))


@pytest.mark.slow
def test_roll_rate_is_exactly_zero_in_every_realization(big):
    wx = column("wx_rad_s")
    assert np.all(big.min[:, wx] == 0.0) and np.all(big.max[:, wx] == 0.0)
    assert np.all(big.slices.states[:, :, wx] == 0.0) and np.all(big.kept_states()[..., wx] == 0.0)


@pytest.mark.slow
def test_side_loads_spread_pitch_and_yaw(table_one):
    """At dt = 1 ms (at 5 ms a few realizations of the run of 1000 tilt far enough that
    their shock leaves the nozzle later, or never: measured)."""
    wy, wz = column("wy_rad_s"), column("wz_rad_s")
    i11 = int(np.argmin(np.abs(table_one.t - 11.0)))
    assert table_one.std[i11, wy] > 0.01 and table_one.std[i11, wz] > 0.01
    kept = table_one.kept.side_force  # all 100 realizations
    assert np.any(kept[:, :50] != 0.0) and np.all(kept[:, 120:] == 0.0)  # ends near 11.3 s


@pytest.mark.slow
def test_mean_lateral_position_is_zero_within_three_standard_errors(big):
    for name in ("Y_m", "Z_m"):
        samples = big.slices.states[:, :, column(name)]
        z = samples.mean(axis=1) / (samples.std(axis=1, ddof=1) / np.sqrt(samples.shape[1]))
        assert np.all(np.abs(z) < 3.0), (name, z)


@pytest.mark.slow
def test_y_and_z_statistics_are_symmetric(big):
    """Equal variances of Y and Z (and of vY, vZ) at every slice: two-sided F-test, p > 0.001."""
    m = big.slices.states.shape[1]  # the usable realizations
    for a, b in (("Y_m", "Z_m"), ("vY_m_s", "vZ_m_s"), ("wy_rad_s", "wz_rad_s")):
        for k in range(len(SLICES)):
            x, y = big.slices.states[k, :, column(a)], big.slices.states[k, :, column(b)]
            ratio = np.var(x, ddof=1) / np.var(y, ddof=1)
            p = 2 * min(stats.f.cdf(ratio, m - 1, m - 1), stats.f.sf(ratio, m - 1, m - 1))
            assert p > 0.001, (a, b, SLICES[k], ratio)


@pytest.mark.slow
def test_statistics_merge_exactly(big):
    """The streamed statistics equal those of the kept slices, computed at once."""
    for k, time in enumerate(SLICES):
        i = int(np.argmin(np.abs(big.t - time)))
        np.testing.assert_allclose(
            big.mean[i], big.slices.states[k].mean(axis=0), rtol=1e-9, atol=1e-12
        )
        np.testing.assert_allclose(
            big.std[i], big.slices.states[k].std(axis=0, ddof=1), rtol=1e-9, atol=1e-12
        )
        np.testing.assert_array_equal(big.min[i], big.slices.states[k].min(axis=0))


# ---------------------------------------------------------------- one program, many runs


@pytest.mark.slow
def test_kept_trajectories_are_the_realizations_behind_the_statistics(paper):
    """Kept trajectories come out of the same block program as the statistics: at the
    slice times they equal the slice samples bit for bit, in any block, in the order
    asked for (duplicates included)."""
    grid = short_grid(5e-3, 1.0)  # saved every 0.05 s
    keep = (249, 7, 120, 7)
    result = run_ensemble(paper, 250, 3, grid=grid, output=rj.EnsembleOutput((0.3, 0.5), keep))
    assert result.n_faulty == 0
    np.testing.assert_array_equal(result.kept_indices, keep)
    at_slices = result.kept_states()[:, [6, 10], :]
    np.testing.assert_array_equal(at_slices.transpose(1, 0, 2), result.slices.states[:, list(keep)])


@pytest.mark.slow
def test_ensemble_standard_errors_match_the_samples(paper):
    result = rj.run_ensemble(paper, 250, 3, grid=short_grid(0.01, 2.0), output=short_output(2.0))
    for k, i in enumerate((SHORT // 2, SHORT)):  # the slices at 1 and 2 s
        np.testing.assert_allclose(
            result.std_stderr[i], Moments.of_samples(result.slices.states[k]).std_stderr, rtol=1e-8
        )
    np.testing.assert_allclose(result.mean_stderr, result.std / np.sqrt(250), rtol=1e-12)


@pytest.mark.slow
def test_default_slices_past_the_end_are_dropped_asked_for_ones_refused(paper):
    """The default slices (1, 2.5, 7, 15, 25 s) are those up to the last saved time: a
    2.5 s run keeps 1 and 2.5 s, exactly as if asked for; a slice asked for past the end
    is an error, before any flight."""
    grid = short_grid(5e-3, 2.5)  # saved every 0.125 s
    default = rj.run_ensemble(paper, 100, 3, grid=grid, output=rj.EnsembleOutput(keep=(0,)))
    asked = rj.run_ensemble(paper, 100, 3, grid=grid, output=rj.EnsembleOutput((1.0, 2.5), (0,)))
    np.testing.assert_array_equal(default.slice_times, [1.0, 2.5])
    np.testing.assert_array_equal(default.slices.states, asked.slices.states)
    assert rj.EnsembleOutput().slice_times_until(7.0) == (1.0, 2.5, 7.0)
    assert rj.EnsembleOutput().slice_times_until(25.0) == rj.DEFAULT_SLICE_TIMES
    with pytest.raises(rj.ParameterError, match="time slice 15.0 s is not a saved time"):
        rj.run_ensemble(
            paper, 100, grid=rj.TimeGrid(1e-3, 7.0, 10), output=rj.EnsembleOutput((2.5, 15.0))
        )


@pytest.mark.slow
def test_one_compiled_block_program_serves_every_n_dt_and_slice(paper, monkeypatch):
    """n, dt, the save interval and the slice times are traced values of the block
    program, not part of its shape: ensembles of 200, 300 and 450 realizations (the last
    block padded differently each time), then dt = 2.5 and 10 ms at the same saved times
    and another slice time, trace it once. (The counting wrapper is named `block`, as
    the engine's function: its program is then the engine's, which the short runs above
    compiled into the persistent cache, so it is loaded, not compiled again.)"""
    traces = []

    def block(runner, first, kept_slots):
        traces.append(1)
        return _engine._Runner.block(runner, first, kept_slots)

    monkeypatch.setattr(_engine, "_run_block", eqx.filter_jit(block))
    grid = rj.TimeGrid(dt=5e-3, t_final=1.0, save_every=10)
    output = short_output(1.0)
    results = [run_ensemble(paper, n, 0, grid=grid, output=output) for n in (200, 300, 450)]
    for dt, save_every in ((2.5e-3, 20), (1e-2, 5)):
        run_ensemble(paper, 200, 0, grid=rj.TimeGrid(dt, 1.0, save_every), output=output)
    run_ensemble(paper, 200, 0, grid=grid, output=rj.EnsembleOutput((0.4, 1.0), (0,)))
    assert len(traces) == 1
    # the padding never reaches a statistic: the first 200 realizations agree
    np.testing.assert_array_equal(results[0].slices.states, results[2].slices.states[:, :200])


@pytest.mark.slow
def test_until_stderr_stops_at_the_first_chunk_that_reaches_it(paper, tmp_path):
    """The run stops after the first chunk whose slice stds all have relative standard
    errors <= 4 % (the chunk before did not reach it), and equals, bit for bit, a run of
    the realizations it flew; a target out of reach runs to n. Resumed from a
    checkpoint cut back to its first chunk, the stopped run gives the same result,
    kept trajectories included."""
    grid = short_grid(0.01, 2.0)
    output = short_output(2.0, keep=(0, 250, 990))
    execution = rj.Execution(200)
    result = rj.run_ensemble(
        paper, 1000, 0, grid=grid, output=output, execution=execution, until=rj.UntilStderr(0.04)
    )
    assert result.n < 1000 and result.n % 200 == 0 and result.reached_stderr <= 0.04

    def largest_relative(samples):
        columns = [rj.VARIABLES.index(v) for v in rj.UntilStderr(0.04).variables]
        chosen = samples[:, :, columns]
        return np.max(Moments.of_samples(chosen, axis=1).std_stderr / chosen.std(axis=1, ddof=1))

    assert largest_relative(result.slices.states) == pytest.approx(result.reached_stderr, rel=1e-9)
    shorter = rj.run_ensemble(paper, result.n - 200, 0, grid=grid, output=short_output(2.0))
    assert largest_relative(shorter.slices.states) > 0.04
    kept = [i for i in output.keep if i < result.n]
    reference = rj.run_ensemble(
        paper,
        result.n,
        0,
        grid=grid,
        output=short_output(2.0, keep=kept),
        execution=execution,
    )
    for name in ("mean", "std", "std_stderr", "kept_indices"):
        np.testing.assert_array_equal(getattr(result, name), getattr(reference, name))
    np.testing.assert_array_equal(result.slices.states, reference.slices.states)
    np.testing.assert_array_equal(result.kept_states(), reference.kept_states())
    never = rj.run_ensemble(
        paper,
        400,
        0,
        grid=grid,
        output=short_output(2.0),
        until=rj.UntilStderr(1e-4),
    )
    assert never.n == 400 and never.reached_stderr > 1e-4
    folder = tmp_path / "checkpoint"
    first = rj.run_ensemble(
        paper,
        1000,
        0,
        grid=grid,
        output=output,
        execution=rj.Execution(200, checkpoint=folder),
        until=rj.UntilStderr(0.04),
    )
    manifest = json.loads((folder / "manifest.json").read_text())
    manifest["chunks"] = {k: v for k, v in manifest["chunks"].items() if k == "0"}
    (folder / "manifest.json").write_text(json.dumps(manifest))
    resumed = rj.run_ensemble(
        paper,
        1000,
        0,
        grid=grid,
        output=output,
        execution=rj.Execution(200, checkpoint=folder),
        until=rj.UntilStderr(0.04),
    )
    for run in (first, resumed):
        assert run.n == result.n
        np.testing.assert_array_equal(run.std, result.std)
        np.testing.assert_array_equal(run.kept_states(), result.kept_states())
    with pytest.raises(rj.ParameterError, match="until_stderr"):
        rj.UntilStderr(0.0)
