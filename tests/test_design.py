"""Design gradients: AD against finite differences, no NaN over the sweep, the optax loop.

Sizes. Common random numbers make every objective a deterministic function of the
parameters for fixed keys, so AD and finite differences are compared on the same sample
function and a small ensemble (N = 4) has all the power the check needs; no statistics
are involved. The AD-vs-FD matrix (5 objectives x 4 parameters x 3 area ratios x 2
temporal models) flies to T = 15 s, past the side-load end at every tested area ratio
(about 7.8, 11.3 and 13.5 s for eps = 20, 25, 30). Forward mode gives all five
objectives' derivatives per parameter in one pass; reverse mode (`estimate_with_grad`)
is checked against it at one configuration, under per-step loads.

Programs. Compiling a block program costs far more than flying it (measured on 2 cores:
about 7 s for values, 17 s for forward mode, 50 s for reverse mode, against 0.05, 0.16
and 0.7 s for a block of 2 flown 2000 steps). So every flight here is `STEPS` = 2000 RK4
steps in blocks of 2, dt = T / 2000 (dt is traced, the step count is not): a values and
a forward program per temporal model and one reverse program serve the whole module,
and the T = 2 s, dt = 1 ms studies of the command line, the notebook and the standard
errors are the same programs (as are those of `tests/test_dask.py`, through the session's cache).
Where T > 2 s, dt is coarser than the default 1 ms (7.5 ms at T = 15 s, 12.5 ms at 25 s):
AD against differences of the same fixed-step map, finiteness, and where side loads act
do not depend on dt (the FD errors at T = 15 s were measured at both dt, below).
"""

import json
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import rocket_jax as rj
from rocket_jax.cli._main import main
from rocket_jax.design import _area_ratio as ar
from rocket_jax.design import _objectives as design
from rocket_jax.model import _temporal as sl
from rocket_jax.model._fields import get_value, with_value

PARAMETERS = (
    "nozzle.exit_radius",
    "separation.interaction_length",
    "chamber.pressure",
    "separation.pressure_rise",
)
AREA_RATIOS = (20.0, 25.0, 30.0)
FD_STEP = 1e-5  # relative; FD error at this step: about 4e-4 (measured at dt = 1 and 7.5 ms)
STEPS = 2000  # RK4 steps of every flight here: one compiled program per kind (module docstring)
BLOCK = 2


def grid(t_final: float) -> rj.TimeGrid:
    """T = `t_final` in `STEPS` steps."""
    return rj.TimeGrid(dt=t_final / STEPS, t_final=t_final)


MATRIX_T = 15.0
# the OU model with the correlation per step it has at the default 1 ms (rho = 0.71):
# tau_s scaled with dt, so that the load stays correlated over several steps
OU_TIME = sl.DEFAULT_CORRELATION_TIME * (MATRIX_T / STEPS) / 1e-3
TEMPORAL = {"per_step": sl.PerStep(), "ou": sl.OrnsteinUhlenbeck(correlation_time=OU_TIME)}


def central_difference(params, name, study, step=FD_STEP):
    value = float(get_value(params, name))
    h = step * value
    up = design.evaluate_objectives(with_value(params, name, value + h), study)
    down = design.evaluate_objectives(with_value(params, name, value - h), study)
    return {k: (up[k] - down[k]) / (2 * h) for k in up}


def temporal_study(mode: str, n: int) -> design.Study:
    """`n` realizations (seed 3) of temporal model `mode` to `MATRIX_T` in blocks of 2."""
    return design.make_study(
        n,
        seed=3,
        grid=grid(MATRIX_T),
        side_load=rj.SideLoadSpec(temporal=TEMPORAL[mode], gate_width=0.02),
        block=BLOCK,
    )


@pytest.fixture(scope="module", params=sorted(TEMPORAL))
def mode_study(request):
    return request.param, temporal_study(request.param, 4)


@pytest.fixture(scope="module")
def forward_estimates(paper, mode_study):
    """`forward_estimates(area_ratio)`: {parameter: forward-mode estimates} of the mode's
    study, computed here for every area ratio (the forward program compiles in this
    set-up, the values program of the differences in the first test)."""
    _, study = mode_study
    done = {}
    for area_ratio in AREA_RATIOS:
        params = ar.with_area_ratio(paper, area_ratio)
        done[area_ratio] = {
            name: design.estimates_along(params, design.parameter_direction(params, name), study)
            for name in PARAMETERS
        }
    return done.__getitem__


@pytest.mark.slow
@pytest.mark.parametrize("area_ratio", AREA_RATIOS)
def test_forward_ad_matches_central_differences(paper, mode_study, forward_estimates, area_ratio):
    """Every objective, every parameter: AD within 2 % of the central difference."""
    _, study = mode_study
    params = ar.with_area_ratio(paper, area_ratio)
    for name in PARAMETERS:
        estimates = forward_estimates(area_ratio)[name]
        assert all(e.value > 0 for e in estimates.values()), estimates  # the side load acted
        fd = central_difference(params, name, study)
        for objective in design.OBJECTIVES:
            assert estimates[objective].derivative == pytest.approx(fd[objective], rel=0.02), (
                name,
                objective,
            )


@pytest.mark.slow
def test_reverse_mode_gradient_equals_forward_mode(paper):
    """Reverse mode's value and gradient equal forward mode's along each parameter, every
    objective: an identity of the two programs to rounding, with no statistics in it,
    checked on one block (N = 2: reverse mode costs 4 times forward mode per block; the
    merge of reverse-mode blocks is checked in `test_standard_errors_of_values_and_derivatives`).
    With per-step loads only: the identity is JAX's (no custom derivative rule is specific
    to a temporal model), and the OU model's reverse program would cost about 20 s more
    to compile; both models' forward mode is checked against differences above."""
    study = temporal_study("per_step", 2)  # n is traced: the programs of `mode_study`
    params = ar.with_area_ratio(paper, 25.0)  # the paper's own nozzle, bit for bit
    leaves = (jax.tree_util.tree_leaves(p) for p in (params, paper))
    assert all(np.array_equal(a, b) for a, b in zip(*leaves, strict=True))
    forward = {
        name: design.estimates_along(paper, design.parameter_direction(paper, name), study)
        for name in PARAMETERS
    }
    for objective in design.OBJECTIVES:
        reverse = design.estimate_with_grad(paper, objective, study)
        for name, estimates in forward.items():
            assert reverse.value == pytest.approx(estimates[objective].value, rel=1e-12)
            assert float(get_value(reverse.derivative, name)) == pytest.approx(
                estimates[objective].derivative, rel=1e-8
            )


@pytest.mark.slow
def test_deterministic_flight_gradient_matches_to_1e_5(paper):
    """At eps = 10 the shock is outside the nozzle from lift-off: one deterministic flight.
    Its gradients match central differences to 1e-5; the side-load objectives are exactly
    zero with zero (not NaN) gradients.

    T = 15 s keeps the flight below 11 km. The NASA Glenn pressure jumps by 0.05 % at
    11 km and by 1.6 % at 25 km (`atmosphere`); past a jump the fixed-step map itself
    jumps whenever an RK stage crosses it, and central differences then differ from the
    pathwise derivative: by 1e-5 in the altitude at 20 s, by 3e-4 in the speed at 25 s
    (measured, at any dt). Below 11 km the map has kinks only, where an RK stage crosses
    a node of the drag table; a central difference that straddles one differs from the
    pathwise derivative. At dt = 1 ms the step 1e-4 averaged over many small kinks (FD
    errors in the mass derivative: 1e-6 at 1e-4, 2e-5 at 1e-5). At this module's
    dt = 7.5 ms the kinks are fewer and 7.5 times larger: the largest FD error of the
    three derivatives below, measured at T = 12, 14 and 15 s, is 1.2e-5 at the step 1e-4
    and 6e-7 at 3e-5 (2e-7 at T = 15 s), so the step here is 3e-5."""
    params = ar.with_area_ratio(paper, 10.0)
    # one realization in a block of 2: the block programs of `mode_study`'s per_step case
    study = design.make_study(1, seed=0, grid=grid(MATRIX_T), block=BLOCK)
    for objective in ("mean_altitude", "mean_speed"):
        grads = design.estimate_with_grad(params, objective, study).derivative
        for name in ("nozzle.exit_radius", "chamber.pressure", "vehicle.mass"):
            fd = central_difference(params, name, study, step=3e-5)[objective]
            assert float(get_value(grads, name)) == pytest.approx(fd, rel=1e-5), (objective, name)
        for name in ("separation.interaction_length", "separation.pressure_rise"):
            assert float(get_value(grads, name)) == 0.0
    for objective in ("rms_lateral", "rms_rate", "side_load_impulse"):
        estimate = design.estimate_with_grad(params, objective, study)
        value, grads = estimate.value, estimate.derivative
        assert value == 0.0
        leaves = [float(np.max(np.abs(g))) for g in jax.tree_util.tree_leaves(grads)]
        assert max(leaves) == 0.0, objective


@pytest.fixture(scope="module")
def sweep_study():
    """The paper's whole flight, T = 25 s (past the side-load end at every swept eps:
    16.5 s at eps = 40), in the module's 2000 steps (dt = 12.5 ms)."""
    return design.make_study(2, seed=5, grid=grid(25.0), block=BLOCK)


@pytest.fixture(scope="module")
def full_sweep(paper, sweep_study):
    """The sweep and one optimisation, with the block programs traced meanwhile: `traces`
    counts those of the first evaluation (at most the forward program: none if another
    test compiled it first), `retraces` those of the sweep's 15 and the optimisation's 11
    evaluations after it."""
    before = design.trace_counts()
    ar.evaluate_area_ratio(paper, sweep_study, ar.DEFAULT_AREA_RATIOS[0])
    first = design.trace_counts()
    result = ar.area_ratio_sweep(paper, sweep_study)
    optimisations = [ar.optimise(paper, sweep_study, 0.5, start=result.best(0.5), steps=10)]
    after = design.trace_counts()
    traces = {name: first[name] - before[name] for name in before}
    retraces = sum(after[name] - first[name] for name in after)
    return result, optimisations, (traces, retraces)


@pytest.mark.slow
def test_no_nan_anywhere_in_the_swept_range(paper, full_sweep):
    result, _, _ = full_sweep
    assert result.area_ratio[0] == 5.0 and result.area_ratio[-1] == 40.0
    for name in design.OBJECTIVES:
        assert np.all(np.isfinite(result.values[name])), name
        assert np.all(np.isfinite(result.derivatives[name])), name
    # reverse mode at both ends of the range, every parameter
    study = design.make_study(2, seed=5, grid=rj.TimeGrid(t_final=2.0))
    for eps in (5.0, 40.0):
        params = ar.with_area_ratio(paper, eps)
        grads = design.estimate_with_grad(params, "rms_lateral", study).derivative
        assert all(np.all(np.isfinite(g)) for g in jax.tree_util.tree_leaves(grads)), eps


@pytest.mark.slow
def test_side_loads_only_above_the_lift_off_area_ratio(paper, full_sweep):
    """The shock is inside the nozzle at lift-off only above eps of about 14.6 (where the
    exit ambient pressure equals the sea-level pressure): no side load below."""
    result, _, _ = full_sweep
    sea_level = float(paper.atmosphere.pressure(0.0))
    for eps, impulse in zip(result.area_ratio, result.values["side_load_impulse"], strict=True):
        exit_pressure = float(rj.exit_ambient_pressure(ar.with_area_ratio(paper, eps)))
        assert (impulse > 0.0) == (sea_level > exit_pressure), eps


@pytest.mark.slow
def test_optax_reaches_the_sweeps_best_and_a_stationary_point(full_sweep):
    result, optimisations, traces = full_sweep
    spacing = 2.5
    for opt in optimisations:
        swept = ar.tradeoff(result.values, opt.lam)
        sweep_slopes = np.abs(ar.tradeoff(result.derivatives, opt.lam) * result.area_ratio)
        assert abs(opt.optimum - result.best(opt.lam)) <= spacing
        assert abs(opt.gradient[-1]) < 0.01 * np.max(sweep_slopes)
        assert opt.objective[-1] >= np.max(swept) - 1e-9 * abs(np.max(swept))
        # the AD slopes of the sweep bracket the optimum: rising before, falling after
        below = result.area_ratio < opt.optimum
        derivative = ar.tradeoff(result.derivatives, opt.lam)
        assert derivative[below][-1] > 0 and derivative[~below][0] < 0
    traces, retraces = traces
    # one compiled program for the whole sweep and the optimisation: the forward program,
    # traced at most once, and nothing traced again for any later area ratio
    assert traces["jvp"] <= 1 and traces["values"] == traces["value_and_grad"] == 0
    assert retraces == 0


@pytest.mark.slow
def test_smooth_gate_is_c1_and_zero_outside(paper):
    closure = jax.jit(rj.SideLoadClosure.build)(paper)  # traced, as in a flight (7 s eager)
    pe = float(closure.exit_pressure)
    w = 0.02
    assert float(closure.gate(pe * 0.999, w)) == 0.0
    assert float(closure.gate(pe * (1 + 0.5 * w), w)) == pytest.approx(0.5, abs=1e-12)
    assert float(closure.gate(pe * (1 + w) * 1.0001, w)) == 1.0
    assert float(closure.gate(pe * 1.0001, 0.0)) == 1.0  # width 0: the paper's switch

    slope = jax.grad(lambda p: closure.gate(p, w))
    assert float(slope(pe * (1 + 1e-9))) == pytest.approx(0.0, abs=1e-3 / pe)
    assert float(slope(pe * (1 + w) * (1 - 1e-9))) == pytest.approx(0.0, abs=1e-3 / pe)
    assert float(jax.grad(lambda p: closure.gate(p, 0.0))(pe * 1.01)) == 0.0


# ------------------------------------------------------------------------------ CLI

CLI_STUDY = ["--n", "2", "--t-final", "2", "--seed", "7", "--no-progress"]


def run_cli(capsys, *args):
    code = main(["design", *args, *CLI_STUDY])
    return code, capsys.readouterr()


@pytest.mark.slow
def test_design_gradient_json_agrees_with_differences_of_its_value(capsys):
    args = ["gradient", "--param", "nozzle.exit_radius", "--objective", "side_load_impulse"]
    args += ["--json"]
    code, captured = run_cli(capsys, *args)
    assert code == 0
    result = json.loads(captured.out)
    assert {"param", "objective", "value", "gradient", "value_stderr", "gradient_stderr"} <= set(
        result
    )
    assert result["value_stderr"] > 0 and result["gradient_stderr"] > 0
    h = 1e-5 * result["param_value"]
    values = []
    for sign in (1, -1):
        radius = result["param_value"] + sign * h
        _, out = run_cli(capsys, *args, "--set", f"nozzle.exit_radius={radius!r}")
        values.append(json.loads(out.out)["value"])
    assert result["gradient"] == pytest.approx((values[0] - values[1]) / (2 * h), rel=1e-4)


@pytest.mark.slow
def test_design_sensitivity_elasticities(tmp_path, capsys):
    """Closed forms: the side load is linear in L_s, so the impulse has elasticity 1 to
    it (exactly, but for the altitude's feedback on the ambient pressure) and the early
    lateral displacement about 1 (small-deviation dynamics are linear in the load);
    parameters that enter only through a combination have tied elasticities."""
    code, captured = run_cli(capsys, "sensitivity", "--out", str(tmp_path))
    assert code == 0
    data = json.loads((tmp_path / "sensitivity.json").read_text())
    elasticity = {k: v["elasticity"] for k, v in data["objectives"].items()}
    assert elasticity["side_load_impulse"]["separation.interaction_length"] == pytest.approx(
        1.0, abs=1e-6
    )
    assert elasticity["rms_lateral"]["separation.interaction_length"] == pytest.approx(
        1.0, abs=1e-3
    )
    for objective, e in elasticity.items():
        # the model sees R and T_0 only as R T_0 (mass flow, exhaust velocity), and the
        # length L and centre of mass b only as the lever arm L - b (L = 2 b here)
        assert e["chamber.temperature"] == pytest.approx(e["chamber.gas_constant"], rel=1e-9)
        assert e["vehicle.length"] == pytest.approx(-2 * e["vehicle.cg_from_apex"], rel=1e-9)
        assert e["vehicle.roll_inertia"] == 0.0, objective  # nothing excites roll
    assert elasticity["mean_altitude"]["flight.gravity"] < 0
    assert elasticity["mean_altitude"]["chamber.pressure"] > 0
    names = rj.physical_parameters(rj.presets.paper())
    assert set(elasticity["mean_altitude"]) == set(names)
    assert "separation.interaction_length" in (tmp_path / "sensitivity.md").read_text()


@pytest.mark.slow
def test_design_area_ratio_writes_the_study(tmp_path, capsys):
    args = ["area-ratio", "--area-ratios", "20", "25", "--lambdas", "0", "--steps", "2"]
    code, captured = run_cli(capsys, *args, "--out", str(tmp_path))
    assert code == 0
    data = json.loads((tmp_path / "area_ratio_study.json").read_text())
    assert len(data["optimisations"][0]["path"]["area_ratio"]) == 3
    assert data["sweep"]["area_ratio"] == [20.0, 25.0]
    for name in ("sweep.png", "optimisation.png", "pareto.png"):
        assert (tmp_path / name).stat().st_size > 10_000
    assert "optimum eps" in captured.out


@pytest.mark.parametrize(
    "args, message",
    [
        (["gradient", "--param", "nozzle.colour", "--objective", "mean_speed"], "nozzle.colour"),
        (["gradient", "--param", "vehicle.reference_area", "--objective", "mean_speed"], "None"),
        (["area-ratio", "--area-ratios", "0.5"], "area ratio 0.5"),
        (["area-ratio", "--gate-width", "-1"], "gate_width"),
        (["area-ratio", "--lambdas", "nan"], "--lambdas"),
    ],
)
def test_bad_design_input_exits_2(capsys, args, message):
    code, captured = run_cli(capsys, *args)
    assert code == 2
    assert message in captured.err and "Traceback" not in captured.err


@pytest.mark.slow
def test_notebook_runs(tmp_path, run_notebook):
    env = {
        "ROCKET_JAX_NOTEBOOK_N": "2",
        "ROCKET_JAX_NOTEBOOK_TIME": "2",
        "ROCKET_JAX_NOTEBOOK_RATIOS": "15 20 25",
        "ROCKET_JAX_NOTEBOOK_STEPS": "2",
        "ROCKET_JAX_NOTEBOOK_OUT": str(tmp_path),
    }
    run_notebook("02_area_ratio_study.ipynb", env)
    assert (tmp_path / "area_ratio_study.json").exists()
    assert math.isfinite(json.loads((tmp_path / "area_ratio_study.json").read_text())["n"])


@pytest.mark.slow
def test_one_compiled_block_program_serves_every_n(paper):
    """A study's n is traced: studies of 2, 3 and 5 realizations on one grid share the
    block program (one trace: the first study's, or none where an earlier test of the
    module compiled this grid's program; the later studies trace nothing)."""
    # T = 2 s, dt = 1 ms, blocks of 2: the grid of the command-line tests
    study_grid = rj.TimeGrid(dt=1e-3, t_final=2.0, save_every=1)
    before = design.trace_counts()["values"]
    design.evaluate_objectives(paper, design.make_study(2, seed=1, grid=study_grid, block=2))
    first = design.trace_counts()["values"]
    assert first - before <= 1
    for n in (3, 5):
        design.evaluate_objectives(paper, design.make_study(n, seed=1, grid=study_grid, block=2))
    assert design.trace_counts()["values"] == first


@pytest.fixture(scope="module")
def stderr_case(paper):
    """N = 40, T = 2 s: every realization's q_i and derivative d_i along the exit radius,
    computed here one realization at a time on the module's forward block program (blocks
    of 2 at T = 2 s, dt = 1 ms, 2000 steps, compiled once for all): the block that starts
    at realization i of the study cut to n = i + 1 holds i as its only valid realization,
    and the moments of one sample are that sample (count 1, mean q_i, d_i)."""
    study = design.make_study(40, seed=1, grid=rj.TimeGrid(1e-3, 2.0, 1), block=2)
    direction = design.parameter_direction(paper, "nozzle.exit_radius")
    q, d, device = [], [], jax.devices()[0]
    for i in range(study.n):
        alone = design.make_study(i + 1, seed=1, grid=rj.TimeGrid(1e-3, 2.0, 1), block=2)
        job = design._DirectionJob(params=paper, study=alone, tangent=direction)
        # placed on the device as the executor places a job: the same compiled program
        moments = jax.device_get(jax.device_put(job, device).block(jnp.asarray(i)))
        assert int(moments.q.count) == 1
        q.append(np.asarray(moments.q.mean))
        d.append(np.asarray(moments.pair.y.mean))
    return study, direction, np.asarray(q), np.asarray(d)


def jackknife(statistic, samples):
    n = samples.shape[0]
    leave_one_out = np.array([statistic(np.delete(samples, i, axis=0)) for i in range(n)])
    return np.sqrt((n - 1) / n * np.sum((leave_one_out - leave_one_out.mean()) ** 2))


@pytest.mark.slow
def test_standard_errors_of_values_and_derivatives(paper, stderr_case):
    """Means: exactly the sample std / sqrt(N) of the per-realization samples. Roots of
    means (rms_lateral): the delta method against the jackknife, an independent
    estimator that agrees to O(1/N) (within 15 % at N = 40). Reverse mode gives the
    forward mode's gradient and standard error: an identity to rounding, with no
    statistics in it, checked on the first 4 realizations (2 blocks, merged as the 20
    above are; reverse mode costs 4 times forward mode per block)."""
    study, direction, q, d = stderr_case
    estimates = design.estimates_along(paper, direction, study)
    n = study.n
    for k, name in enumerate(design.OBJECTIVES):
        e = estimates[name]
        if name in ("rms_lateral", "rms_rate"):
            value_jk = jackknife(lambda s: np.sqrt(s[:, 0].mean()), np.stack([q[:, k]], 1))
            grad_jk = jackknife(
                lambda s: s[:, 1].mean() / (2 * np.sqrt(s[:, 0].mean())),
                np.stack([q[:, k], d[:, k]], 1),
            )
            assert e.value == pytest.approx(np.sqrt(q[:, k].mean()), rel=1e-12)
            assert e.value_stderr == pytest.approx(value_jk, rel=0.15), name
            assert e.derivative_stderr == pytest.approx(grad_jk, rel=0.15), name
        else:
            assert e.value == pytest.approx(q[:, k].mean(), rel=1e-12)
            assert e.value_stderr == pytest.approx(q[:, k].std(ddof=1) / np.sqrt(n), rel=1e-8)
            assert e.derivative_stderr == pytest.approx(d[:, k].std(ddof=1) / np.sqrt(n), rel=1e-8)
    first = design.make_study(4, seed=1, grid=rj.TimeGrid(1e-3, 2.0, 1), block=2)
    reverse = design.estimate_with_grad(paper, "rms_lateral", first)
    forward = design.estimates_along(paper, direction, first)["rms_lateral"]
    assert reverse.value == pytest.approx(forward.value, rel=1e-12)
    assert reverse.value_stderr == pytest.approx(forward.value_stderr, rel=1e-10)
    radius = "nozzle.exit_radius"
    assert float(get_value(reverse.derivative, radius)) == pytest.approx(
        forward.derivative, rel=1e-9
    )
    assert float(get_value(reverse.derivative_stderr, radius)) == pytest.approx(
        forward.derivative_stderr, rel=1e-6
    )
