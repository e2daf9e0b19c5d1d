"""Per-realization gimbal use, seen at every RK4 step (`model._control.PEAKS`).

With the control on, each realization of an ensemble reports the largest gimbal angle
|delta| [rad] and rate |delta'| [rad/s] over both axes, and the time [s] with an angle
or a rate at its limit (within `AT_LIMIT`). They are taken from the state every step
ends in (`GimbalPeaks`, an observer of the flight loop), so that a contact with a limit
shorter than the saved interval is seen; each step at the limit counts for dt.
"""

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import Array, Float

from ..integrate._observers import AbstractObserver
from ..model._control import PEAKS, GimbalControl, gimbal_setting, limit_thresholds
from ..model._dynamics import body_axes
from ..model._params import Launch


class GimbalPeaks(AbstractObserver):
    """The running `PEAKS` of one flight: (largest angle, largest rate, steps at a limit).

    **Fields:** `control` (`GimbalControl`), `launch` (`Launch`: the reference
    direction), `dt` [s], and `angle_limit` [rad] and `rate_limit` [rad/s], the
    controller's `limit_thresholds`, computed once per flight (`of_control`).
    """

    control: GimbalControl
    launch: Launch
    dt: Array
    angle_limit: Array
    rate_limit: Array

    @classmethod
    def of_control(cls, control: GimbalControl, launch: Launch, dt) -> GimbalPeaks:
        return cls(control, launch, dt, *limit_thresholds(control))

    def init(self, start):
        zero = jnp.zeros((), dtype=start.state.position.dtype)
        return zero, zero, zero

    def update(self, accumulator, step, carry, force):
        angle_peak, rate_peak, at_limit_steps = accumulator
        state = carry.state
        setting = gimbal_setting(
            self.control, body_axes(state), state.omega, state.gimbal, self.launch
        )
        angle = jnp.max(jnp.abs(setting.angles))
        rate = jnp.max(jnp.abs(setting.rate))
        at_limit = (angle >= self.angle_limit) | (rate >= self.rate_limit)
        return (
            jnp.maximum(angle_peak, angle),
            jnp.maximum(rate_peak, rate),
            at_limit_steps + at_limit,
        )

    def peaks(self, accumulator) -> Float[Array, "3"]:
        """The `PEAKS` values of a finished flight's accumulator."""
        angle_peak, rate_peak, at_limit_steps = accumulator
        return jnp.stack([angle_peak, rate_peak, self.dt * at_limit_steps])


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
