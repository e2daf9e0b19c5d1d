"""Temporal side-load models: how the standard-normal inputs of a spatial model evolve
from step to step (`docs/model.md#time-correlation`).

`PerStep()`: a fresh draw every integration step, the paper's choice; the load is then
white noise whose effect scales with sqrt(dt). `Held(hold_time)`: a fresh draw every
`hold_time` seconds (dt-independent when dt divides it).
`OrnsteinUhlenbeck(correlation_time)`: each standard-normal input an OU process of
correlation time tau_s, z_{n+1} = rho z_n + sqrt(1 - rho^2) xi_n with rho = exp(-dt/tau_s)
(the exact discretisation; stationary variance 1, started from its stationary law), so the
load has stationary variance sigma^2(H) and autocorrelation exp(-|lag|/tau_s).

Default tau_s (the paper is silent): the paper puts the large-amplitude separation-line
motion at 10-300 Hz (Sec. III C 1). We place the OU corner frequency 1/(2 pi tau_s) at the
logarithmic centre of that band, sqrt(10 * 300) Hz = 54.8 Hz, so tau_s = 2.906 ms: half the
band lies below the corner, half above, and tau_s is resolved by the default dt = 1 ms
(piecewise-constant holding over a step changes the impulse variance by (dt/tau_s)^2/12,
about 1 %).

**Keys.** Step n (or hold interval n, or OU innovation n) folds the integer n into the
realization's step stream (`sideload`), so draws never depend on chunking or devices. The
hot loop computes `fold_in` and `normal` with `kernels` (unrolled Threefry, bit-identical
to `jax.random`, which on CPU runs the hash as a rolled loop).
"""

from __future__ import annotations

import abc
import math

import equinox as eqx
import jax
import jax.numpy as jnp

from ..core._errors import ParameterError, float_field
from . import _kernels as kernels

DEFAULT_CORRELATION_TIME = 1.0 / (2.0 * math.pi * math.sqrt(10.0 * 300.0))
"""Default OU correlation time tau_s [s] = 1 / (2 pi sqrt(10 Hz * 300 Hz)), 2.906 ms."""


class AbstractTemporalModel(eqx.Module):
    """How the standard-normal inputs of the spatial model evolve from step to step."""

    @abc.abstractmethod
    def init(self, key, inputs: int, dt):
        """The carry before step 0 (e.g. the OU state drawn from its stationary law)."""

    @abc.abstractmethod
    def draw(self, key, step, dt, carry, inputs: int):
        """`(xi, carry)`: the `inputs` standard normals of step `step` and the new carry."""


class PerStep(AbstractTemporalModel):
    """A fresh draw every integration step (the paper's choice; dt-dependent).

    See `docs/model.md#time-correlation`.
    """

    def init(self, key, inputs: int, dt):
        del key, inputs, dt
        return None

    def draw(self, key, step, dt, carry, inputs: int):
        del dt
        return kernels.normal(kernels.fold_in(key, step), inputs), carry


class Held(AbstractTemporalModel):
    """A fresh draw every `hold_time` seconds, held in between.

    **Fields:** `hold_time` [s] (default 10 ms). Step n uses the draw of interval
    floor((n + 1/2) dt / hold_time), which is dt-independent when dt divides hold_time.
    """

    hold_time: jax.Array = float_field(0.01)

    def init(self, key, inputs: int, dt):
        del key, inputs, dt
        return None

    def draw(self, key, step, dt, carry, inputs: int):
        interval = jnp.floor((step + 0.5) * dt / self.hold_time).astype(jnp.int32)
        return kernels.normal(kernels.fold_in(key, interval), inputs), carry


class OrnsteinUhlenbeck(AbstractTemporalModel):
    """Each standard-normal input an exactly discretised OU process.

    **Fields:**

    - `correlation_time`: tau_s [s] (default `DEFAULT_CORRELATION_TIME`, 2.906 ms).
    - `substeps`: innovations per integration step (static, default 1). The OU path is
      advanced exactly over dt / substeps with innovation m = n * substeps + j, so runs
      with (dt, substeps) and (dt / 2, 2 substeps ... ) that share a noise clock
      dt / substeps sample the *same* OU path: a coupling that isolates the effect of dt.
    """

    correlation_time: jax.Array = float_field(DEFAULT_CORRELATION_TIME)
    substeps: int = eqx.field(static=True, default=1)

    def __check_init__(self):
        if not (isinstance(self.substeps, int) and self.substeps >= 1):
            raise ParameterError(
                f"OrnsteinUhlenbeck.substeps = {self.substeps!r} is not allowed: "
                "it must be an integer >= 1"
            )

    def init(self, key, inputs: int, dt):
        del dt
        return kernels.normal(key, inputs)

    def draw(self, key, step, dt, carry, inputs: int):
        rho = jnp.exp(-dt / (self.substeps * self.correlation_time))
        spread = jnp.sqrt(1.0 - rho**2)
        z = carry
        for j in range(self.substeps):
            index = step * self.substeps + j
            z = rho * z + spread * kernels.normal(kernels.fold_in(key, index), inputs)
        return carry, z


TEMPORAL_MODELS: dict[str, type[AbstractTemporalModel]] = {
    "per_step": PerStep,
    "held": Held,
    "ou": OrnsteinUhlenbeck,
}
"""The temporal models by name (the command line's `--temporal` choices)."""
