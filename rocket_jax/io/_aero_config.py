"""The `[aero]` and `[wind]` tables of a parameter file (`model._aero`,
`docs/aerodynamics.md`).

```toml
[aero]                      # a table of Mach number, C_N_alpha and centre of pressure ...
mach = [0.0, 2.0, 8.0]
cn_alpha = [9.0, 8.0, 5.0]  # [1/rad] on the reference area
x_cp = [7.6, 7.3, 6.9]      # [m] from the apex
# scale = 1.0, pitch_damping = 0.0

[aero]                      # ... or the geometry (model = "barrowman" when cn_alpha is absent)
nose_shape = "vonkarman"    # conical, ogive, vonkarman, lvhaack
nose_length = 1.2
fin_count = 4
fin_root_chord = 0.6        # and fin_tip_chord, fin_span, fin_sweep_length, fin_position,
                            # boattail_length, boattail_aft_radius, pitch_damping

[wind]                      # constant: speed [m/s] and the azimuth it blows towards [deg] ...
speed = 8.0
azimuth_deg = 0.0

[wind]                      # ... or a profile against altitude (arrays), times scale
altitude = [0.0, 1000.0, 5000.0]
speed = [5.0, 10.0, 20.0]
azimuth_deg = [0.0, 20.0, 45.0]
```
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..model._aero import AERO_MODELS, AeroTable, ConstantWind, WindProfile
from ..model._params import ParameterError

STRING_FIELDS = {"nose_shape", "limits"}
INTEGER_FIELDS = {"fin_count"}


def _fail(source: str, message: str, field: str):
    raise ParameterError(f"{source}: {message}", field=field)


def _table(section: str, values, source: str) -> dict:
    if not isinstance(values, dict):
        _fail(source, f"{section} must be a table ([{section}]), got {values!r}", section)
    return dict(values)


def _known(section: str, cls, values: dict, source: str, extra=()) -> None:
    known = [f.name for f in dataclasses.fields(cls)] + list(extra)
    for key in values:
        if key not in known:
            _fail(
                source,
                f"unknown key {section}.{key}; the fields of {section} ({cls.__name__}) are "
                f"{', '.join(known)}",
                f"{section}.{key}",
            )


def _number(name: str, value, source: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        _fail(source, f"{name} = {value!r} has the wrong type: it must be a number", name)
    return float(value)


def _value(section: str, key: str, value, source: str):
    name = f"{section}.{key}"
    if key in STRING_FIELDS:
        if not isinstance(value, str):
            _fail(source, f"{name} = {value!r} has the wrong type: it must be a string", name)
        return value
    if key in INTEGER_FIELDS:
        if isinstance(value, bool) or not isinstance(value, int):
            _fail(source, f"{name} = {value!r} has the wrong type: it must be an integer", name)
        return value
    if isinstance(value, list):
        return [_number(f"{name}[{i}]", v, source) for i, v in enumerate(value)]
    return _number(name, value, source)


def aero_from_table(values, source: str = "config"):
    """The `AbstractAerodynamics` of an `[aero]` table (raises `ParameterError`)."""
    values = _table("aero", values, source)
    model = values.pop("model", "table" if "cn_alpha" in values else "barrowman")
    if model not in AERO_MODELS:
        _fail(
            source,
            f"aero.model = {model!r} is not allowed: choose one of "
            f"{', '.join(repr(m) for m in AERO_MODELS)}",
            "aero.model",
        )
    cls = AERO_MODELS[model]
    _known("aero", cls, values, source)
    if cls is AeroTable:
        missing = [k for k in ("mach", "cn_alpha", "x_cp") if k not in values]
        if missing:
            _fail(source, f"aero: a table needs {', '.join(missing)} (arrays)", "aero")
    return _build(cls, "aero", values, source)


def wind_from_table(values, source: str = "config"):
    """The `AbstractWind` of a `[wind]` table: numbers give a `ConstantWind`, arrays
    (with `altitude`) a `WindProfile`."""
    values = _table("wind", values, source)
    cls = WindProfile if "altitude" in values else ConstantWind
    _known("wind", cls, values, source)
    return _build(cls, "wind", values, source)


def _build(cls, section: str, values: dict, source: str):
    arguments = {key: _value(section, key, value, source) for key, value in values.items()}
    try:
        return cls(**arguments)
    except ParameterError as error:
        _fail(source, str(error), error.field)
    except TypeError as error:
        _fail(source, f"{section}: {error}", section)


def dump_lines(params) -> list[str]:
    """The `[aero]` and `[wind]` tables of `params` (none when they are `None`)."""
    lines = []
    for section in ("aero", "wind"):
        module = getattr(params, section)
        if module is None:
            continue
        lines += ["", f"[{section}]"]
        if section == "aero":
            name = next(k for k, v in AERO_MODELS.items() if type(module) is v)
            lines.append(f'model = "{name}"')
        lines += [toml_line(f.name, getattr(module, f.name)) for f in dataclasses.fields(module)]
    return lines


def toml_line(name: str, value) -> str:
    """`name = value` as TOML: floats in `repr` (they load back bit for bit), arrays as
    lists, strings quoted, integers as they are; `None` (unset) as a comment."""
    if value is None:
        return f"# {name} is unset (its documented default)"
    if isinstance(value, str):
        return f'{name} = "{value}"'
    if isinstance(value, int):
        return f"{name} = {value}"
    if np.ndim(value):
        items = ", ".join(repr(float(v)) for v in np.asarray(value))
        return f"{name} = [{items}]"
    return f"{name} = {float(np.asarray(value))!r}"
