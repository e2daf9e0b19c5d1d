"""Monte Carlo ensembles: physics of the spread, reproducibility, bounded memory.

Sizes: the 1000-realization run (direct, per_step, dt = 1 ms, 25 s) is the no-NaN check
and serves the symmetry tests (at N = 1000 the F-test of equal variances detects a ratio
of 1.45 with power 0.99 at its 0.001 level, 1.3 with 0.80); the same check at N = 10 000 and
100 000 is `benchmarks/bench_ensemble.py`'s (`all_finite`, `n_faulty`). The dt studies
use 500-1000 realizations, enough for their margins (stated at each test).
"""

import json

import numpy as np
import pytest
from scipy import stats

import rocket_jax as rj
from rocket_jax.core._moments import Moments
from rocket_jax.ensemble._engine import BLOCK, run_ensemble
from rocket_jax.ensemble._faults import FAULTS, EnsembleFault, fault_flags
from rocket_jax.model import _temporal as sl
from rocket_jax.model._dynamics import VARIABLES

SLICES = (1.0, 2.5, 7.0, 15.0, 25.0)
BIG_N = 1000


@pytest.fixture(scope="module")
def big(paper):
    return run_ensemble(
        paper,
        BIG_N,
        seed=1,
        grid=rj.TimeGrid(dt=1e-3, t_final=25.0, save_every=100),
        output=rj.EnsembleOutput(slice_times=SLICES, keep=(0, 1)),
    )


def column(name):
    return VARIABLES.index(name)


@pytest.mark.slow
def test_no_nan_or_inf_in_a_thousand_realizations(big):
    assert big.n == BIG_N and big.slices.shape == (5, BIG_N, 12)
    assert big.n_faulty == 0  # none flagged at Table I
    for array in (big.mean, big.std, big.min, big.max, big.slices):
        assert np.all(np.isfinite(array))


@pytest.mark.slow
def test_roll_rate_is_exactly_zero_in_every_realization(big):
    wx = column("wx_rad_s")
    assert np.all(big.min[:, wx] == 0.0) and np.all(big.max[:, wx] == 0.0)
    assert np.all(big.slices[:, :, wx] == 0.0)


@pytest.mark.slow
def test_side_loads_spread_pitch_and_yaw(big):
    wy, wz = column("wy_rad_s"), column("wz_rad_s")
    i11 = int(np.argmin(np.abs(big.t - 11.0)))
    assert big.std[i11, wy] > 0.01 and big.std[i11, wz] > 0.01
    kept = big.kept.side_force
    assert np.any(kept[:, :50] != 0.0) and np.all(kept[:, 120:] == 0.0)  # ends near 11.3 s


@pytest.mark.slow
def test_mean_lateral_position_is_zero_within_three_standard_errors(big):
    for name in ("Y_m", "Z_m"):
        samples = big.slices[:, :, column(name)]
        z = samples.mean(axis=1) / (samples.std(axis=1, ddof=1) / np.sqrt(big.n))
        assert np.all(np.abs(z) < 3.0), (name, z)


@pytest.mark.slow
def test_y_and_z_statistics_are_symmetric(big):
    """Equal variances of Y and Z (and of vY, vZ) at every slice: two-sided F-test, p > 0.001."""
    for a, b in (("Y_m", "Z_m"), ("vY_m_s", "vZ_m_s"), ("wy_rad_s", "wz_rad_s")):
        for k in range(len(SLICES)):
            x, y = big.slices[k, :, column(a)], big.slices[k, :, column(b)]
            ratio = np.var(x, ddof=1) / np.var(y, ddof=1)
            p = 2 * min(
                stats.f.cdf(ratio, big.n - 1, big.n - 1), stats.f.sf(ratio, big.n - 1, big.n - 1)
            )
            assert p > 0.001, (a, b, SLICES[k], ratio)


@pytest.mark.slow
def test_statistics_merge_exactly(big):
    """The streamed statistics equal those of the kept slices, computed at once."""
    for k, time in enumerate(SLICES):
        i = int(np.argmin(np.abs(big.t - time)))
        np.testing.assert_allclose(big.mean[i], big.slices[k].mean(axis=0), rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(
            big.std[i], big.slices[k].std(axis=0, ddof=1), rtol=1e-9, atol=1e-12
        )
        np.testing.assert_array_equal(big.min[i], big.slices[k].min(axis=0))


def wy_std_at_11s(paper, temporal, dt, n):
    result = run_ensemble(
        paper,
        n,
        seed=5,
        grid=rj.TimeGrid(dt=dt, t_final=11.0, save_every=round(11.0 / dt)),
        side_load=rj.SideLoadSpec(temporal=temporal),
        output=rj.EnsembleOutput(slice_times=(11.0,), keep=()),
    )
    return float(result.std[-1, column("wy_rad_s")])


@pytest.mark.slow
def test_ou_spread_does_not_depend_on_dt(paper):
    """OU, dt 1 ms -> 0.5 ms: std of w_y at 11 s moves by < 3 %. The statistical noise is
    controlled by coupling: both runs sample the same OU paths on a 0.5 ms noise clock
    (substeps 2 and 1), so their difference is the discretisation effect alone."""
    coarse = wy_std_at_11s(paper, sl.OrnsteinUhlenbeck(substeps=2), 1e-3, 500)
    fine = wy_std_at_11s(paper, sl.OrnsteinUhlenbeck(substeps=1), 5e-4, 500)
    assert abs(coarse / fine - 1) < 0.03, (coarse, fine)


@pytest.mark.slow
def test_per_step_spread_grows_like_sqrt_dt(paper):
    """per_step draws white noise of intensity ~ dt (`docs/model.md#time-correlation`):
    std(w_y at 11 s) doubles from dt = 1 ms to 4 ms. With 1000 realizations each, the
    ratio's standard error is about 3 %, so +-10 % is a 3-sigma band; the independent
    re-derivation measured 0.032 rad/s at 1 ms (`docs/model.md#time-correlation`)."""
    std_1ms = wy_std_at_11s(paper, sl.PerStep(), 1e-3, BLOCK * 10)
    std_4ms = wy_std_at_11s(paper, sl.PerStep(), 4e-3, BLOCK * 10)
    assert std_4ms / std_1ms == pytest.approx(2.0, rel=0.10)
    assert std_1ms == pytest.approx(0.032, rel=0.10)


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


@pytest.mark.slow
def test_statistics_only_run_keeps_no_per_realization_data(paper):
    """For million-realization runs: no slices, no kept trajectories, a small chunk size;
    what is returned does not grow with n."""
    result = run_ensemble(
        paper,
        300,
        seed=0,
        grid=rj.TimeGrid(t_final=1.0, save_every=100),
        output=rj.EnsembleOutput(slice_times=(), keep=()),
        execution=rj.Execution(chunk_size=100),
    )
    assert result.slices.shape == (0, 300, 12) and result.kept is None
    assert result.mean.shape == (11, 12) and np.all(np.isfinite(result.std))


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


FAULT_GRID = rj.TimeGrid(dt=5e-3, t_final=25.0, save_every=20)


@pytest.fixture(scope="module")
def tumbling(paper):
    """L_s ten times Table I's: side loads large enough that some realizations tip over
    and come back to the ground (45 of 100 at dt = 5 ms, seed 3) or pitch past
    pi/2 - 0.01 (1 of them; 42 of 100 with margin 0.1: measured)."""
    return rj.with_value(paper, "separation.interaction_length", 0.3)


@pytest.mark.slow
def test_faulty_realizations_are_flagged_and_kept_out_of_the_statistics(tumbling):
    n = 100
    output = rj.EnsembleOutput(slice_times=(25.0,), keep=tuple(range(n)))
    policy = rj.FaultPolicy(euler_margin=0.1)
    result = run_ensemble(tumbling, n, 3, grid=FAULT_GRID, output=output, faults=policy)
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
    assert result.slices.shape == (1, usable.size, 12)


@pytest.mark.slow
def test_fail_fast_stops_at_the_first_flagged_realization(tumbling):
    with pytest.raises(EnsembleFault, match=r"realization \d+, .* at t = .* \(fail_fast\)"):
        run_ensemble(
            tumbling,
            100,
            3,
            grid=FAULT_GRID,
            output=rj.EnsembleOutput(slice_times=(25.0,), keep=()),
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
            grid=FAULT_GRID,
            output=rj.EnsembleOutput((25.0,), ()),
            faults=everyone,
        )


@pytest.mark.slow
def test_realizations_that_come_down_are_kept_at_their_impact_state(tumbling):
    """Impacts are outcomes, not faults: every realization whose saved altitude reaches
    0 after lift-off is reported with its impact time and position, stays at its state
    at impact from then on (X = 0, nothing moves), and is in the statistics."""
    n = 100
    output = rj.EnsembleOutput(slice_times=(25.0,), keep=tuple(range(n)))
    result = run_ensemble(tumbling, n, 3, grid=FAULT_GRID, output=output)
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
    stays = run_ensemble(too_heavy, 100, 0, grid=FAULT_GRID, output=rj.EnsembleOutput((25.0,), ()))
    assert stays.n_impacted == 100 and (stays.impact_times == 0.0).all()
    assert stays.n_faulty == 0 and (stays.mean == 0.0).all()


@pytest.mark.slow
def test_one_compiled_block_program_serves_every_n_dt_and_slice(paper, monkeypatch):
    """n, dt, the save interval and the slice times are traced values of the block
    program, not part of its shape: ensembles of 200, 300 and 450 realizations (the last
    block padded differently each time), then dt = 2.5 and 10 ms at the same saved times
    and another slice time, trace it once."""
    import equinox as eqx

    from rocket_jax.ensemble import _engine

    traces = []

    def counted(runner, first, kept_slots):
        traces.append(1)
        return _engine._Runner.block(runner, first, kept_slots)

    monkeypatch.setattr(_engine, "_run_block", eqx.filter_jit(counted))
    grid = rj.TimeGrid(dt=5e-3, t_final=0.5, save_every=20)
    output = rj.EnsembleOutput(slice_times=(0.5,), keep=())
    results = [run_ensemble(paper, n, 0, grid=grid, output=output) for n in (200, 300, 450)]
    for dt, save_every in ((2.5e-3, 40), (1e-2, 10)):
        run_ensemble(paper, 200, 0, grid=rj.TimeGrid(dt, 0.5, save_every), output=output)
    run_ensemble(paper, 200, 0, grid=grid, output=rj.EnsembleOutput((0.4,), ()))
    assert len(traces) == 1
    # the padding never reaches a statistic: the first 200 realizations agree
    np.testing.assert_array_equal(results[0].slices, results[2].slices[:, :200])


@pytest.mark.slow
def test_kept_trajectories_are_the_realizations_behind_the_statistics(paper):
    """Kept trajectories come out of the same block program as the statistics: at the
    slice times they equal the slice samples bit for bit, in any block, in the order
    asked for (duplicates included)."""
    grid = rj.TimeGrid(dt=5e-3, t_final=0.5, save_every=20)
    keep = (249, 7, 120, 7)
    result = run_ensemble(paper, 250, 3, grid=grid, output=rj.EnsembleOutput((0.3, 0.5), keep))
    assert result.n_faulty == 0
    np.testing.assert_array_equal(result.kept_indices, keep)
    at_slices = result.kept_states()[:, [3, 5], :]  # saved every 0.1 s
    np.testing.assert_array_equal(at_slices.transpose(1, 0, 2), result.slices[:, list(keep)])


@pytest.mark.slow
def test_ensemble_standard_errors_match_the_samples(paper):
    result = rj.run_ensemble(
        paper, 250, 3, grid=rj.TimeGrid(0.01, 2.0, 10), output=rj.EnsembleOutput((2.0,), ())
    )
    np.testing.assert_allclose(
        result.std_stderr[-1], Moments.of_samples(result.slices[0]).std_stderr, rtol=1e-8
    )
    np.testing.assert_allclose(result.mean_stderr, result.std / np.sqrt(250), rtol=1e-12)


@pytest.mark.slow
def test_default_slices_past_the_end_are_dropped_asked_for_ones_refused(paper):
    """The default slices (1, 2.5, 7, 15, 25 s) are those up to the last saved time: a
    2 s run keeps 1 s, exactly as if asked for; a slice asked for past the end is an
    error, before any flight."""
    grid = rj.TimeGrid(0.01, 2.0, 10)
    default = rj.run_ensemble(paper, 100, 3, grid=grid, output=rj.EnsembleOutput(keep=()))
    asked = rj.run_ensemble(paper, 100, 3, grid=grid, output=rj.EnsembleOutput((1.0,), ()))
    np.testing.assert_array_equal(default.slice_times, [1.0])
    np.testing.assert_array_equal(default.slices, asked.slices)
    assert rj.EnsembleOutput().slice_times_until(7.0) == (1.0, 2.5, 7.0)
    assert rj.EnsembleOutput().slice_times_until(25.0) == rj.DEFAULT_SLICE_TIMES
    with pytest.raises(rj.ParameterError, match="time slice 15.0 s is not a saved time"):
        rj.run_ensemble(
            paper, 100, grid=rj.TimeGrid(1e-3, 7.0, 10), output=rj.EnsembleOutput((2.5, 15.0))
        )


@pytest.mark.slow
def test_until_stderr_stops_at_the_first_chunk_that_reaches_it(paper, tmp_path):
    """The run stops after the first chunk whose slice stds all have relative standard
    errors <= 4 % (the chunk before did not reach it), and equals, bit for bit, a run of
    the realizations it flew; a target out of reach runs to n. Resumed from a
    checkpoint cut back to its first chunk, the stopped run gives the same result,
    kept trajectories included."""
    grid = rj.TimeGrid(0.01, 2.0, 10)
    output = rj.EnsembleOutput((1.0, 2.0), (0, 250, 990))
    execution = rj.Execution(200)
    result = rj.run_ensemble(
        paper, 1000, 0, grid=grid, output=output, execution=execution, until=rj.UntilStderr(0.04)
    )
    assert result.n < 1000 and result.n % 200 == 0 and result.reached_stderr <= 0.04

    def largest_relative(samples):
        columns = [rj.VARIABLES.index(v) for v in rj.UntilStderr(0.04).variables]
        chosen = samples[:, :, columns]
        return np.max(Moments.of_samples(chosen, axis=1).std_stderr / chosen.std(axis=1, ddof=1))

    assert largest_relative(result.slices) == pytest.approx(result.reached_stderr, rel=1e-9)
    shorter = rj.run_ensemble(
        paper, result.n - 200, 0, grid=grid, output=rj.EnsembleOutput((1.0, 2.0), ())
    )
    assert largest_relative(shorter.slices) > 0.04
    kept = [i for i in output.keep if i < result.n]
    reference = rj.run_ensemble(
        paper,
        result.n,
        0,
        grid=grid,
        output=rj.EnsembleOutput((1.0, 2.0), kept),
        execution=execution,
    )
    for name in ("mean", "std", "std_stderr", "slices", "kept_indices"):
        np.testing.assert_array_equal(getattr(result, name), getattr(reference, name))
    np.testing.assert_array_equal(result.kept_states(), reference.kept_states())
    never = rj.run_ensemble(
        paper,
        400,
        0,
        grid=grid,
        output=rj.EnsembleOutput((1.0, 2.0), ()),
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
