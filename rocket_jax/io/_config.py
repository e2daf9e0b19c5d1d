"""Parameter files: every model parameter as TOML, read with `tomllib`, checked key by key.

A configuration file has one table per parameter section plus two top-level keys:

```toml
preset = "paper"            # starting point: paper or literal (default paper)
thrust_model = "isentropic" # or "separated"

[vehicle]
mass = 1200.0               # any subset of a section's fields; the rest keep the preset's
...
[drag]
mach = [0.0, 0.8, 1.2, 1.8, 5.0]
cd = [0.15, 0.15, 0.4, 0.25, 0.15]
scale = 1.0                 # a factor on the whole C_D curve

[dispersion]                # optional: uncertain inputs of ensembles (model._dispersion)
"vehicle.mass" = { distribution = "normal", std = 12.0 }
```

`dump(params)` writes every field (floats in `repr`, so that loading the text gives the
same float64 values bit for bit); `vehicle.reference_area = None` (pi R_i^2) is written as
a comment, since TOML has no null. `load_params(path)` and `from_table(table)` raise
`ParameterError` with one clear message for an unknown section or key, a value of the
wrong type, a non-finite or out-of-range value (the range checks of `model._params`),
a file that cannot be read or parsed.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from pathlib import Path

import numpy as np

from ..model import _presets as presets
from ..model._dispersion import Dispersion, check_fields
from ..model._fields import SECTIONS, STATIC_SOURCES, with_value
from ..model._params import ATTITUDES, THRUST_MODELS, ParameterError, RocketParams
from ._aero_config import aero_from_table, dump_lines, turbulence_from_table, wind_from_table
from ._control_config import control_dump_lines, control_from_table
from ._dispersion import distribution_from_table
from ._toml import as_table, check_known, module_lines, number

TOP_LEVEL_KEYS = ("preset", "thrust_model", "attitude")
DISPERSION_KEY = "dispersion"
"""The table of dispersed parameters (`dispersion_from_table`); not a parameter section."""
ARRAY_SECTIONS = ("drag",)
OPTIONAL_TABLES = {
    "aero": aero_from_table,
    "wind": wind_from_table,
    "turbulence": turbulence_from_table,
}
"""Tables of the options beside the paper's model (`io._aero_config`); `[control]`
(`io._control_config`) follows them, as its gains may be designed for the vehicle."""
CONTROL_KEY = "control"


def read(path, source: str | None = None) -> dict:
    """The parsed TOML table of the file `path` (raises `ParameterError`; messages start
    with `source`, default "parameter file PATH")."""
    path = Path(path)
    source = f"parameter file {path}" if source is None else source
    try:
        text = path.read_text()
    except OSError as error:
        raise ParameterError(f"{source}: cannot read the file ({error.strerror})") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as error:
        raise ParameterError(f"{source}: not valid TOML: {error}") from None


def load_params(path, base: RocketParams | None = None) -> RocketParams:
    """The parameters of the TOML file `path` (see the module docstring)."""
    return from_table(read(path), base, source=f"parameter file {path}")


def load_dispersion(path, params: RocketParams | None = None) -> Dispersion | None:
    """The `Dispersion` of the TOML file `path`'s `[dispersion]` table (None without
    one), its names checked against `params` (default: the file's own parameters)."""
    source = f"parameter file {path}"
    table = read(path, source)
    params = from_table(table, source=source) if params is None else params
    return dispersion_from_table(table, params, source)


def check_top_level(table: dict, source: str = "config") -> None:
    """Raise `ParameterError` for an unknown top-level key, preset or thrust model."""
    known = (
        *TOP_LEVEL_KEYS,
        *SECTIONS,
        *ARRAY_SECTIONS,
        *OPTIONAL_TABLES,
        CONTROL_KEY,
        DISPERSION_KEY,
    )
    unknown = [key for key in table if key not in known]
    if unknown:
        raise ParameterError(
            f"{source}: unknown key {unknown[0]!r}; allowed: {', '.join(known)}", field=unknown[0]
        )
    if "preset" in table and table["preset"] not in presets.PRESETS:
        raise ParameterError(
            f"{source}: preset = {table['preset']!r} is not allowed: choose one of "
            f"{', '.join(repr(p) for p in sorted(presets.PRESETS))}",
            field="preset",
        )
    if "attitude" in table and table["attitude"] not in ATTITUDES:
        raise ParameterError(
            f"{source}: attitude = {table['attitude']!r} is not allowed: choose one of "
            f"{', '.join(repr(m) for m in ATTITUDES)}",
            field="attitude",
        )
    if "thrust_model" in table and table["thrust_model"] not in THRUST_MODELS:
        raise ParameterError(
            f"{source}: thrust_model = {table['thrust_model']!r} is not allowed: choose one "
            f"of {', '.join(repr(m) for m in THRUST_MODELS)}",
            field="thrust_model",
        )


def from_table(table: dict, base: RocketParams | None = None, source: str = "config"):
    """Apply a parsed TOML table to `base` (default: the table's `preset`, else paper)."""
    check_top_level(table, source)
    params = base if base is not None else presets.by_name(table.get("preset", "paper"))
    if "thrust_model" in table:
        params = dataclasses.replace(params, thrust_model=table["thrust_model"])
    if "attitude" in table:
        params = dataclasses.replace(params, attitude=table["attitude"])
    try:
        for section in SECTIONS:
            module = getattr(params, section)
            for field, value in _section(table, section, module, source).items():
                value = number(f"{section}.{field}", value, source)
                params = with_value(params, f"{section}.{field}", value)  # range check
                if not math.isfinite(value):  # a field without a range check
                    raise ParameterError(
                        f"{section}.{field} = {value!r} is not allowed: it must be finite",
                        field=f"{section}.{field}",
                    )
        if "drag" in table:
            params = dataclasses.replace(params, drag=_drag(table, params, source))
        optional = {k: f(table[k], source) for k, f in OPTIONAL_TABLES.items() if k in table}
        if optional:
            params = dataclasses.replace(params, **optional)
        if CONTROL_KEY in table:
            control, poles = control_from_table(table[CONTROL_KEY], source)
            params = dataclasses.replace(params, control=control)
            params = params if poles is None else poles.apply(params)
    except ParameterError as error:
        message = str(error)
        prefixed = message if message.startswith(source) else f"{source}: {message}"
        raise ParameterError(prefixed, field=error.field) from None
    return params


def dispersion_from_table(
    table: dict, params: RocketParams, source: str = "config"
) -> Dispersion | None:
    """The `Dispersion` of a parsed file's `[dispersion]` table (None without one), e.g.
    `"vehicle.mass" = { distribution = "normal", std = 12.0 }`; every name must be a
    scalar parameter of `params` (raises `ParameterError`)."""
    entries = table.get(DISPERSION_KEY)
    if entries is None:
        return None
    if not isinstance(entries, dict):
        raise ParameterError(f"{source}: dispersion must be a table ([dispersion])")
    dispersion = Dispersion(
        tuple(entries),
        tuple(distribution_from_table(name, value, source) for name, value in entries.items()),
    )
    try:
        check_fields(dispersion, params)
    except ParameterError as error:
        raise ParameterError(f"{source}: dispersion: {error}", field=error.field) from None
    return dispersion


def dump(params: RocketParams) -> str:
    """Every parameter of `params` as TOML text that `from_table` loads back unchanged."""
    lines = [
        "# rocket_jax parameters (load with --config FILE.toml; units as in docs/model.md)",
        f'thrust_model = "{params.thrust_model}"',
        f'attitude = "{params.attitude}"',
    ]
    for section in (*SECTIONS, *ARRAY_SECTIONS):
        options = STATIC_SOURCES if section == "vehicle" else ()
        lines += module_lines(section, getattr(params, section), options=options)
    lines += dump_lines(params)
    lines += control_dump_lines(params)
    return "\n".join(lines) + "\n"


def _section(table: dict, section: str, module, source: str) -> dict:
    values = as_table(section, table.get(section, {}), source)
    check_known(section, module, values, source, label=section)
    return values


def _drag(table: dict, params: RocketParams, source: str):
    values = _section(table, "drag", params.drag, source)
    arrays = {}
    for field in ("mach", "cd"):
        value = values.get(field, np.asarray(getattr(params.drag, field)).tolist())
        if not isinstance(value, list) or not value:
            raise ParameterError(
                f"{source}: drag.{field} = {value!r} has the wrong type: it must be an array "
                "of numbers",
                field=f"drag.{field}",
            )
        arrays[field] = [number(f"drag.{field}[{i}]", v, source) for i, v in enumerate(value)]
    if "scale" in values:
        arrays["scale"] = number("drag.scale", values["scale"], source)
    return dataclasses.replace(params.drag, **arrays)
