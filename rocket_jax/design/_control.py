"""Controller gains tuned by gradient through the ensemble (`docs/control.md#tuning`).

**Objective.** For N realizations flown to T with the control on (`model._control`), each
realization i gives four quantities q_i (`TERMS`, in this order):

| term | q_i | objective term | unit |
| --- | --- | --- | --- |
| `drift` | Y(T)^2 + Z(T)^2 | sqrt(mean q) | m |
| `attitude` | (1/T) integral of e_y^2 + e_z^2 over [0, T] | sqrt(mean q) | deg |
| `gimbal` | (1/T) integral of delta_1^2 + delta_2^2 | sqrt(mean q) | deg |
| `saturation` | (1/T) integral of sum_axes max(abs(u) - sin delta_max, 0)^2 | mean q | deg^2 |

e is the attitude error, delta the gimbal angles in effect and u the sines the PD law
asks for before the position limit (`GimbalControl.demand`), all in degrees
(x 180/pi; the sines of small angles). The saturation term is a smooth penalty: it is 0
while the demand stays within the limit and grows with the square of the excess, so
its gradient tells the optimiser how far a gain pushes past the limit even where the
clipped angle itself has no gradient. The integrals are right Riemann sums over the
RK4 steps. The tuned objective is J = sum over terms of weight x term
(`ControlObjective`).

**Tuned fields.** Any subset of the controller's float fields (`TUNABLE`), each on
x = ln(value) (all are positive: a gain stays positive and a step is relative). The
gradient dJ/dx comes from forward-mode AD (one tangent per field, all four q at once)
or reverse mode (one backward pass per weighted term, `jax.checkpoint` on each RK4 step;
a term of weight 0 adds nothing to dJ/dx or to its standard error, so its pass is
skipped and its row of dq/dx is 0); `mode = "auto"` takes forward mode for up to
`FORWARD_UP_TO` fields, measured the cheaper (`benchmarks/bench_tuning.py`).

**Standard errors.** J and dJ/dx are smooth functions of the sample means of q and of
its derivatives; their standard errors are the delta method's, from each realization's
linearised contribution (its influence value) over sqrt(N).

**Blocks.** The study (`ControlStudy`, on `_study.AbstractStudy`) flies each
realization once with the `ControlIntegrals` observer (`ControlFlight`); one job per
program kind (`_ValuesJob`, `_ForwardJob`, `_ReverseJob`) runs the blocks. The optimiser
and the grid scan built on `evaluate_control` are in `_tuning`.
"""

from __future__ import annotations

import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from ..core._errors import ParameterError, check_range
from ..core._penalty import AbstractPenalty
from ..ensemble._executor import AbstractExecutor
from ..ensemble._realizations import Realizations
from ..integrate._flight import fly_observed
from ..integrate._grid import TimeGrid
from ..integrate._observers import AbstractObserver
from ..model._control import GimbalControl, attitude_error, launch_direction
from ..model._dispersion import Dispersion
from ..model._dispersion import check_fields as check_dispersed
from ..model._fields import get_value
from ..model._params import RocketParams
from ..model._sideload import SideLoadSpec
from ..model._state import body_axes
from ._evaluation import TERMS, Evaluation, estimate, with_penalty
from ._study import AbstractStudy, AbstractStudyJob, per_realization, study_fields

_ALL_TERMS = tuple(range(len(TERMS)))
TUNABLE = (
    "proportional_gain",
    "derivative_gain",
    "actuator_time_constant",
    "max_angle_deg",
    "max_rate_deg_s",
    "pivot_from_apex",
)
"""The `GimbalControl` fields that can be tuned."""
DEFAULT_FIELDS = ("proportional_gain", "derivative_gain")
FORWARD_UP_TO = 6
"""`mode = "auto"` uses forward mode for up to this many tuned fields: every field of
`TUNABLE`. Measured (`benchmarks/bench_tuning.py`, N = 1000, 25 s): forward mode costs
4.8 times J alone for 2 fields and 7.6 times for 4, about 1.4 more per field; reverse
mode cost 19.4 times whatever the field count with one backward pass for each of the 4
terms, and now skips the terms of weight 0 (the default objective's two: 11.4-14.6
times at N = 200, 5 s, `docs/benchmarks.md#reverse-speed-ii`)."""
MODES = ("auto", "forward", "reverse")
_DEG = 180.0 / math.pi


class ControlObjective(eqx.Module):
    """The weights of J = sum of weight x term (module docstring).

    **Fields:** `drift` [1/m], `attitude` [1/deg], `gimbal` [1/deg], `saturation`
    [1/deg^2]; each >= 0, at least one > 0; `penalty` (optional, an `AbstractPenalty`
    such as `analysis._margins.MarginPenalty`): a deterministic term added to J and its
    gradient. The default, 1 per m of drift and 10 per
    degree of RMS gimbal angle, trades drift against gimbal use (on
    `examples/gimbal.toml` at 25 s its optimum lies near a natural frequency of
    14 rad/s, below the actuator's stability bound, `docs/control.md#tuning`).
    """

    drift: float = 1.0
    attitude: float = 0.0
    gimbal: float = 10.0
    saturation: float = 0.0
    penalty: AbstractPenalty | None = None

    def __check_init__(self):
        for name in TERMS:
            check_range(f"weight {name}", getattr(self, name), ge=0.0)
        if not any(getattr(self, name) > 0.0 for name in TERMS):
            raise ParameterError("the objective needs at least one weight > 0")

    def weights(self) -> np.ndarray:
        """The weights in the order of `TERMS`."""
        return np.array([float(getattr(self, name)) for name in TERMS])

    def describe(self) -> str:
        """J as a formula, e.g. "1 drift [m] + 1 gimbal [deg]"."""
        units = {"drift": "m", "attitude": "deg", "gimbal": "deg", "saturation": "deg^2"}
        parts = [
            f"{getattr(self, name):g} {name} [{units[name]}]"
            for name in TERMS
            if getattr(self, name) > 0.0
        ]
        if self.penalty is not None:
            parts.append(self.penalty.describe())
        return " + ".join(parts)


class ControlStudy(AbstractStudy):
    """Which realizations and time grid the tuning flies.

    **Fields:** `realizations` (`Realizations`), `dt` [s], `instability_tilt` [rad] (a
    realization tilted further from the reference has diverged), static `n_steps`, and
    `dispersion` (a `Dispersion` whose draws each realization flies, from the
    realizations' root key: the vehicle the gains are tuned over; `None`, the default,
    the nominal vehicle). Build it with `make_control_study`.
    """

    realizations: Realizations
    dt: Array
    instability_tilt: Array
    n_steps: int = eqx.field(static=True)
    dispersion: Dispersion | None = None

    def outcome(self, params: RocketParams, index) -> ControlFlight:
        """The `ControlFlight` of realization `index` (with its dispersed values)."""
        if self.dispersion is not None:
            params = self.dispersion.realization(params, self.realizations.root_key, index)
        control = params.control
        observer = ControlIntegrals(
            control=control,
            reference=launch_direction(params.launch),
            cos_bound=jnp.cos(self.instability_tilt),
            limit=jnp.sin(jnp.deg2rad(control.max_angle_deg)),
            dt=self.dt,
        )
        side_force = self.realizations.side_force(index)
        final, ((sums, peak, diverged),) = fly_observed(
            params, side_force, self.dt, self.n_steps, (observer,)
        )
        state = final.state
        drift = state.position[1] ** 2 + state.position[2] ** 2
        means = sums * (_DEG**2 / (self.n_steps * self.dt))
        commanded = jnp.arcsin(jnp.minimum(peak, 0.5))  # the command stops at 30 degrees
        performance = jnp.stack([state.position[0], _DEG * commanded])
        return ControlFlight(jnp.concatenate([drift[None], means]), performance, diverged)


class ControlFlight(eqx.Module):
    """What one realization of a `ControlStudy` gives.

    **Fields:** `q` (4,), the per-realization quantities in the order of `TERMS`;
    `performance` (2,): X(T) [m] and the peak commanded gimbal angle [deg]; `diverged`,
    the time [s] the realization diverged (`inf` if it did not).
    """

    q: Float[Array, "4"]
    performance: Float[Array, "2"]
    diverged: Array


class ControlIntegrals(AbstractObserver):
    """Along a flight with the control on: the integrals over the steps of e_y^2 + e_z^2,
    delta_1^2 + delta_2^2 and the squared excess of the demand over the limit [rad^2 s]
    (right Riemann sums), the largest |u| over both axes and every step (u the sines
    the PD law asks for before the position limit; with `limit_shape = "conical"` the
    length of u, which that limit bounds, and its excess), and the time [s] the body axis
    first tilted more than the bound from `reference` (`inf` if it did not; NaN states
    count as tilted).

    **Fields:** `control` (`GimbalControl`), `reference` (the launch direction), `cos_bound`
    (the cosine of the instability tilt), `limit` (sin delta_max), `dt` [s].
    """

    control: GimbalControl
    reference: Array
    cos_bound: Array
    limit: Array
    dt: Array

    def init(self, start):
        return jnp.zeros(3), 0.0, jnp.inf

    def update(self, accumulator, step, carry, force):
        sums, peak, diverged = accumulator
        control, state = self.control, carry.state
        axes = body_axes(state)
        error = attitude_error(axes, self.reference)
        demand = control.demand_in_effect(error, state.omega, state.held)
        angles = control.angles(state.gimbal, control.limited(demand))
        size = control.sizes(demand)
        excess = jnp.maximum(size - self.limit, 0.0)
        rates = jnp.stack([jnp.sum(error**2), jnp.sum(angles**2), jnp.sum(excess**2)])
        peak = jnp.maximum(peak, jnp.max(size))
        stable = jnp.dot(axes[0], self.reference) >= self.cos_bound  # False for NaN
        diverged = jnp.where(stable | jnp.isfinite(diverged), diverged, (step + 1) * self.dt)
        return sums + self.dt * rates, peak, diverged


def make_control_study(
    n: int = 200,
    seed: int = 0,
    *,
    grid: TimeGrid | None = None,
    side_load: SideLoadSpec | None = None,
    block: int | None = None,
    instability_tilt_deg: float = 30.0,
    dispersion: Dispersion | None = None,
    params: RocketParams | None = None,
) -> ControlStudy:
    """A `ControlStudy` of `n` realizations (seed `seed`) flown to T = `grid.t_final`.

    **Arguments:** `grid` (default `TimeGrid()`, T = 25 s; `save_every` unused);
    `side_load` (default per-step side loads with the smooth end of
    `DEFAULT_GATE_WIDTH`, as the other design studies); `block` (default
    min(n, 50)); `instability_tilt_deg` (default 30) [deg], 0 < it < 90;
    `dispersion` (default none): each realization flies its draws, checked against
    `params` (needed with a dispersion) before any flight.
    """
    check_range("instability_tilt_deg", instability_tilt_deg, gt=0.0, lt=90.0)
    tilt = jnp.deg2rad(jnp.asarray(instability_tilt_deg, float))
    fields = study_fields(n, seed, grid, side_load, block)
    if dispersion is not None and not dispersion.size:
        dispersion = None
    if dispersion is not None:
        if params is None:
            raise ParameterError("a dispersed control study needs the parameters to check")
        check_dispersed(dispersion, params)
        dispersion.check(params, dispersion.sample(params, seed, n))
    return ControlStudy(**fields, instability_tilt=tilt, dispersion=dispersion)


def with_log_values(params: RocketParams, fields: tuple[str, ...], x) -> RocketParams:
    """`params` with control field `fields[j]` = exp(x[j]) (traceable: no checks)."""
    for j, name in enumerate(fields):
        params = eqx.tree_at(
            lambda p, name=name: getattr(p.control, name),
            params,
            jnp.exp(x[j]),
            is_leaf=lambda v: v is None,
        )
    return params


# ------------------------------------------------------------- compiled block programs


def _q_and_divergence(flown: ControlFlight) -> tuple[Array, Array]:
    return flown.q, flown.diverged


def _block_of(study: ControlStudy, first, one):
    indices, valid = study.realizations.block_indices(first)
    return (*jax.vmap(one)(indices), valid)


@eqx.filter_jit
@eqx.debug.assert_max_traces(max_traces=None)
def _block_values(params, fields, x, study: ControlStudy, first):
    """(q (b, 4), divergence times (b,), valid (b,)) of one block."""
    tuned = with_log_values(params, fields, x)
    return _block_of(study, first, lambda i: _q_and_divergence(study.outcome(tuned, i)))


@eqx.filter_jit
@eqx.debug.assert_max_traces(max_traces=None)
def _block_forward(params, fields, x, study: ControlStudy, first):
    """(q, dq/dx (b, 4, P), divergence times, valid): one tangent per tuned field."""

    def one(index):
        def q(x):
            return _q_and_divergence(study.outcome(with_log_values(params, fields, x), index))

        tangents = jnp.eye(x.size, dtype=x.dtype)
        (value, diverged), (dq, _) = jax.vmap(lambda t: jax.jvp(q, (x,), (t,)), out_axes=(None, 0))(
            tangents
        )
        return value, dq.T, diverged

    return _block_of(study, first, one)


@eqx.filter_jit
@eqx.debug.assert_max_traces(max_traces=None)
def _block_reverse(params, fields, x, study: ControlStudy, first, terms):
    """(q, dq/dx (b, 4, P), divergence times, valid): one backward pass per term in
    `terms` (indices into `TERMS`); the rows of the other terms are 0."""

    def one(index):
        def q(x):
            return _q_and_divergence(study.outcome(with_log_values(params, fields, x), index))

        (value, diverged), pullback = jax.vjp(q, x)
        cotangents = jnp.eye(value.size, dtype=value.dtype)[np.asarray(terms)]
        (dq,) = jax.vmap(lambda c: pullback((c, jnp.zeros_like(diverged))))(cotangents)
        return (
            value,
            jnp.zeros((value.size, x.size), dq.dtype).at[np.asarray(terms)].set(dq),
            diverged,
        )

    return _block_of(study, first, one)


def trace_counts() -> dict[str, int]:
    """How often each block program has been traced in this process."""
    return {
        name: eqx.debug.get_num_traces(fn)
        for name, fn in (
            ("values", _block_values),
            ("forward", _block_forward),
            ("reverse", _block_reverse),
        )
    }


class _AbstractTuningJob(AbstractStudyJob):
    """The blocks of one evaluation of J at x = ln(values) of `fields`; a subclass per
    program kind. A block's outputs are per-realization arrays, the validity mask last
    (`per_realization`)."""

    params: eqx.AbstractVar[RocketParams]
    fields: eqx.AbstractVar[tuple[str, ...]]
    x: eqx.AbstractVar[Array]
    study: eqx.AbstractVar[ControlStudy]


class _ValuesJob(_AbstractTuningJob):
    """q and the divergence times."""

    params: RocketParams
    fields: tuple[str, ...] = eqx.field(static=True)
    x: Array
    study: ControlStudy

    def block(self, first):
        return _block_values(self.params, self.fields, self.x, self.study, first)


class _ForwardJob(_AbstractTuningJob):
    """q, dq/dx by forward mode (one tangent per field) and the divergence times."""

    params: RocketParams
    fields: tuple[str, ...] = eqx.field(static=True)
    x: Array
    study: ControlStudy

    def block(self, first):
        return _block_forward(self.params, self.fields, self.x, self.study, first)


class _ReverseJob(_AbstractTuningJob):
    """q, dq/dx by reverse mode (one backward pass per index in `terms`, the weighted
    terms) and the divergence times."""

    params: RocketParams
    fields: tuple[str, ...] = eqx.field(static=True)
    x: Array
    study: ControlStudy
    terms: tuple[int, ...] = eqx.field(static=True, default=_ALL_TERMS)

    def block(self, first):
        return _block_reverse(self.params, self.fields, self.x, self.study, first, self.terms)


def check_fields(params: RocketParams, fields) -> tuple[str, ...]:
    """`fields` as a tuple, each a set, positive `TUNABLE` field of `params.control`."""
    if params.control is None:
        raise ParameterError(
            "tuning needs a controller: add a [control] table (e.g. examples/gimbal.toml)",
            field="control",
        )
    fields = tuple(fields)
    if not fields:
        raise ParameterError("name at least one field to tune", field="fields")
    for name in fields:
        if name not in TUNABLE:
            raise ParameterError(
                f"control.{name} cannot be tuned; choose from {', '.join(TUNABLE)}",
                field="fields",
            )
        value = get_value(params, f"control.{name}")
        if value is None or not float(value) > 0.0:
            raise ParameterError(
                f"control.{name} = {value} cannot be tuned in log space: it must be set and > 0",
                field="fields",
            )
    if len(set(fields)) != len(fields):
        raise ParameterError(f"fields {fields} name one twice", field="fields")
    return fields


def log_values(params: RocketParams, fields) -> np.ndarray:
    """x = ln(value) of each tuned field."""
    return np.log([float(get_value(params, f"control.{name}")) for name in fields])


def evaluate_control(
    params: RocketParams,
    study: ControlStudy,
    objective: ControlObjective,
    fields=DEFAULT_FIELDS,
    x=None,
    *,
    gradient: str | None = "auto",
    executor: AbstractExecutor | None = None,
) -> Evaluation:
    """J (and dJ/dx unless `gradient` is `None`; else "auto", "forward" or "reverse") at
    x = ln(values) of `fields` (default: the values in `params`)."""
    fields = check_fields(params, fields)
    dispersed = () if study.dispersion is None else study.dispersion.fields
    tuned_and_dispersed = [name for name in fields if f"control.{name}" in dispersed]
    if tuned_and_dispersed:
        raise ParameterError(
            f"control.{tuned_and_dispersed[0]} is both tuned and dispersed: tune it or disperse it",
            field="fields",
        )
    x = log_values(params, fields) if x is None else np.asarray(x, dtype=float)
    weights = objective.weights()
    terms = tuple(int(k) for k in np.flatnonzero(weights > 0.0))
    job = _tuning_job(gradient, params, fields, jnp.asarray(x), study, terms)
    outputs = per_realization(job, executor)
    q, diverged = outputs[0], outputs[-1]
    dq = None if isinstance(job, _ValuesJob) else outputs[1]
    unstable = [(int(i), float(diverged[i])) for i in np.flatnonzero(np.isfinite(diverged))]
    evaluation = estimate(q, dq, weights, np.exp(x), unstable)
    if objective.penalty is None:
        return evaluation
    value, gradient = objective.penalty.value_and_gradient(
        lambda at: with_log_values(params, fields, at), x
    )
    return with_penalty(evaluation, value, gradient)


def _tuning_job(gradient, params, fields, x, study, terms) -> _AbstractTuningJob:
    """The job of `evaluate_control`'s `gradient` option."""
    point = dict(params=params, fields=fields, x=x, study=study)
    if gradient is None:
        return _ValuesJob(**point)
    if resolve_mode(gradient, len(fields)) == "forward":
        return _ForwardJob(**point)
    return _ReverseJob(**point, terms=terms)


def resolve_mode(mode: str, n_fields: int) -> str:
    if mode not in MODES:
        raise ParameterError(f"mode {mode!r} is not allowed: choose one of {', '.join(MODES)}")
    if mode == "auto":
        return "forward" if n_fields <= FORWARD_UP_TO else "reverse"
    return mode
