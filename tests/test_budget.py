"""The gimbal authority budget (`design._budget`, `rocket-jax design budget`): the peaks
at every step against a NumPy maximum over a trajectory saved at every step, a static
source against its closed-form trim, each source alone against the combined need, the
sources' draws independent of which are on, and the command's files and table."""

from __future__ import annotations

import dataclasses
import json
import math
import tomllib

import jax
import numpy as np
import pytest

import rocket_jax as rj
from rocket_jax.cli import main
from rocket_jax.design import _budget as budget
from rocket_jax.design._budget import owner, with_sources
from rocket_jax.io import _config as config
from rocket_jax.model._control import attitude_error, launch_direction
from rocket_jax.model._dispersion import Dispersion, Normal, Uniform
from rocket_jax.model._state import body_axes

CONFIG = """preset = "paper"
[vehicle]
cg_offset_y = 0.005
[control]
natural_frequency = 6.0
damping_ratio = 0.7
actuator_time_constant = 0.05
max_angle_deg = 5.0
max_rate_deg_s = 30.0
"""
N, T, P = 100, 1.0, 0.05
"""A budget the tests can afford: at P(sat) = 5 % the 95 % interval has its upper end
from N = 72 on."""


@pytest.fixture(scope="module")
def flown(tmp_path_factory):
    """`design budget` of the paper's vehicle with the gimbal example's loop and a 5 mm
    centre-of-mass offset: the baseline, side loads alone, the offset alone, both."""
    folder = tmp_path_factory.mktemp("budget")
    (folder / "budget.toml").write_text(CONFIG)
    out = folder / "out"
    args = ["design", "budget", "--config", str(folder / "budget.toml"), "--n", str(N)]
    args += ["--t-final", str(T), "--probability", str(P), "--out", str(out), "--no-progress"]
    assert main(args) == 0
    return json.loads((out / "budget.json").read_text()), out


def from_text(text):
    return config.from_table(tomllib.loads(text))


def raised(params):
    control = dataclasses.replace(
        params.control,
        max_angle_deg=30.0,
        max_rate_deg_s=budget.UNLIMITED_RATE_DEG_S,
        limits="hard",
    )
    return dataclasses.replace(params, control=control)


def numpy_peaks(params, side_force=None):
    """(peak demanded angle [deg], peak rate asked [deg/s]) of one flight saved at every
    step: the largest over the axes and the saved states (step 0 excluded: the observer
    sees the states the steps end in)."""
    grid = rj.TimeGrid(dt=1e-3, t_final=T, save_every=1)
    trajectory = rj.simulate(params, grid, side_force=side_force)
    control, reference = params.control, launch_direction(params.launch)
    states = jax.tree_util.tree_map(lambda a: a[1:], trajectory.state)

    def demand_and_rate(state):
        error = attitude_error(body_axes(state), reference)
        demand = control.demand_in_effect(error, state.omega, state.held)
        return demand, control.rate_demand(state.gimbal, control.limited(demand))

    demand, rate = (np.asarray(a) for a in jax.vmap(demand_and_rate)(states))
    return np.degrees(np.arcsin(np.abs(demand).max())), np.degrees(np.abs(rate).max())


@pytest.mark.slow
def test_a_static_source_flies_once_and_its_peaks_are_every_steps(flown):
    """The offset alone is deterministic (one realization); its peaks equal NumPy's
    maximum over the same flight saved at every step, and the angle is at least the
    closed-form trim asin(d / l_g) (the loop overshoots it on the way: here by less than
    half)."""
    data, _ = flown
    run = data["runs"]["cg_offset"]
    assert run["deterministic"] and run["n"] == 1
    params = raised(with_sources(from_text(CONFIG), ("cg_offset",)))
    angle, rate = numpy_peaks(params)
    assert run["angle_deg"]["needed"] == pytest.approx(angle, rel=1e-12)
    assert run["rate_deg_s"]["needed"] == pytest.approx(rate, rel=1e-12)
    lever = float(params.vehicle.length - params.vehicle.cg_from_apex)
    trim = math.degrees(math.asin(0.005 / lever))
    assert trim <= run["angle_deg"]["needed"] < 1.5 * trim
    baseline = data["runs"]["baseline"]
    assert baseline["deterministic"] and baseline["angle_deg"]["needed"] == 0.0


@pytest.mark.slow
def test_each_source_alone_needs_at_most_the_combined_and_the_totals_add(flown):
    """Side loads and the offset push the same gimbal: the combined point estimate is at
    least each source's alone and at most their sum; the sum and the root-sum-square of
    the sizing figures, the shares and the margin are what the runs give."""
    data, _ = flown
    runs = data["runs"]
    alone = {name: runs[name]["angle_deg"] for name in data["sources"]}
    assert data["sources"] == ["side_loads", "cg_offset"]
    combined = runs["combined"]["angle_deg"]
    assert all(combined["point"] >= a["point"] for a in alone.values())
    assert combined["point"] <= sum(a["point"] for a in alone.values())
    needed = np.array([a["needed"] for a in alone.values()])
    angle = data["angle_deg"]
    assert angle["sum_of_sources"] == pytest.approx(needed.sum(), rel=1e-12)
    assert angle["rss_of_sources"] == pytest.approx(np.sqrt(np.sum(needed**2)), rel=1e-12)
    assert sum(angle["shares"].values()) == pytest.approx(1.0, rel=1e-12)
    assert angle["margin"] == pytest.approx(5.0 - combined["needed"], rel=1e-12)
    low, high = combined["interval"]
    assert low <= combined["point"] <= high == combined["needed"]


@pytest.mark.slow
def test_the_command_writes_the_budget_table_and_figure(flown, capsys):
    data, out = flown
    assert (out / "budget.png").stat().st_size > 10_000
    assert data["probability"] == P and data["confidence"] == 0.95 and data["n"] == N
    assert data["runs"]["side_loads"]["n"] == N and not data["runs"]["side_loads"]["deterministic"]
    assert data["rate_sized"] is True


def test_the_sources_and_their_dispersed_fields():
    """A dispersed field goes with its source; a run keeps the draws of a field whatever
    else is dispersed (each field's draws come from its name)."""
    assert owner("vehicle.thrust_misalignment_azimuth_deg") == "misalignment"
    assert owner("turbulence.sigma") == "wind" and owner("wind.speed") == "wind"
    assert owner("control.rate_noise_deg_s") == "sensor_noise"
    assert owner("vehicle.mass") == "dispersions"
    params = from_text(CONFIG)
    params = rj.with_value(params, "vehicle.thrust_misalignment_deg", 0.25)
    params = rj.with_value(params, "vehicle.thrust_misalignment_azimuth_deg", 0.0)
    both = Dispersion(
        ("vehicle.mass", "vehicle.thrust_misalignment_azimuth_deg"),
        (Normal(std=10.0), Uniform(low=0.0, high=360.0)),
    )
    alone = budget._run_dispersion(both, ("misalignment",))
    assert alone.fields == ("vehicle.thrust_misalignment_azimuth_deg",)
    key = jax.random.PRNGKey(4)
    full = both.draw(key, 7, both.nominal(params))
    part = alone.draw(key, 7, alone.nominal(params))
    assert float(part[0]) == float(full[1])
    assert budget.configured_sources(params, both) == (
        "side_loads",
        "misalignment",
        "cg_offset",
        "dispersions",
    )
    stripped = with_sources(params, ("cg_offset",))
    assert stripped.vehicle.thrust_misalignment_deg is None
    assert float(stripped.vehicle.cg_offset_y) == 0.005


def test_a_budget_needs_a_controller_and_a_sensible_probability():
    realizations = rj.Realizations.of_seed(rj.SideLoadSpec(), 10, 0, 10)
    grid = rj.TimeGrid(t_final=0.1)
    with pytest.raises(rj.ParameterError, match="needs a controller"):
        budget.authority_budget(rj.presets.paper(), realizations, grid)
    with pytest.raises(rj.ParameterError, match="probability"):
        budget.authority_budget(from_text(CONFIG), realizations, grid, probability=1.5)


def test_params_warns_of_a_loop_that_loses_its_margin_by_burn_out(capsys):
    """The example budget's gains, designed at lift-off, with the 50 Hz controller and its
    10 ms delay: stable at lift-off, the sampled loop's discrete poles outside the unit
    circle at the burn's last step (mu_c has grown from 38 to about 150 s^-2), and the
    command says so."""
    assert main(["params", "--config", "examples/budget_paper.toml"]) == 0
    captured = capsys.readouterr()
    lines = dict(line.split(" = ", 1) for line in captured.out.splitlines() if " = " in line)
    assert lines["control_liftoff_stable"] == "true"
    assert lines["control_burnout_stable"] == "false"
    assert float(lines["control_burnout_time_s"]) == pytest.approx(24.99)
    assert float(lines["control_burnout_discrete_spectral_radius"]) > 1.0
    assert "unstable at burn-out (t = 24.99 s)" in captured.err
