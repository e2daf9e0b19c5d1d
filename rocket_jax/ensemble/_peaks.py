"""Per-realization gimbal use, seen at every RK4 step (`model._control.PEAKS`).

With the control on, each realization of an ensemble reports the largest gimbal angle
|delta| [rad] and rate |delta'| [rad/s] over both axes, the time [s] with an angle
or a rate at its limit (within `AT_LIMIT`; per axis, or for the resultants with
`limit_shape = "conical"`), and the resultants a conical gimbal must fit: the largest
cone angle theta achieved and commanded, and the largest resultant rate achieved and
asked for (`model._control.PEAKS`). They are taken from the state every step ends in
(`GimbalPeaks`, an observer of the flight loop), so that a contact with a limit shorter
than the saved interval is seen; each step at the limit counts for dt.
"""

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import Array, Float

from ..integrate._observers import AbstractObserver
from ..model._control import (
    PEAKS,
    GimbalControl,
    gimbal_setting,
    limit_thresholds,
    resultant,
)
from ..model._kernels import sin_small
from ..model._params import Launch
from ..model._state import body_axes


class GimbalPeaks(AbstractObserver):
    """The running `PEAKS` of one flight.

    The accumulator: `(maxima, steps)`, the largest |delta_i|, |delta_i'|, sin theta
    achieved and commanded (sqrt(sin^2 delta_1 + sin^2 delta_2): theta follows at the
    end, asin being increasing), the resultant rate achieved and asked for, and the
    number of steps at a limit.

    **Fields:** `control` (`GimbalControl`), `launch` (`Launch`: the reference
    direction), `dt` [s], and `angle_limit` [rad] and `rate_limit` [rad/s], the
    controller's `limit_thresholds`, and `cone_sine_limit`, sin `angle_limit` (for the
    conical shape), computed once per flight (`of_control`).
    """

    control: GimbalControl
    launch: Launch
    dt: Array
    angle_limit: Array
    rate_limit: Array
    cone_sine_limit: Array

    @classmethod
    def of_control(cls, control: GimbalControl, launch: Launch, dt) -> GimbalPeaks:
        angle_limit, rate_limit = limit_thresholds(control)
        return cls(control, launch, dt, angle_limit, rate_limit, jnp.sin(angle_limit))

    def init(self, start):
        zero = jnp.zeros((), dtype=start.state.position.dtype)
        return (zero,) * (len(PEAKS) - 1), zero

    def update(self, accumulator, step, carry, force):
        maxima, steps = accumulator
        state = carry.state
        setting = gimbal_setting(
            self.control, body_axes(state), state.omega, state.gimbal, self.launch, state.held
        )
        angle = jnp.max(jnp.abs(setting.angles))
        rate = jnp.max(jnp.abs(setting.rate))
        cone_sine = resultant(sin_small(setting.angles))  # |delta| <= 30 degrees
        rate_resultant = resultant(setting.rate)
        if self.control.limit_shape == "conical":
            at_limit = (cone_sine >= self.cone_sine_limit) | (rate_resultant >= self.rate_limit)
        else:
            at_limit = (angle >= self.angle_limit) | (rate >= self.rate_limit)
        seen = (
            angle,
            rate,
            cone_sine,
            resultant(sin_small(setting.command)),
            rate_resultant,
            resultant(self.control.rate_demand(state.gimbal, setting.command)),
        )
        maxima = tuple(jnp.maximum(old, new) for old, new in zip(maxima, seen, strict=True))
        return maxima, steps + at_limit

    def peaks(self, accumulator) -> Float[Array, " P"]:
        """The `PEAKS` values (P = 7) of a finished flight's accumulator."""
        (angle, rate, cone_sine, command_sine, rate_resultant, rate_demand), steps = accumulator
        return jnp.stack(
            [
                angle,
                rate,
                self.dt * steps,
                jnp.arcsin(jnp.minimum(cone_sine, 1.0)),
                jnp.arcsin(jnp.minimum(command_sine, 1.0)),
                rate_resultant,
                rate_demand,
            ]
        )


def peak_names(params) -> tuple[str, ...]:
    """The names of the per-realization `peaks` of an ensemble of `params`:
    `model._control.PEAKS` with the control on, none without."""
    return () if params.control is None else PEAKS


def peak_observers(params, dt) -> tuple:
    """The observers an ensemble flight of `params` carries: `GimbalPeaks` with the
    control on, none without."""
    if params.control is None:
        return ()
    return (GimbalPeaks.of_control(params.control, params.launch, dt),)


def realization_peaks(observers: tuple, accumulators: tuple, dtype) -> Array:
    """One realization's `peak_names` values from its flight's observers; shape (0,)
    without the control."""
    if not observers:
        return jnp.zeros(0, dtype=dtype)
    (observer,), (accumulator,) = observers, accumulators
    return observer.peaks(accumulator)
