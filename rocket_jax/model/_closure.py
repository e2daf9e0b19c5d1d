"""The side-load closure: how large the nozzle side load is at an altitude (Sec. III,
Eqs. 36 and 48).

**Closure.** With sigma_s = L_s, Eq. 48 gives <A^2> = 2 pi sigma_s^2 R^2 (P_i - P_a)^2 and
Eq. 36 sigma^2 = <A^2>/2, so each component F_sy, F_sz has variance
sigma^2 = pi sigma_s^2 R^2 (P_i - P_a)^2, with R = R(x_s) and P_i from the mean separation
line (`separation`). The load acts only while the mean separation line is inside the
nozzle (P_a above `separation.exit_ambient_pressure`).

**End of the side load, hard or smooth.** The paper switches the load off when the mean
separation line reaches the exit (P_a = P_exit). That switch is a jump in time, so a
pathwise derivative (AD) misses how a design parameter moves the end time: with common
random numbers the objective jumps whenever the switch crosses a step, and AD sees only
the smooth part. `gate_width` w (relative, in ambient pressure) replaces the switch by
the C1 ramp gate(P_a) = smoothstep((P_a - P_exit) / (w P_exit)) on [0, 1]: the load is
the paper's wherever P_a >= (1 + w) P_exit, ramps to 0 over the last w of the pressure
range, and is 0 once the shock is outside (never active beyond the paper's period).
w = 0 (the default of the ensemble and paper commands) is the paper's hard switch;
`design` uses w = 0.02 by default (about 150 m of altitude, 0.2 s of flight at the
Table I exit; measured effect in the README).

**Hot loop.** R(x_s) and P_i depend on the ambient pressure only through the root solve
of Eq. 49. `SideLoadClosure` tabulates them once per configuration on a uniform grid in
P_a (inside jit, so differentiable in the parameters) and interpolates linearly; the
table error is below 1e-7 relative (tested against the root solve).
"""

from __future__ import annotations

import math

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import ArrayLike, Float

from ._separation import UniformTable, pressure_grid_bounds, separation_state


def load_scale(radius, jump, interaction_length):
    """sqrt(pi) sigma_s R (P_i - P_a) [N]: its magnitude is the per-component standard
    deviation sigma of Eqs. 36 and 48 (sign kept, as the line's Eq. 45 carries it)."""
    return math.sqrt(math.pi) * interaction_length * radius * jump


class SideLoadClosure(eqx.Module):
    """R(x_s) and P_i tabulated on a uniform grid of ambient pressure (per configuration).

    **Fields:** `table` (`separation.UniformTable` of R(x_s) [m] and P_i [Pa] over
    P_a), `exit_pressure` [Pa] (shock at the exit), `interaction_length` sigma_s = L_s [m].
    """

    table: UniformTable
    exit_pressure: jax.Array
    interaction_length: jax.Array

    @classmethod
    def build(cls, params) -> SideLoadClosure:
        def radius_and_upstream(pa):
            state = separation_state(pa, params)
            return jnp.stack([state.radius, state.upstream_pressure])

        low, high = pressure_grid_bounds(params)
        return cls(
            table=UniformTable.build(radius_and_upstream, low, high),
            exit_pressure=low,
            interaction_length=params.separation.interaction_length,
        )

    def active(self, ambient_pressure: Float[ArrayLike, ""]) -> jax.Array:
        """Whether the mean separation line is inside the nozzle."""
        return ambient_pressure > self.exit_pressure

    def gate(self, ambient_pressure: Float[ArrayLike, ""], width: Float[ArrayLike, ""]):
        """Side-load gate in [0, 1]: smoothstep((P_a - P_exit) / (width P_exit)) for
        `width` > 0, the hard switch (1 inside, 0 outside) for `width` = 0."""
        smooth = width > 0.0
        scale = jnp.where(smooth, width, 1.0) * self.exit_pressure  # double where: no 0/0
        u = jnp.clip((ambient_pressure - self.exit_pressure) / scale, 0.0, 1.0)
        ramp = u * u * (3.0 - 2.0 * u)
        return jnp.where(smooth, ramp, 1.0) * self.active(ambient_pressure)

    def radius_and_pressure_jump(self, ambient_pressure: Float[ArrayLike, ""]):
        """(R(x_s) [m], P_i - P_a [Pa]) at ambient pressure `ambient_pressure` [Pa]."""
        radius, upstream = self.table(ambient_pressure)
        return radius, upstream - ambient_pressure

    def sigma(self, ambient_pressure: Float[ArrayLike, ""]) -> jax.Array:
        """Per-component standard deviation sigma [N] of Eqs. 36 and 48; 0 when the
        shock is outside the nozzle."""
        radius, jump = self.radius_and_pressure_jump(ambient_pressure)
        value = jnp.abs(load_scale(radius, jump, self.interaction_length))
        return jnp.where(self.active(ambient_pressure), value, 0.0)


def side_load_sigma(ambient_pressure: Float[ArrayLike, ""], params) -> jax.Array:
    """sigma [N] of Eqs. 36 and 48 from the root solve (no table); 0 outside the nozzle."""
    state = separation_state(ambient_pressure, params)
    jump = state.upstream_pressure - ambient_pressure
    value = jnp.abs(load_scale(state.radius, jump, params.separation.interaction_length))
    return jnp.where(state.inside, value, 0.0)
