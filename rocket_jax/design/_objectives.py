"""Design sensitivities: differentiable ensemble objectives with common random numbers.

An objective is a statistic of an ensemble of N realizations at time T (= `time`):

| name | definition | unit |
| --- | --- | --- |
| `mean_altitude` | mean of X(T) | m |
| `mean_speed` | mean of abs(v(T)) | m/s |
| `rms_lateral` | sqrt(mean(Y(T)^2 + Z(T)^2)) | m |
| `rms_rate` | sqrt(mean(w_y(T)^2 + w_z(T)^2)), pitch and yaw rate | rad/s |
| `side_load_impulse` | mean of the integral over [0, T] of abs(F_s) dt | N s |

**Common random numbers.** Realization i always draws its side loads from
`fold_in(PRNGKey(seed), i)` (`sideload`), whatever the parameter values: the objective is
then a smooth function of the parameters for fixed keys (once the side-load end is
smoothed, below), its AD gradient is the pathwise derivative, and finite differences of
`value` with the same seed check it.

**Side-load end.** The paper's hard switch when the shock leaves the nozzle loses the
derivative of the end time (see `sideload`). Studies here use the smooth gate by
default, `gate_width` = `DEFAULT_GATE_WIDTH` = 0.02; `gate_width=0` restores the
paper's switch, whose AD gradient then misses the end-time term.

**Evaluation.** Every objective is g(mean over realizations of a per-realization
quantity q_i), with g the identity or the square root. The means are sums over fixed
blocks of realizations, merged in block order on the host, so memory does not grow with
N. Reverse mode (`value_and_grad`, all parameters at once) keeps one RK4-step carry per
step on its tape (`jax.checkpoint` on each step); forward mode (`value_and_derivative`,
one direction, all five objectives at once) keeps no tape and serves scalar studies such
as the area ratio (`area_ratio`). Each block program is compiled once per study
configuration (`eqx.debug.get_num_traces` counts it) and reused for every parameter
value, objective and block.
"""

from __future__ import annotations

import dataclasses

import equinox as eqx
import jax
import jax.numpy as jnp
import jax.tree_util as jtu
import numpy as np
from jaxtyping import Array, Float

from ..core._progress import AbstractProgressMeter, NoProgressMeter
from ..ensemble._executor import AbstractBlockJob, AbstractExecutor
from ..ensemble._realizations import Realizations
from ..integrate._flight import initial_carry, step_function
from ..integrate._grid import TimeGrid, step_count
from ..model._dynamics import launch_state
from ..model._params import ParameterError, RocketParams, field_names, get_value
from ..model._separation import engine_state
from ..model._sideload import SideLoadSpec

OBJECTIVES = {
    "mean_altitude": "mean altitude X(T) [m]",
    "mean_speed": "mean speed |v(T)| [m/s]",
    "rms_lateral": "RMS lateral displacement sqrt(<Y^2 + Z^2>) at T [m]",
    "rms_rate": "RMS pitch/yaw rate sqrt(<w_y^2 + w_z^2>) at T [rad/s]",
    "side_load_impulse": "mean side-load impulse <integral |F_s| dt> over [0, T] [N s]",
}
"""Objective names and what they measure."""

_ROOT_OF_MEAN = {"rms_lateral", "rms_rate"}
DEFAULT_GATE_WIDTH = 0.02
"""Default relative width of the smooth side-load end in design studies (`sideload`)."""
DEFAULT_BLOCK = 50


def _safe_norm(vector: Float[Array, " k"]) -> Float[Array, ""]:
    """Euclidean norm with a zero (not NaN) gradient at the zero vector (double where)."""
    square = jnp.sum(vector**2)
    positive = square > 0.0
    return jnp.where(positive, jnp.sqrt(jnp.where(positive, square, 1.0)), 0.0)


class Study(eqx.Module):
    """One ensemble-objective configuration: which realizations and time grid.

    **Fields:** `realizations` (`Realizations`: side load, seed, n, block), `dt` [s], and,
    static, `n_steps` (RK4 steps to T). Build it with `make_study`.
    """

    realizations: Realizations
    dt: Array
    n_steps: int = eqx.field(static=True)

    @property
    def n(self) -> int:
        """Number of realizations."""
        return self.realizations.n

    @property
    def block(self) -> int:
        """Realizations per compiled block."""
        return self.realizations.block

    def outcome(self, params: RocketParams, index) -> Float[Array, "5"]:
        """Per-realization quantities q_i = (X, |v|, Y^2 + Z^2, w_y^2 + w_z^2, impulse) at T."""
        prepared = self.realizations.side_force(index).prepare(params, self.dt)
        one_step = step_function(params, prepared, engine_state(params), self.dt)

        @jax.checkpoint
        def body(carry, step):
            flight, impulse = carry
            flight, force = one_step(flight, step)
            return (flight, impulse + self.dt * _safe_norm(force)), None

        start = (initial_carry(prepared, launch_state(params)), jnp.zeros(()))
        ((state, *_), impulse), _ = jax.lax.scan(body, start, jnp.arange(self.n_steps))
        return jnp.stack(
            [
                state.position[0],
                _safe_norm(state.velocity),
                state.position[1] ** 2 + state.position[2] ** 2,
                state.omega[1] ** 2 + state.omega[2] ** 2,
                impulse,
            ]
        )

    def block_sum(self, params: RocketParams, first) -> Float[Array, "5"]:
        """Sum of q_i over realizations first, ..., first + block - 1 (those < n)."""
        indices, valid = self.realizations.block_indices(first)
        q = jax.vmap(lambda i: self.outcome(params, i))(indices)
        return jnp.sum(jnp.where(valid[:, None], q, 0.0), axis=0)


def make_study(
    n: int = 100,
    seed: int = 0,
    *,
    grid: TimeGrid | None = None,
    side_load: SideLoadSpec | None = None,
    block: int | None = None,
) -> Study:
    """A `Study` of `n` realizations (seed `seed`) evaluated at T = `grid.t_final`.

    **Arguments:**

    - `grid`: the `TimeGrid` (default `TimeGrid()`, T = 25 s); its `save_every` is not
      used (objectives are read at T).
    - `side_load`: the `SideLoadSpec` (default `Direct()` x `PerStep()` with the smooth
      end `gate_width = DEFAULT_GATE_WIDTH` = 0.02; `gate_width = 0` is the paper's hard
      switch, whose AD gradient misses the end-time term).
    - `block`: realizations per compiled block (default min(n, 50)).
    """
    grid = TimeGrid() if grid is None else grid
    if side_load is None:
        side_load = SideLoadSpec(gate_width=DEFAULT_GATE_WIDTH)
    if isinstance(n, int) and not isinstance(n, bool) and block is None:
        block = min(n, DEFAULT_BLOCK)
    return Study(
        realizations=Realizations.of_seed(side_load, n, seed, block),
        dt=jnp.asarray(grid.dt, float),
        n_steps=step_count(grid.dt, grid.t_final, 1),
    )


# ------------------------------------------------------------- compiled block programs


@eqx.filter_jit
@eqx.debug.assert_max_traces(max_traces=None)
def _block_values(params, study: Study, first):
    return study.block_sum(params, first)


@eqx.filter_jit
@eqx.debug.assert_max_traces(max_traces=None)
def _block_value_and_grad(params, study: Study, first, column):
    """The block's `_Moments` of q and of the gradient of q[column], from each
    realization's own reverse-mode gradient (the same tape as the gradient of the sum)."""
    indices, valid = study.realizations.block_indices(first)

    def one(index):
        def loss(p):
            q = study.outcome(p, index)
            return q[column], q

        (_, q), grads = eqx.filter_value_and_grad(loss, has_aux=True)(params)
        return q, grads

    q, grads = jax.vmap(one)(indices)
    return _Moments.of_block(q, q[:, column], grads, valid)


@eqx.filter_jit
@eqx.debug.assert_max_traces(max_traces=None)
def _block_jvp(params, tangent, study: Study, first):
    """The block's `_Moments` of q and of its derivative along `tangent` (5,)."""
    indices, valid = study.realizations.block_indices(first)

    def one(index):
        return eqx.filter_jvp(lambda p: study.outcome(p, index), (params,), (tangent,))

    q, dq = jax.vmap(one)(indices)
    return _Moments.of_block(q, q, dq, valid)


class _Moments(eqx.Module):
    """Centred moments over a set of realizations, merged block by block with Chan's
    pairwise formulas (no cancellation, unlike sums of squares): `count`; `q_mean`,
    `q_m2` of q (5,); `d_mean`, `d_m2` of the derivative d (the gradient of one
    objective's q, a PyTree like the parameters, or the five derivatives along a
    direction); `c_mean` of the q that pairs with d (that objective's, or all five) and
    `qd`, the co-moment sum (c - c_mean)(d - d_mean)."""

    count: Array
    q_mean: Array
    q_m2: Array
    c_mean: Array
    d_mean: object
    d_m2: object
    qd: object

    @classmethod
    def of_block(cls, q, c, d, valid) -> _Moments:
        count = jnp.sum(valid)
        safe = jnp.maximum(count, 1)

        def moments(x):
            weights = valid.reshape(valid.shape + (1,) * (x.ndim - 1))
            mean = jnp.sum(jnp.where(weights, x, 0.0), axis=0) / safe
            return mean, jnp.where(weights, x - mean, 0.0)

        q_mean, q_dev = moments(q)
        c_mean, c_dev = moments(c)
        d_pairs = jtu.tree_map(moments, d)
        is_pair = lambda x: isinstance(x, tuple)  # noqa: E731
        d_mean = jtu.tree_map(lambda pair: pair[0], d_pairs, is_leaf=is_pair)
        d_dev = jtu.tree_map(lambda pair: pair[1], d_pairs, is_leaf=is_pair)

        def co_moment(dev):
            paired = c_dev.reshape(c_dev.shape + (1,) * (dev.ndim - c_dev.ndim))
            return jnp.sum(paired * dev, axis=0)

        return cls(
            count=count,
            q_mean=q_mean,
            q_m2=jnp.sum(q_dev**2, axis=0),
            c_mean=c_mean,
            d_mean=d_mean,
            d_m2=jtu.tree_map(lambda dev: jnp.sum(dev**2, axis=0), d_dev),
            qd=jtu.tree_map(co_moment, d_dev),
        )

    def merge(self, other: _Moments) -> _Moments:
        """The moments of both sets (NumPy, on the host)."""
        na, nb = float(self.count), float(other.count)
        n = na + nb
        if nb == 0:
            return self
        if na == 0:
            return other
        weight = na * nb / n

        def mean(a, b):
            return a + (b - a) * (nb / n)

        delta_q = other.q_mean - self.q_mean
        delta_c = other.c_mean - self.c_mean

        def co_moment(a, b, ma, mb):
            delta = mb - ma
            paired = np.reshape(
                delta_c, np.shape(delta_c) + (1,) * (np.ndim(delta) - np.ndim(delta_c))
            )
            return a + b + paired * delta * weight

        return _Moments(
            count=np.asarray(n),
            q_mean=mean(self.q_mean, other.q_mean),
            q_m2=self.q_m2 + other.q_m2 + delta_q**2 * weight,
            c_mean=mean(self.c_mean, other.c_mean),
            d_mean=jtu.tree_map(mean, self.d_mean, other.d_mean),
            d_m2=jtu.tree_map(
                lambda a, b, ma, mb: a + b + (mb - ma) ** 2 * weight,
                self.d_m2,
                other.d_m2,
                self.d_mean,
                other.d_mean,
            ),
            qd=jtu.tree_map(co_moment, self.qd, other.qd, self.d_mean, other.d_mean),
        )


def trace_counts() -> dict[str, int]:
    """How often each block program has been traced (compiled) in this process."""
    return {
        name: eqx.debug.get_num_traces(fn)
        for name, fn in (
            ("values", _block_values),
            ("value_and_grad", _block_value_and_grad),
            ("jvp", _block_jvp),
        )
    }


class _DesignJob(AbstractBlockJob):
    """A study's block sums for an executor: `program` is `"values"` (the sums of q),
    `"value_and_grad"` (the `_Moments` of q and of the gradient of column `column`) or
    `"jvp"` (the `_Moments` of q and of its derivative along `tangent`)."""

    params: RocketParams
    study: Study
    program: str = eqx.field(static=True)
    column: Array | None = None
    tangent: RocketParams | None = None

    def realization_steps_per_block(self) -> int:
        return self.study.block * self.study.n_steps

    def prepare(self, devices: list):
        inputs = (self.params, self.study, self.column, self.tangent)
        return [jax.device_put(inputs, device) for device in devices]

    def run_block(self, prepared, block_id: int):
        """The block's results as NumPy: sums, or `_Moments`."""
        params, study, column, tangent = prepared[block_id % len(prepared)]
        first = jnp.asarray(block_id * study.block)
        if self.program == "values":
            out = _block_values(params, study, first)
        elif self.program == "value_and_grad":
            out = _block_value_and_grad(params, study, first, column)
        else:
            out = _block_jvp(params, tangent, study, first)
        return jax.device_get(out)


def _block_results(job: _DesignJob, executor: AbstractExecutor | None):
    """The job's block results in block order: on `executor`, or (None) one block after
    the other on the default device."""
    blocks = range(-(-job.study.n // job.study.block))
    if executor is not None:
        return executor.results(job, blocks)
    prepared = [(job.params, job.study, job.column, job.tangent)]
    return (job.run_block(prepared, block_id) for block_id in blocks)


def _finish(name: str, moment: float, tangent):
    """Objective value and its derivative (a number or a PyTree) from the mean of q."""
    if name not in _ROOT_OF_MEAN:
        return moment, tangent
    value = float(np.sqrt(max(moment, 0.0)))
    factor = 0.5 / value if value > 0.0 else 0.0
    return value, jtu.tree_map(lambda g: g * factor, tangent)


def _check_objective(name: str) -> int:
    if name not in OBJECTIVES:
        raise ParameterError(f"unknown objective {name!r}; choose from {', '.join(OBJECTIVES)}")
    return list(OBJECTIVES).index(name)


# ------------------------------------------------------------------------ public API


def evaluate(
    params: RocketParams, study: Study, executor: AbstractExecutor | None = None
) -> dict[str, float]:
    """Every objective's value, keyed by name (`executor`: where the blocks run, default
    one after the other on the default device; the sums are added in block order, so
    the values do not depend on it)."""
    job = _DesignJob(params, study, "values")
    total = sum(np.asarray(sums) for sums in _block_results(job, executor))
    means = np.asarray(total) / study.n
    return {
        name: _finish(name, float(mean), 0.0)[0]
        for name, mean in zip(OBJECTIVES, means, strict=True)
    }


@dataclasses.dataclass(frozen=True)
class Estimate:
    """A Monte Carlo estimate of an objective and its derivative, with standard errors.

    **Fields:** `value` and `value_stderr`; `derivative` and `derivative_stderr` (numbers
    for a forward-mode direction, `RocketParams` PyTrees of the gradient for reverse
    mode); `n`, the realizations. The standard errors come from the spread of the
    per-realization quantities q_i and their derivatives: sd / sqrt(n) for a mean; for
    a root of a mean, J = sqrt(m), by the delta method on (m, dm) with their sample
    covariance (`docs/commands/design.md#standard-errors`). The moments are merged
    block by block with Chan's pairwise formulas.
    """

    value: float
    value_stderr: float
    derivative: object
    derivative_stderr: object
    n: int


def _estimate(name: str, n: int, m, m2, dm, d_m2, qd) -> tuple:
    """`(value, value_stderr, derivative, derivative_stderr)` of objective `name` from
    the mean m and M2 of q, the mean dm and M2 of its derivative and their co-moment."""
    if n < 2:
        nan = np.full_like(np.asarray(dm, dtype=float), np.nan)
        se_m, se_d, covariance = np.nan, nan, nan
    else:
        se_m = np.sqrt(np.maximum(m2, 0.0) / (n - 1) / n)
        se_d = np.sqrt(np.maximum(d_m2, 0.0) / (n - 1) / n)
        covariance = qd / (n - 1) / n  # Cov(mean q, mean d)
    if name not in _ROOT_OF_MEAN:
        return m, se_m, dm, se_d
    value = np.sqrt(np.maximum(m, 0.0))
    if not value > 0.0:
        return value, np.nan, np.zeros_like(dm), np.full_like(np.asarray(se_d), np.nan)
    a = -dm / (4.0 * m * value)  # d(dJ)/dm for dJ = dm / (2 sqrt(m))
    b = 1.0 / (2.0 * value)  # d(dJ)/d(dm)
    variance = a**2 * se_m**2 + b**2 * se_d**2 + 2.0 * a * b * covariance
    return value, se_m / (2.0 * value), dm * b, np.sqrt(np.maximum(variance, 0.0))


def _merged(job: _DesignJob, executor) -> _Moments:
    total = None
    for moments in _block_results(job, executor):
        total = moments if total is None else total.merge(moments)
    return total


def estimate_with_grad(
    params: RocketParams, objective: str, study: Study, executor: AbstractExecutor | None = None
) -> Estimate:
    """`objective`, its gradient with respect to every float field (reverse mode) and
    both standard errors, as an `Estimate` (`executor`: as for `evaluate`)."""
    column = _check_objective(objective)
    job = _DesignJob(params, study, "value_and_grad", column=jnp.asarray(column))
    total = _merged(job, executor)
    n = study.n
    m, m2 = total.q_mean[column], total.q_m2[column]
    value, value_se, _, _ = _estimate(objective, n, m, m2, 0.0, 0.0, 0.0)
    leaves = [
        _estimate(objective, n, m, m2, dm, d_m2, qd)
        for dm, d_m2, qd in zip(
            *(jtu.tree_leaves(t) for t in (total.d_mean, total.d_m2, total.qd)), strict=True
        )
    ]
    structure = jtu.tree_structure(total.d_mean)
    gradient = jtu.tree_unflatten(structure, [np.asarray(leaf[2]) for leaf in leaves])
    gradient_se = jtu.tree_unflatten(structure, [np.asarray(leaf[3]) for leaf in leaves])
    return Estimate(float(value), float(value_se), gradient, gradient_se, n)


def value_and_grad(
    params: RocketParams, objective: str, study: Study, executor: AbstractExecutor | None = None
):
    """Value of `objective` and its gradient with respect to every float field
    (`executor`: as for `evaluate`; `estimate_with_grad` adds standard errors).

    **Returns:** `(value, gradient)`, the gradient a `RocketParams` whose fields hold
    d objective / d field (reverse mode); read one with
    `params.get_value(gradient, "nozzle.exit_radius")`.
    """
    estimate = estimate_with_grad(params, objective, study, executor)
    return estimate.value, estimate.derivative


def estimates_along(
    params: RocketParams,
    direction: RocketParams,
    study: Study,
    executor: AbstractExecutor | None = None,
) -> dict[str, Estimate]:
    """Every objective and its derivative along `direction` (forward mode), with
    standard errors: `{objective: Estimate}` (`executor`: as for `evaluate`)."""
    total = _merged(_DesignJob(params, study, "jvp", tangent=direction), executor)
    estimates = {}
    for k, name in enumerate(OBJECTIVES):
        value, value_se, derivative, derivative_se = _estimate(
            name,
            study.n,
            total.q_mean[k],
            total.q_m2[k],
            total.d_mean[k],
            total.d_m2[k],
            total.qd[k],
        )
        estimates[name] = Estimate(
            float(value), float(value_se), float(derivative), float(derivative_se), study.n
        )
    return estimates


def value_and_derivative(
    params: RocketParams,
    direction: RocketParams,
    study: Study,
    executor: AbstractExecutor | None = None,
):
    """Every objective and its derivative along `direction` (forward mode; `executor`:
    as for `evaluate`; `estimates_along` adds standard errors).

    **Arguments:** `direction`: a tangent with the structure of `params`, e.g.
    `parameter_direction(params, "nozzle.exit_radius")`.

    **Returns:** `(values, derivatives)`, two dicts keyed by objective name.
    """
    estimates = estimates_along(params, direction, study, executor)
    values = {name: e.value for name, e in estimates.items()}
    return values, {name: e.derivative for name, e in estimates.items()}


def parameter_direction(params: RocketParams, name: str, scale: float = 1.0) -> RocketParams:
    """The tangent that moves field `name` (`section.field`) at rate `scale`, nothing else."""
    get_value(params, name)  # raises ParameterError for an unknown name
    zeros = jtu.tree_map(jnp.zeros_like, params)
    section, field = name.split(".")
    return eqx.tree_at(
        lambda p: getattr(getattr(p, section), field), zeros, jnp.asarray(scale, float)
    )


def physical_parameters(params: RocketParams) -> list[str]:
    """The float fields a sensitivity table covers (every `section.field` that is set)."""
    return [name for name in field_names(params) if get_value(params, name) is not None]


@dataclasses.dataclass(frozen=True)
class Sensitivity:
    """Elasticities e = (dJ/dp) p / J of each objective J to each parameter p.

    **Fields:** `parameters` (names), `values` (parameter values), `objectives` (names),
    `objective_values` (J), `gradients` and `elasticities`, arrays (objectives,
    parameters); an elasticity is NaN where J = 0.
    """

    parameters: tuple[str, ...]
    values: np.ndarray
    objectives: tuple[str, ...]
    objective_values: np.ndarray
    gradients: np.ndarray
    elasticities: np.ndarray

    def table(self) -> str:
        """A markdown table: one row per parameter, one column per objective."""
        head = "| parameter | value | " + " | ".join(self.objectives) + " |"
        rule = "| --- | --- | " + " | ".join("---" for _ in self.objectives) + " |"
        rows = [head, rule]
        for j, name in enumerate(self.parameters):
            cells = " | ".join(f"{e:.4g}" for e in self.elasticities[:, j])
            rows.append(f"| {name} | {self.values[j]:.6g} | {cells} |")
        return "\n".join(rows)

    def as_dict(self) -> dict:
        return {
            "parameters": list(self.parameters),
            "parameter_values": self.values.tolist(),
            "objectives": {
                name: {
                    "value": float(self.objective_values[i]),
                    "gradient": dict(zip(self.parameters, self.gradients[i].tolist(), strict=True)),
                    "elasticity": dict(
                        zip(self.parameters, _json_floats(self.elasticities[i]), strict=True)
                    ),
                }
                for i, name in enumerate(self.objectives)
            },
        }


def _json_floats(values) -> list:
    return [float(v) if np.isfinite(v) else None for v in values]


def sensitivity(
    params: RocketParams,
    study: Study,
    objectives=tuple(OBJECTIVES),
    progress: AbstractProgressMeter | None = None,
    executor: AbstractExecutor | None = None,
) -> Sensitivity:
    """Elasticities of `objectives` to every physical parameter (one reverse pass each;
    `executor`: as for `evaluate`)."""
    names = physical_parameters(params)
    values = np.array([float(get_value(params, name)) for name in names])
    objective_values, gradients = [], []
    progress = NoProgressMeter() if progress is None else progress
    for objective in progress.open(objectives, label="sensitivity"):
        value, grads = value_and_grad(params, objective, study, executor)
        objective_values.append(value)
        gradients.append([float(np.asarray(get_value(grads, name))) for name in names])
    objective_values = np.asarray(objective_values)
    gradients = np.asarray(gradients)
    with np.errstate(divide="ignore", invalid="ignore"):
        elasticities = np.where(
            objective_values[:, None] != 0.0,
            gradients * values[None, :] / objective_values[:, None],
            np.nan,
        )
    return Sensitivity(
        parameters=tuple(names),
        values=values,
        objectives=tuple(objectives),
        objective_values=objective_values,
        gradients=gradients,
        elasticities=elasticities,
    )
