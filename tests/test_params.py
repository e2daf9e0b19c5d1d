import dataclasses

import jax
import jax.numpy as jnp
import pytest

import rocket_jax as rj
from rocket_jax.model._fields import field_names, get_value, with_value


def test_paper_preset_holds_table_one(paper):
    expected = {
        "vehicle.mass": 1200.0,
        "vehicle.roll_inertia": 135.0,
        "vehicle.pitch_inertia": 10_000.0,
        "vehicle.length": 10.0,
        "vehicle.cg_from_apex": 5.0,
        "vehicle.body_radius": 0.2,
        "nozzle.throat_radius": 0.05,
        "nozzle.exit_radius": 0.25,
        "nozzle.half_angle_deg": 15.0,
        "chamber.pressure": 7.0e6,
        "chamber.temperature": 3600.0,
        "chamber.gamma": 1.34,
        "chamber.gas_constant": 355.47,
        "atmosphere.gamma": 1.4,
        "atmosphere.gas_constant": 287.0,
        "separation.pressure_rise": 1.096,
        "separation.deflection_angle_deg": 15.2,
        "separation.interaction_length": 0.03,
        "flight.burn_time": 25.0,
        "flight.gravity": 9.80665,
    }
    for name, value in expected.items():
        assert float(get_value(paper, name)) == value, name
    assert float(paper.vehicle.drag_area) == pytest.approx(jnp.pi * 0.04)


def test_literal_preset_differs_only_in_c(paper, literal):
    assert float(literal.separation.pressure_rise) == 0.85
    for name in field_names(paper):
        if name != "separation.pressure_rise":
            assert get_value(paper, name) is None or float(get_value(paper, name)) == float(
                get_value(literal, name)
            )


def test_fields_are_float64_arrays(paper):
    for leaf in jax.tree_util.tree_leaves(paper):
        assert isinstance(leaf, jax.Array) and leaf.dtype == jnp.float64


@pytest.mark.parametrize(
    "name, value, fragment",
    [
        ("vehicle.mass", 0.0, "vehicle.mass = 0.0"),
        ("vehicle.mass", -5.0, "> 0.0"),
        ("vehicle.body_radius", -0.1, "vehicle.body_radius"),
        ("vehicle.cg_from_apex", 10.0, "< 10.0"),
        ("vehicle.cg_from_apex", 0.0, "> 0.0"),
        ("nozzle.exit_radius", 0.05, "> 0.05"),
        ("nozzle.throat_radius", 0.0, "nozzle.throat_radius"),
        ("chamber.pressure", -1.0, "chamber.pressure"),
        ("chamber.temperature", 0.0, "chamber.temperature"),
        ("chamber.gamma", 1.0, "> 1.0"),
        ("chamber.gamma", float("nan"), "finite"),
        ("vehicle.pitch_inertia", float("inf"), "finite"),
        ("atmosphere.gamma", 0.9, "atmosphere.gamma"),
        ("separation.pressure_rise", 0.0, "separation.pressure_rise"),
    ],
)
def test_invalid_values_name_field_value_and_range(paper, name, value, fragment):
    with pytest.raises(rj.ParameterError) as info:
        with_value(paper, name, value)
    message = str(info.value)
    assert name in message and fragment in message and "must be" in message
    assert info.value.field == name


def test_unknown_parameter_lists_known_fields(paper):
    with pytest.raises(rj.ParameterError, match="fields of nozzle are") as info:
        with_value(paper, "nozzle.radius", 1.0)
    assert info.value.field == "nozzle.radius"
    with pytest.raises(rj.ParameterError, match="section one of") as info:
        with_value(paper, "engine.radius", 1.0)
    assert info.value.field == "engine.radius"


def test_parameter_error_keeps_its_field_through_pickling():
    """Errors raised on a Dask worker reach the client pickled."""
    import pickle

    error = pickle.loads(pickle.dumps(rj.ParameterError("vehicle.mass = -1.0", "vehicle.mass")))
    assert str(error) == "vehicle.mass = -1.0" and error.field == "vehicle.mass"
    assert rj.ParameterError("no field").field is None


def test_with_value_changes_one_field_and_keeps_arrays(paper):
    changed = with_value(paper, "nozzle.exit_radius", 0.3)
    assert float(changed.nozzle.exit_radius) == 0.3
    assert float(changed.nozzle.area_ratio) == pytest.approx(36.0)
    assert jax.tree_util.tree_structure(changed) == jax.tree_util.tree_structure(paper)
    assert float(paper.nozzle.exit_radius) == 0.25


def test_bad_drag_tables_are_refused():
    with pytest.raises(rj.ParameterError, match="strictly increasing"):
        rj.DragTable(mach=[0.0, 2.0, 1.0], cd=[0.1, 0.2, 0.3])
    with pytest.raises(rj.ParameterError, match="equal length"):
        rj.DragTable(mach=[0.0, 1.0], cd=[0.1, 0.2, 0.3])
    with pytest.raises(rj.ParameterError, match="drag.cd"):
        rj.DragTable(mach=[0.0, 1.0], cd=[0.1, -0.2])


def test_burning_more_than_the_mass_is_refused(paper):
    heavy_burn = dataclasses.replace(paper, flight=rj.Flight(burn_time=40.0))
    with pytest.raises(rj.ParameterError, match="flight.burn_time") as info:
        rj.simulate(heavy_burn, rj.TimeGrid(t_final=1.0))
    assert info.value.field == "flight.burn_time"
