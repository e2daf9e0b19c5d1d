"""Stochastic nozzle side load built on the random separation line (Sec. III, Eqs. 27-48).

A side load is a *spatial* model (how one instantaneous load is drawn from standard
normal numbers) times a *temporal* model (how those numbers evolve from step to step),
scaled by the altitude-dependent closure of Eqs. 36 and 48.

**Closure.** With sigma_s = L_s, Eq. 48 gives <A^2> = 2 pi sigma_s^2 R^2 (P_i - P_a)^2 and
Eq. 36 sigma^2 = <A^2>/2, so each component F_sy, F_sz has variance
sigma^2 = pi sigma_s^2 R^2 (P_i - P_a)^2, with R = R(x_s) and P_i from the mean separation
line (`separation`). The load acts only while the mean separation line is inside the
nozzle (P_a above `separation.exit_ambient_pressure`). Departure from the paper's
Eq. 42 (`docs/model.md#discrete-separation-line`): a discrete line of N segments gives each
segment displacement the variance sigma_s^2 / dphi, dphi = 2 pi / N, the discretisation of
the delta-correlated line of Eq. 40; with variance sigma_s^2 per segment (Eq. 42 read
literally) the load would shrink like 1/sqrt(N) and disagree with Eq. 48.

**Spatial models.** `Line(segments=64)`: N displacements s_j (independent Gaussians,
Eqs. 39-42) at phi_j = j dphi, and, by the single-realization form of Eq. 45,
F_sy = R (P_i - P_a) sum_j s_j cos(phi_j) dphi, F_sz = R (P_i - P_a) sum_j s_j sin(phi_j) dphi.
Convention: cos goes with F_sy (F_sy = A cos phi, Sec. III B); Eqs. 43-44 pair sin with
F_sy, which changes nothing statistically. `Direct()`: (F_sy, F_sz) drawn directly as two
independent N(0, sigma^2), the same distribution at O(1) cost. `Off()`: no side load.

**Temporal models.** `PerStep()`: a fresh draw every integration step, the paper's
choice; the load is then white noise whose effect scales with sqrt(dt)
(`docs/model.md#time-correlation`). `Held(hold_time)`: a fresh draw every `hold_time`
seconds (dt-independent when dt divides it). `OrnsteinUhlenbeck(correlation_time)`: each
standard-normal input an OU process of correlation time tau_s,
z_{n+1} = rho z_n + sqrt(1 - rho^2) xi_n with rho = exp(-dt/tau_s)
(the exact discretisation; stationary variance 1, started from its stationary law), so the
load has stationary variance sigma^2(H) and autocorrelation exp(-|lag|/tau_s).

Default tau_s (the paper is silent; `docs/model.md#time-correlation`): the paper puts the
large-amplitude separation-line motion at 10-300 Hz (Sec. III C 1). We place the OU corner
frequency 1/(2 pi tau_s) at the logarithmic centre of that band,
sqrt(10 * 300) Hz = 54.8 Hz, so tau_s = 2.906 ms: half the band lies below the corner, half
above, and tau_s is resolved by the default dt = 1 ms (piecewise-constant holding over a
step changes the impulse variance by (dt/tau_s)^2/12, about 1 %).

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

**Keys.** Realization i uses `jax.random.fold_in(root_key, i)`; that key is split once
into a step stream and an initial-state stream, and step n (or hold interval n) folds the
integer n into the step stream. Draws therefore never depend on chunking or devices. The
hot loop computes `fold_in` and `normal` with `kernels` (unrolled Threefry, bit-identical
to `jax.random`, which on CPU runs the hash as a rolled loop).

**Hot loop.** R(x_s) and P_i depend on the ambient pressure only through the root solve
of Eq. 49. `SideLoadClosure` tabulates them once per configuration on a uniform grid in
P_a (inside jit, so differentiable in the parameters) and interpolates linearly; the
table error is below 1e-7 relative (tested against the root solve).
"""

from __future__ import annotations

import abc
import math

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float, Int, PRNGKeyArray

from ..core._errors import ParameterError, check_range, float_field
from . import _kernels as kernels
from ._separation import UniformTable, pressure_grid_bounds, separation_state
from ._side_force import AbstractPreparedSideForce, AbstractSideForce

DEFAULT_CORRELATION_TIME = 1.0 / (2.0 * math.pi * math.sqrt(10.0 * 300.0))
"""Default OU correlation time tau_s [s] = 1 / (2 pi sqrt(10 Hz * 300 Hz)), 2.906 ms."""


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


def sigma_exact(ambient_pressure: Float[ArrayLike, ""], params) -> jax.Array:
    """sigma [N] of Eqs. 36 and 48 from the root solve (no table); 0 outside the nozzle."""
    state = separation_state(ambient_pressure, params)
    jump = state.upstream_pressure - ambient_pressure
    value = jnp.abs(load_scale(state.radius, jump, params.separation.interaction_length))
    return jnp.where(state.inside, value, 0.0)


# ------------------------------------------------------------------------ spatial models


class AbstractSpatialModel(eqx.Module):
    """How one instantaneous side load is built from `inputs` standard-normal numbers."""

    @property
    @abc.abstractmethod
    def inputs(self) -> int:
        """How many standard-normal numbers one load draws."""

    @abc.abstractmethod
    def force(self, xi, radius, jump, interaction_length) -> Float[Array, "2"]:
        """(F_sy, F_sz) [N] from the draws `xi` (`inputs`,), the separation radius R [m],
        the pressure jump P_i - P_a [Pa] and sigma_s = L_s [m]."""


class Direct(AbstractSpatialModel):
    """(F_sy, F_sz) = sqrt(pi) sigma_s R (P_i - P_a) (xi_1, xi_2): O(1) per draw."""

    @property
    def inputs(self) -> int:
        return 2

    def force(self, xi, radius, jump, interaction_length):
        return load_scale(radius, jump, interaction_length) * xi


class Line(AbstractSpatialModel):
    """An explicit random separation line of `segments` azimuthal segments (Eqs. 37-45)."""

    segments: int = eqx.field(static=True, default=64)

    def __check_init__(self):
        if not (isinstance(self.segments, int) and self.segments >= 3):
            raise ParameterError(
                f"Line.segments = {self.segments!r} is not allowed: it must be an integer >= 3"
            )

    @property
    def inputs(self) -> int:
        return self.segments

    @property
    def angles(self) -> Float[Array, " n"]:
        """phi_j = j 2 pi / N, j = 1..N (Sec. IV)."""
        return jnp.arange(1, self.segments + 1) * (2.0 * jnp.pi / self.segments)

    def displacements(self, xi, interaction_length):
        """Segment displacements s_j [m], variance sigma_s^2 / dphi.

        See `docs/model.md#discrete-separation-line`.
        """
        dphi = 2.0 * math.pi / self.segments
        return interaction_length / math.sqrt(dphi) * xi

    def force(self, xi, radius, jump, interaction_length):
        dphi = 2.0 * math.pi / self.segments
        s = self.displacements(xi, interaction_length)
        phi = self.angles
        return radius * jump * dphi * kernels.components(s @ jnp.cos(phi), s @ jnp.sin(phi))


class Off(AbstractSpatialModel):
    """No side load (F_sy = F_sz = 0): a pure parameter-dispersion run (`--side-load off`).
    It draws no random numbers."""

    @property
    def inputs(self) -> int:
        return 0

    def force(self, xi, radius, jump, interaction_length):
        del xi, radius, jump, interaction_length
        return jnp.zeros(2)


SPATIAL_MODELS: dict[str, type[AbstractSpatialModel]] = {
    "direct": Direct,
    "line": Line,
    "off": Off,
}
"""The spatial models by name (the command line's `--spatial` choices)."""


# ----------------------------------------------------------------------- temporal models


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


def model_name(model: AbstractSpatialModel | AbstractTemporalModel) -> str:
    """The registry name of a spatial or temporal model (`SPATIAL_MODELS`,
    `TEMPORAL_MODELS`), e.g. `"ou"` for an `OrnsteinUhlenbeck`."""
    for registry in (SPATIAL_MODELS, TEMPORAL_MODELS):
        for name, cls in registry.items():
            if type(model) is cls:
                return name
    raise ParameterError(f"{type(model).__name__} is not a registered side-load model")


# ------------------------------------------------------------------------- the side load


def realization_key(root_key: PRNGKeyArray, index: Int[ArrayLike, ""]) -> PRNGKeyArray:
    """Key of realization `index`: `fold_in(root_key, index)`."""
    return kernels.fold_in(root_key, index)


class SideLoadSpec(eqx.Module):
    """What random side load an ensemble or a study flies: spatial x temporal model and
    the end of the load.

    **Fields:** `spatial` (default `Direct()`), `temporal` (default `PerStep()`, the
    paper's), `gate_width`: relative width w >= 0 of the smooth end of the load (module
    docstring; default 0, the paper's hard switch).
    """

    spatial: AbstractSpatialModel = eqx.field(default_factory=lambda: Direct())
    temporal: AbstractTemporalModel = eqx.field(default_factory=lambda: PerStep())
    gate_width: jax.Array = float_field(0.0)

    def __check_init__(self):
        check_range("gate_width", self.gate_width, ge=0.0, lt=1.0)

    def realization(
        self,
        root_key: PRNGKeyArray,
        index: Int[ArrayLike, ""],
        closure: SideLoadClosure | None = None,
    ) -> RandomSideLoad:
        """The side-force model of realization `index` of an ensemble with key `root_key`
        (`closure`: see `RandomSideLoad`)."""
        key = realization_key(root_key, index)
        return RandomSideLoad(self.spatial, self.temporal, key, self.gate_width, closure)


class RandomSideLoad(AbstractSideForce):
    """Side-force model of one realization: spatial x temporal model, scaled by the closure.

    **Fields:** `spatial` (an `AbstractSpatialModel`), `temporal` (an
    `AbstractTemporalModel`), `key` (the realization's key, see `realization_key`),
    `gate_width`: relative width w >= 0 of the smooth end of the load (module docstring;
    default 0, the paper's hard switch), `closure`: a `SideLoadClosure` built beforehand
    from the same parameters, or `None` (default).

    `prepare(params, dt)` builds the closure table once per flight (unless it was given:
    the ensemble engine builds it once per run, outside the compiled block, which keeps
    the root finding out of that program; a given table is then a constant, not
    differentiated with respect to `params`); the integrator then calls the prepared
    model once per step with the state at the step start.
    """

    spatial: AbstractSpatialModel
    temporal: AbstractTemporalModel
    key: PRNGKeyArray
    gate_width: jax.Array = float_field(0.0)
    closure: SideLoadClosure | None = None

    def __check_init__(self):
        check_range("gate_width", self.gate_width, ge=0.0, lt=1.0)

    def prepare(self, params, dt) -> _PreparedSideLoad:
        step_key, init_key = jax.random.split(self.key)
        closure = SideLoadClosure.build(params) if self.closure is None else self.closure
        return _PreparedSideLoad(
            closure=closure,
            spatial=self.spatial,
            temporal=self.temporal,
            step_key=step_key,
            init_key=init_key,
            dt=jnp.asarray(dt, float),
            atmosphere=params.atmosphere,
            gate_width=self.gate_width,
        )


class _PreparedSideLoad(AbstractPreparedSideForce):
    closure: SideLoadClosure
    spatial: AbstractSpatialModel
    temporal: AbstractTemporalModel
    step_key: PRNGKeyArray
    init_key: PRNGKeyArray
    dt: jax.Array
    atmosphere: eqx.Module
    gate_width: jax.Array

    def init(self):
        return self.temporal.init(self.init_key, self.spatial.inputs, self.dt)

    def __call__(self, step, t, state, carry):
        del t
        xi, carry = self.temporal.draw(self.step_key, step, self.dt, carry, self.spatial.inputs)
        pressure = self.atmosphere.pressure(state.position[0])
        radius, jump = self.closure.radius_and_pressure_jump(pressure)
        force = self.spatial.force(xi, radius, jump, self.closure.interaction_length)
        gate = self.closure.gate(pressure, self.gate_width)
        return jnp.where(self.closure.active(pressure), force * gate, 0.0), carry


def draw_loads(
    params,
    spatial,
    key: PRNGKeyArray,
    count: int,
    ambient_pressure: Float[ArrayLike, ""],
) -> Float[Array, "count 2"]:
    """`count` independent side loads (F_sy, F_sz) [N] at one ambient pressure, for
    statistical checks of a spatial model (draw k uses `fold_in(key, k)`)."""
    closure = SideLoadClosure.build(params)
    radius, jump = closure.radius_and_pressure_jump(ambient_pressure)
    active = closure.active(ambient_pressure)

    def one(k):
        xi = kernels.normal(kernels.fold_in(key, k), spatial.inputs)
        force = spatial.force(xi, radius, jump, closure.interaction_length)
        return jnp.where(active, force, 0.0)

    return jax.vmap(one)(jnp.arange(count))


def separation_line(params, spatial: Line, key: PRNGKeyArray, ambient_pressure):
    """One random separation line for plots: (phi_j [rad], s_j [m], mean radius R [m],
    mean axial position x_s [m], force (F_sy, F_sz) [N])."""
    state = separation_state(ambient_pressure, params)
    xi = jax.random.normal(key, (spatial.inputs,))
    s = spatial.displacements(xi, params.separation.interaction_length)
    force = spatial.force(
        xi,
        state.radius,
        state.upstream_pressure - ambient_pressure,
        params.separation.interaction_length,
    )
    return spatial.angles, s, state.radius, state.axial_position, force
