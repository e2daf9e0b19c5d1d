"""Controller gains tuned by gradient through the ensemble (`design._control`,
`rocket-jax design control`): the objective's terms against the saved flights, its
gradients against central differences and across AD modes, its standard errors against
the design studies' own, the optimiser against a grid scan on the same keys, the keys,
divergence reports and the command line.

Programs. Compiling a block program costs 20 to 60 s (forward mode about 30 s, reverse
mode more, measured on 2 cores), flying one block of N = 12 to T = 2 s under a second:
every test reuses the few programs the file needs, one compilation per test at most.
Those of the smooth limits (`tight`): forward and reverse mode. Those of the example's
hard limits (`base`, `clipped`): values, forward mode, the saved flights, and the design
studies' forward mode for the comparison of standard errors. Every tuning tunes the
default two fields (`FIELDS`). The block programs take the tuned fields, the limits and
the reverse mode's terms as static arguments, so each combination is a program of its
own."""

from __future__ import annotations

import dataclasses
import json
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import rocket_jax as rj
from rocket_jax.design import _control as tuning
from rocket_jax.design import _evaluation
from rocket_jax.design import _objectives as design
from rocket_jax.design import _tuning as tuner
from rocket_jax.design._study import per_realization
from rocket_jax.integrate._grid import TimeGrid
from rocket_jax.io import _config as config
from rocket_jax.model._attitude import rotation_matrix
from rocket_jax.model._params import ParameterError
from rocket_jax.model._sideload import SideLoadSpec
from rocket_jax.model._state import output_columns, output_variables

N, T, DT = 12, 2.0, 2e-3
GRID = TimeGrid(dt=DT, t_final=T, save_every=1)
FIELDS = tuning.DEFAULT_FIELDS


def _with_control(params, **changes):
    return dataclasses.replace(params, control=dataclasses.replace(params.control, **changes))


@pytest.fixture(scope="module")
def base():
    return config.load_params("examples/gimbal.toml")


def study_side_load():
    return SideLoadSpec(gate_width=rj.DEFAULT_GATE_WIDTH)


@pytest.fixture(scope="module")
def study():
    return tuning.make_control_study(N, 3, grid=GRID, side_load=study_side_load())


@pytest.fixture(scope="module")
def tight(base):
    """A limit the side loads reach, smooth so that every term has a gradient."""
    return _with_control(base, max_angle_deg=0.05, limits="smooth")


@pytest.fixture(scope="module")
def clipped(base):
    """The same limit as a hard clip, the example's own `limits`: every term is exercised,
    on the programs of `base` (the grid scan, the tuning and the divergence checks)."""
    return _with_control(base, max_angle_deg=0.05)


def _numpy_terms(params, study):
    """q_i of each realization from its saved flight (every step), by the issue's
    formulas: drift Y^2 + Z^2 at T; |e|^2 = 1 - (i . r)^2 = sin^2 of the tilt; the
    gimbal columns; u from K_p e - K_d omega with r in body axes."""
    control = params.control
    kp, kd = float(control.proportional_gain), float(control.derivative_gain)
    limit = math.sin(math.radians(float(control.max_angle_deg)))
    names = output_variables(params)
    columns_of = jax.jit(lambda states: output_columns(states, params))
    axes_of = jax.jit(jax.vmap(rotation_matrix))
    out = []
    for i in range(study.n):
        side_force = study.realizations.side_force(i)
        trajectory = rj.simulate(params, GRID, side_force=side_force)
        columns = np.asarray(columns_of(trajectory.state))[1:]  # right sums
        omega = np.asarray(trajectory.state.omega)[1:]
        axes = np.asarray(axes_of(trajectory.state.euler))[1:]
        reference = np.array([1.0, 0.0, 0.0])  # vertical launch
        r_body = axes @ reference
        tilt_sq = 1.0 - r_body[:, 0] ** 2
        e_y, e_z = -r_body[:, 2], r_body[:, 1]
        u = np.stack([-(kp * e_z - kd * omega[:, 2]), kp * e_y - kd * omega[:, 1]], axis=1)
        excess = np.maximum(np.abs(u) - limit, 0.0)
        delta = columns[:, [names.index("gimbal_1_rad"), names.index("gimbal_2_rad")]]
        y, z = columns[-1, 1], columns[-1, 2]
        deg2 = math.degrees(1.0) ** 2
        out.append(
            [
                y**2 + z**2,
                deg2 * DT * np.sum(tilt_sq) / T,
                deg2 * DT * np.sum(delta**2) / T,
                deg2 * DT * np.sum(excess**2) / T,
            ]
        )
    return np.array(out)


@pytest.fixture(scope="module")
def saved_terms(clipped, study):
    """`_numpy_terms` of `clipped`, computed here: the flights' program compiles in this
    set-up, the objective's values program in the test."""
    return _numpy_terms(clipped, study)


@pytest.mark.slow
def test_the_terms_match_the_saved_flights(clipped, study, saved_terms):
    q = saved_terms
    assert np.all(q[:, 3] > 0.0) and np.all(q[:, 1:3] > 0.0)  # every term is exercised
    means = q.mean(axis=0)
    expected = np.array([math.sqrt(means[0]), math.sqrt(means[1]), math.sqrt(means[2]), means[3]])
    objective = tuning.ControlObjective(drift=1.0, attitude=2.0, gimbal=3.0, saturation=4.0)
    e = tuning.evaluate_control(clipped, study, objective, gradient=None)
    np.testing.assert_allclose(e.terms, expected, rtol=1e-9)
    assert e.objective == pytest.approx(float(objective.weights() @ expected), rel=1e-9)
    assert e.unstable == [] and e.n == N


@pytest.fixture(scope="module")
def all_terms():
    return tuning.ControlObjective(drift=1.0, attitude=2.0, gimbal=3.0, saturation=4.0)


@pytest.fixture(scope="module")
def three_terms():
    """Every term but the attitude: reverse mode skips the backward pass of weight 0."""
    return tuning.ControlObjective(drift=1.0, attitude=0.0, gimbal=3.0, saturation=4.0)


@pytest.mark.slow
def test_forward_gradients_match_central_differences(tight, study, all_terms):
    """Forward mode's dJ/dx, every term weighted, against central differences of J.
    J at x0 +- h is the value the forward program returns beside its derivatives (its
    primal output, never its tangents): the smooth limits then need no values program
    of their own (the values program is checked against the flights on the clipped
    limits, above). Reverse mode is compared with forward mode in the next test: one
    compilation in each."""
    forward = tuning.evaluate_control(tight, study, all_terms, gradient="forward")
    x0, h = tuning.log_values(tight, FIELDS), 1e-5
    for j in range(len(FIELDS)):
        step = h * np.eye(len(FIELDS))[j]
        up, down = (
            tuning.evaluate_control(tight, study, all_terms, FIELDS, x, gradient="forward")
            for x in (x0 + step, x0 - step)
        )
        central = (up.objective - down.objective) / (2 * h)
        assert forward.gradient[j] == pytest.approx(central, rel=1e-6)
        assert abs(forward.gradient[j]) > 1e-2 * forward.objective  # not a trivial zero


@pytest.mark.slow
def test_forward_and_reverse_gradients_agree(tight, study, three_terms):
    forward = tuning.evaluate_control(tight, study, three_terms, gradient="forward")
    reverse = tuning.evaluate_control(tight, study, three_terms, gradient="reverse")
    np.testing.assert_allclose(reverse.gradient, forward.gradient, rtol=1e-10)
    np.testing.assert_allclose(reverse.gradient_stderr, forward.gradient_stderr, rtol=1e-8)


@pytest.mark.slow
def test_reverse_mode_runs_no_backward_pass_for_a_term_of_weight_zero(tight, study):
    """The reverse program of the drift, gimbal and saturation terms (the one of the test
    above) returns 0 for the attitude's row of dq/dx, where forward mode has its
    derivative, and forward mode's rows for the other three. The jobs run as
    `evaluate_control` runs them (placed on the device), so the programs are those of the
    test above: called on arrays not placed, the same programs would compile again."""
    point = dict(params=tight, fields=FIELDS, x=jnp.asarray(tuning.log_values(tight, FIELDS)))
    reverse_job = tuning._ReverseJob(**point, study=study, terms=(0, 2, 3))
    q, reverse, _ = per_realization(reverse_job, None)
    q_forward, forward, _ = per_realization(tuning._ForwardJob(**point, study=study), None)
    np.testing.assert_allclose(q, q_forward, rtol=1e-12)
    assert np.all(np.asarray(reverse[:, 1]) == 0.0) and np.all(np.asarray(forward[:, 1]) != 0.0)
    np.testing.assert_allclose(reverse[:, [0, 2, 3]], forward[:, [0, 2, 3]], rtol=1e-9, atol=1e-12)


@pytest.mark.slow
def test_common_keys_repeat_the_realizations_and_fresh_keys_draw_new_ones(base, study):
    objective = tuning.ControlObjective()
    still = dict(steps=2, learning_rate=1e-300, patience=0)
    common = tuner.tune_control(base, study, objective, options=tuner.TuningOptions(**still))
    fresh = tuner.tune_control(
        base, study, objective, options=tuner.TuningOptions(keys="fresh", **still)
    )
    values = [e.objective for e in common.iterates]
    assert values[0] == values[1] == values[2]
    fresh_values = [e.objective for e in fresh.iterates]
    assert len(set(fresh_values)) == 3 and fresh_values[0] != values[0]
    assert fresh.result == 2  # fresh keys: the last stable iterate


@pytest.mark.slow
def test_standard_errors_match_the_design_studies_delta_method(base, study):
    """J = RMS drift alone is the design studies' rms_lateral: same value, same
    derivative along ln K_p and the same standard errors (`design.estimates_along`)."""
    drift_only = tuning.ControlObjective(drift=1.0, gimbal=0.0)
    e = tuning.evaluate_control(base, study, drift_only, gradient="forward")
    reference_study = design.make_study(
        N, 3, grid=GRID, side_load=SideLoadSpec(gate_width=rj.DEFAULT_GATE_WIDTH)
    )
    kp = float(base.control.proportional_gain)
    direction = design.parameter_direction(base, "control.proportional_gain", kp)
    reference = design.estimates_along(base, direction, reference_study)["rms_lateral"]
    assert e.objective == pytest.approx(reference.value, rel=1e-12)
    assert e.objective_stderr == pytest.approx(reference.value_stderr, rel=1e-9)
    assert e.gradient[0] == pytest.approx(reference.derivative, rel=1e-9)
    assert e.gradient_stderr[0] == pytest.approx(reference.derivative_stderr, rel=1e-6)


@pytest.mark.slow
def test_the_tuned_gains_are_no_worse_than_the_best_grid_point(base, study):
    objective = tuning.ControlObjective(drift=1.0, gimbal=1.0)
    axes = tuner.grid_axes(base, FIELDS, 5, 3.0)
    grid = tuner.control_grid_scan(base, study, objective, FIELDS, axes)
    best_values, best = grid.best()
    index = np.unravel_index(np.argmin(grid.objective), grid.objective.shape)
    assert 0 < index[0] < 4  # an interior optimum in K_p: the check means something
    # 20 steps: best J 0.15693 against the grid's 0.15866, gradient 0.016 of the start's
    # (measured; 40 steps gave 0.15693 and 0.020)
    options = tuner.TuningOptions(steps=20, learning_rate=0.2, patience=0)
    traces = tuning.trace_counts()["forward"]
    result = tuner.tune_control(base, study, objective, FIELDS, options)
    assert tuning.trace_counts()["forward"] <= traces + 1  # one program for every iterate
    assert result.best.objective <= best
    assert result.best.objective < result.iterates[0].objective
    # the gradient at the result is small against the start's
    assert np.linalg.norm(result.best.gradient) < 0.1 * np.linalg.norm(result.iterates[0].gradient)
    tuned = result.params(base)
    assert float(tuned.control.proportional_gain) == result.best.values[0]


@pytest.mark.slow
def test_a_diverging_realization_is_reported_not_stepped_on(base, study):
    # omega_n = 30 rad/s, zeta = 0.1 with a 50 ms actuator: tau > 2 zeta / omega_n
    mu_c = 36.0 / float(base.control.proportional_gain)
    unstable = _with_control(base, proportional_gain=900.0 / mu_c, derivative_gain=6.0 / mu_c)
    e = tuning.evaluate_control(unstable, study, tuning.ControlObjective(), gradient=None)
    assert len(e.unstable) >= N // 2
    # the first reported step is the first whose tilt exceeds 30 degrees
    index, time = e.unstable[0]
    flight = rj.simulate(unstable, GRID, side_force=study.realizations.side_force(index))
    cos_tilt = np.asarray(jax.vmap(rotation_matrix)(flight.state.euler))[:, 0, 0]
    step = round(time / DT)
    assert cos_tilt[step] < math.cos(math.radians(30.0)) <= cos_tilt[:step].min()
    with pytest.raises(ParameterError, match="starting gains are unstable"):
        tuner.tune_control(unstable, study, tuning.ControlObjective())
    # a huge step from stabilising gains into the unstable region stops the tuning there
    # (both gains, on the forward program of the other tests: Adam's first step takes
    # both x e^4 and stays stable, its second takes K_p x 4.4 and K_d / 3.9 and 8 of the
    # 12 realizations diverge, measured)
    options = tuner.TuningOptions(steps=3, learning_rate=4.0, clip=1e6, patience=0)
    drift_only = tuning.ControlObjective(drift=1.0, gimbal=0.0)
    stopped = tuner.tune_control(base, study, drift_only, FIELDS, options)
    assert "diverged" in stopped.stop_reason
    assert stopped.iterates[-1].unstable and not stopped.best.unstable


@pytest.mark.slow
def test_command_line_tunes_writes_the_files_and_refuses_bad_input(capsys, tmp_path, base, study):
    from rocket_jax.cli import main

    folder = tmp_path / "tuning"
    argv = ["design", "control", "--config", "examples/gimbal.toml", "--n", str(N), "--seed", "3"]
    argv += ["--t-final", str(T), "--dt", str(DT), "--steps", "2", "--grid-points", "2"]
    assert main([*argv, "--out", str(folder), "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert "grid scan (4 points, same keys)" in out and "<- result" in out
    data = json.loads((folder / "control_tuning.json").read_text())
    assert data["fields"] == list(FIELDS) and data["keys"] == "common"
    assert data["mode"] == "forward" and len(data["iterates"]) == 3
    start = tuning.evaluate_control(base, study, tuning.ControlObjective(), gradient=None)
    assert data["start"]["objective"] == pytest.approx(start.objective, rel=1e-12)
    assert data["grid_check"]["best_grid_objective"] == data["grid_scan"]["best_objective"]
    # the hold-out: seed 4 (the default --seed + 1) flies the start's and the result's
    # gains; at the start, neither set of keys was tuned on, so the two J estimate the
    # same mean: within 4 combined standard errors
    holdout = data["holdout"]
    assert holdout["seed"] == 4 and holdout["n"] == N
    other = tuning.make_control_study(N, 4, grid=GRID, side_load=study_side_load())
    again = tuning.evaluate_control(base, other, tuning.ControlObjective(), gradient=None)
    assert holdout["start"]["objective"] == pytest.approx(again.objective, rel=1e-12)
    assert holdout["start"]["objective"] != data["start"]["objective"]
    gap = abs(holdout["start"]["objective"] - data["start"]["objective"])
    combined = math.hypot(holdout["start"]["objective_stderr"], data["start"]["objective_stderr"])
    assert gap < 4.0 * combined
    assert holdout["result"]["values"] == data["result"]["values"]
    assert "hold-out (seed 4, N = 12)" in out
    tuned = config.load_params(folder / "tuned.toml")
    result = data["result"]["values"]
    assert float(tuned.control.proportional_gain) == result["proportional_gain"]
    assert float(tuned.control.derivative_gain) == result["derivative_gain"]
    assert (folder / "convergence.png").stat().st_size > 10_000
    for bad, message in [
        (["design", "control", "--n", "4", "--t-final", "1"], "add a [control] table"),
        ([*argv, "--drift-weight", "0", "--gimbal-weight", "0"], "at least one weight"),
        ([*argv, "--fields", "max_rate_deg_s", "max_rate_deg_s"], "name one twice"),
        ([*argv, "--grid-points", "1"], "grid points"),
    ]:
        assert main([*bad, "--out", str(tmp_path / "bad"), "--no-progress"]) == 2
        assert message in capsys.readouterr().err


def test_delta_method_standard_errors_match_a_numerical_linearisation():
    """`estimate` on synthetic samples against sqrt(grad f' Sigma grad f / n), with f
    the map from the sample means of (q, dq) to J (or to dJ/dx) and grad f by central
    differences: independent of the hand-derived g' and g''."""
    rng = np.random.default_rng(7)
    n, p = 400, 2
    q = np.abs(rng.normal(1.0, 0.3, (n, 4))) * np.array([4.0, 0.5, 0.2, 0.01])
    dq = rng.normal(0.0, 1.0, (n, 4, p)) + 0.5 * q[:, :, None]  # correlated with q
    weights = np.array([1.0, 2.0, 3.0, 4.0])
    e = _evaluation.estimate(q, dq, weights, np.ones(p), [])
    root = np.array([True, True, True, False])

    def objective(m):
        return weights @ np.where(root, np.sqrt(m), m)

    def gradient(m, dm, j):
        factor = np.where(root, 0.5 / np.sqrt(m), 1.0)
        return weights @ (factor * dm[:, j])

    samples = np.concatenate([q, dq.reshape(n, -1)], axis=1)
    mean, cov = samples.mean(axis=0), np.cov(samples, rowvar=False)

    def linearised_se(f):
        h = 1e-6 * np.maximum(np.abs(mean), 1e-3)
        grad = np.array(
            [
                (f(mean + h * u) - f(mean - h * u)) / (2 * h[i])
                for i, u in enumerate(np.eye(mean.size))
            ]
        )
        return math.sqrt(grad @ cov @ grad / n)

    def split(v):
        return v[:4], v[4:].reshape(4, p)

    assert e.objective == pytest.approx(objective(q.mean(axis=0)), rel=1e-14)
    assert e.objective_stderr == pytest.approx(
        linearised_se(lambda v: objective(split(v)[0])), rel=1e-6
    )
    for j in range(p):
        se = linearised_se(lambda v, j=j: gradient(*split(v), j))
        assert e.gradient_stderr[j] == pytest.approx(se, rel=1e-6)


def test_control_integrals_read_the_demands_length_with_conical_limits():
    """On the pad (no attitude error) body rates (0, -0.4 / K_d, 0.4 / K_d) ask for
    u = (0.4, 0.4): square limits read the larger component, 0.4, as the peak and
    (0.4 - sin 5 deg) on each axis as the excess; conical ones the length 0.4 sqrt 2,
    which the conical limit bounds, and its one excess (`design._control.ControlIntegrals`)."""
    from rocket_jax.integrate._flight import FlightCarry, Landing
    from rocket_jax.model._control import launch_direction
    from rocket_jax.model._state import launch_state

    params = rj.load_params("examples/gimbal.toml")
    kd, dt, bound = float(params.control.derivative_gain), 1e-3, math.sin(math.radians(5.0))
    length = 0.4 * math.sqrt(2.0)
    expected = {"square": (0.4, 2 * (0.4 - bound) ** 2), "conical": (length, (length - bound) ** 2)}
    for shape, (peak, excess_squared) in expected.items():
        control = dataclasses.replace(params.control, limit_shape=shape)
        observer = tuning.ControlIntegrals(
            control=control,
            reference=launch_direction(params.launch),
            cos_bound=jnp.cos(jnp.radians(30.0)),
            limit=jnp.sin(jnp.radians(control.max_angle_deg)),
            dt=jnp.asarray(dt),
        )
        state = dataclasses.replace(
            launch_state(params), omega=jnp.asarray([0.0, -0.4 / kd, 0.4 / kd])
        )
        carry = FlightCarry(state, (), jnp.zeros(2), None, Landing.none(state))
        sums, seen, _ = observer.update(observer.init(carry), 0, carry, jnp.zeros(2))
        assert float(seen) == pytest.approx(peak, rel=1e-14)
        assert float(sums[2]) == pytest.approx(dt * excess_squared, rel=1e-12)
