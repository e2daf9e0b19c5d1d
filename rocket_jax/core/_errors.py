"""Range checks for parameter modules: clear errors that name the field, value and range."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np


class ParameterError(ValueError):
    """A parameter value outside its allowed range (or not finite).

    **Arguments:**

    - `message`: what is wrong, naming the field, its value and what is allowed.
    - `field`: the name of the field it is about, e.g. `"vehicle.mass"` or `"t_final"`
      (`"t_final / dt"` for the two of a time grid together); None when it names none.
      Kept as the attribute `field`, so that a caller can say which of its own inputs set
      that field (the command line names the flag) without reading the message.
    """

    def __init__(self, message: str, field: str | None = None):
        super().__init__(message)
        self.field = field

    def __reduce__(self):
        return type(self), (str(self), self.field)


def as_float(value) -> jax.Array:
    """Converter for float fields: a JAX array of the default float dtype (float64 here)."""
    return jnp.asarray(value, dtype=float)


def float_field(default):
    """An `eqx.field` whose value is stored as a float64 array (see `as_float`)."""
    import equinox as eqx

    return eqx.field(default=default, converter=as_float)


def optional_float(value) -> jax.Array | None:
    """Converter for optional float fields: `None` (unset), or `as_float(value)`."""
    return None if value is None else as_float(value)


def optional_float_field():
    """An `eqx.field` that is `None` (unset) by default, else a float64 array."""
    import equinox as eqx

    return eqx.field(default=None, converter=optional_float)


def _is_traced(value) -> bool:
    return isinstance(value, jax.core.Tracer)


def _describe(gt, ge, lt, le) -> str:
    parts = []
    if gt is not None:
        parts.append(f"> {gt}")
    if ge is not None:
        parts.append(f">= {ge}")
    if lt is not None:
        parts.append(f"< {lt}")
    if le is not None:
        parts.append(f"<= {le}")
    return " and ".join(parts) if parts else "any finite number"


def check_range(name: str, value, *, gt=None, ge=None, lt=None, le=None) -> None:
    """Raise `ParameterError` unless every element of `value` is finite and in range.

    Traced values (inside `jit`/`grad`) are not checked: the check is for values a
    user writes, before any transformation.

    **Arguments:**

    - `name`: dotted field name used in the message and as the error's `field`, e.g.
      `"nozzle.exit_radius"`.
    - `value`: the value to check.
    - `gt`, `ge`, `lt`, `le`: strict / non-strict bounds (numbers), any may be omitted.
    """
    if _is_traced(value):
        return
    array = np.asarray(value, dtype=float)
    allowed = _describe(gt, ge, lt, le)
    shown = array.item() if array.ndim == 0 else array.tolist()
    ok = np.all(np.isfinite(array))
    if ok and gt is not None:
        ok = np.all(array > gt)
    if ok and ge is not None:
        ok = np.all(array >= ge)
    if ok and lt is not None:
        ok = np.all(array < lt)
    if ok and le is not None:
        ok = np.all(array <= le)
    if not ok:
        raise ParameterError(
            f"{name} = {shown} is not allowed: it must be finite and {allowed}", field=name
        )


def concrete_float(value) -> float | np.ndarray | None:
    """The Python float of a concrete scalar (a float64 NumPy array of a concrete array:
    parameter modules may hold one value per realization, `model._dispersion`), or None
    when traced."""
    if _is_traced(value):
        return None
    array = np.asarray(value, dtype=float)
    return float(array) if array.ndim == 0 else array


def check_knots(name: str, knots, *columns) -> None:
    """1-D arrays of equal length >= 2, `knots` strictly increasing (concrete values)."""
    if any(isinstance(a, jax.core.Tracer) for a in (knots, *columns)):
        return
    knots = np.asarray(knots)
    shapes = [np.shape(c) for c in columns]
    if knots.ndim != 1 or knots.size < 2 or any(s != knots.shape for s in shapes):
        raise ParameterError(
            f"{name}: the arrays must be 1-D of equal length >= 2, got shapes "
            f"{[knots.shape, *shapes]}",
            field=name,
        )
    if not np.all(np.diff(knots) > 0):
        raise ParameterError(f"{name} = {knots.tolist()} must be strictly increasing", field=name)
