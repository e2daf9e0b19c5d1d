"""JSON values of numbers: a non-finite float (NaN, +-inf) is written as `null`, since
JSON has no literal for it."""

from __future__ import annotations

import numpy as np


def json_float(value) -> float | None:
    """`value` (a number or a 0-d array) as a Python float, `None` where it is not finite."""
    value = float(np.asarray(value))
    return value if np.isfinite(value) else None


def json_floats(values) -> list:
    """`json_float` of every element of `values`, nested lists for arrays of rank > 1."""
    array = np.asarray(values, dtype=float)
    if array.ndim == 0:
        return json_float(array)
    return [json_floats(row) if array.ndim > 1 else json_float(row) for row in array]
