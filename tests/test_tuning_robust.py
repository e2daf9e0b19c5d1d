"""Tuning that holds up (`analysis._margins`, `design._control`): the margin penalty and its
gradient against the closed form of the sampled-free PD double integrator, J with the
penalty is J without plus the penalty, and a dispersed study flies the ensemble's draws."""

from __future__ import annotations

import dataclasses
import json
import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import rocket_jax as rj
from rocket_jax.analysis._control import pitch_plane
from rocket_jax.analysis._margins import MarginPenalty
from rocket_jax.design import _control as tuning
from rocket_jax.integrate._grid import TimeGrid
from rocket_jax.io import _config as config
from rocket_jax.model._dispersion import Dispersion, Normal
from rocket_jax.model._params import ParameterError
from rocket_jax.model._sideload import SideLoadSpec

FIELDS = tuning.DEFAULT_FIELDS


@pytest.fixture(scope="module")
def ideal():
    """The gimbal example with an ideal actuator: the loop is mu_c (K_p + K_d s) / s^2."""
    params = config.load_params("examples/gimbal.toml")
    control = dataclasses.replace(params.control, actuator_time_constant=0.0)
    return dataclasses.replace(params, control=control)


def closed_form_phase_margin(mu, log_kp, log_kd):
    """PM [deg] of mu (K_p + K_d s) / s^2: |L(j w)| = 1 at w^2 = (mu^2 K_d^2 +
    sqrt(mu^4 K_d^4 + 4 mu^2 K_p^2)) / 2, PM = atan2(K_d w, K_p)."""
    kp, kd = jnp.exp(log_kp), jnp.exp(log_kd)
    w2 = 0.5 * (mu**2 * kd**2 + jnp.sqrt(mu**4 * kd**4 + 4 * mu**2 * kp**2))
    return jnp.degrees(jnp.arctan2(kd * jnp.sqrt(w2), kp))


def test_the_phase_margin_penalty_and_its_gradient_match_the_closed_form(ideal):
    mu = pitch_plane(ideal).control_authority
    x = tuning.log_values(ideal, FIELDS)
    margin = float(closed_form_phase_margin(mu, *x))
    assert pitch_plane(ideal).phase_margin_deg() == pytest.approx(margin, rel=1e-9)
    penalty = MarginPenalty(weight=0.5, min_phase_margin_deg=margin + 10.0)

    def closed(x):
        return 0.5 * (penalty.min_phase_margin_deg - closed_form_phase_margin(mu, *x)) ** 2

    value, gradient = penalty.value_and_gradient(
        lambda at: tuning.with_log_values(ideal, FIELDS, at), x
    )
    assert value == pytest.approx(50.0, rel=1e-9)
    np.testing.assert_allclose(gradient, jax.grad(closed)(jnp.asarray(x)), rtol=1e-6)
    met = MarginPenalty(weight=0.5, min_phase_margin_deg=margin - 1.0)
    assert met.value_and_gradient(lambda at: tuning.with_log_values(ideal, FIELDS, at), x) == (
        0.0,
        pytest.approx(np.zeros(2)),
    )


def test_the_high_gain_margin_shortfall_of_a_lagged_loop():
    """With the lag, the hold and a delay the phase falls through -180 deg: the high gain
    margin in dB is 20 log10 of `PitchPlane.gain_margins`' factor, and its shortfall is
    what the penalty reads."""
    params = config.load_params("examples/gimbal.toml")
    sampled = dataclasses.replace(params.control, rate_hz=50.0, delay_s=0.01)
    params = dataclasses.replace(params, control=sampled)
    _, high = pitch_plane(params).gain_margins()
    high_db = 20.0 * math.log10(high)
    shortfall = MarginPenalty(min_phase_margin_deg=0.0, min_gain_margin_db=high_db + 3.0)
    np.testing.assert_allclose(shortfall.shortfalls(params), [0.0, 0.0, 3.0], atol=1e-9)


N, GRID = 6, TimeGrid(dt=2e-3, t_final=0.4, save_every=1)
DISPERSION = Dispersion(
    ("vehicle.mass", "control.actuator_time_constant"), (Normal(40.0), Normal(0.01))
)


@pytest.fixture(scope="module")
def gimbal():
    return config.load_params("examples/gimbal.toml")


def _study(dispersion, params=None, seed=2):
    side_load = SideLoadSpec(gate_width=rj.DEFAULT_GATE_WIDTH)
    return tuning.make_control_study(
        N, seed, grid=GRID, side_load=side_load, dispersion=dispersion, params=params
    )


@pytest.mark.slow
def test_a_dispersed_study_flies_the_ensembles_draws_and_the_penalty_adds(gimbal):
    """Realization i of the dispersed study flies the nominal study's flight of the
    parameters the ensemble would draw for it (`Dispersion.sample`, same seed), and J
    with a margin penalty is J without it plus the penalty (gradient likewise)."""
    dispersed = _study(DISPERSION, gimbal)
    nominal = _study(None)
    draws = DISPERSION.sample(gimbal, 2, N)
    dispersed_outcome = eqx.filter_jit(dispersed.outcome)  # compiled once, i traced
    nominal_outcome = eqx.filter_jit(nominal.outcome)
    for i in (0, 4):
        drawn = rj.with_value(gimbal, "vehicle.mass", draws[i, 0])
        drawn = rj.with_value(drawn, "control.actuator_time_constant", draws[i, 1])
        a = dispersed_outcome(gimbal, jnp.asarray(i))
        b = nominal_outcome(drawn, jnp.asarray(i))
        np.testing.assert_allclose(a.q, b.q, rtol=1e-12)
        # the draws matter: the undispersed vehicle flies otherwise
        assert not np.allclose(nominal_outcome(gimbal, jnp.asarray(i)).q, a.q, rtol=1e-6)
    plain = tuning.ControlObjective()
    penalised = dataclasses.replace(plain, penalty=MarginPenalty(min_phase_margin_deg=60.0))
    without = tuning.evaluate_control(gimbal, dispersed, plain, gradient="forward")
    with_it = tuning.evaluate_control(gimbal, dispersed, penalised, gradient="forward")
    x = tuning.log_values(gimbal, FIELDS)
    value, gradient = penalised.penalty.value_and_gradient(
        lambda at: tuning.with_log_values(gimbal, FIELDS, at), x
    )
    assert value > 0.0 and with_it.penalty == value
    assert with_it.objective == without.objective + value
    np.testing.assert_array_equal(with_it.gradient, without.gradient + gradient)
    np.testing.assert_array_equal(with_it.objective_stderr, without.objective_stderr)


def test_a_tuned_field_cannot_be_dispersed(gimbal):
    gains = Dispersion(("control.proportional_gain",), (Normal(0.1),))
    study = _study(gains, gimbal)
    with pytest.raises(ParameterError, match="both tuned and dispersed"):
        tuning.evaluate_control(gimbal, study, tuning.ControlObjective(), gradient=None)
    with pytest.raises(ParameterError, match="needs the parameters"):
        _study(gains)


@pytest.mark.slow
def test_the_command_tunes_over_the_dispersion_with_the_penalty(tmp_path, capsys):
    from rocket_jax.cli import main

    path = tmp_path / "dispersed.toml"
    path.write_text(
        open("examples/gimbal.toml").read()
        + '\n[dispersion]\n"vehicle.mass" = { distribution = "normal", std = 40.0 }\n'
    )
    folder = tmp_path / "out"
    argv = ["design", "control", "--config", str(path), "--n", str(N), "--t-final", "0.4"]
    argv += ["--dt", "0.002", "--steps", "1", "--dispersed", "--margin-weight", "0.01"]
    argv += ["--min-phase-margin-deg", "60", "--no-holdout", "--no-progress", "--out", str(folder)]
    assert main(argv) == 0
    data = json.loads((folder / "control_tuning.json").read_text())
    assert data["dispersion"] == ["vehicle.mass"]
    assert data["penalty"] == {
        "kind": "MarginPenalty",
        "weight": 0.01,
        "min_phase_margin_deg": 60.0,
        "min_gain_margin_db": 6.0,
    }
    assert data["start"]["penalty"] > 0.0
    assert "margins [PM >= 60 deg" in data["objective"]
