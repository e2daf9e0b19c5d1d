"""Quaternion attitude kinematics (model._attitude): the conversions, agreement with the
paper's Euler-angle kinematics where those are regular, and flights through theta = 90°."""

import dataclasses

import numpy as np
import pytest

import rocket_jax as rj
from rocket_jax.model import _attitude as attitude
from rocket_jax.model._attitude import rotation_matrix
from rocket_jax.model._dynamics import euler_rates


def skew(w):
    return np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])


def test_conversions_and_kinematics_match_the_euler_convention():
    """For random attitudes with |theta| < 90°: the quaternion of R(phi, theta, psi) gives
    R back and the same angles; R' from q' = q (x) (0, w) / 2 is -[w x] R, the relation
    Eq. 15's Euler rates satisfy (checked too, by central differences)."""
    rng = np.random.default_rng(2)
    for _ in range(20):
        euler = rng.uniform([-3.0, -1.5, -3.0], [3.0, 1.5, 3.0])
        omega = rng.normal(size=3)
        r = np.asarray(rotation_matrix(euler))
        q = attitude.quaternion_from_rotation(r)
        assert np.linalg.norm(q) == pytest.approx(1.0, abs=1e-14)
        np.testing.assert_allclose(attitude.rotation_from_quaternion(q), r, atol=1e-14)
        np.testing.assert_allclose(attitude.euler_from_quaternion(q), euler, atol=1e-12)
        h = 1e-6
        qd = np.asarray(attitude.quaternion_rate(q, omega))
        rd = (
            np.asarray(attitude.rotation_from_quaternion(q + h * qd))
            - np.asarray(attitude.rotation_from_quaternion(q - h * qd))
        ) / (2 * h)
        np.testing.assert_allclose(rd, -skew(omega) @ r, atol=1e-8)
        ed = np.asarray(euler_rates(euler, omega, np.zeros(3)))
        rd_euler = (
            np.asarray(rotation_matrix(euler + h * ed))
            - np.asarray(rotation_matrix(euler - h * ed))
        ) / (2 * h)
        np.testing.assert_allclose(rd_euler, -skew(omega) @ r, atol=1e-7)


@pytest.mark.slow
def test_quaternion_flight_agrees_with_euler_to_1e9(paper):
    """A constant side force and a tilted launch (theta stays far from 90°): the two
    kinematics give the same flight, Euler angles to 1e-9 rad and positions to 1e-9
    relative, over 20 s at dt = 1 ms."""
    tilted = rj.with_value(
        rj.with_value(paper, "launch.elevation_deg", 3.0), "launch.azimuth_deg", 40.0
    )
    grid = rj.TimeGrid(1e-3, 20.0, 100)
    euler = rj.simulate(tilted, grid, side_force=(150.0, -90.0))
    quaternion_params = dataclasses.replace(tilted, attitude="quaternion")
    quaternion = rj.simulate(quaternion_params, grid, side_force=(150.0, -90.0))
    a, b = np.asarray(euler.state.as_array()), np.asarray(quaternion.state.as_array())
    assert np.abs(a[:, 7]).max() < 1.2  # regular all along
    np.testing.assert_allclose(b[:, 6:9], a[:, 6:9], atol=1e-9)
    np.testing.assert_allclose(b[:, :3], a[:, :3], rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(b[:, 9:], a[:, 9:], atol=1e-9)


@pytest.mark.slow
def test_tumbling_realizations_fly_through_90_degrees(paper):
    """L_s ten times Table I's: with Euler angles some realizations reach the
    singularity and are left out; with quaternions none is flagged, every state is
    finite, the quaternions stay unit, and realizations that pitch past 90° are flown."""
    tumbling = rj.with_value(paper, "separation.interaction_length", 0.3)
    # the paper's slices, 100 kept: with Euler angles the program of test_ensemble's
    # long runs
    grid = rj.TimeGrid(5e-3, 25.0, 20)
    output = rj.EnsembleOutput(rj.DEFAULT_SLICE_TIMES, tuple(range(100)))
    by_euler = rj.run_ensemble(
        tumbling, 100, 3, grid=grid, output=output, faults=rj.FaultPolicy(0.1)
    )
    assert by_euler.n_faulty > 10
    quaternion_params = dataclasses.replace(tumbling, attitude="quaternion")
    by_quaternion = rj.run_ensemble(quaternion_params, 100, 3, grid=grid, output=output)
    assert by_quaternion.n_faulty == 0
    assert np.isfinite(by_quaternion.kept_states()).all()
    q = np.asarray(by_quaternion.kept.state.quaternion)
    np.testing.assert_allclose(np.linalg.norm(q, axis=-1), 1.0, atol=1e-12)
    # the body axis (first row of R) tilts past the horizontal in some realizations
    axis_up = 1 - 2 * (q[..., 2] ** 2 + q[..., 3] ** 2)  # R_00: the axis' vertical part
    assert (axis_up.min(axis=1) < 0.0).any()
