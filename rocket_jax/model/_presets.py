"""Named parameter sets.

- `paper()`: every Table I value, the documented defaults of `docs/model.md#unstated-inputs`
  (thrust for the whole 25 s, inertias proportional to mass, Sutton's V-2 drag curve,
  L_s = 3 cm, g = 9.80665 m/s^2) and the calibrated c = 1.096 of
  `docs/model.md#separation-criterion`, which puts the end of the side-load period at about
  3.85 km and 11 s as in the paper's figures.
- `literal()`: the same with the paper's stated c = 0.85 (side loads end near 1.84 km).
"""

from __future__ import annotations

from ._params import RocketParams, Separation

PAPER_PRESSURE_RISE = 1.096
LITERAL_PRESSURE_RISE = 0.85


def paper() -> RocketParams:
    """Table I with the calibrated separation closure c = 1.096."""
    return RocketParams(separation=Separation(pressure_rise=PAPER_PRESSURE_RISE))


def literal() -> RocketParams:
    """Table I with the paper's literal c = 0.85."""
    return RocketParams(separation=Separation(pressure_rise=LITERAL_PRESSURE_RISE))


PRESETS = {"paper": paper, "literal": literal}


def by_name(name: str) -> RocketParams:
    """The preset called `name` (`paper` or `literal`)."""
    try:
        return PRESETS[name]()
    except KeyError:
        raise ValueError(f"unknown preset {name!r}; choose one of {', '.join(PRESETS)}") from None
