"""The per-step gimbal peaks (`ensemble._peaks.GimbalPeaks`) on hand-made states; the
ensemble check is `tests/test_control.py::test_per_realization_peaks_are_seen_at_every_step`."""

import dataclasses

import jax.numpy as jnp
import numpy as np
import pytest

import rocket_jax as rj
from rocket_jax.ensemble._peaks import GimbalPeaks, peak_names, peak_observers
from rocket_jax.integrate._flight import FlightCarry, Landing
from rocket_jax.model._state import launch_state


def test_gimbal_peaks_keep_the_largest_values_and_count_the_steps_at_a_limit():
    """On the pad (no attitude error, no rate: the command is 0) with tau = 0.05 s the
    actuator rate is -delta / tau, limited to 30 deg/s. Three steps: small angles (0.4
    deg/s), one axis at the 5 deg limit (its rate limited too), small again: the peaks
    are 5 deg, 30 deg/s and one step of dt at a limit; the cone angle's peak is 5 deg
    (one axis), the command's 0, the resultant rate's 30 deg/s and the rate asked for
    5 deg / 0.05 s = 100 deg/s."""
    params = rj.load_params("examples/gimbal.toml")
    control = params.control
    assert float(control.actuator_time_constant) == 0.05 and control.limits == "hard"
    dt = 1e-3
    observer = GimbalPeaks.of_control(control, params.launch, jnp.asarray(dt))
    at_rest = launch_state(params)
    limit = np.radians(float(control.max_angle_deg))
    accumulator = observer.init(FlightCarry(at_rest, (), jnp.zeros(2), None, Landing.none(at_rest)))
    for step, gimbal in enumerate(([0.02, -0.01], [0.0, -5.0], [0.01, 0.0])):
        state = dataclasses.replace(at_rest, gimbal=jnp.radians(jnp.asarray(gimbal)))
        carry = FlightCarry(state, (), jnp.zeros(2), None, Landing.none(state))
        accumulator = observer.update(accumulator, step, carry, jnp.zeros(2))
    peaks = dict(zip(peak_names(params), np.asarray(observer.peaks(accumulator)), strict=True))
    rate_limit = np.radians(float(control.max_rate_deg_s))
    assert peaks["gimbal_angle_peak_rad"] == pytest.approx(limit, rel=1e-15)
    assert peaks["gimbal_rate_peak_rad_s"] == pytest.approx(rate_limit, rel=1e-15)
    assert peaks["gimbal_time_at_limit_s"] == pytest.approx(dt, rel=1e-15)
    assert peaks["gimbal_cone_angle_peak_rad"] == pytest.approx(limit, rel=1e-14)
    assert peaks["gimbal_cone_angle_command_peak_rad"] == 0.0
    assert peaks["gimbal_rate_resultant_peak_rad_s"] == pytest.approx(rate_limit, rel=1e-15)
    assert peaks["gimbal_rate_resultant_command_peak_rad_s"] == pytest.approx(
        limit / 0.05, rel=1e-14
    )


def test_no_peaks_without_the_control(paper):
    assert peak_names(paper) == () and peak_observers(paper, 1e-3) == ()
    gimbal = rj.load_params("examples/gimbal.toml")
    assert len(peak_names(gimbal)) == 7 and len(peak_observers(gimbal, 1e-3)) == 1


def test_conical_limits_count_the_cone_angle_at_the_limit():
    """One step at (3.6, 3.6) deg, the rate limit out of reach (10^4 deg/s): each axis is
    below the 5 deg limit, the cone angle asin(sqrt 2 sin 3.6 deg) = 5.09 deg above it.
    Square limits count no step at the limit, conical ones the step; the peaks agree."""
    params = rj.load_params("examples/gimbal.toml")
    at_rest = launch_state(params)
    state = dataclasses.replace(at_rest, gimbal=jnp.radians(jnp.asarray([3.6, 3.6])))
    carry = FlightCarry(state, (), jnp.zeros(2), None, Landing.none(state))
    seen = {}
    for shape in ("square", "conical"):
        control = dataclasses.replace(params.control, max_rate_deg_s=1e4, limit_shape=shape)
        observer = GimbalPeaks.of_control(control, params.launch, jnp.asarray(1e-3))
        accumulator = observer.update(observer.init(carry), 0, carry, jnp.zeros(2))
        seen[shape] = dict(
            zip(peak_names(params), np.asarray(observer.peaks(accumulator)), strict=True)
        )
    cone = np.degrees(np.arcsin(np.sqrt(2.0) * np.sin(np.radians(3.6))))
    assert cone == pytest.approx(5.09, abs=5e-3)
    assert seen["square"]["gimbal_time_at_limit_s"] == 0.0
    assert seen["conical"]["gimbal_time_at_limit_s"] == pytest.approx(1e-3, rel=1e-15)
    for peaks in seen.values():
        assert np.degrees(peaks["gimbal_cone_angle_peak_rad"]) == pytest.approx(cone, rel=1e-13)
        assert np.degrees(peaks["gimbal_angle_peak_rad"]) == pytest.approx(3.6, rel=1e-13)
