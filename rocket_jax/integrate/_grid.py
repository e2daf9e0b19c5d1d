"""The time grid of a flight: step, final time and how often states are saved."""

from __future__ import annotations

import math
import operator

import equinox as eqx

from ..core._errors import ParameterError

MAX_STEPS = 2**31 - 1
"""Most RK4 steps one flight may take (step indices are 32-bit integers in the compiled
loop)."""


class TimeGrid(eqx.Module):
    """A fixed-step time grid: RK4 steps of `dt` from t = 0 to `t_final`, a state saved
    every `save_every` steps (t = 0 included).

    **Fields:** `dt` [s] (default 1 ms, `docs/model.md#unstated-inputs`), `t_final` [s]
    (default 25, the paper's flight), `save_every` (default 10). `t_final` must be a whole
    number of steps and `save_every` must divide that number; a bad grid raises
    `ParameterError` naming the field.
    """

    dt: float = eqx.field(default=1.0e-3, converter=lambda v: _as_kind(v, float))
    t_final: float = eqx.field(default=25.0, converter=lambda v: _as_kind(v, float))
    save_every: int = eqx.field(default=10, converter=lambda v: _as_kind(v, operator.index))

    def __check_init__(self):
        step_count(self.dt, self.t_final, self.save_every)

    @property
    def n_steps(self) -> int:
        """Number of RK4 steps from 0 to `t_final`."""
        return step_count(self.dt, self.t_final, self.save_every)

    @property
    def n_saved(self) -> int:
        """Number of saved states, t = 0 included."""
        return self.n_steps // self.save_every + 1

    @property
    def save_dt(self) -> float:
        """Time between saved states [s]."""
        return self.save_every * self.dt


def _as_kind(value, kind):
    """`kind(value)` where that works (NumPy scalars, ints for floats), else `value`
    unchanged for `step_count` to reject with a clear message."""
    if isinstance(value, bool):
        return value
    try:
        return kind(value)
    except (TypeError, ValueError):
        return value


def step_count(dt: float, t_final: float, save_every: int) -> int:
    """Number of RK4 steps; raises `ParameterError` for a bad grid."""
    if not (isinstance(dt, float) and math.isfinite(dt) and dt > 0.0):
        raise ParameterError(f"dt = {dt} is not allowed: it must be finite and > 0", field="dt")
    if not (isinstance(t_final, float) and math.isfinite(t_final) and t_final > 0.0):
        raise ParameterError(
            f"t_final = {t_final} is not allowed: it must be finite and > 0", field="t_final"
        )
    if not (isinstance(save_every, int) and not isinstance(save_every, bool) and save_every >= 1):
        raise ParameterError(
            f"save_every = {save_every} is not allowed: it must be an integer >= 1",
            field="save_every",
        )
    ratio = t_final / dt
    if not ratio <= MAX_STEPS + 0.5:  # also catches an infinite ratio (t_final / 5e-324)
        raise ParameterError(
            f"t_final / dt = {ratio:.3g} steps is not allowed: a flight takes at most "
            f"{MAX_STEPS} steps",
            field="t_final / dt",
        )
    n_steps = round(ratio)
    if n_steps < 1 or abs(n_steps * dt - t_final) > 1e-9 * max(1.0, t_final):
        raise ParameterError(
            f"t_final = {t_final} is not a whole number of steps dt = {dt}: "
            f"choose dt so that t_final / dt is an integer",
            field="t_final / dt",
        )
    if n_steps % save_every:
        raise ParameterError(
            f"save_every = {save_every} does not divide the {n_steps} steps of "
            f"t_final / dt: choose a divisor of {n_steps}",
            field="save_every",
        )
    return n_steps
