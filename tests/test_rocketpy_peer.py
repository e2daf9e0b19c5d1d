"""A full flight against RocketPy (`benchmarks/peers/rocketpy_aero.py`): the finned rocket
of `examples/finned.toml`, matched in mass, inertia, thrust, drag and geometry, in a
5 m/s cross wind, 20 s from a 30 m/s start on the pad.

Tolerances, from what differs between the two (the peer's docstring): altitude 0.1 %
(measured 0.015 % at 20 s), the drift along the wind 3 % (measured 1.5 % at 5 s, 1.25 % at
20 s: RocketPy damps each surface at its own omega x r, rocket_jax lumps them at the centre
of pressure), the axis tilt 0.2 degrees (measured 0.12), the cross-wind drift below 0.5 %
of the along-wind one (RocketPy keeps the Earth's rotation: 2.3 m at 20 s; rocket_jax 0),
the static margin at Mach 0 to 1e-9 (both Barrowman)."""

import dataclasses
import sys
from pathlib import Path

import numpy as np
import pytest

import rocket_jax as rj

pytest.importorskip("rocketpy")
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from peers import rocketpy_aero  # noqa: E402


@pytest.fixture(scope="module")
def flights():
    params = rj.load_params("examples/finned.toml")
    params = dataclasses.replace(params, wind=rj.ConstantWind(speed=5.0, azimuth_deg=0.0))
    return rocketpy_aero.compared(params)


@pytest.mark.slow
def test_finned_flight_in_a_cross_wind_agrees_with_rocketpy(flights):
    ours, theirs = flights["altitude_m"]
    np.testing.assert_allclose(ours, theirs, rtol=1e-3)
    ours_y, theirs_y = flights["Y_m"]
    assert np.all(ours_y < -40.0)  # upwind: the wind blows towards +Y
    np.testing.assert_allclose(ours_y, theirs_y, rtol=0.03)
    assert np.all(np.abs(flights["Z_m"][1]) < 5e-3 * np.abs(theirs_y))
    ours_tilt, theirs_tilt = flights["tilt_deg"]
    np.testing.assert_allclose(ours_tilt, theirs_tilt, atol=0.2)
    margin, rocketpy_margin = flights["static_margin_cal"]
    assert margin == pytest.approx(rocketpy_margin, rel=1e-9)
