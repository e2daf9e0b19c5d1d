"""The side-force interface of the integrator, and the constant side force.

A side-force model says which body-frame lateral force (F_sy, F_sz) [N] acts at the
nozzle during each RK4 step. It is an `equinox.Module`, so that its arrays are traced, not
baked into the compiled program. `prepare(params, dt)` returns the per-flight model
(e.g. with the side-load closure tabulated for `params`): its `init()` gives the initial
carry (the state of an OU process, or `None`), and `model(step, t, state, carry)` returns
`((F_sy, F_sz), carry)` from the state at the start of step `step`. The integrator holds
that force over the four RK stages, as a sampled random load must be
(`docs/model.md#numerical-method`).
"""

from __future__ import annotations

import abc

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float, Int, PRNGKeyArray

from ._state import State


class AbstractPreparedSideForce(eqx.Module):
    """A side-force model prepared for one flight (one parameter set and step)."""

    @abc.abstractmethod
    def init(self):
        """The carry before step 0 (a PyTree of arrays, or `None`)."""

    @abc.abstractmethod
    def __call__(self, step: Int[ArrayLike, ""], t: Float[ArrayLike, ""], state: State, carry):
        """`((F_sy, F_sz), carry)` for step `step` at time `t` from the step's start state."""

    @abc.abstractmethod
    def realization_key(self):
        """The realization's key, from which its sensor noise
        (`model._control.sensor_key`) and gusts (`model._turbulence.gust_key`) are
        drawn; `None`: neither."""


class AbstractSideForce(eqx.Module):
    """A side-force model, before it knows the flight's parameters."""

    @abc.abstractmethod
    def prepare(self, params, dt) -> AbstractPreparedSideForce:
        """The model for one flight of `params` with step `dt` [s]."""


class ConstantSideForce(AbstractSideForce, AbstractPreparedSideForce):
    """A fixed body-frame side load (F_sy, F_sz) [N]; `(0, 0)` is the no-side-load flight.
    `key` (optional): a realization key whose `sensor_key` draws the sensor noise of a
    sampled controller and whose `gust_key` draws the turbulence; `None` (default): the
    sensors read without noise and the air has no gusts."""

    force: Float[Array, "2"] = eqx.field(
        default=(0.0, 0.0), converter=lambda v: jnp.asarray(v, dtype=float)
    )
    key: PRNGKeyArray | None = None

    def realization_key(self):
        """`key` (`None` without one)."""
        return self.key

    def prepare(self, params, dt) -> ConstantSideForce:
        del params, dt
        return self

    def init(self):
        return None

    def __call__(self, step: Int[ArrayLike, ""], t: Float[ArrayLike, ""], state: State, carry):
        del step, t, state
        return self.force, carry
