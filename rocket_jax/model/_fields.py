"""Parameters by name: every settable scalar float field of a `RocketParams` as
`section.field` (`field_names`), read (`get_value`) and replaced, checked like a new
module (`with_value`). The names are those of `--set`, `[dispersion]` and the design
studies' fields.
"""

from __future__ import annotations

import dataclasses

import jax
import numpy as np

from ..core._errors import ParameterError
from ._params import RocketParams

SECTIONS = ("vehicle", "nozzle", "chamber", "separation", "flight", "launch", "atmosphere")
"""The sections whose fields are all scalar floats."""
SCALAR_FIELDS_OF = {"drag": ("scale",)}
"""The scalar float fields of the other sections (`drag` also holds the C_D table)."""
STATIC_SOURCES = (
    "thrust_misalignment_deg",
    "thrust_misalignment_azimuth_deg",
    "cg_offset_y",
    "cg_offset_z",
)
"""The `Vehicle` fields of the static budget sources: `None` (off) by default, and left
out of listings and parameter dumps while unset, so that those read as before them."""
OPTIONAL_SECTIONS = ("aero", "wind", "control", "turbulence")
"""Sections that may be `None` (the paper's model); when set, their scalar float fields
are parameters like any other (`--set`, `[dispersion]`)."""


def _scalar_fields(params: RocketParams, section: str, unset: bool = False) -> tuple[str, ...]:
    """The scalar float fields of `section`; of an optional section, those set, and with
    `unset` those unset (`None`) too: they may be set (`with_value`), not listed."""
    if section in SCALAR_FIELDS_OF:
        return SCALAR_FIELDS_OF[section]
    module = getattr(params, section)
    if section in OPTIONAL_SECTIONS:
        return tuple(
            field.name
            for field in dataclasses.fields(module)
            if not field.metadata.get("static", False)
            and (
                (getattr(module, field.name) is None and unset)
                or (
                    getattr(module, field.name) is not None
                    and np.ndim(getattr(module, field.name)) == 0
                )
            )
        )
    return tuple(field.name for field in dataclasses.fields(module))


def _sections(params: RocketParams) -> tuple[str, ...]:
    present = tuple(s for s in OPTIONAL_SECTIONS if getattr(params, s) is not None)
    return (*SECTIONS, *SCALAR_FIELDS_OF, *present)


def field_names(params: RocketParams) -> list[str]:
    """Every settable scalar float field as `section.field`, less the `STATIC_SOURCES`
    while they are unset (they can still be set: `with_value`)."""
    return [
        f"{section}.{field}"
        for section in _sections(params)
        for field in _scalar_fields(params, section)
        if not (
            section == "vehicle"
            and field in STATIC_SOURCES
            and get_value(params, f"vehicle.{field}") is None
        )
    ]


def get_value(params: RocketParams, name: str) -> jax.Array:
    """The value of field `section.field`."""
    section, field = _split(params, name)
    return getattr(getattr(params, section), field)


def with_value(params: RocketParams, name: str, value) -> RocketParams:
    """A copy of `params` with `section.field` set to `value`, checked like a new module.

    The value is stored as a float64 array, so the new params trace like the old ones.
    """
    section, field = _split(params, name)
    module = getattr(params, section)
    try:
        new_module = dataclasses.replace(module, **{field: value})
    except (TypeError, ValueError) as error:
        if isinstance(error, ParameterError):
            raise
        raise ParameterError(f"{name} = {value!r}: {error}", field=name) from error
    return dataclasses.replace(params, **{section: new_module})


def _split(params: RocketParams, name: str) -> tuple[str, str]:
    section, _, field = name.partition(".")
    sections = _sections(params)
    if section in OPTIONAL_SECTIONS and section not in sections:
        raise ParameterError(
            f"parameter {name!r}: these parameters have no {section} (add an [{section}] "
            "table to the parameter file)",
            field=name,
        )
    if section not in sections or not field:
        raise ParameterError(
            f"unknown parameter {name!r}: expected section.field with section one of "
            f"{', '.join(sections)}",
            field=name,
        )
    known = _scalar_fields(params, section, unset=True)
    if field not in known:
        raise ParameterError(
            f"unknown parameter {name!r}: the fields of {section} are {', '.join(known)}",
            field=name,
        )
    return section, field
