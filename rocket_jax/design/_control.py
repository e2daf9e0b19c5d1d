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

**Keys.** Common random numbers (default): every iteration flies the same realizations,
so J is a deterministic function of the gains, its iterates can be compared and a grid
scan on the same keys checks the optimiser (`control_grid_scan`). Fresh keys: iteration k flies
realizations drawn from `fold_in(PRNGKey(seed), FRESH_OFFSET + k)`, unbiased stochastic
gradients.

**Unstable realizations.** A realization whose body axis tilts more than
`instability_tilt_deg` from the reference (or whose state stops being finite) has
diverged; the iteration reports which ones and when, and the tuning stops there with
the last stable iterate (`Tuning.stop_reason`) instead of stepping on a NaN gradient.
"""

from __future__ import annotations

import abc
import dataclasses
import itertools
import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optax
from jaxtyping import Array, Float

from ..core._errors import ParameterError, check_range
from ..core._progress import AbstractProgressMeter, NoProgressMeter
from ..ensemble._executor import AbstractExecutor, AbstractReplicatedJob, LocalDevices
from ..ensemble._realizations import Realizations
from ..integrate._flight import fly_observed
from ..integrate._grid import TimeGrid, step_count
from ..integrate._observers import AbstractObserver
from ..model._control import GimbalControl, attitude_error, launch_direction
from ..model._dynamics import body_axes
from ..model._params import RocketParams, get_value
from ..model._sideload import SideLoadSpec
from ._objectives import DEFAULT_BLOCK, DEFAULT_GATE_WIDTH

TERMS = {
    "drift": "RMS lateral drift sqrt(<Y^2 + Z^2>) at T [m]",
    "attitude": "RMS attitude error over [0, T] [deg]",
    "gimbal": "RMS gimbal angle over [0, T] [deg]",
    "saturation": "mean squared excess of the commanded gimbal over its limit [deg^2]",
}
"""The objective's terms, in the order of the per-realization quantities q."""
_ROOT_OF_MEAN = np.array([True, True, True, False])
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
UPPER_BOUNDS = {"max_angle_deg": 30.0}
"""Largest values a tuned field may take (the controller's own limits)."""
DEFAULT_FIELDS = ("proportional_gain", "derivative_gain")
FORWARD_UP_TO = 6
"""`mode = "auto"` uses forward mode for up to this many tuned fields: every field of
`TUNABLE`. Measured (`benchmarks/bench_tuning.py`, N = 1000, 25 s): forward mode costs
4.8 times J alone for 2 fields and 7.6 times for 4, about 1.4 more per field; reverse
mode cost 19.4 times whatever the field count with one backward pass for each of the 4
terms, and now skips the terms of weight 0 (the default objective's two: 11.4-14.6
times at N = 200, 5 s, `docs/benchmarks.md#reverse-speed-ii`)."""
MODES = ("auto", "forward", "reverse")
KEYS = ("common", "fresh")
FRESH_OFFSET = 1_000_003
"""Fresh keys of iteration k fold `FRESH_OFFSET + k` into the seed's key."""
MAX_GRID_POINTS = 1000
"""The most points a grid scan may have."""
_DEG = 180.0 / math.pi


class ControlObjective(eqx.Module):
    """The weights of J = sum of weight x term (module docstring).

    **Fields:** `drift` [1/m], `attitude` [1/deg], `gimbal` [1/deg], `saturation`
    [1/deg^2]; each >= 0, at least one > 0. The default, 1 per m of drift and 10 per
    degree of RMS gimbal angle, trades drift against gimbal use (on
    `examples/gimbal.toml` at 25 s its optimum lies near a natural frequency of
    14 rad/s, below the actuator's stability bound, `docs/control.md#tuning`).
    """

    drift: float = 1.0
    attitude: float = 0.0
    gimbal: float = 10.0
    saturation: float = 0.0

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
        return " + ".join(parts)


class ControlStudy(eqx.Module):
    """Which realizations and time grid the tuning flies.

    **Fields:** `realizations` (`Realizations`), `dt` [s], `instability_tilt` [rad] (a
    realization tilted further from the reference has diverged) and, static, `n_steps`.
    Build it with `make_control_study`.
    """

    realizations: Realizations
    dt: Array
    instability_tilt: Array
    n_steps: int = eqx.field(static=True)

    @property
    def n(self) -> int:
        return self.realizations.n

    @property
    def block(self) -> int:
        return self.realizations.block

    @property
    def t_final(self) -> float:
        return float(self.dt) * self.n_steps

    def with_keys(self, root_key) -> ControlStudy:
        """The same study flying the realizations of `root_key`."""
        return eqx.tree_at(lambda s: s.realizations.root_key, self, root_key)

    def outcome(self, params: RocketParams, index) -> tuple[Float[Array, "4"], Array]:
        """(q_i (4,) in the order of `TERMS`, the time [s] realization `index` diverged,
        `inf` if it did not)."""
        flown = self.flight_summary(params, index)
        return flown.q, flown.diverged

    def authority_outcome(self, params: RocketParams, index) -> tuple[Float[Array, "2"], Array]:
        """((X(T) [m], the peak commanded gimbal angle [deg]), the time [s] realization
        `index` diverged, `inf` if it did not). The peak is arcsin of the largest |u|
        over both axes and every step, u the sines the PD law asks for before the
        position limit (at most 30 degrees, where the command stops)."""
        flown = self.flight_summary(params, index)
        return flown.performance, flown.diverged

    def flight_summary(self, params: RocketParams, index) -> ControlFlight:
        """The `ControlFlight` of realization `index`."""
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
    the PD law asks for before the position limit), and the time [s] the body axis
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
        demand = control.demand(error, state.omega)
        angles = control.angles(state.gimbal, control.command(error, state.omega))
        excess = jnp.maximum(jnp.abs(demand) - self.limit, 0.0)
        rates = jnp.stack([jnp.sum(error**2), jnp.sum(angles**2), jnp.sum(excess**2)])
        peak = jnp.maximum(peak, jnp.max(jnp.abs(demand)))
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
) -> ControlStudy:
    """A `ControlStudy` of `n` realizations (seed `seed`) flown to T = `grid.t_final`.

    **Arguments:** `grid` (default `TimeGrid()`, T = 25 s; `save_every` unused);
    `side_load` (default per-step side loads with the smooth end of
    `design.DEFAULT_GATE_WIDTH`, as the other design studies); `block` (default
    min(n, 50)); `instability_tilt_deg` (default 30) [deg], 0 < it < 90.
    """
    grid = TimeGrid() if grid is None else grid
    side_load = SideLoadSpec(gate_width=DEFAULT_GATE_WIDTH) if side_load is None else side_load
    check_range("instability_tilt_deg", instability_tilt_deg, gt=0.0, lt=90.0)
    if block is None and isinstance(n, int):
        block = min(n, DEFAULT_BLOCK)
    return ControlStudy(
        realizations=Realizations.of_seed(side_load, n, seed, block),
        dt=jnp.asarray(grid.dt, float),
        instability_tilt=jnp.deg2rad(jnp.asarray(instability_tilt_deg, float)),
        n_steps=step_count(grid.dt, grid.t_final, 1),
    )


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


def _block_of(study: ControlStudy, first, one):
    indices, valid = study.realizations.block_indices(first)
    return (*jax.vmap(one)(indices), valid)


@eqx.filter_jit
@eqx.debug.assert_max_traces(max_traces=None)
def _block_values(params, fields, x, study: ControlStudy, first):
    """(q (b, 4), divergence times (b,), valid (b,)) of one block."""
    tuned = with_log_values(params, fields, x)
    return _block_of(study, first, lambda i: study.outcome(tuned, i))


@eqx.filter_jit
@eqx.debug.assert_max_traces(max_traces=None)
def _block_forward(params, fields, x, study: ControlStudy, first):
    """(q, dq/dx (b, 4, P), divergence times, valid): one tangent per tuned field."""

    def one(index):
        def q(x):
            return study.outcome(with_log_values(params, fields, x), index)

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
            return study.outcome(with_log_values(params, fields, x), index)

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


_PROGRAMS = {"values": _block_values, "forward": _block_forward, "reverse": _block_reverse}


class AbstractStudyJob(AbstractReplicatedJob):
    """The blocks of one evaluation of a `ControlStudy`, for an executor: a subclass
    says which block program runs (`block`)."""

    study: eqx.AbstractVar[ControlStudy]

    @abc.abstractmethod
    def block(self, first):
        """The block program's outputs for the block starting at realization `first`,
        the last of them the validity mask."""

    def realization_steps_per_block(self) -> int:
        return self.study.block * self.study.n_steps

    def block_outputs(self, block_id: int):
        return self.block(jnp.asarray(block_id * self.study.block))


class _TuningJob(AbstractStudyJob):
    """The blocks of one evaluation of J (and its gradient); `terms`, the indices of the
    weighted terms, picks reverse mode's backward passes."""

    params: RocketParams
    fields: tuple[str, ...] = eqx.field(static=True)
    x: Array
    study: ControlStudy
    program: str = eqx.field(static=True)
    terms: tuple[int, ...] = eqx.field(static=True, default=_ALL_TERMS)

    def block(self, first):
        program, args = _PROGRAMS[self.program], (self.params, self.fields, self.x, self.study)
        if self.program == "reverse":
            return program(*args, first, self.terms)
        return program(*args, first)


def per_realization(job: AbstractStudyJob, executor: AbstractExecutor | None):
    """Each output of the job's block program for realizations 0, ..., n - 1, the blocks
    run on `executor` (default `LocalDevices()`: every local device, one block per CPU
    core after `use_all_cores`). A realization's numbers do not depend on where its
    block ran."""
    blocks = range(-(-job.study.n // job.study.block))
    executor = LocalDevices() if executor is None else executor
    results = list(executor.results(job, blocks))
    *outputs, valid = (np.concatenate(parts) for parts in zip(*results, strict=True))
    return [np.asarray(out)[valid] for out in outputs]


# ------------------------------------------------------------- estimates on the host


@dataclasses.dataclass(frozen=True)
class Evaluation:
    """J and its terms at one iterate, with standard errors.

    **Fields:** `values` (P,) of the tuned fields; `objective` J and `objective_stderr`;
    `terms` and `terms_stderr` (4,) in the order of `TERMS`; `gradient` and
    `gradient_stderr` (P,) of dJ/d ln(value) (`None` for values only); `unstable`, a
    list of (realization, time [s]) that diverged; `n`.
    """

    values: np.ndarray
    objective: float
    objective_stderr: float
    terms: np.ndarray
    terms_stderr: np.ndarray
    gradient: np.ndarray | None
    gradient_stderr: np.ndarray | None
    unstable: list
    n: int


def _link(means: np.ndarray):
    """g(m) of each term (the root for RMS terms), g' and g''."""
    safe = np.where(means > 0.0, means, 1.0)
    root = np.sqrt(safe)
    g = np.where(_ROOT_OF_MEAN, np.sqrt(np.maximum(means, 0.0)), means)
    g1 = np.where(_ROOT_OF_MEAN, np.where(means > 0.0, 0.5 / root, 0.0), 1.0)
    g2 = np.where(_ROOT_OF_MEAN, np.where(means > 0.0, -0.25 / (safe * root), 0.0), 0.0)
    return g, g1, g2


def _stderr(influence: np.ndarray) -> np.ndarray:
    """sd / sqrt(n) of each column of the influence values (NaN for n < 2)."""
    n = influence.shape[0]
    if n < 2:
        return np.full(influence.shape[1:], np.nan)
    return np.std(influence, axis=0, ddof=1) / math.sqrt(n)


def estimate(q, dq, weights, values, unstable) -> Evaluation:
    """The `Evaluation` of J = sum_k w_k g_k(mean q_k) from the per-realization q (n, 4)
    and, unless `None`, dq/dx (n, 4, P).

    Delta method: J's influence value is sum_k w_k g'_k (q_ik - m_k); the gradient's,
    sum_k w_k [g''_k dm_k (q_ik - m_k) + g'_k (dq_ik - dm_k)], with m and dm the means.
    """
    means = q.mean(axis=0)
    g, g1, g2 = _link(means)
    centred = q - means
    terms_se = _stderr(centred * g1)
    objective = float(weights @ g)
    objective_se = float(_stderr((centred * g1) @ weights[:, None])[0])
    gradient = gradient_se = None
    if dq is not None:
        dmean = dq.mean(axis=0)  # (4, P)
        gradient = np.einsum("k,kp->p", weights * g1, dmean)
        influence = np.einsum("k,ik,kp->ip", weights * g2, centred, dmean) + np.einsum(
            "k,ikp->ip", weights * g1, dq - dmean
        )
        gradient_se = _stderr(influence)
    return Evaluation(
        values=np.asarray(values, dtype=float),
        objective=objective,
        objective_stderr=objective_se,
        terms=g,
        terms_stderr=terms_se,
        gradient=gradient,
        gradient_stderr=gradient_se,
        unstable=unstable,
        n=q.shape[0],
    )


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
    x = log_values(params, fields) if x is None else np.asarray(x, dtype=float)
    program = "values" if gradient is None else _mode(gradient, len(fields))
    weights = objective.weights()
    terms = tuple(int(k) for k in np.flatnonzero(weights > 0.0))
    job = _TuningJob(
        params=params, fields=fields, x=jnp.asarray(x), study=study, program=program, terms=terms
    )
    outputs = per_realization(job, executor)
    q, diverged = outputs[0], outputs[-1]
    dq = outputs[1] if program != "values" else None
    unstable = [(int(i), float(diverged[i])) for i in np.flatnonzero(np.isfinite(diverged))]
    return estimate(q, dq, weights, np.exp(x), unstable)


def _mode(mode: str, n_fields: int) -> str:
    if mode not in MODES:
        raise ParameterError(f"mode {mode!r} is not allowed: choose one of {', '.join(MODES)}")
    if mode == "auto":
        return "forward" if n_fields <= FORWARD_UP_TO else "reverse"
    return mode


# ------------------------------------------------------------------- the optimiser


class TuningOptions(eqx.Module):
    """How `tune_control` steps. **Fields:** `steps` (Adam steps, default 30), `learning_rate`
    (on x = ln value, default 0.2: about 20 % per step at first), `decay` (the learning rate falls
    exponentially to this fraction of itself over `steps`, default 0.1), `clip` (the
    largest global norm of dJ/dx, relative to |J| at the start, default 10),
    `keys` (`"common"` or `"fresh"`), `mode` (`MODES`), `patience` (stop after this many
    successive iterates whose every gradient component lies within 2 standard errors of
    0, default 2; 0: never)."""

    steps: int = 30
    learning_rate: float = 0.2
    decay: float = 0.1
    clip: float = 10.0
    keys: str = "common"
    mode: str = "auto"
    patience: int = 2

    def __check_init__(self):
        if not (isinstance(self.steps, int) and self.steps >= 0):
            raise ParameterError(f"steps = {self.steps!r}: it must be an integer >= 0")
        check_range("learning_rate", self.learning_rate, gt=0.0)
        check_range("decay", self.decay, gt=0.0, le=1.0)
        check_range("clip", self.clip, gt=0.0)
        if self.keys not in KEYS:
            raise ParameterError(f"keys {self.keys!r}: choose one of {', '.join(KEYS)}")
        _mode(self.mode, 1)
        if not (isinstance(self.patience, int) and self.patience >= 0):
            raise ParameterError(f"patience = {self.patience!r}: it must be an integer >= 0")


@dataclasses.dataclass(frozen=True)
class Tuning:
    """The tuning's iterates and result.

    **Fields:** `fields`; `iterates`, one `Evaluation` per iterate (the first at the
    start); `result`, the index of the chosen iterate (common keys: the lowest J among
    the stable iterates; fresh keys: the last stable one); `stop_reason`; `mode` (the
    AD mode used); `objective` (the weights).
    """

    fields: tuple[str, ...]
    iterates: tuple[Evaluation, ...]
    result: int
    stop_reason: str
    mode: str
    objective: ControlObjective
    keys: str

    @property
    def best(self) -> Evaluation:
        return self.iterates[self.result]

    def params(self, params: RocketParams) -> RocketParams:
        """`params` with the tuned values of the result (checked)."""
        control = params.control
        for name, value in zip(self.fields, self.best.values, strict=True):
            control = dataclasses.replace(control, **{name: float(value)})
        return dataclasses.replace(params, control=control)


def _bounds(fields) -> tuple[np.ndarray, np.ndarray]:
    high = np.array([math.log(UPPER_BOUNDS.get(name, math.inf)) for name in fields])
    return np.full(len(fields), -np.inf), high


def _within_noise(evaluation: Evaluation) -> bool:
    g, se = evaluation.gradient, evaluation.gradient_stderr
    return bool(np.all(np.abs(g) <= 2.0 * se))


def tune_control(
    params: RocketParams,
    study: ControlStudy,
    objective: ControlObjective | None = None,
    fields=DEFAULT_FIELDS,
    options: TuningOptions | None = None,
    *,
    progress: AbstractProgressMeter | None = None,
    executor: AbstractExecutor | None = None,
) -> Tuning:
    """Minimise J over ln(value) of `fields` with Adam (`optax.adam` after
    `optax.clip_by_global_norm`), from the values in `params` (e.g. the analytic design
    of `[control]`'s natural frequency and damping ratio).

    **Arguments:** `study` (`make_control_study`; its seed gives the common keys);
    `objective` (default `ControlObjective()`); `options` (`TuningOptions`);
    `progress`, `executor` as for the ensembles.

    **Returns:** a `Tuning`.
    """
    objective = ControlObjective() if objective is None else objective
    options = TuningOptions() if options is None else options
    fields = check_fields(params, fields)
    mode = _mode(options.mode, len(fields))
    progress = NoProgressMeter() if progress is None else progress
    low, high = _bounds(fields)
    x = np.clip(log_values(params, fields), low, high)
    schedule = optax.exponential_decay(
        options.learning_rate, transition_steps=max(options.steps, 1), decay_rate=options.decay
    )
    iterates, quiet, stop_reason = [], 0, f"{options.steps} steps done"
    optimiser = state = None
    root = study.realizations.root_key
    for k in progress.open(range(options.steps + 1), label="tune control"):
        keyed = study
        if options.keys == "fresh":
            keyed = study.with_keys(jax.random.fold_in(root, FRESH_OFFSET + k))
        evaluation = evaluate_control(
            params, keyed, objective, fields, x, gradient=mode, executor=executor
        )
        if evaluation.unstable:
            stop_reason = (
                f"iterate {k}: {len(evaluation.unstable)} realization(s) diverged "
                f"(first: realization {evaluation.unstable[0][0]} at "
                f"{evaluation.unstable[0][1]:.3f} s); stopped at the last stable iterate"
            )
            iterates.append(evaluation)
            break
        iterates.append(evaluation)
        quiet = quiet + 1 if _within_noise(evaluation) else 0
        if options.patience and quiet >= options.patience:
            stop_reason = (
                f"iterate {k}: the gradient was within 2 standard errors of 0 for "
                f"{options.patience} successive iterates"
            )
            break
        if k == options.steps:
            break
        if optimiser is None:
            clip = options.clip * max(abs(evaluation.objective), 1e-300)
            optimiser = optax.chain(optax.clip_by_global_norm(clip), optax.adam(schedule))
            state = optimiser.init(jnp.asarray(x))
        updates, state = optimiser.update(jnp.asarray(evaluation.gradient), state)
        x = np.clip(np.asarray(optax.apply_updates(jnp.asarray(x), updates)), low, high)
    stable = [k for k, e in enumerate(iterates) if not e.unstable]
    if not stable:
        raise ParameterError(
            f"the starting gains are unstable: {len(iterates[0].unstable)} realization(s) "
            f"diverged (first: realization {iterates[0].unstable[0][0]} at "
            f"{iterates[0].unstable[0][1]:.3f} s); start from stabilising gains",
            field="control",
        )
    if options.keys == "common":
        result = min(stable, key=lambda k: iterates[k].objective)
    else:
        result = stable[-1]
    return Tuning(fields, tuple(iterates), result, stop_reason, mode, objective, options.keys)


# ------------------------------------------------------------------- the grid check


@dataclasses.dataclass(frozen=True)
class GridScan:
    """J on the Cartesian grid of `axes` (one array of values per tuned field).

    **Fields:** `fields`, `axes`, `objective` and `objective_stderr` (shape of the grid),
    `unstable` (the number of diverged realizations at each point).
    """

    fields: tuple[str, ...]
    axes: tuple[np.ndarray, ...]
    objective: np.ndarray
    objective_stderr: np.ndarray
    unstable: np.ndarray

    def best(self) -> tuple[tuple[float, ...], float]:
        """(values, J) of the stable grid point of lowest J."""
        masked = np.where(self.unstable == 0, self.objective, np.inf)
        index = np.unravel_index(np.argmin(masked), masked.shape)
        return tuple(float(a[i]) for a, i in zip(self.axes, index, strict=True)), float(
            masked[index]
        )


def grid_axes(params: RocketParams, fields, points: int, span: float) -> tuple[np.ndarray, ...]:
    """`points` values per field, log-spaced from value / `span` to value x `span`
    around the values in `params` (within `UPPER_BOUNDS`)."""
    if not (isinstance(points, int) and points >= 2):
        raise ParameterError(f"grid points = {points!r}: it must be an integer >= 2")
    check_range("grid span", span, gt=1.0)
    if points ** len(fields) > MAX_GRID_POINTS:
        raise ParameterError(
            f"grid points = {points} for {len(fields)} fields is {points ** len(fields)} "
            f"evaluations; at most {MAX_GRID_POINTS}"
        )
    x0 = log_values(params, fields)
    _, high = _bounds(fields)
    offsets = np.linspace(-math.log(span), math.log(span), points)
    return tuple(np.exp(np.minimum(x + offsets, h)) for x, h in zip(x0, high, strict=True))


def control_grid_scan(
    params: RocketParams,
    study: ControlStudy,
    objective: ControlObjective,
    fields,
    axes,
    *,
    progress: AbstractProgressMeter | None = None,
    executor: AbstractExecutor | None = None,
) -> GridScan:
    """J at every point of the grid `axes` on the study's (common) keys."""
    fields = check_fields(params, fields)
    axes = tuple(np.asarray(a, dtype=float) for a in axes)
    shape = tuple(a.size for a in axes)
    values, errors, unstable = np.empty(shape), np.empty(shape), np.zeros(shape, dtype=int)
    progress = NoProgressMeter() if progress is None else progress
    points = list(itertools.product(*(range(s) for s in shape)))
    for index in progress.open(points, label="grid scan"):
        x = np.log([a[i] for a, i in zip(axes, index, strict=True)])
        e = evaluate_control(params, study, objective, fields, x, gradient=None, executor=executor)
        values[index], errors[index], unstable[index] = (
            e.objective,
            e.objective_stderr,
            len(e.unstable),
        )
    return GridScan(fields, axes, values, errors, unstable)
