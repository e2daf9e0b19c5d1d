"""What is accumulated along a flight, step by step: observers of the one flight loop.

The design studies need more than the saved states: the side-load impulse, the tuning
integrals, the peak commanded gimbal angle, the time a realization diverged. Each is
an `AbstractObserver` (in the spirit of diffrax's `SaveAt(fn=...)`): an accumulator it
starts (`init`) and updates after every RK4 step from the carry the step ended in and
the force it flew (`update`). `observe` flies the steps of `integrate._flight` once
and updates every observer; a new per-step quantity is one more observer, not another
copy of the loop.
"""

from __future__ import annotations

import abc
from typing import TYPE_CHECKING

import equinox as eqx
import jax
import jax.numpy as jnp

if TYPE_CHECKING:
    from ._flight import FlightCarry


class AbstractObserver(eqx.Module):
    """One quantity accumulated over the steps of a flight."""

    @abc.abstractmethod
    def init(self, start: FlightCarry):
        """The accumulator (a PyTree of arrays) before the first step."""

    @abc.abstractmethod
    def update(self, accumulator, step, carry: FlightCarry, force):
        """The accumulator after step `step` (0-based), which flew the side force `force`
        [N] (2,) and ended in `carry`."""


def observe(one_step, start: FlightCarry, observers: tuple, n_steps: int, remat: bool = True):
    """Fly `n_steps` steps of `one_step` (`step_function`) from `start`, updating every
    observer after each step.

    **Arguments:** `observers`, a tuple of `AbstractObserver`; `n_steps` (static);
    `remat`: `jax.checkpoint` on each step (default), so that reverse mode keeps one
    step's carry per step on its tape instead of every intermediate of the RK stages.

    **Returns:** `(final FlightCarry, tuple of the observers' accumulators)`.
    """

    def body(carry, step):
        return observed_step(one_step, observers)(carry, step), None

    body = jax.checkpoint(body) if remat else body
    (final, accumulators), _ = jax.lax.scan(
        body, (start, initial_accumulators(observers, start)), jnp.arange(n_steps)
    )
    return final, accumulators


def initial_accumulators(observers: tuple, start: FlightCarry) -> tuple:
    """Every observer's accumulator before the first step."""
    return tuple(observer.init(start) for observer in observers)


def observed_step(one_step, observers: tuple):
    """`one_step` followed by every observer's update:
    `((FlightCarry, accumulators), step) -> (FlightCarry, accumulators)`."""

    def step_and_update(carry, step):
        flight, accumulators = carry
        flight, force = one_step(flight, step)
        updated = tuple(
            observer.update(accumulator, step, flight, force)
            for observer, accumulator in zip(observers, accumulators, strict=True)
        )
        return flight, updated

    return step_and_update
