"""Control authority against the area ratio (`design._authority`, `rocket-jax design
authority`): the peaks against the ensemble's, P(saturation at x) = P(peak >= x) against
an ensemble flown with the limit x, the quantile's AD derivative against central
differences, the front, and the command line."""

from __future__ import annotations

import dataclasses
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import rocket_jax as rj
from rocket_jax.core._quantile_sensitivity import quantile_derivative
from rocket_jax.design import _authority as authority
from rocket_jax.design import _control as tuning
from rocket_jax.integrate._grid import TimeGrid
from rocket_jax.model._attitude import rotation_matrix
from rocket_jax.model._sideload import SideLoadSpec

N, T, DT, EPS = 12, 2.0, 2e-3, 20.0
GRID = TimeGrid(dt=DT, t_final=T, save_every=1)
SIDE_LOAD = SideLoadSpec(gate_width=rj.DEFAULT_GATE_WIDTH)


@pytest.fixture(scope="module")
def base():
    return rj.load_params("examples/gimbal.toml")


@pytest.fixture(scope="module")
def study():
    return tuning.make_control_study(N, 3, grid=GRID, side_load=SIDE_LOAD)


@pytest.fixture(scope="module")
def flown(base, study):  # (values, tangents, divergence times)
    return authority.flights(base, study, EPS)


def _ensemble_peaks(params, max_angle_deg):
    control = dataclasses.replace(params.control, max_angle_deg=jnp.asarray(max_angle_deg))
    config = rj.with_area_ratio(dataclasses.replace(params, control=control), EPS)
    output = rj.EnsembleOutput(slice_times=(1.0,))
    result = rj.run_ensemble(config, N, 3, grid=GRID, side_load=SIDE_LOAD, output=output)
    return result.peaks.values


def _ensemble(params, max_angle_deg):
    control = dataclasses.replace(params.control, max_angle_deg=jnp.asarray(max_angle_deg))
    config = rj.with_area_ratio(dataclasses.replace(params, control=control), EPS)
    output = rj.EnsembleOutput(slice_times=(1.0,), keep=tuple(range(N)))
    return rj.run_ensemble(config, N, 3, grid=GRID, side_load=SIDE_LOAD, output=output)


def _commanded_peaks(params, result):
    """arcsin of the largest |u| = |K_p e - K_d omega| of each kept flight, in NumPy."""
    control = params.control
    kp, kd = float(control.proportional_gain), float(control.derivative_gain)
    euler, omega = np.asarray(result.kept.state.euler), np.asarray(result.kept.state.omega)
    peaks = []
    for angles, rates in zip(euler[:, 1:], omega[:, 1:], strict=True):
        axes = np.asarray(jax.vmap(rotation_matrix)(angles))
        r_body = axes[:, :, 0]  # R (1, 0, 0): the vertical in body axes
        u1 = -(kp * r_body[:, 1] - kd * rates[:, 2])
        u2 = kp * -r_body[:, 2] - kd * rates[:, 1]
        peaks.append(np.degrees(np.arcsin(np.max(np.abs([u1, u2])))))
    return np.array(peaks)


@pytest.mark.slow
def test_peaks_are_the_commands_and_a_limit_acts_on_exactly_the_flights_above_it(base, flown):
    values, _, diverged = flown
    peaks = values[:, 1]
    assert np.all(np.isinf(diverged)) and np.all(peaks > 0.0)
    unlimited = _ensemble(base, authority.UNLIMITED_DEG)
    np.testing.assert_allclose(_commanded_peaks(base, unlimited), peaks, rtol=1e-9)
    assert np.all(np.degrees(unlimited.peaks.values[:, 0]) < peaks)  # the lagged angle peaks lower
    # a limit between the 8th and 9th peaks acts on the top four flights, and only on them
    ordered = np.sort(peaks)
    limit = 0.5 * (ordered[7] + ordered[8])
    limited = _ensemble(base, limit)
    same = np.all(
        np.asarray(limited.kept.state.gimbal) == np.asarray(unlimited.kept.state.gimbal),
        axis=(1, 2),
    )
    np.testing.assert_array_equal(same, peaks < limit)
    assert np.all(np.degrees(limited.peaks.values[:, 0]) <= limit)


@pytest.mark.slow
def test_the_quantile_and_its_derivative_match_numpy_and_central_differences(base, study, flown):
    point = authority.control_authority_at(base, study, EPS, quantile=0.5)
    values, tangents, _ = flown
    assert point.gimbal_needed == np.quantile(values[:, 1], 0.5)
    assert point.mean_altitude == pytest.approx(values[:, 0].mean(), rel=1e-15)
    h = 1e-4 * EPS
    up = authority.control_authority_at(base, study, EPS + h, quantile=0.5)
    down = authority.control_authority_at(base, study, EPS - h, quantile=0.5)
    central = (up.gimbal_needed - down.gimbal_needed) / (2 * h)
    # on common keys the sample quantile moves with its order statistics: the pathwise
    # derivative is its derivative; the consistent estimate averages near the quantile
    assert point.gimbal_needed_derivative_pathwise == pytest.approx(central, rel=1e-4)
    expected = quantile_derivative(values[:, 1], tangents[:, 1], 0.5)
    assert point.gimbal_needed_derivative == expected.derivative
    assert point.gimbal_needed_derivative_stderr == expected.stderr > 0.0
    altitude = (up.mean_altitude - down.mean_altitude) / (2 * h)
    assert point.mean_altitude_derivative == pytest.approx(altitude, rel=1e-6)
    assert point.mean_altitude_derivative < 0.0  # a larger exit loses altitude here
    lower, upper = point.gimbal_needed_interval
    assert lower <= point.gimbal_needed <= upper


def _point(eps, altitude, needed, unstable=()):
    return authority.AuthorityPoint(
        eps,
        altitude,
        1.0,
        0.0,
        0.0,
        needed,
        (None, None),
        0.0,
        0.0,
        0.0,
        needed,
        0,
        0.997,
        list(unstable),
        10,
    )


def test_the_front_keeps_the_points_nothing_beats():
    points = [_point(10, 100.0, 0.0), _point(15, 120.0, 0.2), _point(20, 110.0, 0.3)]
    points.append(_point(25, 120.0, 0.25))  # beaten by eps 15 in angle, tied in altitude
    points.append(_point(30, 130.0, 0.1, unstable=[(3, 1.5)]))  # would beat all: diverged
    points.append(_point(35, np.nan, 0.0))
    assert authority.AuthoritySweep(tuple(points)).front == [0, 1]


@pytest.mark.slow
def test_command_line_writes_the_sweep_and_refuses_bad_input(capsys, tmp_path):
    from rocket_jax.cli import main

    folder = tmp_path / "authority"
    argv = ["design", "authority", "--config", "examples/gimbal.toml", "--n", str(N)]
    argv += ["--seed", "3", "--t-final", str(T), "--dt", str(DT), "--area-ratios", "10", "20"]
    assert main([*argv, "--out", str(folder), "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert "front" in out
    data = json.loads((folder / "authority.json").read_text())
    assert [p["area_ratio"] for p in data["points"]] == [10.0, 20.0]
    no_separation, separated = data["points"]
    assert no_separation["gimbal_needed"] == 0.0  # no side loads below eps 14.6: no gimbal
    assert separated["gimbal_needed"] > 0.0 and data["front_area_ratios"] == [10.0]
    assert separated["capped"] == 0 and separated["unstable"] == []
    assert (folder / "authority.png").stat().st_size > 10_000
    for bad, message in [
        (["design", "authority", "--n", "4", "--t-final", "1"], "add a [control] table"),
        ([*argv, "--quantile", "1.5"], "--quantile"),
        ([*argv, "--area-ratios", "0.5"], "area ratio 0.5"),
    ]:
        assert main([*bad, "--out", str(tmp_path / "bad"), "--no-progress"]) == 2
        assert message in capsys.readouterr().err


def test_the_authority_plot_takes_an_interval_above_its_quantile(tmp_path):
    """At N = 8 and q = 0.997 the interval's lower end is the largest peak, above the
    interpolated quantile: the plot draws it (matplotlib refuses a negative bar)."""
    from rocket_jax.io._tuning import plot_authority

    def point(ratio, needed, low):
        return authority.AuthorityPoint(
            ratio, 30.0, 0.1, 0.5, 0.05, needed, (low, None), 0.01, 0.0, 0.0, low, 0, 0.997, [], 8
        )

    sweep = authority.AuthoritySweep((point(10.0, 0.0, 0.0), point(20.0, 0.2727, 0.2734)))
    path = plot_authority(tmp_path / "authority.png", sweep, 1.0)
    assert path.stat().st_size > 10_000
